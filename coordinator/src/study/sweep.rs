//! Sweeps: every point × run of an experiment of SPEC §8, with the local driver,
//! several runs at once, resumable, shardable across machines.
//!
//! An experiment file (`experiments/fig*.toml`) names a grid: robot counts (or
//! benchmark functions) × series, where a series may vary one parameter over a
//! list of values. Each run is seeded from (experiment, point, run index), so any
//! run can be redone alone, and is written to its own folder
//! `DIR/points/<point>/run-<r>/` the moment it ends; `row.json`, written last,
//! marks it complete. A killed sweep rerun with the same `--out` skips complete
//! runs and redoes the rest. `DIR/runs.csv` is the table of every complete run.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use robot_agent::{Function, PsoParams};
use serde::{Deserialize, Serialize};

use crate::run::behaviour::behaviour_of;
use crate::run::config::RunConfig;
use crate::run::local::{run_learning, LocalOptions, Silent};
use crate::run::output::{write_atomic, write_run, Summary};
use crate::study::functions::minimise;

/// A parameter a series can vary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Parameter {
    /// Np.
    Population,
    /// Ni.
    Iterations,
    /// Nre.
    Reevals,
    /// te, s.
    EvalSpanS,
    /// Arena side, m.
    ArenaSide,
}

impl Parameter {
    /// The name used in files.
    pub fn name(self) -> &'static str {
        match self {
            Parameter::Population => "population",
            Parameter::Iterations => "iterations",
            Parameter::Reevals => "reevals",
            Parameter::EvalSpanS => "eval_span_s",
            Parameter::ArenaSide => "arena_side",
        }
    }
}

/// Fixed values a series sets on top of the base.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Overrides {
    /// Np.
    pub population: Option<u32>,
    /// Ni.
    pub iterations: Option<u32>,
    /// Nre.
    pub reevals: Option<u32>,
    /// te, s.
    pub eval_span_s: Option<f64>,
    /// Arena side, m.
    pub arena_side: Option<f64>,
}

/// One series of an experiment: a line in a line plot, a bar colour in a bar plot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Series {
    /// Its name, in legends and tables.
    pub name: String,
    /// Robot counts for this series only (default: the experiment's).
    #[serde(default)]
    pub robots: Option<Vec<usize>>,
    /// Values set on top of the base.
    #[serde(default)]
    pub set: Overrides,
    /// The parameter varied along the series, if any.
    #[serde(default)]
    pub vary: Option<Parameter>,
    /// Its values.
    #[serde(default)]
    pub values: Vec<f64>,
    /// Test every point against the series' first value (Mann-Whitney U).
    #[serde(default)]
    pub compare_to_first: bool,
}

/// The column of `runs.csv` a figure's x axis shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlotX {
    /// Robots in the arena.
    Robots,
    /// Np.
    Population,
    /// Ni.
    Iterations,
    /// Nre.
    Reevals,
    /// te, s.
    EvalSpanS,
    /// Arena side, m.
    #[serde(alias = "arena_side")]
    ArenaM,
    /// t_tot, s.
    TotalEvaluationTimeS,
    /// t_wc, s.
    WallClockEvaluationTimeS,
}

impl PlotX {
    /// The column's name in `runs.csv`.
    pub fn name(self) -> &'static str {
        match self {
            PlotX::Robots => "robots",
            PlotX::Population => "population",
            PlotX::Iterations => "iterations",
            PlotX::Reevals => "reevals",
            PlotX::EvalSpanS => "eval_span_s",
            PlotX::ArenaM => "arena_m",
            PlotX::TotalEvaluationTimeS => "total_evaluation_time_s",
            PlotX::WallClockEvaluationTimeS => "wall_clock_evaluation_time_s",
        }
    }
}

/// How a figure draws its points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlotKind {
    /// One line per series and group.
    #[default]
    Line,
    /// Groups side by side.
    Bar,
}

