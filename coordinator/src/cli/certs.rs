//! `coordinator certs`: the certificates of a secured run.

use std::path::PathBuf;

use clap::Args;

/// Flags of `coordinator certs`.
#[derive(Debug, Args)]
pub struct CertsArgs {
    /// The run the certificates are for (the access control names its keys).
    #[arg(long = "run", value_name = "NAME")]
    pub bus_run: String,
    /// Robots of the run: one agent certificate each.
    #[arg(long)]
    pub robots: u16,
    /// The folder to make (owner-only; an old certificate folder is replaced).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// How long the certificates are valid: 90s, 30m, 12h, 7d, 1d12h (a link is
    /// closed when its certificate expires).
    #[arg(long, default_value = "12h", value_parser = crate::duration::parse_duration, value_name = "TIME")]
    pub valid_for: std::time::Duration,
    /// An address peers dial, put in every certificate (`ADDR`) or in one
    /// (`NAME=ADDR`, e.g. agent-3=10.0.0.13); repeatable. 127.0.0.1, ::1 and
    /// localhost are always in.
    #[arg(long, value_parser = crate::certs::parse_san, value_name = "[NAME=]ADDR")]
    pub san: Vec<(Option<String>, String)>,
}

impl CertsArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        super::bus_run_name(&self.bus_run)?;
        let mut issue = crate::certs::Issue {
            run: self.bus_run.clone(),
            robots: self.robots,
            valid_for: self.valid_for,
            sans: Vec::new(),
            sans_of: Default::default(),
        };
        for (name, addr) in self.san {
            match name {
                Some(n) => issue.sans_of.entry(n).or_default().push(addr),
                None => issue.sans.push(addr),
            }
        }
        let m = crate::certs::write(&issue, &self.out)?;
        let dir = self.out.display();
        println!(
            "certificates for run `{}` ({} robots) in {dir}, valid until {}",
            m.run, m.robots, m.not_after
        );
        println!("  every process needs {dir}/ca.pem and its own NAME.pem and NAME.key:");
        println!(
            "  world, coordinator, agent-0 … agent-{}, viewer (coordinator view)",
            m.robots - 1
        );
        println!(
            "  give each `--secure {dir}` and quic/ endpoints, e.g. sim-world --run {} --secure {dir} --listen quic/0.0.0.0:7447",
            m.run
        );
        Ok(())
    }
}
