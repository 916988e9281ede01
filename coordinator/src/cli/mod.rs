//! The command line of `coordinator`: argument types, progress display, and the
//! dispatch to the library. Output files and printing live here; logic does not.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use anyhow::{bail, Context};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use robot_agent::{Function, PsoParams};

use crate::run::config::RunConfig;
use crate::run::local::{run_learning, LocalOptions, Progress};
use crate::run::output::{write_atomic, write_run, Summary};
use crate::run::rows::IterationRow;
use crate::study::functions::{minimise, percentile, FunctionRun};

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
    /// How long the certificates are valid: 90s, 30m, 12h, 7d (a link is
    /// closed when its certificate expires).
    #[arg(long, default_value = "12h", value_parser = crate::certs::parse_duration, value_name = "TIME")]
    pub valid_for: std::time::Duration,
    /// An address peers dial, put in every certificate (`ADDR`) or in one
    /// (`NAME=ADDR`, e.g. agent-3=10.0.0.13); repeatable. 127.0.0.1, ::1 and
    /// localhost are always in.
    #[arg(long, value_parser = crate::certs::parse_san, value_name = "[NAME=]ADDR")]
    pub san: Vec<(Option<String>, String)>,
}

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
    fn zenoh(&self) -> bus::ZenohArgs {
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
}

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

/// Flags of `coordinator sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// The experiment file, e.g. experiments/fig6.toml.
    #[arg(value_name = "EXPERIMENT.toml")]
    pub experiment: PathBuf,
    /// Runs per point [default: the file's, 100 as in the study].
    #[arg(long)]
    pub runs: Option<u32>,
    /// Runs at once [default: all cores].
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Only the K-th of M parts (1-based), to spread a sweep over machines.
    #[arg(long, value_name = "K/M")]
    pub shard: Option<crate::study::sweep::Shard>,
    /// Output folder [default: runs/sweep-NAME]; rerun with the same folder to resume.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the size of the sweep (points, runs, simulated time) and run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// No progress display.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Flags of `coordinator merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Shard folders (outputs of `coordinator sweep --shard K/M`).
    #[arg(required = true, value_name = "SHARD_DIR")]
    pub shards: Vec<PathBuf>,
    /// The merged folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Flags of `coordinator report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A sweep folder, or a folder of sweep folders (one report each).
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// Image format.
    #[arg(long, value_enum, default_value = "png")]
    pub format: ImageFormat,
}

/// Image format of `coordinator report`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ImageFormat {
    /// Bitmap.
    Png,
    /// Vector.
    Svg,
}

impl From<ImageFormat> for crate::study::report::Format {
    fn from(f: ImageFormat) -> Self {
        match f {
            ImageFormat::Png => crate::study::report::Format::Png,
            ImageFormat::Svg => crate::study::report::Format::Svg,
        }
    }
}

/// Flags of `coordinator run`. Flags override the TOML file; both default to the
/// study's baseline (Np 100, Ni 50, te 150 s, Nre 1, 1 robot, 1 m arena).
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Experiment file (TOML, see experiments/baseline.toml).
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Robots learning at once in the arena.
    #[arg(long, value_name = "N")]
    pub robots: Option<usize>,
    /// Population size Np.
    #[arg(long, value_name = "NP")]
    pub population: Option<u32>,
    /// Iterations Ni.
    #[arg(long, value_name = "NI")]
    pub iterations: Option<u32>,
    /// Evaluation span te in seconds.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub eval_span: Option<f64>,
    /// Re-evaluations of each personal best per iteration, Nre.
    #[arg(long, value_name = "NRE")]
    pub reevals: Option<u32>,
    /// Side of the square arena in metres.
    #[arg(long, value_name = "METRES", allow_negative_numbers = true)]
    pub arena: Option<f64>,
    /// Run seed (every random stream derives from it).
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Evaluations of the final test.
    #[arg(long, value_name = "N")]
    pub final_evals: Option<u32>,
    /// Span of each final-test evaluation in seconds.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub final_span: Option<f64>,
    /// Run name (default from the file, else `run`).
    #[arg(long)]
    pub name: Option<String>,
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
    /// Zenoh session flags (connect to the run's world, tcp/127.0.0.1:7447 by default).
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