/// How results are drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlotSpec {
    /// Column of the x axis.
    pub x: PlotX,
    /// `line` (one line per series and group) or `bar` (groups side by side).
    #[serde(default)]
    pub kind: PlotKind,
    /// Logarithmic x axis.
    #[serde(default)]
    pub log_x: bool,
    /// Logarithmic y axis.
    #[serde(default)]
    pub log_y: bool,
}

fn default_runs() -> u32 {
    100
}

/// A comparison of two series at every group (Mann-Whitney U).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Compare {
    /// First series.
    pub a: String,
    /// Second series.
    pub b: String,
}

/// An experiment file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Short name (folder names, seeds).
    pub name: String,
    /// Title of the figure.
    #[serde(default)]
    pub title: String,
    /// What the experiment shows.
    #[serde(default)]
    pub description: String,
    /// Independent runs per point.
    #[serde(default = "default_runs")]
    pub runs: u32,
    /// Robot counts (robot experiments).
    #[serde(default)]
    pub robots: Vec<usize>,
    /// Benchmark functions (function experiments; then `robots` must be empty).
    #[serde(default)]
    pub functions: Vec<Function>,
    /// Record the final test's trajectories and analyse step lengths and turns.
    #[serde(default)]
    pub behaviour: bool,
    /// Behaviour sampling interval, s.
    #[serde(default = "default_interval")]
    pub behaviour_interval_s: f64,
    /// The base run (robot experiments); keys as in `experiments/baseline.toml`.
    #[serde(default)]
    pub base: RunConfig,
    /// The series.
    pub series: Vec<Series>,
    /// How to draw it.
    pub plot: PlotSpec,
    /// Series to test against each other.
    #[serde(default)]
    pub compare: Vec<Compare>,
}

fn default_interval() -> f64 {
    1.0
}

/// What a point is run on.
#[derive(Debug, Clone, PartialEq)]
pub enum Group {
    /// This many robots in one arena.
    Robots(usize),
    /// A benchmark function.
    Function(Function),
}

impl Group {
    /// `robots-4` or `sphere`.
    pub fn label(&self) -> String {
        match self {
            Group::Robots(n) => format!("robots-{n}"),
            Group::Function(f) => f.name().to_string(),
        }
    }
}

/// One point of the grid.
#[derive(Debug, Clone)]
pub struct Point {
    /// Stable id, also its folder under `points/`.
    pub id: String,
    /// Series name.
    pub series: String,
    /// Robots or function.
    pub group: Group,
    /// The varied parameter and its value, if any.
    pub varied: Option<(Parameter, f64)>,
    /// The run (robot experiments), validated; the seed is set per run.
    pub run: Option<RunConfig>,
    /// The optimiser parameters (function experiments), validated.
    pub pso: Option<PsoParams>,
}

fn slug(s: &str) -> String {
    let mut out: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect();
    while out.contains("--") {
        out = out.replace("--", "-");
    }
    out.trim_matches('-').to_string()
}

fn apply(o: &Overrides, pso: &mut PsoParams, run: Option<&mut RunConfig>) {
    if let Some(v) = o.population {
        pso.population = v;
    }
    if let Some(v) = o.iterations {
        pso.iterations = v;
    }
    if let Some(v) = o.reevals {
        pso.reevals = v;
    }
    if let Some(run) = run {
        if let Some(v) = o.eval_span_s {
            run.eval_span_s = v;
        }
        if let Some(v) = o.arena_side {
            run.world.arena_side = v;
        }
    }
}

fn set_value(p: Parameter, v: f64) -> Result<Overrides, String> {
    let whole = || {
        if v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64 {
            Ok(v as u32)
        } else {
            Err(format!("{} takes whole numbers, got {v}", p.name()))
        }
    };
    let mut o = Overrides::default();
    match p {
        Parameter::Population => o.population = Some(whole()?),
        Parameter::Iterations => o.iterations = Some(whole()?),
        Parameter::Reevals => o.reevals = Some(whole()?),
        Parameter::EvalSpanS => o.eval_span_s = Some(v),
        Parameter::ArenaSide => o.arena_side = Some(v),
    }
    Ok(o)
}

