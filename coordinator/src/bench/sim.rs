//! The simulation's own benchmark: µs per control tick of the full world
//! (physics, 9 IR rays per robot, noise, a controller per robot) against the bare
//! Rapier step of the same scene, single thread.

use std::time::Instant;

use protocol::SlotId;
use robot_agent::{Evaluation, FitnessConfig};
use serde::Serialize;
use sim_world::{ConfigError, Wheels, World, WorldConfig};

/// One line of the benchmark.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimBench {
    /// Robots in the arena.
    pub robots: usize,
    /// Full tick as users run it (free-motion shortcut on), µs.
    pub full_us_per_tick: f64,
    /// Bare Rapier step of the same scene (no sensors, no controller, Rapier on
    /// every step), µs.
    pub bare_us_per_tick: f64,
    /// full / bare.
    pub ratio: f64,
    /// Simulated seconds per wall second of the full tick.
    pub real_time_factor: f64,
    /// Full tick with Rapier on every step (shortcut off), µs.
    pub full_rapier_every_step_us_per_tick: f64,
    /// Fraction of the full run's steps that needed Rapier's contact pipeline.
    pub rapier_step_fraction: f64,
}

fn scene(robots: usize, arena: f64, shortcut: bool) -> WorldConfig {
    WorldConfig {
        robots,
        arena_side: arena,
        free_motion_shortcut: shortcut,
        ..WorldConfig::default()
    }
}

/// Runs the full world for `ticks`; returns (seconds, commands sent, Rapier fraction).
fn full_run(
    config: WorldConfig,
    weights: &[f64],
    ticks: u64,
    seed: u64,
) -> (f64, Vec<Wheels>, f64) {
    let n = config.robots;
    let max = config.robot.max_wheel_speed;
    let mut world = World::new(config, seed).expect("bench scene is valid");
    world.begin_slot(SlotId {
        iteration: 1,
        slot: 0,
    });
    let mut evals: Vec<Evaluation> = (0..n)
        .map(|_| Evaluation::new(weights, max, FitnessConfig::default()))
        .collect();
    let mut wheels = vec![Wheels::default(); n];
    let mut sent = Vec::with_capacity(ticks as usize * n);
    let start = Instant::now();
    for _ in 0..ticks {
        let readings = world.readings();
        let measured = world.wheel_speeds();
        for (r, e) in evals.iter_mut().enumerate() {
            let m = measured[r];
            let (left, right) = e.tick(&readings[r], [m.left, m.right]);
            wheels[r] = Wheels { left, right };
        }
        world.step(&wheels);
        sent.extend_from_slice(&wheels);
    }
    let secs = start.elapsed().as_secs_f64();
    let (contact, free) = world.step_counts();
    (secs, sent, contact as f64 / (contact + free).max(1) as f64)
}

/// Benchmarks `robots` robots in an arena of side `arena` for `seconds` simulated.
/// Every robot runs the controller `weights`.
pub fn bench(
    robots: usize,
    arena: f64,
    seconds: f64,
    seed: u64,
    weights: &[f64],
) -> Result<SimBench, ConfigError> {
    let fast = scene(robots, arena, true);
    fast.validate()?;
    let ticks = fast.ticks_for(seconds).max(1);
    let (full_s, _, fraction) = full_run(fast, weights, ticks, seed);
    let (every_s, commands, _) = full_run(scene(robots, arena, false), weights, ticks, seed);

    // The bare step replays the commands of the Rapier-every-step run: the very same
    // motion, without sensors or controllers.
    let mut world = World::new(scene(robots, arena, false), seed)?;
    world.begin_slot(SlotId {
        iteration: 1,
        slot: 0,
    });
    let start = Instant::now();
    for tick in commands.chunks(robots) {
        world.step_bare(tick);
    }
    let bare_s = start.elapsed().as_secs_f64();

    let us = |s: f64| s * 1e6 / ticks as f64;
    Ok(SimBench {
        robots,
        full_us_per_tick: us(full_s),
        bare_us_per_tick: us(bare_s),
        ratio: full_s / bare_s,
        real_time_factor: ticks as f64 * WorldConfig::default().control_period / full_s,
        full_rapier_every_step_us_per_tick: us(every_s),
        rapier_step_fraction: fraction,
    })
}