/// Flags of `coordinator benchmark`.
#[derive(Debug, Args)]
pub struct BenchmarkArgs {
    /// sphere, rosenbrock, rastrigin or griewank.
    #[arg(long)]
    pub function: Function,
    /// Population size Np.
    #[arg(long, default_value_t = 100)]
    pub population: u32,
    /// Iterations Ni.
    #[arg(long, default_value_t = 500)]
    pub iterations: u32,
    /// Independent runs (seeds seed, seed+1, …).
    #[arg(long, default_value_t = 30)]
    pub runs: u32,
    /// Seed of the first run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Agents the population is split among (does not change the result).
    #[arg(long, default_value_t = 1)]
    pub agents: u32,
    /// Runs at once [default: all cores].
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Output folder [default: runs/benchmark-FUNCTION].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Flags of `coordinator plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Time budget: total evaluation time over all robots (or wall-clock time
    /// with --wall-clock), e.g. 8h, 90m, 3600s.
    #[arg(long)]
    pub budget: String,
    /// The budget is wall-clock time, not total evaluation time.
    #[arg(long)]
    pub wall_clock: bool,
    /// Robots learning at once.
    #[arg(long)]
    pub robots: u32,
    /// Dimension of the search (controller weights).
    #[arg(long, default_value_t = 24)]
    pub dim: u32,
    /// Evaluation span te in seconds.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub eval_span: f64,
    /// Re-evaluations Nre (the study advises 1 when robots share the arena).
    #[arg(long, default_value_t = 1)]
    pub reevals: u32,
    /// Arena side in metres, to check te against the time to cross the arena.
    #[arg(long, default_value_t = 1.0)]
    pub arena: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Flags of `coordinator bench-sim`.
#[derive(Debug, Args)]
pub struct BenchSimArgs {
    /// Robot counts to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub robots: Vec<usize>,
    /// Arena side in metres.
    #[arg(long, default_value_t = 1.0)]
    pub arena: f64,
    /// Simulated seconds per measurement.
    #[arg(long, default_value_t = 3600.0)]
    pub seconds: f64,
    /// Seed of the scene.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The controller every robot runs: a TOML file with `weights = [...]` or a
    /// run's summary.json [default: the learned avoider of
    /// experiments/controllers/avoider.toml, built in].
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// Print a JSON array.
    #[arg(long)]
    pub json: bool,
}

/// Flags of `coordinator bench-study`.
#[derive(Debug, Args)]
pub struct BenchStudyArgs {
    /// Robot counts to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub robots: Vec<usize>,
    /// Wall seconds of learning measured per robot count, at least (runs of
    /// successive seeds are added until then).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Iterations of each measured learning run.
    #[arg(long, default_value_t = 5)]
    pub iterations: u32,
    /// The sweeps to project: their folder (every fig*.toml in it).
    #[arg(long, default_value = "experiments", value_name = "DIR")]
    pub experiments: PathBuf,
    /// Cores of the projection [default: all of this machine's; 8 is also shown].
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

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
    /// Also run each real run secured (`--secure`: TLS, mutual authentication,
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

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run(a) => cmd_run(*a),
        Command::Attach(a) => cmd_attach(a),
        Command::Benchmark(a) => cmd_benchmark(a),
        Command::Plan(a) => cmd_plan(a),
        Command::BenchSim(a) => cmd_bench_sim(a),
        Command::BenchLockstep(a) => cmd_bench_lockstep(a),
        Command::BenchStudy(a) => cmd_bench_study(a),
        Command::Sweep(a) => cmd_sweep(a),
        Command::Merge(a) => cmd_merge(a),
        Command::Report(a) => cmd_report(a),
        Command::Router(a) => cmd_router(a),
        Command::View(a) => cmd_view(a),
        Command::Certs(a) => cmd_certs(a),
    }
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Builds the run configuration from the file and the flags, validated.
pub fn run_config(a: &RunArgs) -> anyhow::Result<RunConfig> {
    let mut c = match &a.config {
        Some(path) => RunConfig::from_toml_file(path)?,
        None => RunConfig::default(),
    };
    if let Some(v) = &a.name {
        c.name = v.clone();
    }
    if let Some(v) = a.robots {
        c.robots = v;
    }
    if let Some(v) = a.population {
        c.pso.population = v;
    }
    if let Some(v) = a.iterations {
        c.pso.iterations = v;
    }
    if let Some(v) = a.eval_span {
        c.eval_span_s = v;
    }
    if let Some(v) = a.reevals {
        c.pso.reevals = v;
    }
    if let Some(v) = a.arena {
        c.world.arena_side = v;
    }
    if let Some(v) = a.seed {
        c.seed = v;
    }
    if let Some(v) = a.final_evals {
        c.final_evaluations = v;
    }
    if let Some(v) = a.final_span {
        c.final_span_s = v;
    }
    c.validate().context("invalid run configuration")?;
    Ok(c)
}

/// Progress on stderr: a bar on a terminal, plain lines otherwise.
struct Display {
    bar: Option<ProgressBar>,
    done: AtomicU64,
    total: AtomicU64,
    last_line: Mutex<u64>,
    quiet: bool,
}

impl Display {
    fn new(quiet: bool) -> Display {
        Display {
            bar: None,
            done: AtomicU64::new(0),
            total: AtomicU64::new(0),
            last_line: Mutex::new(0),
            quiet,
        }
    }
}

impl Progress for Display {
    fn start(&self, total: u64, _what: &str) {
        self.total.store(total, Ordering::Relaxed);
        if let Some(bar) = &self.bar {
            bar.set_length(total);
        }
    }
    fn advance(&self, n: u64) {
        let done = self.done.fetch_add(n, Ordering::Relaxed) + n;
        if let Some(bar) = &self.bar {
            bar.set_position(done);
        }
    }
    fn iteration(&self, row: &IterationRow) {
        if self.quiet {
            return;
        }
        let line = format!(
            "iteration {:>4}  evaluations {:>7}  best {:.4}  mean {:.4}  worst {:.4}",
            row.iteration, row.evaluations, row.best_fitness, row.mean_fitness, row.worst_fitness
        );
        match &self.bar {
            Some(bar) => bar.println(line),
            None => {
                let mut last = self.last_line.lock().expect("not poisoned");
                *last = row.iteration as u64;
                eprintln!("{line}");
            }
        }
    }
    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

fn display(quiet: bool) -> Display {
    let mut d = Display::new(quiet);
    if !quiet && std::io::stderr().is_terminal() {
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} slots, eta {eta}",
            )
            .expect("the template is valid")
            .progress_chars("=> "),
        );
        d.bar = Some(bar);
    }
    d
}

fn cmd_run(a: RunArgs) -> anyhow::Result<()> {
    let config = run_config(&a)?;
    let out = a.out.clone().unwrap_or_else(|| default_out(&config));
    let threads = a.threads.unwrap_or_else(cores).max(1);
    if !a.quiet {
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
    let progress = display(a.quiet);
    if a.transport == Transport::Local && a.zenoh.secure.is_some() {
        bail!("`--secure` secures the zenoh bus: it needs `--transport zenoh`");
    }
    if a.transport == Transport::Local && !config.body.kind.needs_world() {
        bail!(
            "`body.kind = \"{}\"`: real bodies learn over zenoh (`--transport zenoh`, with one \
             `robot-agent --body {}` per robot and no sim-world)",
            config.body.kind,
            config.body.kind
        );
    }
    match a.transport {
        Transport::Local => {
            // The final test is always recorded, to measure what the robots did;
            // trajectories.csv is written only when asked for.
            let options = LocalOptions {
                threads,
                record_final_trajectories: true,
            };
            let view = a
                .view
                .map(|addr| LocalView::start(&config.name, addr))
                .transpose()?;
            let feed = view.as_ref().map(|v| {
                crate::view::local::LocalFeed::new(
                    &progress,
                    v.hub.clone(),
                    config.robots as u32,
                    config.pso.population,
                    10.0,
                )
            });
            let shown: &dyn crate::run::local::Progress = match &feed {
                Some(f) => f,
                None => &progress,
            };
            let mut result = run_learning(&config, &options, shown);
            let behaviour = crate::run::behaviour::behaviour_of(&result, 1.0);
            if !a.trajectories {
                result.trajectories.clear();
            }
            let mut summary = Summary::of(&result, "local", Vec::new());
            summary.behaviour = Some(behaviour.measures);
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            write_atomic(
                &out.join("behaviour.json"),
                &serde_json::to_vec(&behaviour)?,
            )?;
            finish_run(&out, &result, &summary)?;
            match view {
                Some(v) => v.linger(),
                None => Ok(()),
            }
        }
        Transport::Zenoh => {
            let run = a.bus_run.clone().unwrap_or_else(|| config.name.clone());
            if !protocol::is_run_name(&run) {
                bail!("`--run {run}`: use 1 to 64 letters, digits, `-` or `_` (it is a chunk of every key)");
            }
            let save = |_: &RunConfig, outcome: &crate::run::zenoh::ZenohOutcome| {
                save_zenoh(&out, outcome)
            };
            async_runtime()?.block_on(async {
                let hub = a
                    .view
                    .map(|_| std::sync::Arc::new(crate::view::Hub::new(&run)));
                let learning = crate::run::zenoh::run_zenoh(
                    &config,
                    &run,
                    &a.zenoh,
                    std::time::Duration::from_secs(a.patience),
                    &progress,
                    &save,
                    hub.clone(),
                );
                match (a.view, hub) {
                    (Some(addr), Some(hub)) => {
                        let (bound, serve) = crate::view::server::bind(hub, addr).await?;
                        announce_view(&run, bound);
                        let serve = tokio::spawn(serve);
                        learning.await?;
                        eprintln!(
                            "the run is over; the view stays up at http://{bound}/ until Ctrl-C"
                        );
                        tokio::select! {
                            r = serve => r.context("the view's server")?,
                            r = stopped() => r,
                        }
                    }
                    _ => learning.await.map(|_| ()),
                }
            })?;
            Ok(())
        }
    }
}

