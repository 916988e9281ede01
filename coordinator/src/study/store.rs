//! A sweep folder on disk: one folder per run (`points/<point>/run-<r>/`), each
//! marked complete by its [`Row`] (`row.json`, written last), the table of every
//! complete run (`runs.csv`), the experiment it belongs to (`experiment.toml`)
//! and the model it was made with (`model-version`); resuming and merging rest
//! on these alone.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

use robot_agent::PsoParams;

use crate::run::output::{write_atomic, Summary};
use crate::study::functions::Function;
use crate::study::grid::Point;
use crate::study::spec::SweepSpec;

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
    /// Simulated seconds until the last learning evaluation ended (t_wc as the
    /// run went: pauses and waits included).
    #[serde(default)]
    pub learning_s: Option<f64>,
    /// The mean over the robots of the share of learning they stood still
    /// with nothing to evaluate.
    #[serde(default)]
    pub idle_share: Option<f64>,
    /// Wall time of the run, s.
    pub wall_seconds: f64,
}

impl Row {
    /// The row of run `run` of the robot point `point`, from its summary.
    pub fn robot(spec: &SweepSpec, point: &Point, run: u32, summary: &Summary) -> Row {
        let (parameter, value) = point.varied_column();
        let m = summary.behaviour.unwrap_or_default();
        Row {
            experiment: spec.name.clone(),
            series: point.series.clone(),
            point: point.id.clone(),
            robots: Some(summary.robots),
            function: None,
            parameter,
            value,
            run,
            seed: summary.seed,
            population: summary.population,
            iterations: summary.iterations,
            reevals: summary.reevals,
            eval_span_s: Some(summary.eval_span_s),
            arena_m: Some(summary.arena_m),
            total_evaluation_time_s: Some(summary.total_evaluation_time_s),
            wall_clock_evaluation_time_s: Some(summary.wall_clock_evaluation_time_s),
            best_fitness: Some(summary.best_fitness),
            final_fitness_mean: Some(summary.final_fitness_mean),
            final_fitness_std: Some(summary.final_fitness_std),
            best_value: None,
            displacement_1s_m: Some(m.displacement_1s_m),
            reversals_per_30s: Some(m.reversals_per_30s),
            grid_coverage: Some(m.grid_coverage),
            learning_s: Some(summary.schedule.learning_s),
            idle_share: Some(summary.schedule.mean_idle_share()),
            wall_seconds: summary.wall_seconds,
        }
    }

    /// The row of run `run` (seed `seed`) of the function point `point`: the
    /// best f it found in `wall_seconds`.
    #[allow(clippy::too_many_arguments)]
    pub fn function(
        spec: &SweepSpec,
        point: &Point,
        run: u32,
        seed: u64,
        function: Function,
        pso: &PsoParams,
        best_value: f64,
        wall_seconds: f64,
    ) -> Row {
        let (parameter, value) = point.varied_column();
        Row {
            experiment: spec.name.clone(),
            series: point.series.clone(),
            point: point.id.clone(),
            robots: None,
            function: Some(function.name().to_string()),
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
            best_value: Some(best_value),
            displacement_1s_m: None,
            reversals_per_30s: None,
            grid_coverage: None,
            learning_s: None,
            idle_share: None,
            wall_seconds,
        }
    }

    /// The value the figures plot: final fitness (robots) or best f (functions).
    pub fn y(&self) -> Option<f64> {
        self.final_fitness_mean.or(self.best_value)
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

/// Makes `dir` the home of experiment `text`, or checks that it already is
/// (the same experiment, of this build's model).
pub(crate) fn claim(dir: &Path, spec: &SweepSpec, text: &str) -> anyhow::Result<()> {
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
