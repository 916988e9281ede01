//! `coordinator bench-lockstep`: ticks per second of the real distributed
//! lockstep against a bare zenoh echo floor.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;

/// Flags of `coordinator bench-lockstep`.
#[derive(Debug, Args)]
pub struct BenchLockstepArgs {
    /// Robot counts to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub robots: Vec<usize>,
    /// Ticks of each floor measurement.
    #[arg(long, default_value_t = 5000)]
    pub floor_ticks: u64,
    /// Particles per robot in the real run.
    #[arg(long, default_value_t = 2)]
    pub particles_per_robot: u32,
    /// Iterations of the real run.
    #[arg(long, default_value_t = 2)]
    pub iterations: u32,
    /// Evaluation span of the real run, s.
    #[arg(long, default_value_t = 10.0)]
    pub eval_span: f64,
    /// The real run's telemetry: `off` (none sent), `idle` (the default of a
    /// run, nobody subscribed) or `watched` (a `coordinator view` subscribed).
    #[arg(long, value_enum, default_value = "idle")]
    pub telemetry: crate::bench::lockstep::Telemetry,
    /// Also run each real run secured (`--secure`: QUIC with TLS 1.3, mutual authentication,
    /// access control; certificates made in the logs folder), right after the
    /// plain one, and print its ticks/s beside.
    #[arg(long)]
    pub secure: bool,
    /// Folder for every process's log [default: a temporary folder].
    #[arg(long, value_name = "DIR")]
    pub logs: Option<PathBuf>,
    /// Print a JSON array.
    #[arg(long)]
    pub json: bool,
}

impl BenchLockstepArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        let a = self;
        if a.robots.is_empty() || a.robots.contains(&0) {
            bail!("`--robots` needs robot counts of at least 1, e.g. 1,2,4,8");
        }
        if a.floor_ticks == 0 || a.particles_per_robot == 0 || a.iterations == 0 {
            bail!("`--floor-ticks`, `--particles-per-robot` and `--iterations` must be at least 1");
        }
        if !(a.eval_span.is_finite() && a.eval_span > 0.0) {
            bail!("`--eval-span` must be positive");
        }
        let binaries = crate::bench::lockstep::Binaries::next_to_me()?;
        let logs = a.logs.clone().unwrap_or_else(|| {
            std::env::temp_dir().join(format!("bench-lockstep-{}", std::process::id()))
        });
        std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
        let real = crate::bench::lockstep::RealRun {
            particles_per_robot: a.particles_per_robot,
            iterations: a.iterations,
            eval_span_s: a.eval_span,
            telemetry: a.telemetry,
            secure: a.secure,
        };
        if !a.json {
            eprintln!("logs in {}", logs.display());
            println!(
                "{:>6} {:>16} {:>16} {:>8} {:>12}{}",
                "robots",
                "floor ticks/s",
                "real ticks/s",
                "ratio",
                "real ticks",
                if a.secure {
                    format!(" {:>16} {:>14}", "secured ticks/s", "secured/real")
                } else {
                    String::new()
                }
            );
        }
        let json = a.json;
        let rows = crate::bench::lockstep::bench(
            &binaries,
            &a.robots,
            a.floor_ticks,
            &real,
            &logs,
            |row| {
                if !json {
                    println!(
                        "{:>6} {:>16.0} {:>16.0} {:>8.2} {:>12}{}",
                        row.robots,
                        row.floor_ticks_per_s,
                        row.real_ticks_per_s,
                        row.ratio,
                        row.real_ticks,
                        row.secured_ticks_per_s.map_or(String::new(), |s| format!(
                            " {:>16.0} {:>14.2}",
                            s,
                            s / row.real_ticks_per_s
                        ))
                    );
                }
            },
        )?;
        if a.json {
            println!("{}", serde_json::to_string_pretty(&rows)?);
        }
        Ok(())
    }
}