fn cmd_attach(a: AttachArgs) -> anyhow::Result<()> {
    let progress = display(a.quiet);
    async_runtime()?.block_on(crate::run::zenoh::attach_zenoh(
        &a.bus_run,
        &a.zenoh,
        std::time::Duration::from_secs(a.patience),
        &progress,
        &|config, outcome| {
            let out = a.out.clone().unwrap_or_else(|| default_out(config));
            save_zenoh(&out, outcome)
        },
    ))?;
    Ok(())
}

/// Writes and prints the outcome of a run over zenoh.
fn save_zenoh(out: &Path, outcome: &crate::run::zenoh::ZenohOutcome) -> anyhow::Result<()> {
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
    finish_run(out, &outcome.result, &summary)
}

fn cmd_certs(a: CertsArgs) -> anyhow::Result<()> {
    let mut plan = crate::certs::Plan {
        run: a.bus_run.clone(),
        robots: a.robots,
        valid_for: a.valid_for,
        sans: Vec::new(),
        sans_of: Default::default(),
    };
    for (name, addr) in a.san {
        match name {
            Some(n) => plan.sans_of.entry(n).or_default().push(addr),
            None => plan.sans.push(addr),
        }
    }
    let m = crate::certs::write(&plan, &a.out)?;
    let dir = a.out.display();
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
        "  give each `--secure {dir}` and tls/ endpoints, e.g. sim-world --run {} --secure {dir} --listen tls/0.0.0.0:7447",
        m.run
    );
    Ok(())
}

