//! The experiment-file schema of a sweep (`experiments/fig*.toml`):
//! [`SweepSpec`] with its [`Series`], the [`Parameter`] a series varies, the
//! plot and the comparisons. What the grid of a file expands to is
//! [`super::grid`]'s.

use serde::{Deserialize, Serialize};

use crate::run::config::{Overrides, RunConfig};
use crate::study::functions::Function;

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

/// One series of an experiment: a line in a line plot, a bar colour in a bar plot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Series {
    /// Its name, in legends and tables.
    pub name: String,
    /// Robot counts for this series only (default: the experiment's).
    #[serde(default)]
    pub robots: Option<Vec<usize>>,
    /// Values set on top of the base (any of `coordinator run`'s overrides
    /// but those the grid sets: `name`, `seed`, `robots`).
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
    /// Report how the schedule went at every point: t_wc as run, the robots'
    /// idle shares, the staleness of the moves (SPEC §9.1).
    #[serde(default)]
    pub schedule: bool,
    /// Report who was whose neighbour at every point: the mean neighbourhood
    /// size, the records the radio delivered (SPEC §9.2).
    #[serde(default)]
    pub neighbourhoods: bool,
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

impl SweepSpec {
    /// Parses an experiment file; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> anyhow::Result<SweepSpec> {
        toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))
    }
}