impl SweepSpec {
    /// Parses an experiment file; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> anyhow::Result<SweepSpec> {
        toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))
    }

    /// Every point of the grid, validated, in file order.
    pub fn points(&self) -> anyhow::Result<Vec<Point>> {
        if slug(&self.name) != self.name {
            bail!(
                "`name` must be lowercase letters, digits and `-`, got `{}`",
                self.name
            );
        }
        if self.runs == 0 {
            bail!("`runs` must be at least 1");
        }
        let functions = !self.functions.is_empty();
        let robots = !self.robots.is_empty() || self.series.iter().any(|s| s.robots.is_some());
        if functions == robots {
            bail!("give either `robots` (robot experiments) or `functions` (benchmark functions)");
        }
        if self.series.is_empty() {
            bail!("an experiment needs at least one [[series]]");
        }
        let mut names = BTreeSet::new();
        let mut points = Vec::new();
        for s in &self.series {
            if !names.insert(slug(&s.name)) {
                bail!("two series are named `{}`", s.name);
            }
            if s.vary.is_some() == s.values.is_empty() {
                bail!(
                    "series `{}`: give `vary` together with its `values`",
                    s.name
                );
            }
            let groups: Vec<Group> = if functions {
                self.functions.iter().map(|f| Group::Function(*f)).collect()
            } else {
                s.robots
                    .clone()
                    .unwrap_or_else(|| self.robots.clone())
                    .into_iter()
                    .map(Group::Robots)
                    .collect()
            };
            let values: Vec<Option<f64>> = if s.values.is_empty() {
                vec![None]
            } else {
                s.values.iter().copied().map(Some).collect()
            };
            for g in &groups {
                for v in &values {
                    let varied = s.vary.zip(*v);
                    let mut id = format!("{}/{}", slug(&s.name), g.label());
                    if let Some((p, v)) = varied {
                        id.push_str(&format!("/{}-{}", p.name(), v));
                    }
                    let extra = match varied {
                        Some((p, v)) => set_value(p, v)
                            .map_err(|e| anyhow::anyhow!("series `{}`: {e}", s.name))?,
                        None => Overrides::default(),
                    };
                    let point = match g {
                        Group::Robots(n) => {
                            let mut run = self.base.clone();
                            run.robots = *n;
                            let mut pso = run.pso.clone();
                            apply(&s.set, &mut pso, Some(&mut run));
                            apply(&extra, &mut pso, Some(&mut run));
                            run.pso = pso;
                            run.name = slug(&format!("{}-{}", self.name, id));
                            run.validate()
                                .with_context(|| format!("point `{id}` of series `{}`", s.name))?;
                            Point {
                                id,
                                series: s.name.clone(),
                                group: g.clone(),
                                varied,
                                run: Some(run),
                                pso: None,
                            }
                        }
                        Group::Function(_) => {
                            let mut pso = PsoParams::benchmark();
                            apply(&s.set, &mut pso, None);
                            apply(&extra, &mut pso, None);
                            pso.validate().map_err(|e| {
                                anyhow::anyhow!("point `{id}` of series `{}`: {e}", s.name)
                            })?;
                            Point {
                                id,
                                series: s.name.clone(),
                                group: g.clone(),
                                varied,
                                run: None,
                                pso: Some(pso),
                            }
                        }
                    };
                    points.push(point);
                }
            }
        }
        for c in &self.compare {
            for n in [&c.a, &c.b] {
                if !self.series.iter().any(|s| &s.name == n) {
                    bail!("[[compare]] names `{n}`, which is no series");
                }
            }
        }
        Ok(points)
    }
}