fn cmd_router(a: RouterArgs) -> anyhow::Result<()> {
    // A router relays everyone's traffic: it needs zenoh's own thread pools,
    // not the few-threads setting (`ZENOH_RUNTIME` handing zenoh's work to the
    // application's one worker) that launch/spawn.sh gives its processes. With
    // it, the router falls behind its clients' keep-alives and they all lose it.
    // (Still one thread here: zenoh reads the variable at its first use, below.)
    std::env::remove_var("ZENOH_RUNTIME");
    async_runtime()?.block_on(async {
        let session = bus::open_router(&a.listen, a.lease_ms).await?;
        // Tests and scripts wait for this line.
        println!(
            "{}",
            serde_json::json!({"event": "routing", "listen": a.listen, "zid": session.zid().to_string()})
        );
        eprintln!(
            "routing on {}: give every process `--mode client --connect {}`; Ctrl-C stops",
            a.listen.join(", "),
            a.listen[0]
        );
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .context("listening for SIGTERM")?;
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    })
}

fn cmd_view(a: ViewArgs) -> anyhow::Result<()> {
    if !protocol::is_run_name(&a.bus_run) {
        bail!(
            "`--run {}`: use 1 to 64 letters, digits, `-` or `_` (it is a chunk of every key)",
            a.bus_run
        );
    }
    async_runtime()?.block_on(async {
        let run = a.bus_run.clone();
        let zenoh = a.zenoh();
        let view =
            crate::view::server::watch(&run, &zenoh, a.listen, |bound| announce_view(&run, bound));
        tokio::select! {
            r = view => r,
            r = stopped() => r,
        }
    })
}

