//! `bench-study`: what a robot-tick of real learning costs, the figure that
//! decides how long the study takes. Per robot count, a real local learning run
//! on one thread (the study's arena and robot, the motor model, the
//! limited-time schedule: Np = max(24, N), te 20 s, Nre 1), repeated with
//! successive seeds until the measurement has lasted `seconds`; then the bare
//! Rapier step of the very same motion (every slot's recorded wheel commands
//! replayed with `World::step_bare`, no sensors, no controllers, Rapier on
//! every step). From the per-robot-tick cost it projects the wall time of each
//! sweep file on `jobs` cores.

use std::collections::BTreeMap;
use std::time::Instant;

use serde::Serialize;
use sim_world::World;

use crate::run::config::RunConfig;
use crate::run::local::{run_learning_with_commands, LocalOptions, SlotCommands};
use crate::run::result::Silent;

/// One robot count.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyBench {
    /// Robots learning at once.
    pub robots: usize,
    /// Learning runs measured.
    pub runs: u32,
    /// Robot-ticks simulated (world ticks × robots).
    pub robot_ticks: u64,
    /// µs per robot-tick of real learning (physics, sensors, controllers,
    /// fitness, the swarm), one thread.
    pub us_per_robot_tick: f64,
    /// µs per robot-tick of the bare Rapier step of the same motion.
    pub bare_us_per_robot_tick: f64,
    /// Learning / bare.
    pub ratio: f64,
    /// Share of the learning's physics steps that went through Rapier's
    /// contact pipeline (some robot could touch something); the others were
    /// free motion in closed form.
    pub contact_share: f64,
}

/// The learning run measured for `robots` robots with seed `seed`.
pub fn config(robots: usize, seed: u64, iterations: u32) -> RunConfig {
    let mut c = RunConfig {
        name: "bench-study".into(),
        seed,
        robots,
        eval_span_s: 20.0,
        final_evaluations: 2,
        final_span_s: 20.0,
        ..RunConfig::default()
    };
    c.pso.population = 24.max(robots as u32);
    c.pso.iterations = iterations;
    c.pso.reevals = 1;
    c.validate()
        .expect("the benchmark's configuration is valid");
    c
}

/// Measures `robots` robots for at least `seconds` of learning.
pub fn bench(robots: usize, seconds: f64, iterations: u32) -> StudyBench {
    let (mut learn_s, mut bare_s, mut robot_ticks, mut runs) = (0.0, 0.0, 0u64, 0u32);
    let (mut contact, mut free) = (0u64, 0u64);
    while runs == 0 || learn_s < seconds {
        let c = config(robots, 1 + runs as u64, iterations);
        let options = LocalOptions {
            threads: 1,
            record_final_trajectories: false,
        };
        let start = Instant::now();
        let (result, slots) = run_learning_with_commands(&c, &options, &Silent);
        learn_s += start.elapsed().as_secs_f64();
        let ticks = (result.simulated_seconds / c.world.control_period).round() as u64;
        robot_ticks += ticks * robots as u64;
        // The same motion, bare: Rapier on every step, nothing else.
        let mut bare = c.world.clone();
        bare.free_motion_shortcut = false;
        let start = Instant::now();
        replay(bare, c.seed, &slots);
        bare_s += start.elapsed().as_secs_f64();
        // And once more as learning stepped it, for its share of contact steps
        // (the commands are the same, so the motion is too).
        let (c, f) = replay(c.world.clone(), c.seed, &slots).step_counts();
        contact += c;
        free += f;
        runs += 1;
    }
    let us = |s: f64| s * 1e6 / robot_ticks.max(1) as f64;
    StudyBench {
        robots,
        runs,
        robot_ticks,
        us_per_robot_tick: us(learn_s),
        bare_us_per_robot_tick: us(bare_s),
        ratio: learn_s / bare_s.max(f64::MIN_POSITIVE),
        contact_share: contact as f64 / (contact + free).max(1) as f64,
    }
}

/// Steps a world of `config` through every slot's recorded wheel commands,
/// motion only (no sensors); returns it for its step counts.
fn replay(config: sim_world::WorldConfig, seed: u64, slots: &[SlotCommands]) -> World {
    let robots = config.robots;
    let mut world = World::new(config, seed).expect("validated");
    for slot in slots {
        world.begin_slot(slot.id);
        for tick in slot.wheels.chunks(robots) {
            world.step_bare(tick);
        }
    }
    world
}

