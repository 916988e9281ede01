//! `coordinator run`: one learning run, in this process (`--transport local`,
//! the default) or handed to a `sim-world` and one `robot-agent` per robot over
//! zenoh; then the final test, the files, and one line of what the robots did.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::Args;

use crate::cli::progress::RunProgress;
use crate::run::config::{Overrides, RunConfig};
use crate::run::output::{write_run, write_stalled, StalledSummary, Summary};
use crate::run::record::{record_local, Keep, RecordOptions};
use crate::run::result::{Progress, RunResult};
use crate::run::zenoh::Outcome;

/// Flags of `coordinator run`. Flags override the TOML file; both default to the
/// study's baseline (Np 100, Ni 50, te 150 s, Nre 1, 1 robot, 1 m arena).
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Experiment file (TOML, see experiments/baseline.toml).
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Values on top of the file's.
    #[command(flatten)]
    pub set: Overrides,
    /// Output folder [default: runs/NAME-seedSEED].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Threads simulating evaluation slots at once; the result does not depend on it
    /// [default: all cores].
    #[arg(long, value_name = "J")]
    pub threads: Option<usize>,
    /// Also record the final test's trajectories (DIR/trajectories.csv; local only).
    #[arg(long)]
    pub trajectories: bool,
    /// `local`: every robot in this process; `zenoh`: hand the experiment to a
    /// `sim-world` and one `robot-agent` per robot over zenoh (see launch/spawn.sh).
    #[arg(long, value_enum, default_value = "local")]
    pub transport: Transport,
    /// Run name on the bus (zenoh): the key prefix `swarm/<run>/` [default: the run's name].
    #[arg(long = "run", value_name = "NAME")]
    pub bus_run: Option<String>,
    /// Seconds to wait for the world and the agents (zenoh).
    #[arg(long, default_value_t = 60)]
    pub patience: u64,
    /// Seconds with no report from any agent after which a run over zenoh is a
    /// stall: it ends with an error that says what it waited for (which
    /// iteration, which agents, whether the world is up), written to
    /// DIR/stalled.json. [default: ten times the simulated time one iteration
    /// takes an agent, at least 60; 0: never]
    #[arg(long, value_name = "SECONDS")]
    pub stall_after: Option<f64>,
    /// Serve the live view of this run on ADDR (e.g. 127.0.0.1:8080; port 0
    /// picks a free one), as `coordinator view` does, for a local or a zenoh
    /// run; the page stays up after the run until Ctrl-C.
    #[arg(long, value_name = "ADDR")]
    pub view: Option<std::net::SocketAddr>,
    /// Zenoh session flags.
    #[command(flatten)]
    pub zenoh: bus::ZenohArgs,
    /// No progress display.
    #[arg(long, short)]
    pub quiet: bool,
}

/// How a run's robots are driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// In this process.
    Local,
    /// Separate processes over zenoh.
    Zenoh,
}

/// Builds the run configuration from the file and the flags, validated.
pub fn run_config(a: &RunArgs) -> anyhow::Result<RunConfig> {
    let mut c = match &a.config {
        Some(path) => RunConfig::from_toml_file(path)?,
        None => RunConfig::default(),
    };
    c.apply(&a.set);
    c.validate().context("invalid run configuration")?;
    Ok(c)
}

/// The default output folder of a run, for scripts and tests.
pub fn default_out(config: &RunConfig) -> PathBuf {
    Path::new("runs").join(format!("{}-seed{}", config.name, config.seed))
}