/// Until Ctrl-C or SIGTERM.
async fn stopped() -> anyhow::Result<()> {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("listening for SIGTERM")?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
    Ok(())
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
        let runtime = async_runtime()?;
        let hub = std::sync::Arc::new(crate::view::Hub::new(run));
        let (bound, serve) = runtime.block_on(crate::view::server::bind(hub.clone(), addr))?;
        runtime.spawn(serve);
        announce_view(run, bound);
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
        self.runtime.block_on(stopped())
    }
}

/// Tells where the view is: a JSON line on stdout (scripts and tests wait for
/// it) and a sentence on stderr.
fn announce_view(run: &str, bound: std::net::SocketAddr) {
    let url = format!("http://{bound}/");
    println!(
        "{}",
        serde_json::json!({"event": "view", "run": run, "url": url})
    );
    eprintln!("the live view of run `{run}`: open {url}");
}

/// The runtime of the zenoh transport (zenoh needs a multi-thread one).
fn async_runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting the async runtime")
}

/// Writes a run's files and prints its outcome.
fn finish_run(
    out: &Path,
    result: &crate::run::local::RunResult,
    summary: &Summary,
) -> anyhow::Result<()> {
    write_run(out, result, summary)?;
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
    println!("wrote {}/summary.json and iterations.csv", out.display());
    Ok(())
}

fn cmd_benchmark(a: BenchmarkArgs) -> anyhow::Result<()> {
    let params = PsoParams {
        population: a.population,
        iterations: a.iterations,
        ..PsoParams::benchmark()
    };
    params
        .validate()
        .map_err(|e| anyhow::anyhow!("{e} (use --{})", e.field))?;
    if a.runs == 0 {
        bail!("`--runs` must be at least 1");
    }
    if a.agents == 0 {
        bail!("`--agents` must be at least 1");
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/benchmark-{}", a.function.name())));
    let jobs = a.jobs.unwrap_or_else(cores);
    let indices: Vec<u32> = (0..a.runs).collect();
    let runs = crate::pool::map(
        &indices,
        jobs,
        || (),
        |_, &run| {
            let seed = a.seed + run as u64;
            let (best_value, _) = minimise(a.function, &params, seed, a.agents);
            FunctionRun {
                function: a.function.name(),
                run,
                seed,
                population: a.population,
                iterations: a.iterations,
                best_value,
            }
        },
    );
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in &runs {
        w.serialize(r)?;
    }
    write_atomic(&out.join("runs.csv"), &w.into_inner()?)?;
    let values: Vec<f64> = runs.iter().map(|r| r.best_value).collect();
    println!(
        "{}: {} runs, Np {}, Ni {}: median {:.6e}, 10th percentile {:.6e}, 90th percentile {:.6e}",
        a.function.name(),
        runs.len(),
        a.population,
        a.iterations,
        percentile(&values, 0.5),
        percentile(&values, 0.1),
        percentile(&values, 0.9)
    );
    println!("wrote {}", out.join("runs.csv").display());
    Ok(())
}

fn cmd_plan(a: PlanArgs) -> anyhow::Result<()> {
    let budget = crate::study::plan::parse_duration(&a.budget)
        .map_err(|e| anyhow::anyhow!("--budget {e}"))?;
    let p = crate::study::plan::plan(
        budget,
        a.wall_clock,
        a.robots,
        a.dim,
        a.eval_span,
        a.reevals,
    )?;
    if a.json {
        println!("{}", serde_json::to_string(&p)?);
        return Ok(());
    }
    let cross = a.arena / sim_world::KheperaConfig::default().max_wheel_speed;
    println!("population Np       {}", p.population);
    println!("iterations Ni       {}", p.iterations);
    println!(
        "total evaluation    {:.0} s ({:.2} h over all robots)",
        p.total_evaluation_time_s,
        p.total_evaluation_time_s / 3600.0
    );
    println!(
        "wall-clock          {:.0} s ({:.2} h)",
        p.wall_clock_evaluation_time_s,
        p.wall_clock_evaluation_time_s / 3600.0
    );
    println!("run it with         coordinator run --robots {} --population {} --iterations {} --eval-span {} --reevals {} --arena {}",
        a.robots, p.population, p.iterations, a.eval_span, a.reevals, a.arena);
    if a.eval_span < cross {
        println!(
            "warning: te = {} s is shorter than the {:.1} s a robot needs to cross a {} m arena at top speed; \
             it may never meet an obstacle during an evaluation",
            a.eval_span, cross, a.arena
        );
    }
    if a.robots > 1 && a.reevals == 0 {
        println!("note: with several robots sharing the arena the study advises --reevals 1");
    }
    Ok(())
}

fn cmd_bench_lockstep(a: BenchLockstepArgs) -> anyhow::Result<()> {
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
    let rows =
        crate::bench::lockstep::bench(&binaries, &a.robots, a.floor_ticks, &real, &logs, |row| {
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
        })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    }
    Ok(())
}

