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

/// The projection of one sweep file: its size and its wall time at the costs
/// of a measured table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Projection {
    /// The experiment file.
    pub experiment: String,
    /// Its runs (points × runs per point, as the file asks).
    pub runs: usize,
    /// Its robot-ticks (world ticks × robots).
    pub robot_ticks: f64,
    /// Projected hours on the measurement's cores.
    pub hours_on_jobs: f64,
    /// Projected hours on 8 cores.
    pub hours_on_8: f64,
}

/// The projection of every robot sweep file of `dir` (`fig*.toml`, the
/// function sweeps left out) at the costs of `table`, on `jobs` cores and on 8.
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
        let size = crate::study::exec::plan_sweep(&spec)?;
        let period = spec.base.world.control_period;
        let robot_ticks: f64 = size
            .simulated_s_by_robots
            .iter()
            .map(|(r, s)| s / period * *r as f64)
            .sum();
        out.push(Projection {
            experiment: origin,
            runs: size.runs,
            robot_ticks,
            hours_on_jobs: project(&size.simulated_s_by_robots, period, table, jobs) / 3600.0,
            hours_on_8: project(&size.simulated_s_by_robots, period, table, 8) / 3600.0,
        });
    }
    Ok(out)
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
