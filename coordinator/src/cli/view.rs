//! `coordinator view`: the live view of any distributed run whose world it can
//! reach, in a browser, until Ctrl-C.

use std::path::PathBuf;

use clap::Args;

/// Flags of `coordinator view`.
#[derive(Debug, Args)]
pub struct ViewArgs {
    /// The run to watch (the key prefix `swarm/<run>/`; launch/spawn.sh prints it).
    #[arg(long = "run", value_name = "NAME")]
    pub bus_run: String,
    /// Where to serve the page (port 0 picks a free one; the address is printed).
    #[arg(long, default_value = "127.0.0.1:8080", value_name = "ADDR")]
    pub listen: std::net::SocketAddr,
    /// Zenoh endpoints to connect to (repeatable) [default: the world at tcp/127.0.0.1:7447].
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh endpoints to listen on (repeatable) [default: tcp/127.0.0.1:0].
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_listen: Vec<String>,
    /// A zenoh configuration file (JSON5); the flags above are applied on top.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// `peer` (a member of the run's mesh) or `client` (through the router given
    /// with `--connect`).
    #[arg(long, value_enum, default_value = "peer")]
    pub mode: bus::Mode,
    /// The run's certificate folder (`coordinator certs`): the view joins a
    /// secured swarm as `viewer`, which may only listen.
    #[arg(long, value_name = "DIR")]
    pub secure: Option<PathBuf>,
}

impl ViewArgs {
    /// The zenoh session flags these make (the page's own `--listen` is not one).
    pub fn zenoh(&self) -> bus::ZenohArgs {
        bus::ZenohArgs {
            connect: self.connect.clone(),
            listen: self.zenoh_listen.clone(),
            config: self.zenoh_config.clone(),
            lease_ms: 1000,
            mode: self.mode,
            secure: self.secure.clone(),
            identity: None,
        }
    }

    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        super::bus_run_name(&self.bus_run)?;
        super::async_runtime()?.block_on(async {
            let run = self.bus_run.clone();
            let zenoh = self.zenoh();
            let view = crate::view::server::watch(&run, &zenoh, self.listen, |bound| {
                super::announce_view(&run, bound)
            });
            tokio::select! {
                r = view => r,
                r = super::stopped() => r,
            }
        })
    }
}
