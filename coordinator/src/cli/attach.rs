//! `coordinator attach`: takes over the books of a distributed run whose
//! coordinator died, from the agents' histories, and writes its results.

use std::path::PathBuf;

use clap::Args;

use crate::cli::progress::RunProgress;

/// Flags of `coordinator attach`.
#[derive(Debug, Args)]
pub struct AttachArgs {
    /// Run name on the bus, as given to `run --run` (launch/spawn.sh prints it).
    #[arg(long = "run", value_name = "NAME")]
    pub bus_run: String,
    /// Output folder [default: runs/NAME-seedSEED of the run's configuration].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seconds to wait for an agent of the run to answer.
    #[arg(long, default_value_t = 30)]
    pub patience: u64,
    /// Seconds with no report after which the run is a stall (as for `run`):
    /// the error says what it waited for. [default: ten times the simulated
    /// time one iteration takes an agent, at least 60; 0: never]
    #[arg(long, value_name = "SECONDS")]
    pub stall_after: Option<f64>,
    /// Zenoh session flags (connect to the run's world, tcp/127.0.0.1:7447 by default).
    #[command(flatten)]
    pub zenoh: bus::ZenohArgs,
    /// No progress display.
    #[arg(long, short)]
    pub quiet: bool,
}

impl AttachArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        super::bus_run_name(&self.bus_run)?;
        let progress = RunProgress::new(self.quiet);
        super::async_runtime()?.block_on(async {
            let session = crate::run::zenoh::open_attach(&self.bus_run, &self.zenoh).await?;
            crate::run::zenoh::attach_zenoh(
                &session,
                &self.bus_run,
                std::time::Duration::from_secs(self.patience),
                crate::run::zenoh::StallAfter::from_flag(self.stall_after)?,
                &progress,
                &super::run::Files {
                    out: self.out.clone(),
                },
            )
            .await
        })?;
        Ok(())
    }
}
