//! The asynchronous schedule of SPEC §9.1 through the whole system: the local
//! driver (`run::stepped`) against the in-process mesh of the real nodes, bit for
//! bit; the staleness bound at work when robots differ in pace; and the
//! synchronous schedule's counts of idle time, the same in every driver.

use std::time::Duration;

use coordinator::run::local::{run_learning, LocalOptions};
use coordinator::run::lockstep::{run_mesh, Scripted};
use coordinator::run::output::ScheduleSummary;
use coordinator::run::result::{RunResult, Silent};
use coordinator::RunConfig;
use robot_agent::Schedule;

fn small(robots: usize, population: u32, schedule: Schedule, max_lag: Option<u32>) -> RunConfig {
    let mut c = RunConfig {
        seed: 17,
        robots,
        eval_span_s: 2.0,
        final_evaluations: 2,
        final_span_s: 2.0,
        ..RunConfig::default()
    };
    c.pso.population = population;
    c.pso.iterations = 5;
    c.pso.schedule = schedule;
    c.pso.max_lag = max_lag;
    c.validate().unwrap();
    c
}

fn local(c: &RunConfig) -> RunResult {
    run_learning(c, &LocalOptions::default(), &Silent)
}

fn assert_same(a: &RunResult, b: &RunResult, what: &str) {
    assert_eq!(a.best_particle, b.best_particle, "{what}");
    assert_eq!(a.best_weights, b.best_weights, "{what}");
    assert_eq!(a.best_fitness.to_bits(), b.best_fitness.to_bits(), "{what}");
    assert_eq!(a.final_fitness, b.final_fitness, "{what}");
    assert_eq!(a.iterations, b.iterations, "{what}");
    assert_eq!(a.messages, b.messages, "{what}");
    assert_eq!(a.schedule, b.schedule, "{what}");
}

#[test]
fn an_asynchronous_run_is_the_same_in_the_local_driver_and_the_mesh_of_the_nodes() {
    for (robots, population, lag, pause) in [
        (3, 7, None, [0.0, 0.0]),
        (4, 8, Some(0), [0.0, 1.0]),
        (8, 16, Some(1), [0.0, 2.0]),
    ] {
        let mut c = small(robots, population, Schedule::Asynchronous, lag);
        c.world.robot.pause_s = pause;
        c.validate().unwrap();
        let what = format!("{robots} robots, Np {population}, s {lag:?}, pause {pause:?}");
        let l = local(&c);
        let mesh = run_mesh(&c, &[]).unwrap();
        assert_same(&mesh.outcome.result, &l, &what);
        assert_eq!(l.evaluations, c.pso.evaluations(), "{what}");
        assert_eq!(l.iterations.len(), 5, "{what}");
        assert!(mesh.outcome.faults.is_empty(), "{what}");
        // Robots evaluated on their own: each evaluation was one start.
        let starts = mesh.worlds.last().unwrap().slots;
        assert_eq!(starts, c.pso.evaluations() + 2, "{what}");
    }
}

#[test]
fn the_synchronous_schedule_counts_the_same_idle_and_pause_time_in_every_driver() {
    for (robots, population, pause) in [(3, 7, [0.0, 0.0]), (4, 8, [0.5, 1.5])] {
        let mut c = small(robots, population, Schedule::Synchronous, None);
        c.world.robot.pause_s = pause;
        c.validate().unwrap();
        let l = local(&c);
        let mesh = run_mesh(&c, &[]).unwrap();
        let what = format!("{robots} robots, Np {population}, pause {pause:?}");
        assert_same(&mesh.outcome.result, &l, &what);
        if pause[1] == 0.0 {
            // Today's run, bit for bit: the pauses changed nothing else.
            let mut plain = c.clone();
            plain.world.robot.pause_s = [0.0, 0.0];
            assert_same(&local(&plain), &l, &what);
        }
    }
}

#[test]
fn with_robots_of_uneven_pace_no_staleness_bound_finishes_sooner_and_s_0_shows_the_idle_time() {
    // Every robot pauses 0-6 s before each 2 s evaluation: their paces differ.
    let run = |lag| {
        let mut c = small(8, 16, Schedule::Asynchronous, lag);
        c.world.robot.pause_s = [0.0, 6.0];
        c.validate().unwrap();
        ScheduleSummary::of(&local(&c))
    };
    let bounded = run(Some(0));
    let free = run(None);
    let sync = {
        let mut c = small(8, 16, Schedule::Synchronous, None);
        c.world.robot.pause_s = [0.0, 6.0];
        c.validate().unwrap();
        ScheduleSummary::of(&local(&c))
    };
    eprintln!("s = 0: {bounded:?}\ns = ∞: {free:?}\nsynchronous: {sync:?}");
    assert!(
        free.learning_s < bounded.learning_s,
        "s = ∞ took {} s, s = 0 {} s",
        free.learning_s,
        bounded.learning_s
    );
    // A robot waits with s = 0 only for its ring neighbours (one step apart at
    // most), so far less than in the synchronous schedule, but more than with
    // no bound.
    assert!(free.mean_idle_share() < bounded.mean_idle_share());
    // The synchronous schedule waits for the slowest robot of every slot.
    assert!(sync.learning_s > free.learning_s, "{sync:?}");
    assert!(sync.mean_idle_share() > free.mean_idle_share());
    // Stale records only without a bound.
    assert_eq!(bounded.staleness.iter().skip(1).sum::<u64>(), 0);
    assert!(free.staleness.iter().skip(1).sum::<u64>() > 0, "{free:?}");
}

#[test]
fn a_killed_agent_in_the_asynchronous_schedule_leaves_no_particle_behind() {
    let c = small(4, 8, Schedule::Asynchronous, None);
    for tick in [40, 200, 500] {
        let mesh = run_mesh(&c, &[Scripted::Kill { robot: 2, tick }]).unwrap();
        assert_eq!(mesh.held(), (0..8).collect::<Vec<_>>(), "kill at {tick}");
        assert_eq!(mesh.outcome.result.iterations.len(), 5, "kill at {tick}");
        assert_eq!(mesh.finals.len(), 3);
    }
    // And a hang past the lease, and a world restarted.
    let script = [
        Scripted::Hang {
            robot: 1,
            tick: 150,
            duration: Duration::from_secs(3),
        },
        Scripted::WorldRestart {
            tick: 400,
            down: Duration::from_millis(500),
        },
    ];
    let mesh = run_mesh(&c, &script).unwrap();
    assert_eq!(mesh.held(), (0..8).collect::<Vec<_>>());
}