fn cmd_bench_sim(a: BenchSimArgs) -> anyhow::Result<()> {
    if a.robots.is_empty() || a.robots.contains(&0) {
        bail!("`--robots` needs robot counts of at least 1, e.g. 1,2,4,8");
    }
    if !(a.seconds.is_finite() && a.seconds > 0.0) {
        bail!("`--seconds` must be positive");
    }
    let weights = match &a.controller {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            robot_agent::parse_weights(&text, &path.display().to_string())?
        }
        None => robot_agent::learned_avoider(),
    };
    if !a.json {
        eprintln!(
            "every robot runs {}",
            a.controller.as_ref().map_or(
                "the learned avoider of experiments/controllers/avoider.toml".to_string(),
                |p| p.display().to_string()
            )
        );
    }
    let mut rows = Vec::new();
    for &n in &a.robots {
        let row = crate::bench::sim::bench(n, a.arena, a.seconds, a.seed, &weights)
            .with_context(|| format!("{n} robots in a {} m arena", a.arena))?;
        if !a.json {
            if rows.is_empty() {
                println!(
                    "{:>6} {:>12} {:>12} {:>8} {:>14} {:>18} {:>14}",
                    "robots",
                    "full µs/tick",
                    "bare µs/tick",
                    "ratio",
                    "real-time ×",
                    "Rapier-every-step",
                    "Rapier steps"
                );
            }
            println!(
                "{:>6} {:>12.3} {:>12.3} {:>8.2} {:>14.0} {:>18.3} {:>13.1}%",
                row.robots,
                row.full_us_per_tick,
                row.bare_us_per_tick,
                row.ratio,
                row.real_time_factor,
                row.full_rapier_every_step_us_per_tick,
                100.0 * row.rapier_step_fraction
            );
        }
        rows.push(row);
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    }
    Ok(())
}

/// The default output folder of a run, for scripts and tests.
pub fn default_out(config: &RunConfig) -> PathBuf {
    Path::new("runs").join(format!("{}-seed{}", config.name, config.seed))
}

/// Sweep progress on stderr: one line per finished run, with the robot-ticks
/// per second so far and the ETA of the whole sweep from them (from runs, for a
/// function sweep).
struct SweepDisplay {
    quiet: bool,
    todo: AtomicU64,
    done: AtomicU64,
    ticks_todo: AtomicU64,
    ticks_done: AtomicU64,
    started: std::time::Instant,
}

/// `s` seconds as `1h 02m`, `3m 20s` or `12 s`.
fn duration_text(s: f64) -> String {
    if !s.is_finite() {
        return "?".into();
    }
    let t = s.round() as u64;
    match t {
        0..=99 => format!("{t} s"),
        100..=3599 => format!("{}m {:02}s", t / 60, t % 60),
        _ => format!("{}h {:02}m", t / 3600, t % 3600 / 60),
    }
}