/// The seed of run `run` of `point` in `experiment`: a stable hash, so a run can be
/// redone alone and does not depend on shards, jobs or order.
pub fn run_seed(experiment: &str, point: &str, run: u32) -> u64 {
    // FNV-1a over the names, then SplitMix64 with the run index.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in experiment.bytes().chain([b'/']).chain(point.bytes()) {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    let mut z = h ^ (run as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// One row of `runs.csv`: a complete run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Experiment name.
    pub experiment: String,
    /// Series name.
    pub series: String,
    /// Point id.
    pub point: String,
    /// Robots (robot experiments).
    pub robots: Option<usize>,
    /// Function (function experiments).
    pub function: Option<String>,
    /// Varied parameter.
    pub parameter: Option<String>,
    /// Its value.
    pub value: Option<f64>,
    /// Run index.
    pub run: u32,
    /// Seed.
    pub seed: u64,
    /// Np.
    pub population: u32,
    /// Ni.
    pub iterations: u32,
    /// Nre.
    pub reevals: u32,
    /// te, s.
    pub eval_span_s: Option<f64>,
    /// Arena side, m.
    pub arena_m: Option<f64>,
    /// t_tot, s.
    pub total_evaluation_time_s: Option<f64>,
    /// t_wc, s.
    pub wall_clock_evaluation_time_s: Option<f64>,
    /// Best mean fitness during learning.
    pub best_fitness: Option<f64>,
    /// Final-test mean fitness.
    pub final_fitness_mean: Option<f64>,
    /// Final-test standard deviation.
    pub final_fitness_std: Option<f64>,
    /// Best f (function experiments).
    pub best_value: Option<f64>,
    /// Final test: mean displacement over 1 s, m (robot experiments).
    #[serde(default)]
    pub displacement_1s_m: Option<f64>,
    /// Final test: direction reversals per 30 s.
    #[serde(default)]
    pub reversals_per_30s: Option<f64>,
    /// Final test: share of the arena's 10 × 10 cells visited per evaluation.
    #[serde(default)]
    pub grid_coverage: Option<f64>,
    /// Wall time of the run, s.
    pub wall_seconds: f64,
}

impl Row {
    /// The value the figures plot: final fitness (robots) or best f (functions).
    pub fn y(&self) -> Option<f64> {
        self.final_fitness_mean.or(self.best_value)
    }
}