impl RunArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        let config = run_config(&self)?;
        let out = self.out.clone().unwrap_or_else(|| default_out(&config));
        let threads = self.threads.unwrap_or_else(super::cores).max(1);
        if !self.quiet {
            eprintln!(
                "run `{}`: {} robot(s), Np {}, Ni {}, te {} s, Nre {}, arena {} m, seed {}; \
                 t_tot {:.0} s, t_wc {:.0} s simulated; {} thread(s)",
                config.name,
                config.robots,
                config.pso.population,
                config.pso.iterations,
                config.eval_span_s,
                config.pso.reevals,
                config.world.arena_side,
                config.seed,
                config.total_evaluation_time_s(),
                config.wall_clock_evaluation_time_s(),
                threads
            );
        }
        let progress = RunProgress::new(self.quiet);
        match self.transport {
            Transport::Local => self.local(&config, &out, threads, &progress),
            Transport::Zenoh => self.zenoh(&config, &out, &progress),
        }
    }

    fn local(
        &self,
        config: &RunConfig,
        out: &Path,
        threads: usize,
        progress: &RunProgress,
    ) -> anyhow::Result<()> {
        if self.zenoh.secure.is_some() {
            bail!("`--secure` secures the zenoh bus: it needs `--transport zenoh`");
        }
        if !config.body.kind.needs_world() {
            bail!(
                "`body.kind = \"{}\"`: real bodies learn over zenoh (`--transport zenoh`, with one \
                 `robot-agent --body {}` per robot and no sim-world)",
                config.body.kind,
                config.body.kind
            );
        }
        let view = self
            .view
            .map(|addr| LocalView::start(&config.name, addr))
            .transpose()?;
        let feed = view.as_ref().map(|v| {
            crate::view::local::LocalFeed::new(
                progress,
                v.hub.clone(),
                config.robots as u32,
                config.pso.population,
                10.0,
            )
        });
        let shown: &dyn Progress = match &feed {
            Some(f) => f,
            None => progress,
        };
        // The final test is always recorded, to measure what the robots did;
        // trajectories.csv is written only when asked for.
        let options = RecordOptions {
            threads,
            behaviour_interval_s: 1.0,
            keep: if self.trajectories {
                Keep::All
            } else {
                Keep::None
            },
        };
        let recorded = record_local(config, &options, shown, out)?;
        print_outcome(out, &recorded.summary);
        match view {
            Some(v) => v.linger(),
            None => Ok(()),
        }
    }

    fn zenoh(&self, config: &RunConfig, out: &Path, progress: &RunProgress) -> anyhow::Result<()> {
        let run = self.bus_run.clone().unwrap_or_else(|| config.name.clone());
        super::bus_run_name(&run)?;
        let save = Files {
            out: Some(out.to_path_buf()),
        };
        super::async_runtime()?.block_on(async {
            let session = crate::run::zenoh::open(config, &run, &self.zenoh).await?;
            let hub = self
                .view
                .map(|_| std::sync::Arc::new(crate::view::Hub::new(&run)));
            let _feed = match &hub {
                Some(hub) => crate::view::server::feed(&session, hub.clone()).await?,
                None => Vec::new(),
            };
            let patience = std::time::Duration::from_secs(self.patience);
            let stall = crate::run::zenoh::StallAfter::from_flag(self.stall_after)?;
            let learning = async {
                crate::run::zenoh::run_zenoh(
                    &session, config, &run, patience, stall, progress, &save,
                )
                .await
            };
            match (self.view, hub) {
                (Some(addr), Some(hub)) => {
                    let (bound, serve) = crate::view::server::bind(hub, addr).await?;
                    super::announce_view(&run, bound);
                    let serve = tokio::spawn(serve);
                    learning.await?;
                    eprintln!("the run is over; the view stays up at http://{bound}/ until Ctrl-C");
                    tokio::select! {
                        r = serve => r.context("the view's server")?,
                        r = super::stopped() => r,
                    }
                }
                _ => learning.await.map(|_| ()),
            }
        })
    }
}

/// Where a run over zenoh (`run` and `attach`) writes how it ended: `out`, or
/// the configuration's default folder.
pub(super) struct Files {
    /// The folder, if given.
    pub(super) out: Option<PathBuf>,
}

impl Files {
    fn dir(&self, config: &RunConfig) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| super::default_out(config))
    }
}

impl crate::run::zenoh::Saver for Files {
    fn finished(&self, config: &RunConfig, outcome: &Outcome) -> anyhow::Result<()> {
        save_zenoh(&self.dir(config), outcome)
    }

