//! `coordinator leave`: a planned leave of one robot asked over the bus (a
//! battery swap, SPEC §9.3), from any host that reaches the run, without the
//! agent's process id.

use clap::Args;

/// Flags of `coordinator leave`.
#[derive(Debug, Args)]
pub struct LeaveArgs {
    /// Run name on the bus, as given to `run --run` (launch/spawn.sh prints it).
    #[arg(long = "run", value_name = "NAME")]
    pub bus_run: String,
    /// The robot that leaves.
    #[arg(long, value_name = "K")]
    pub robot: protocol::RobotId,
    /// Seconds to wait for the run, the robot's agent and its leaving notice.
    #[arg(long, default_value_t = 30)]
    pub patience: u64,
    /// Zenoh session flags (connect to the run's world, tcp/127.0.0.1:7447 by
    /// default; `--secure DIR` with the run's certificates: only the
    /// coordinator's may ask).
    #[command(flatten)]
    pub zenoh: bus::ZenohArgs,
}

impl LeaveArgs {
    /// Runs it: prints the notice as one JSON line on stdout, and what it means
    /// on stderr.
    pub fn execute(self) -> anyhow::Result<()> {
        super::bus_run_name(&self.bus_run)?;
        let run = &self.bus_run;
        let notice = super::async_runtime()?.block_on(async {
            let session = crate::run::zenoh::open_attach(run, &self.zenoh).await?;
            crate::run::zenoh::ask_to_leave(
                &session,
                run,
                self.robot,
                std::time::Duration::from_secs(self.patience),
            )
            .await
        })?;
        println!(
            "{}",
            serde_json::json!({
                "event": "left",
                "run": run,
                "robot": notice.robot,
                "tick": notice.tick,
                "particles": notice.particles,
            })
        );
        eprintln!(
            "robot {} left run `{run}` after world tick {}: its particles {:?} go to the others; \
             `robot-agent --run {run} --id {} --rejoin` brings it back (launch/spawn.sh does \
             it after --away seconds)",
            notice.robot, notice.tick, notice.particles, notice.robot
        );
        Ok(())
    }
}