/// Which part of a sweep to run: the K-th of M (1-based), by task index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// K.
    pub index: u32,
    /// M.
    pub count: u32,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Shard, String> {
        let (k, m) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}`: expected K/M, e.g. 2/8"))?;
        let k: u32 = k
            .trim()
            .parse()
            .map_err(|_| format!("`{s}`: K is not a number"))?;
        let m: u32 = m
            .trim()
            .parse()
            .map_err(|_| format!("`{s}`: M is not a number"))?;
        if m == 0 || k == 0 || k > m {
            return Err(format!("`{s}`: need 1 ≤ K ≤ M"));
        }
        Ok(Shard { index: k, count: m })
    }
}

impl Shard {
    /// The whole sweep.
    pub const ALL: Shard = Shard { index: 1, count: 1 };

    fn takes(&self, task: usize) -> bool {
        task % self.count as usize == (self.index - 1) as usize
    }
}

/// The folder of run `run` of `point`.
pub fn run_dir(dir: &Path, point: &str, run: u32) -> PathBuf {
    let mut p = dir.join("points");
    for part in point.split('/') {
        p.push(part);
    }
    p.join(format!("run-{run}"))
}

/// Progress of a sweep, for display.
pub trait SweepProgress: Sync {
    /// `todo` runs to do now, of `robot_ticks` robot-ticks in all (0 for
    /// function sweeps); `skipped` already complete.
    fn start(&self, _todo: usize, _skipped: usize, _robot_ticks: u64) {}
    /// One run finished, of `robot_ticks` robot-ticks.
    fn finished(&self, _row: &Row, _robot_ticks: u64) {}
}

/// Robot-ticks of one run of `point` (world ticks × robots, learning and final
/// test); 0 for a function point.
pub fn robot_ticks(point: &Point) -> u64 {
    point.run.as_ref().map_or(0, |c| {
        let final_s = c.final_evaluations as f64 * c.final_span_s;
        let s = c.wall_clock_evaluation_time_s() + final_s;
        (s / c.world.control_period).round() as u64 * c.robots as u64
    })
}

impl SweepProgress for Silent {}

/// What a sweep did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SweepOutcome {
    /// Runs done by this call.
    pub done: usize,
    /// Runs already complete and skipped.
    pub skipped: usize,
}

fn run_one(spec: &SweepSpec, point: &Point, run: u32, dir: &Path) -> anyhow::Result<Row> {
    let seed = run_seed(&spec.name, &point.id, run);
    let out = run_dir(dir, &point.id, run);
    let (parameter, value) = match point.varied {
        Some((p, v)) => (Some(p.name().to_string()), Some(v)),
        None => (None, None),
    };
    let row = match (&point.run, &point.pso, &point.group) {
        (Some(base), _, _) => {
            let mut config = base.clone();
            config.seed = seed;
            // Every robot run's behaviour is measured, so that any figure can show
            // whether its robots move; `behaviour = true` adds the distributions
            // and pictures to the report.
            let options = LocalOptions {
                threads: 1,
                record_final_trajectories: true,
            };
            let mut result = run_learning(&config, &options, &Silent);
            let behaviour = behaviour_of(&result, spec.behaviour_interval_s);
            // Keep one picture's worth of trajectories per point: run 0's first evaluation.
            if run == 0 {
                result.trajectories.truncate(1);
            } else {
                result.trajectories.clear();
            }
            let mut summary = Summary::of(&result, "local", Vec::new());
            summary.behaviour = Some(behaviour.measures);
            write_run(&out, &result, &summary)?;
            // `coordinator run --config <this file>` redoes this very run.
            let toml = toml::to_string(&config).context("encoding config.toml")?;
            write_atomic(&out.join("config.toml"), toml.as_bytes())?;
            write_atomic(
                &out.join("behaviour.json"),
                &serde_json::to_vec(&behaviour)?,
            )?;
            let m = behaviour.measures;
            Row {
                experiment: spec.name.clone(),
                series: point.series.clone(),
                point: point.id.clone(),
                robots: Some(config.robots),
                function: None,
                parameter,
                value,
                run,
                seed,
                population: config.pso.population,
                iterations: config.pso.iterations,
                reevals: config.pso.reevals,
                eval_span_s: Some(config.eval_span_s),
                arena_m: Some(config.world.arena_side),
                total_evaluation_time_s: Some(summary.total_evaluation_time_s),
                wall_clock_evaluation_time_s: Some(summary.wall_clock_evaluation_time_s),
                best_fitness: Some(summary.best_fitness),
                final_fitness_mean: Some(summary.final_fitness_mean),
                final_fitness_std: Some(summary.final_fitness_std),
                best_value: None,
                displacement_1s_m: Some(m.displacement_1s_m),
                reversals_per_30s: Some(m.reversals_per_30s),
                grid_coverage: Some(m.grid_coverage),
                wall_seconds: summary.wall_seconds,
            }
        }
        (None, Some(pso), Group::Function(f)) => {
            let started = std::time::Instant::now();
            let (best_value, position) = minimise(*f, pso, seed, 1);
            fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let result = serde_json::json!({
                "function": f.name(), "seed": seed, "population": pso.population,
                "iterations": pso.iterations, "best_value": best_value, "best_position": position,
            });
            write_atomic(
                &out.join("summary.json"),
                &serde_json::to_vec_pretty(&result)?,
            )?;
            Row {
                experiment: spec.name.clone(),
                series: point.series.clone(),
                point: point.id.clone(),
                robots: None,
                function: Some(f.name().to_string()),
                parameter,
                value,
                run,
                seed,
                population: pso.population,
                iterations: pso.iterations,
                reevals: pso.reevals,
                eval_span_s: None,
                arena_m: None,
                total_evaluation_time_s: None,
                wall_clock_evaluation_time_s: None,
                best_fitness: None,
                final_fitness_mean: None,
                final_fitness_std: None,
                displacement_1s_m: None,
                reversals_per_30s: None,
                grid_coverage: None,
                best_value: Some(best_value),
                wall_seconds: started.elapsed().as_secs_f64(),
            }
        }
        _ => unreachable!("points are built with a run or with PSO parameters"),
    };
    // Last: its presence marks the run complete.
    write_atomic(&out.join("row.json"), &serde_json::to_vec(&row)?)?;
    Ok(row)
}

/// The model a sweep folder's runs were made with ([`protocol::MODEL_VERSION`]).
/// A folder of another model is never resumed, so that no table mixes two models.
const MODEL_FILE: &str = "model-version";

/// Refuses a sweep folder made with another model than this build's.
fn same_model(dir: &Path) -> anyhow::Result<()> {
    let ours = protocol::MODEL_VERSION.to_string();
    // Folders from before the version file are of the first model.
    let theirs = fs::read_to_string(dir.join(MODEL_FILE)).unwrap_or_else(|_| "1".into());
    if theirs.trim() != ours {
        bail!(
            "{} holds runs of another model (version {}, this build is {ours}; version 4 brought \
             grey robots to the infra-red sensors and wheels that stall against obstacles): \
             choose another --out",
            dir.display(),
            theirs.trim()
        );
    }
    Ok(())
}

fn claim(dir: &Path, spec: &SweepSpec, text: &str) -> anyhow::Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let file = dir.join("experiment.toml");
    let model = dir.join(MODEL_FILE);
    if file.exists() {
        same_model(dir)?;
    } else {
        write_atomic(&model, protocol::MODEL_VERSION.to_string().as_bytes())?;
    }
    match fs::read_to_string(&file) {
        Ok(existing) => {
            let other = SweepSpec::from_toml_str(&existing, &file.display().to_string())?;
            if other.name != spec.name || other.series != spec.series || other.base != spec.base {
                bail!(
                    "{} holds results of another experiment (`{}`); choose another --out",
                    dir.display(),
                    other.name
                );
            }
            Ok(())
        }
        Err(_) => write_atomic(&file, text.as_bytes()),
    }
}

/// The size of a sweep, before running it.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Points of the grid.
    pub points: usize,
    /// Runs in all (points × runs).
    pub runs: usize,
    /// Simulated arena seconds per robot count, learning and final test, all runs.
    pub simulated_s_by_robots: std::collections::BTreeMap<usize, f64>,
    /// Function evaluations in all (function experiments).
    pub function_evaluations: u64,
}

/// What `text` would run with `runs` runs per point.
pub fn plan_sweep(text: &str, origin: &str, runs: Option<u32>) -> anyhow::Result<Plan> {
    let mut spec = SweepSpec::from_toml_str(text, origin)?;
    if let Some(r) = runs {
        spec.runs = r;
    }
    let points = spec.points()?;
    let mut by_robots = std::collections::BTreeMap::new();
    let mut evaluations = 0;
    for p in &points {
        if let Some(c) = &p.run {
            let final_s = c.final_evaluations as f64 * c.final_span_s;
            *by_robots.entry(c.robots).or_insert(0.0) +=
                (c.wall_clock_evaluation_time_s() + final_s) * spec.runs as f64;
        }
        if let Some(pso) = &p.pso {
            evaluations += pso.evaluations() * spec.runs as u64;
        }
    }
    Ok(Plan {
        points: points.len(),
        runs: points.len() * spec.runs as usize,
        simulated_s_by_robots: by_robots,
        function_evaluations: evaluations,
    })
}

/// Runs the sweep described by `text` (an experiment file) into `dir`: `runs` runs
/// per point (default: the file's), `jobs` at once, only the tasks of `shard`.
pub fn run_sweep(
    text: &str,
    origin: &str,
    dir: &Path,
    runs: Option<u32>,
    jobs: usize,
    shard: Shard,
    progress: &dyn SweepProgress,
) -> anyhow::Result<SweepOutcome> {
    let mut spec = SweepSpec::from_toml_str(text, origin)?;
    if let Some(r) = runs {
        spec.runs = r;
    }
    let points = spec.points()?;
    claim(dir, &spec, text)?;
    let tasks: Vec<(usize, u32)> = points
        .iter()
        .enumerate()
        .flat_map(|(p, _)| (0..spec.runs).map(move |r| (p, r)))
        .enumerate()
        .filter(|(i, _)| shard.takes(*i))
        .map(|(_, t)| t)
        .collect();
    let (done, todo): (Vec<_>, Vec<_>) = tasks
        .into_iter()
        .partition(|(p, r)| run_dir(dir, &points[*p].id, *r).join("row.json").exists());
    let ticks: u64 = todo.iter().map(|(p, _)| robot_ticks(&points[*p])).sum();
    progress.start(todo.len(), done.len(), ticks);
    crate::pool::try_map(
        &todo,
        jobs,
        || (),
        |_, &(p, r)| {
            let row = run_one(&spec, &points[p], r, dir)
                .with_context(|| format!("run {r} of point `{}`", points[p].id))?;
            progress.finished(&row, robot_ticks(&points[p]));
            anyhow::Ok(())
        },
    )?;
    write_table(dir)?;
    Ok(SweepOutcome {
        done: todo.len(),
        skipped: done.len(),
    })
}

fn find_rows(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            find_rows(&path, out)?;
        } else if path.file_name().is_some_and(|n| n == "row.json") {
            out.push(path);
        }
    }
    Ok(())
}

/// Every complete run under `dir`, sorted by point then run.
pub fn read_rows(dir: &Path) -> anyhow::Result<Vec<Row>> {
    let mut files = Vec::new();
    let points = dir.join("points");
    if points.is_dir() {
        find_rows(&points, &mut files).with_context(|| format!("reading {}", points.display()))?;
    }
    let mut rows = Vec::with_capacity(files.len());
    for f in files {
        let bytes = fs::read(&f).with_context(|| format!("reading {}", f.display()))?;
        rows.push(
            serde_json::from_slice::<Row>(&bytes)
                .with_context(|| format!("{} is not a run row", f.display()))?,
        );
    }
    rows.sort_by(|a, b| (&a.point, a.run).cmp(&(&b.point, b.run)));
    Ok(rows)
}

/// Writes `dir/runs.csv` from the complete runs under `dir`.
pub fn write_table(dir: &Path) -> anyhow::Result<usize> {
    let rows = read_rows(dir)?;
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in &rows {
        w.serialize(r)?;
    }
    write_atomic(&dir.join("runs.csv"), &w.into_inner()?)?;
    Ok(rows.len())
}

fn copy_tree(from: &Path, to: &Path) -> anyhow::Result<()> {
    fs::create_dir_all(to).with_context(|| format!("creating {}", to.display()))?;
    for entry in fs::read_dir(from)? {
        let path = entry?.path();
        let target = to.join(path.file_name().expect("entries have names"));
        if path.is_dir() {
            copy_tree(&path, &target)?;
        } else if path.extension().is_none_or(|e| e != "tmp") {
            fs::copy(&path, &target)
                .with_context(|| format!("copying {} to {}", path.display(), target.display()))?;
        }
    }
    Ok(())
}

/// Joins the complete runs of several shard folders of one experiment into `out`;
/// returns the number of runs in the merged table.
pub fn merge(out: &Path, shards: &[PathBuf]) -> anyhow::Result<usize> {
    let mut text: Option<String> = None;
    for shard in shards {
        let file = shard.join("experiment.toml");
        let t = fs::read_to_string(&file).with_context(|| {
            format!(
                "{} is not a sweep folder (no experiment.toml)",
                shard.display()
            )
        })?;
        let spec = SweepSpec::from_toml_str(&t, &file.display().to_string())?;
        same_model(shard)?;
        match &text {
            None => {
                claim(out, &spec, &t)?;
                text = Some(t);
            }
            Some(first) => {
                let a = SweepSpec::from_toml_str(first, "first shard")?;
                if a.name != spec.name || a.series != spec.series || a.base != spec.base {
                    bail!(
                        "{} holds another experiment (`{}`)",
                        shard.display(),
                        spec.name
                    );
                }
            }
        }
        let mut files = Vec::new();
        if shard.join("points").is_dir() {
            find_rows(&shard.join("points"), &mut files)?;
        }
        for row in files {
            let run = row.parent().expect("row.json is in a run folder");
            let rel = run.strip_prefix(shard).expect("found under the shard");
            let target = out.join(rel);
            if !target.join("row.json").exists() {
                copy_tree(run, &target)?;
            }
        }
    }
    if text.is_none() {
        bail!("name at least one shard folder to merge");
    }
    write_table(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_stable_and_distinct() {
        assert_eq!(
            run_seed("fig1", "a/robots-1", 0),
            run_seed("fig1", "a/robots-1", 0)
        );
        assert_ne!(
            run_seed("fig1", "a/robots-1", 0),
            run_seed("fig1", "a/robots-1", 1)
        );
        assert_ne!(
            run_seed("fig1", "a/robots-1", 0),
            run_seed("fig1", "a/robots-2", 0)
        );
        assert_ne!(
            run_seed("fig1", "a/robots-1", 0),
            run_seed("fig2", "a/robots-1", 0)
        );
    }

    #[test]
    fn shards_split_the_tasks_without_overlap() {
        let s: Shard = "2/3".parse().unwrap();
        assert_eq!((s.index, s.count), (2, 3));
        assert!("0/3".parse::<Shard>().is_err());
        assert!("4/3".parse::<Shard>().is_err());
        assert!("x".parse::<Shard>().is_err());
        for t in 0..30 {
            let owners = (1..=3)
                .filter(|k| {
                    Shard {
                        index: *k,
                        count: 3,
                    }
                    .takes(t)
                })
                .count();
            assert_eq!(owners, 1);
        }
    }

    #[test]
    fn a_grid_expands_into_points_with_the_varied_values() {
        let text = r#"
            name = "t"
            runs = 2
            robots = [1, 4]
            [base]
            eval_span_s = 10.0
            [[series]]
            name = "population"
            vary = "population"
            values = [10, 5]
            [[series]]
            name = "standard"
            robots = [2]
            set = { reevals = 0, iterations = 100 }
            [plot]
            x = "population"
        "#;
        let spec = SweepSpec::from_toml_str(text, "t").unwrap();
        let points = spec.points().unwrap();
        let ids: Vec<&str> = points.iter().map(|p| p.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "population/robots-1/population-10",
                "population/robots-1/population-5",
                "population/robots-4/population-10",
                "population/robots-4/population-5",
                "standard/robots-2"
            ]
        );
        let run = points[3].run.as_ref().unwrap();
        assert_eq!(
            (run.robots, run.pso.population, run.eval_span_s),
            (4, 5, 10.0)
        );
        let std = points[4].run.as_ref().unwrap();
        assert_eq!((std.pso.reevals, std.pso.iterations), (0, 100));
    }

    #[test]
    fn bad_grids_are_refused_with_the_reason() {
        let bad = |text: &str| {
            SweepSpec::from_toml_str(text, "t")
                .and_then(|s| s.points().map(|_| ()))
                .unwrap_err()
                .to_string()
        };
        let head = "name = \"t\"\nrobots = [1]\n[plot]\nx = \"robots\"\n";
        assert!(bad(&format!(
            "{head}[[series]]\nname = \"a\"\nvary = \"population\"\nvalues = [0]\n"
        ))
        .contains("population"));
        assert!(bad(&format!(
            "{head}[[series]]\nname = \"a\"\nvary = \"population\"\nvalues = [2.5]\n"
        ))
        .contains("whole numbers"));
        assert!(bad(&format!(
            "{head}[[series]]\nname = \"a\"\nvary = \"speed\"\nvalues = [1]\n"
        ))
        .contains("speed"));
        assert!(bad(&format!(
            "{head}[[series]]\nname = \"a\"\n[[compare]]\na = \"a\"\nb = \"z\"\n"
        ))
        .contains("no series"));
    }
}