impl crate::study::sweep::SweepProgress for SweepDisplay {
    fn start(&self, todo: usize, skipped: usize, robot_ticks: u64) {
        self.todo.store(todo as u64, Ordering::Relaxed);
        self.ticks_todo.store(robot_ticks, Ordering::Relaxed);
        if !self.quiet {
            eprintln!(
                "{todo} runs to do ({robot_ticks:.3e} robot-ticks), {skipped} already complete",
                robot_ticks = robot_ticks as f64
            );
        }
    }
    fn finished(&self, row: &crate::study::sweep::Row, robot_ticks: u64) {
        let done = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        let ticks = self.ticks_done.fetch_add(robot_ticks, Ordering::Relaxed) + robot_ticks;
        if self.quiet {
            return;
        }
        let todo = self.todo.load(Ordering::Relaxed);
        let ticks_todo = self.ticks_todo.load(Ordering::Relaxed);
        let elapsed = self.started.elapsed().as_secs_f64();
        let (rate, eta) = if ticks_todo > 0 && ticks > 0 {
            let rate = ticks as f64 / elapsed;
            (
                format!(", {rate:.3e} robot-ticks/s"),
                ticks_todo.saturating_sub(ticks) as f64 / rate,
            )
        } else {
            (String::new(), elapsed / done as f64 * (todo - done) as f64)
        };
        eprintln!(
            "[{done}/{todo}] {} run {}: {:.4}  (elapsed {}{rate}, eta {})",
            row.point,
            row.run,
            row.y().unwrap_or(f64::NAN),
            duration_text(elapsed),
            duration_text(eta)
        );
    }
}

fn cmd_sweep(a: SweepArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&a.experiment)
        .with_context(|| format!("reading {}", a.experiment.display()))?;
    let spec =
        crate::study::sweep::SweepSpec::from_toml_str(&text, &a.experiment.display().to_string())?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/sweep-{}", spec.name)));
    let jobs = a.jobs.unwrap_or_else(cores).max(1);
    let shard = a.shard.unwrap_or(crate::study::sweep::Shard::ALL);
    if a.dry_run {
        let plan =
            crate::study::sweep::plan_sweep(&text, &a.experiment.display().to_string(), a.runs)?;
        println!("{}: {} points, {} runs", spec.name, plan.points, plan.runs);
        for (robots, s) in &plan.simulated_s_by_robots {
            let ticks = s / spec.base.world.control_period;
            println!("  {robots} robot(s): {s:.3e} simulated arena seconds ({ticks:.3e} ticks)");
        }
        if plan.function_evaluations > 0 {
            println!(
                "  {:.3e} function evaluations",
                plan.function_evaluations as f64
            );
        }
        if !plan.simulated_s_by_robots.is_empty() {
            // The cost of a robot-tick measured now, as `bench-study` does, for
            // the robot counts of this sweep (2 s each).
            let counts: Vec<usize> = plan.simulated_s_by_robots.keys().copied().collect();
            eprintln!("measuring the cost of a robot-tick at {counts:?} robot(s)...");
            let table: Vec<_> = counts
                .iter()
                .map(|n| crate::bench::study::bench(*n, 2.0, 2))
                .collect();
            for b in &table {
                println!(
                    "  {} robot(s): {:.3} µs per robot-tick (one core)",
                    b.robots, b.us_per_robot_tick
                );
            }
            let s = crate::bench::study::project(
                &plan.simulated_s_by_robots,
                spec.base.world.control_period,
                &table,
                jobs,
            );
            println!(
                "  projected wall time: {} with {jobs} job(s) (function evaluations not counted)",
                duration_text(s)
            );
        }
        return Ok(());
    }
    let progress = SweepDisplay {
        quiet: a.quiet,
        todo: AtomicU64::new(0),
        done: AtomicU64::new(0),
        ticks_todo: AtomicU64::new(0),
        ticks_done: AtomicU64::new(0),
        started: std::time::Instant::now(),
    };
    let started = std::time::Instant::now();
    let outcome = crate::study::sweep::run_sweep(
        &text,
        &a.experiment.display().to_string(),
        &out,
        a.runs,
        jobs,
        shard,
        &progress,
    )?;
    println!(
        "{}: {} runs done, {} already complete, in {:.1} s with {jobs} job(s); table {}",
        spec.name,
        outcome.done,
        outcome.skipped,
        started.elapsed().as_secs_f64(),
        out.join("runs.csv").display()
    );
    Ok(())
}