/// µs per robot-tick at `robots`, interpolated linearly between the measured
/// counts (the nearest one outside them).
pub fn cost_at(table: &[StudyBench], robots: usize) -> f64 {
    let mut t: Vec<&StudyBench> = table.iter().collect();
    t.sort_by_key(|b| b.robots);
    let n = robots as f64;
    match t.iter().position(|b| b.robots >= robots) {
        Some(0) => t[0].us_per_robot_tick,
        Some(i) => {
            let (a, b) = (t[i - 1], t[i]);
            let f = (n - a.robots as f64) / (b.robots - a.robots) as f64;
            a.us_per_robot_tick + f * (b.us_per_robot_tick - a.us_per_robot_tick)
        }
        None => t.last().map_or(f64::NAN, |b| b.us_per_robot_tick),
    }
}

/// The projected wall time of a sweep, s, on `jobs` cores: its robot-ticks by
/// robot count (from `plan`) at the measured costs. Function evaluations are
/// not counted.
pub fn project(
    simulated_s_by_robots: &BTreeMap<usize, f64>,
    control_period: f64,
    table: &[StudyBench],
    jobs: usize,
) -> f64 {
    let us: f64 = simulated_s_by_robots
        .iter()
        .map(|(robots, s)| s / control_period * *robots as f64 * cost_at(table, *robots))
        .sum();
    us / 1e6 / jobs.max(1) as f64
}

/// The runs per point and the cores every projection is shown at.
pub const PROJECTED: [(u32, usize); 4] = [(10, 2), (10, 8), (100, 2), (100, 8)];

/// One projected wall time: a sweep at `runs_per_point` on `cores` cores.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProjectedHours {
    /// Runs per point of the grid.
    pub runs_per_point: u32,
    /// Cores running at once.
    pub cores: usize,
    /// Hours.
    pub hours: f64,
}

/// The projection of one sweep file: its size and its wall time at the costs
/// of a measured table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Projection {
    /// The experiment file.
    pub experiment: String,
    /// Points of its grid.
    pub points: usize,
    /// Runs per point the file asks for.
    pub runs_per_point: u32,
    /// Its runs (points × runs per point, as the file asks).
    pub runs: usize,
    /// Its robot-ticks (world ticks × robots) as the file asks.
    pub robot_ticks: f64,
    /// Projected hours as the file asks, on the measurement's cores.
    pub hours_on_jobs: f64,
    /// Projected hours at each of [`PROJECTED`].
    pub projected: Vec<ProjectedHours>,
}

impl Projection {
    /// The projected hours at `runs_per_point` on `cores`, if shown.
    pub fn hours(&self, runs_per_point: u32, cores: usize) -> Option<f64> {
        self.projected
            .iter()
            .find(|p| p.runs_per_point == runs_per_point && p.cores == cores)
            .map(|p| p.hours)
    }
}

/// The projection of every robot sweep file of `dir` (`fig*.toml`, the
/// function sweeps left out) at the costs of `table`, on `jobs` cores as each
/// file asks, and at each of [`PROJECTED`].
pub fn project_files(
    dir: &std::path::Path,
    table: &[StudyBench],
    jobs: usize,
) -> anyhow::Result<Vec<Projection>> {
    use anyhow::Context;
    let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            name.starts_with("fig") && name.ends_with(".toml") && !name.contains("functions")
        })
        .collect();
    files.sort();
    let mut out = Vec::new();
    for f in &files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
        let origin = f.display().to_string();
        let spec = crate::study::spec::SweepSpec::from_toml_str(&text, &origin)?;
        out.push(projection(&spec, origin, table, jobs)?);
    }
    Ok(out)
}

/// The projection of `spec` (named `experiment`) at the costs of `table`.
pub fn projection(
    spec: &crate::study::spec::SweepSpec,
    experiment: String,
    table: &[StudyBench],
    jobs: usize,
) -> anyhow::Result<Projection> {
    let size = crate::study::exec::plan_sweep(spec)?;
    let period = spec.base.world.control_period;
    let robot_ticks: f64 = size
        .simulated_s_by_robots
        .iter()
        .map(|(r, s)| s / period * *r as f64)
        .sum();
    // Every run of a point is the same size, so the plan scales with the runs.
    let per_run = spec.runs.max(1) as f64;
    let projected = PROJECTED
        .iter()
        .map(|&(runs_per_point, cores)| {
            let scaled: BTreeMap<usize, f64> = size
                .simulated_s_by_robots
                .iter()
                .map(|(r, s)| (*r, s / per_run * runs_per_point as f64))
                .collect();
            ProjectedHours {
                runs_per_point,
                cores,
                hours: project(&scaled, period, table, cores) / 3600.0,
            }
        })
        .collect();
    Ok(Projection {
        experiment,
        points: size.points,
        runs_per_point: spec.runs,
        runs: size.runs,
        robot_ticks,
        hours_on_jobs: project(&size.simulated_s_by_robots, period, table, jobs) / 3600.0,
        projected,
    })
}

