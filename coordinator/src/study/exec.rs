//! Running a sweep: its size before running ([`plan_sweep`]), and every run of
//! every point with the local driver, several at once, only those of one shard,
//! skipping the complete ones ([`run_sweep`]).

use std::path::Path;

use anyhow::Context;

use crate::run::output::write_atomic;
use crate::run::record::{record_local, Keep, RecordOptions};
use crate::run::result::Silent;
use crate::study::functions::minimise;
use crate::study::grid::{run_seed, Group, Point};
use crate::study::spec::SweepSpec;
use crate::study::store::{claim, run_dir, write_table, Row};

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
    let row = match (&point.run, &point.pso, &point.group) {
        (Some(base), _, _) => {
            let mut config = base.clone();
            config.seed = seed;
            // Every robot run's behaviour is measured, so that any figure can show
            // whether its robots move; `behaviour = true` adds the distributions
            // and pictures to the report. One picture's worth of trajectories is
            // kept per point: run 0's first evaluation.
            let options = RecordOptions {
                threads: 1,
                behaviour_interval_s: spec.behaviour_interval_s,
                keep: if run == 0 { Keep::First } else { Keep::None },
            };
            let recorded = record_local(&config, &options, &Silent, &out)?;
            Row::robot(spec, point, run, &recorded.summary)
        }
        (None, Some(pso), Group::Function(f)) => {
            let started = std::time::Instant::now();
            let (best_value, position) = minimise(*f, pso, seed, 1);
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let result = serde_json::json!({
                "function": f.name(), "seed": seed, "population": pso.population,
                "iterations": pso.iterations, "best_value": best_value, "best_position": position,
            });
            write_atomic(
                &out.join("summary.json"),
                &serde_json::to_vec_pretty(&result)?,
            )?;
            let wall = started.elapsed().as_secs_f64();
            Row::function(spec, point, run, seed, *f, pso, best_value, wall)
        }
        _ => unreachable!("points are built with a run or with PSO parameters"),
    };
    // Last: its presence marks the run complete.
    write_atomic(&out.join("row.json"), &serde_json::to_vec(&row)?)?;
    Ok(row)
}

/// The size of a sweep, before running it.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSize {
    /// Points of the grid.
    pub points: usize,
    /// Runs in all (points × runs).
    pub runs: usize,
    /// Simulated arena seconds per robot count, learning and final test, all runs.
    pub simulated_s_by_robots: std::collections::BTreeMap<usize, f64>,
    /// Function evaluations in all (function experiments).
    pub function_evaluations: u64,
}

/// What `spec` would run.
pub fn plan_sweep(spec: &SweepSpec) -> anyhow::Result<SweepSize> {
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
    Ok(SweepSize {
        points: points.len(),
        runs: points.len() * spec.runs as usize,
        simulated_s_by_robots: by_robots,
        function_evaluations: evaluations,
    })
}

/// Runs the sweep `spec` (parsed from the experiment file `text`, which the
/// folder keeps) into `dir`: `spec.runs` runs per point, `jobs` at once, only the
/// tasks of `shard`.
pub fn run_sweep(
    spec: &SweepSpec,
    text: &str,
    dir: &Path,
    jobs: usize,
    shard: Shard,
    progress: &dyn SweepProgress,
) -> anyhow::Result<SweepOutcome> {
    let points = spec.points()?;
    claim(dir, spec, text)?;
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
            let row = run_one(spec, &points[p], r, dir)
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