fn cmd_bench_study(a: BenchStudyArgs) -> anyhow::Result<()> {
    use crate::bench::study;
    if a.robots.is_empty() || a.robots.contains(&0) || !(a.seconds.is_finite() && a.seconds >= 0.0)
    {
        bail!("`--robots` must list counts ≥ 1 and `--seconds` must be 0 or more");
    }
    if a.iterations == 0 {
        bail!("`--iterations` must be at least 1");
    }
    let jobs = a.jobs.unwrap_or_else(cores).max(1);
    let mut table = Vec::new();
    for &n in &a.robots {
        if !a.json {
            eprintln!("measuring {n} robot(s) for {} s...", a.seconds);
        }
        table.push(study::bench(n, a.seconds, a.iterations));
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(&a.experiments)
        .with_context(|| format!("reading {}", a.experiments.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            name.starts_with("fig") && name.ends_with(".toml") && !name.contains("functions")
        })
        .collect();
    files.sort();
    let mut projections = Vec::new();
    for f in &files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
        let origin = f.display().to_string();
        let spec = crate::study::sweep::SweepSpec::from_toml_str(&text, &origin)?;
        let plan = crate::study::sweep::plan_sweep(&text, &origin, None)?;
        let period = spec.base.world.control_period;
        let robot_ticks: f64 = plan
            .simulated_s_by_robots
            .iter()
            .map(|(r, s)| s / period * *r as f64)
            .sum();
        projections.push(serde_json::json!({
            "experiment": origin,
            "runs": plan.runs,
            "robot_ticks": robot_ticks,
            "hours_on_jobs": study::project(&plan.simulated_s_by_robots, period, &table, jobs) / 3600.0,
            "hours_on_8": study::project(&plan.simulated_s_by_robots, period, &table, 8) / 3600.0,
        }));
    }
    if a.json {
        println!(
            "{}",
            serde_json::json!({"robots": table, "jobs": jobs, "projections": projections})
        );
        return Ok(());
    }
    println!(
        "robots  runs  robot-ticks   µs/robot-tick  bare Rapier µs  learning/bare  contact steps"
    );
    for b in &table {
        println!(
            "{:>6}  {:>4}  {:>11}  {:>14.3}  {:>14.3}  {:>13.2}  {:>12.1}%",
            b.robots,
            b.runs,
            b.robot_ticks,
            b.us_per_robot_tick,
            b.bare_us_per_robot_tick,
            b.ratio,
            100.0 * b.contact_share
        );
    }
    println!(
        "\nprojected wall time of each sweep (100 runs per point; function sweeps not counted):"
    );
    println!("experiment                       runs   robot-ticks  hours on {jobs:>2} core(s)  hours on 8");
    for p in &projections {
        println!(
            "{:<32} {:>5}  {:>12.3e}  {:>19.1}  {:>10.1}",
            p["experiment"].as_str().unwrap_or(""),
            p["runs"],
            p["robot_ticks"].as_f64().unwrap_or(0.0),
            p["hours_on_jobs"].as_f64().unwrap_or(0.0),
            p["hours_on_8"].as_f64().unwrap_or(0.0)
        );
    }
    Ok(())
}

fn cmd_merge(a: MergeArgs) -> anyhow::Result<()> {
    let n = crate::study::sweep::merge(&a.out, &a.shards)?;
    println!(
        "merged {} shard(s): {n} runs in {}",
        a.shards.len(),
        a.out.join("runs.csv").display()
    );
    Ok(())
}

fn cmd_report(a: ReportArgs) -> anyhow::Result<()> {
    let mut dirs = Vec::new();
    if a.dir.join("experiment.toml").exists() {
        dirs.push(a.dir.clone());
    } else {
        let entries =
            std::fs::read_dir(&a.dir).with_context(|| format!("reading {}", a.dir.display()))?;
        for e in entries {
            let p = e?.path();
            if p.join("experiment.toml").exists() {
                dirs.push(p);
            }
        }
        dirs.sort();
    }
    if dirs.is_empty() {
        bail!(
            "{} holds no sweep (no experiment.toml in it or its sub-folders)",
            a.dir.display()
        );
    }
    for d in dirs {
        let md = crate::study::report::report(&d, a.format.into())?;
        println!("wrote {}", md.display());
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