    /// A stalled run's `summary.json` says so ([`StalledSummary`]), with the
    /// iterations done in `iterations.csv` and the stall alone in
    /// `stalled.json` ([`write_stalled`]).
    fn stalled(
        &self,
        config: &RunConfig,
        stall: &crate::run::follower::Stall,
        rows: &[crate::run::rows::IterationRow],
    ) {
        let out = self.dir(config);
        let summary = StalledSummary::of(config, stall, rows);
        match write_stalled(&out, rows, &summary) {
            Ok(()) => eprintln!(
                "the run stalled after {} iteration(s): wrote {}/summary.json (\"outcome\": \"stalled\"), \
                 iterations.csv and stalled.json",
                summary.iterations_completed,
                out.display()
            ),
            Err(w) => eprintln!("could not write the stalled run's files in {}: {w:#}", out.display()),
        }
    }
}

/// Writes and prints the outcome of a run over zenoh (`run` and `attach`).
pub(super) fn save_zenoh(out: &Path, outcome: &Outcome) -> anyhow::Result<()> {
    let mut summary = Summary::of(&outcome.result, "zenoh", outcome.faults.clone());
    summary.dropped_messages = outcome.dropped;
    summary.holders = outcome
        .holders
        .iter()
        .map(|(r, ps)| (r.to_string(), ps.clone()))
        .collect();
    summary.tick_timing = outcome
        .timing
        .iter()
        .map(|(r, t)| (r.to_string(), t.clone()))
        .collect();
    for (r, t) in &outcome.timing {
        eprintln!(
            "robot {r}: {} ticks of {:.0} ms, late {:.2} ms on average, {:.2} ms at most, {} over a \
             period, {} deadlines skipped, {} body errors",
            t.ticks,
            t.period_s * 1e3,
            t.mean_late_s * 1e3,
            t.max_late_s * 1e3,
            t.over_period,
            t.skipped,
            t.bus_errors
        );
    }
    write(out, &outcome.result, &summary)
}

fn write(out: &Path, result: &RunResult, summary: &Summary) -> anyhow::Result<()> {
    write_run(out, result, summary)?;
    print_outcome(out, summary);
    Ok(())
}

/// Prints a written run's outcome: its final test, what the robots did, where.
fn print_outcome(out: &Path, summary: &Summary) {
    println!(
        "final fitness {:.4} ± {:.4} over {} evaluations (best during learning {:.4}, particle {}); \
         {:.1} s wall for {:.0} s simulated",
        summary.final_fitness_mean,
        summary.final_fitness_std,
        summary.final_values,
        summary.best_fitness,
        summary.best_particle,
        summary.wall_seconds,
        summary.simulated_seconds
    );
    if let Some(m) = &summary.behaviour {
        println!("{}", m.line());
        if let Some(w) = m.warning() {
            println!("{w}");
        }
    }
    for m in &summary.membership {
        let what = match m.event.as_str() {
            "leave" => "left (a planned leave); its particles adopted",
            "join" => "joined the run; its share of the particles handed to it",
            _ => "came back; particles handed back",
        };
        println!(
            "robot {} {what} at {:.1} s simulated (tick {}): {:?}",
            m.robot, m.sim_s, m.tick, m.particles
        );
    }
    println!("wrote {}/summary.json and iterations.csv", out.display());
}

/// The live view of a local run: its server on a runtime of its own, beside
/// the synchronous driver.
struct LocalView {
    runtime: tokio::runtime::Runtime,
    hub: std::sync::Arc<crate::view::Hub>,
    url: String,
}

impl LocalView {
    fn start(run: &str, addr: std::net::SocketAddr) -> anyhow::Result<LocalView> {
        let runtime = super::async_runtime()?;
        let hub = std::sync::Arc::new(crate::view::Hub::new(run));
        let (bound, serve) = runtime.block_on(crate::view::server::bind(hub.clone(), addr))?;
        runtime.spawn(serve);
        super::announce_view(run, bound);
        Ok(LocalView {
            runtime,
            hub,
            url: format!("http://{bound}/"),
        })
    }

    /// Keeps the page up after the run (a local run is over in seconds).
    fn linger(self) -> anyhow::Result<()> {
        eprintln!(
            "the run is over; the view stays up at {} until Ctrl-C",
            self.url
        );
        self.runtime.block_on(super::stopped())
    }
}
