//! `coordinator router`: a zenoh router for runs whose processes cannot reach
//! each other directly.

use anyhow::Context;
use clap::Args;

/// Flags of `coordinator router`.
#[derive(Debug, Args)]
pub struct RouterArgs {
    /// Endpoints to listen on (repeatable).
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/127.0.0.1:7447")]
    pub listen: Vec<String>,
    /// Liveliness lease in ms.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub lease_ms: u64,
}

impl RouterArgs {
    /// Runs it until Ctrl-C or SIGTERM.
    pub fn execute(self) -> anyhow::Result<()> {
        // A router relays everyone's traffic: it needs zenoh's own thread pools,
        // not the few-threads setting (`ZENOH_RUNTIME` handing zenoh's work to the
        // application's one worker) that launch/spawn.sh gives its processes. With
        // it, the router falls behind its clients' keep-alives and they all lose it.
        // (Still one thread here: zenoh reads the variable at its first use, below.)
        std::env::remove_var("ZENOH_RUNTIME");
        super::async_runtime()?.block_on(async {
            let session = bus::open_router(&self.listen, self.lease_ms).await?;
            // Tests and scripts wait for this line.
            println!(
                "{}",
                serde_json::json!({"event": "routing", "listen": self.listen, "zid": session.zid().to_string()})
            );
            eprintln!(
                "routing on {}: give every process `--mode client --connect {}`; Ctrl-C stops",
                self.listen.join(", "),
                self.listen[0]
            );
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                    .context("listening for SIGTERM")?;
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
            Ok(())
        })
    }
}