/// The mean over `table`'s robot counts of the learning's µs per robot-tick
/// against the bare Rapier step of one robot, `bare_one` µs (the issue's
/// measure: a robot-tick of learning as a share of what Rapier alone costs for
/// one robot's step).
pub fn mean_vs_bare_one(table: &[StudyBench], bare_one: f64) -> f64 {
    let n = table.len().max(1) as f64;
    table
        .iter()
        .map(|b| b.us_per_robot_tick / bare_one)
        .sum::<f64>()
        / n
}

/// A sweep's projected wall time on `jobs` cores, s, from a quick measurement
/// made now (2 s of learning at each of its robot counts), with the table.
pub fn dry_run(
    size: &crate::study::exec::SweepSize,
    control_period: f64,
    jobs: usize,
) -> (Vec<StudyBench>, f64) {
    let table: Vec<StudyBench> = size
        .simulated_s_by_robots
        .keys()
        .map(|n| bench(*n, 2.0, 2))
        .collect();
    let s = project(&size.simulated_s_by_robots, control_period, &table, jobs);
    (table, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(robots: usize, us: f64) -> StudyBench {
        StudyBench {
            robots,
            runs: 1,
            robot_ticks: 1,
            us_per_robot_tick: us,
            bare_us_per_robot_tick: us / 2.0,
            ratio: 2.0,
            contact_share: 1.0,
        }
    }

    #[test]
    fn costs_are_interpolated_between_measured_counts_and_projected_per_core() {
        let t = [row(1, 1.0), row(2, 2.0), row(8, 5.0)];
        assert_eq!(cost_at(&t, 1), 1.0);
        assert_eq!(cost_at(&t, 5), 3.5);
        assert_eq!(cost_at(&t, 64), 5.0);
        // 3.2 s of 2 robots at 32 ms = 200 robot-ticks of 2 µs, on 2 cores.
        let plan = BTreeMap::from([(2, 3.2)]);
        let s = project(&plan, 0.032, &t, 2);
        assert!((s - 200.0 * 2e-6 / 2.0).abs() < 1e-15, "{s}");
    }

    #[test]
    fn projections_scale_with_runs_per_point_and_cores() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments");
        let t = [row(1, 1.0), row(2, 2.0), row(4, 3.0), row(8, 5.0)];
        let all = project_files(&dir, &t, 2).unwrap();
        let names: Vec<&str> = all.iter().map(|p| p.experiment.as_str()).collect();
        assert!(names.iter().any(|n| n.ends_with("fig1.toml")), "{names:?}");
        assert!(!names.iter().any(|n| n.contains("functions")), "{names:?}");
        for p in &all {
            let h = |r, c| p.hours(r, c).unwrap();
            assert!(h(10, 2) > 0.0, "{}", p.experiment);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
            assert!(close(h(100, 2), 10.0 * h(10, 2)), "{}", p.experiment);
            assert!(close(h(10, 2), 4.0 * h(10, 8)), "{}", p.experiment);
            assert!(close(h(100, 8), 10.0 * h(10, 8)), "{}", p.experiment);
            // As asked, on the 2 cores of the measurement.
            let asked = h(10, 2) * p.runs_per_point as f64 / 10.0;
            assert!(close(p.hours_on_jobs, asked), "{}", p.experiment);
            assert_eq!(p.runs, p.points * p.runs_per_point as usize);
        }
        // The goal's measure: each count's cost over the bare step of 1 robot.
        assert_eq!(
            mean_vs_bare_one(&t, 2.0),
            (1.0 + 2.0 + 3.0 + 5.0) / 4.0 / 2.0
        );
    }

    #[test]
    fn a_measurement_counts_every_robot_tick_of_the_run() {
        let b = bench(2, 0.0, 1);
        let c = config(2, 1, 1);
        // Np 24 over 2 robots: 12 slots × 2 phases, then 2 final evaluations.
        let ticks = (24 + 2) * c.eval_ticks();
        assert_eq!(b.robot_ticks, ticks * 2);
        assert!(b.us_per_robot_tick > 0.0 && b.bare_us_per_robot_tick > 0.0);
        assert!(
            (0.0..=1.0).contains(&b.contact_share),
            "{}",
            b.contact_share
        );
    }
}
