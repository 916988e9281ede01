//! The command line of `coordinator`, one file per command (mini-redis's `cmd/`):
//! each holds its flags (`…Args`, validated by clap and by the library's types)
//! and an `execute` that calls the library one floor down (`run/`, `study/`,
//! `bench/`, `view/`) and prints what it did. No logic of its own lives here.

use clap::{Parser, Subcommand};

mod attach;
mod bench_lockstep;
mod bench_sim;
mod bench_study;
mod benchmark;
mod certs;
mod compare;
mod leave;
mod merge;
mod plan;
mod progress;
mod report;
mod router;
mod run;
mod sweep;
mod view;

pub use attach::AttachArgs;
pub use bench_lockstep::BenchLockstepArgs;
pub use bench_sim::BenchSimArgs;
pub use bench_study::BenchStudyArgs;
pub use benchmark::BenchmarkArgs;
pub use certs::CertsArgs;
pub use compare::CompareArgs;
pub use leave::LeaveArgs;
pub use merge::MergeArgs;
pub use plan::PlanArgs;
pub use report::{ImageFormat, ReportArgs};
pub use router::RouterArgs;
pub use run::{default_out, run_config, RunArgs, Transport};
pub use sweep::SweepArgs;
pub use view::ViewArgs;

/// Distributed multi-robot learning with noise-resistant particle swarm
/// optimisation: Khepera III robots learn obstacle avoidance.
#[derive(Debug, Parser)]
#[command(name = "coordinator", version)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// One learning run (robots sharing one arena) and the final test of the best
    /// controller; writes DIR/summary.json and DIR/iterations.csv.
    Run(Box<RunArgs>),
    /// Re-attaches to a distributed run whose coordinator died: gets the
    /// experiment and every report so far from the agents, follows the run to its
    /// end and writes its results as `run --transport zenoh` would have.
    Attach(AttachArgs),
    /// Asks one robot of a distributed run to leave as a planned leave (as
    /// SIGTERM to its agent does: a battery swap) and waits for its leaving
    /// notice; a new agent started with --rejoin brings it back.
    Leave(LeaveArgs),
    /// Independent runs of the swarm on a benchmark function; writes DIR/runs.csv.
    Benchmark(BenchmarkArgs),
    /// The guidelines of the study: population and iterations for a time budget.
    Plan(PlanArgs),
    /// The simulation's own speed: µs per control tick against bare Rapier.
    BenchSim(BenchSimArgs),
    /// The distributed lockstep's speed: ticks/s of the real sim-world with N
    /// robot-agents against a bare zenoh echo floor (starts the binaries next to
    /// this one).
    BenchLockstep(BenchLockstepArgs),
    /// What a robot-tick of real learning costs (one thread, 1/2/4/8 robots)
    /// against the bare Rapier step of the same motion, and the projected wall
    /// time of every experiments/fig*.toml sweep.
    BenchStudy(BenchStudyArgs),
    /// Every point × run of an experiment (experiments/fig*.toml), resumable.
    Sweep(SweepArgs),
    /// Joins the folders of several shards of one sweep into one.
    Merge(MergeArgs),
    /// Two tables of runs (sweep or benchmark folders, or their runs.csv)
    /// compared point by point and measure by measure, by the Mann-Whitney U
    /// and Kolmogorov-Smirnov tests: are the results after a change the same
    /// as before?
    Compare(CompareArgs),
    /// Figures, tables and tests of a sweep folder, as markdown with images.
    Report(ReportArgs),
    /// A zenoh router for runs whose processes cannot reach each other directly
    /// (a lab network with multicast off, robots on another subnet): start it,
    /// then give every process `--mode client --connect ENDPOINT`.
    Router(RouterArgs),
    /// The live view of a distributed run in a browser: the arena drawn to
    /// scale with every robot's heading and IR rays, each agent's state, the
    /// learning curve and the faults, from the run's telemetry.
    View(ViewArgs),
    /// Certificates for a secured run (`--secure DIR` on every process): a CA
    /// for the run and a short-lived certificate per process (world,
    /// coordinator, agent-0 … agent-{N−1}, viewer). The CA's key is not kept.
    Certs(CertsArgs),
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run(a) => a.execute(),
        Command::Attach(a) => a.execute(),
        Command::Leave(a) => a.execute(),
        Command::Benchmark(a) => a.execute(),
        Command::Plan(a) => a.execute(),
        Command::BenchSim(a) => a.execute(),
        Command::BenchLockstep(a) => a.execute(),
        Command::BenchStudy(a) => a.execute(),
        Command::Sweep(a) => a.execute(),
        Command::Merge(a) => a.execute(),
        Command::Compare(a) => a.execute(),
        Command::Report(a) => a.execute(),
        Command::Router(a) => a.execute(),
        Command::View(a) => a.execute(),
        Command::Certs(a) => a.execute(),
    }
}

/// This machine's cores: the default of every `--jobs` and `--threads`.
fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The runtime of the zenoh transport and the live view (zenoh needs a
/// multi-thread one).
fn async_runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    use anyhow::Context;
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting the async runtime")
}

/// Until Ctrl-C or SIGTERM.
async fn stopped() -> anyhow::Result<()> {
    use anyhow::Context;
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("listening for SIGTERM")?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
    Ok(())
}

/// Tells where a live view is: a JSON line on stdout (scripts and tests wait
/// for it) and a sentence on stderr.
fn announce_view(run: &str, bound: std::net::SocketAddr) {
    let url = format!("http://{bound}/");
    println!(
        "{}",
        serde_json::json!({"event": "view", "run": run, "url": url})
    );
    eprintln!("the live view of run `{run}`: open {url}");
}

/// A run name for the bus, checked: it is a chunk of every key.
fn bus_run_name(run: &str) -> anyhow::Result<()> {
    if !protocol::is_run_name(run) {
        anyhow::bail!(
            "`--run {run}`: use 1 to 64 letters, digits, `-` or `_` (it is a chunk of every key)"
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_is_well_formed() {
        // clap checks every subcommand's flags (unique names, valid defaults).
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }

    #[test]
    fn view_takes_its_page_address_and_zenoh_endpoints_apart() {
        let cli = Cli::try_parse_from([
            "coordinator",
            "view",
            "--run",
            "r1",
            "--listen",
            "127.0.0.1:0",
            "--connect",
            "tcp/127.0.0.1:7000",
        ])
        .unwrap();
        let Command::View(v) = cli.command else {
            panic!("not view")
        };
        assert_eq!(v.listen.port(), 0);
        assert_eq!(v.zenoh().connect, ["tcp/127.0.0.1:7000"]);
        assert!(v.zenoh().listen.is_empty());
    }
}
