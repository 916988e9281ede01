//! Whole learning runs through the library: determinism, thread independence,
//! exact evaluation counts.

use coordinator::run::local::{run_learning, LocalOptions, Silent};
use coordinator::run::output::Summary;
use coordinator::RunConfig;

fn small(seed: u64, robots: usize) -> RunConfig {
    let mut c = RunConfig {
        seed,
        robots,
        eval_span_s: 5.0,
        final_evaluations: 4,
        final_span_s: 5.0,
        ..RunConfig::default()
    };
    c.pso.population = 7;
    c.pso.iterations = 3;
    c.validate().unwrap();
    c
}

fn summary_without_wall_time(config: &RunConfig, threads: usize) -> serde_json::Value {
    let options = LocalOptions {
        threads,
        ..LocalOptions::default()
    };
    let result = run_learning(config, &options, &Silent);
    let mut v = serde_json::to_value(Summary::of(&result, "local", Vec::new())).unwrap();
    v.as_object_mut().unwrap().remove("wall_seconds");
    v
}

#[test]
fn the_same_seed_gives_an_identical_summary_and_another_seed_a_different_one() {
    let a = summary_without_wall_time(&small(5, 2), 1);
    let b = summary_without_wall_time(&small(5, 2), 1);
    assert_eq!(a, b);
    let c = summary_without_wall_time(&small(6, 2), 1);
    assert_ne!(a["best_weights"], c["best_weights"]);
    assert_ne!(a["final_fitness_mean"], c["final_fitness_mean"]);
}

#[test]
fn the_thread_count_does_not_change_the_run() {
    for robots in [1, 3] {
        let one = summary_without_wall_time(&small(9, robots), 1);
        let two = summary_without_wall_time(&small(9, robots), 2);
        let four = summary_without_wall_time(&small(9, robots), 4);
        assert_eq!(one, two, "{robots} robots");
        assert_eq!(one, four, "{robots} robots");
    }
}

#[test]
fn eight_robots_in_contact_give_the_same_run_on_1_2_and_4_threads() {
    // Eight robots in the study's 1 m arena touch each other and the walls in
    // most slots, so this covers the contact path of the physics, not only the
    // free-motion shortcut.
    let mut c = small(4, 8);
    c.pso.population = 16;
    c.pso.iterations = 2;
    c.validate().unwrap();
    let one = summary_without_wall_time(&c, 1);
    assert_eq!(one, summary_without_wall_time(&c, 2));
    assert_eq!(one, summary_without_wall_time(&c, 4));
    // That arena does make contacts: a slot of random controllers goes through
    // Rapier's contact pipeline.
    let mut world = sim_world::World::new(c.world.clone(), c.seed).unwrap();
    world.begin_slot(protocol::SlotId {
        iteration: 1,
        slot: 0,
    });
    let full = sim_world::Wheels {
        left: 0.25,
        right: 0.25,
    };
    for _ in 0..c.eval_ticks() {
        world.step(&[full; 8]);
    }
    let (contact, _free) = world.step_counts();
    assert!(contact > 0, "no step went through the contact pipeline");
}

#[test]
fn a_run_performs_exactly_np_ni_nre_plus_one_evaluations() {
    for robots in [1, 2, 3, 8] {
        let c = small(1, robots);
        let r = run_learning(&c, &LocalOptions::default(), &Silent);
        assert_eq!(r.evaluations, 7 * 3 * 2, "{robots} robots");
        assert_eq!(r.iterations.len(), 3);
        assert_eq!(r.final_fitness.len(), 4 * robots);
        assert!(r.final_fitness.iter().all(|f| (0.0..=1.0).contains(f)));
        // Simulated arena time: Ni · ⌈Np/N⌉ · (Nre+1) slots of round(te / 32 ms)
        // ticks, plus the final test.
        let k = 7u64.div_ceil(robots as u64);
        let ticks = 3 * k * 2 * c.eval_ticks() + 4 * c.final_ticks();
        assert_eq!(c.eval_ticks(), 156);
        assert!((r.simulated_seconds - ticks as f64 * 0.032).abs() < 1e-6);
        // Personal bests only ever improve or are re-measured; best ≥ mean ≥ worst.
        for row in &r.iterations {
            assert!(row.best_fitness >= row.mean_fitness && row.mean_fitness >= row.worst_fitness);
        }
    }
}

#[test]
fn learning_beats_the_initial_random_controllers() {
    // A short but real run: 10 particles, 8 iterations of 20 s.
    let mut c = small(3, 1);
    c.pso.population = 10;
    c.pso.iterations = 8;
    c.eval_span_s = 20.0;
    c.validate().unwrap();
    let r = run_learning(
        &c,
        &LocalOptions {
            threads: 2,
            ..LocalOptions::default()
        },
        &Silent,
    );
    let first = r.iterations.first().unwrap().mean_fitness;
    let last = r.iterations.last().unwrap().mean_fitness;
    assert!(
        last > first,
        "mean personal best did not rise: {first} → {last}"
    );
}

#[test]
fn trajectories_are_recorded_for_every_final_evaluation() {
    let c = small(2, 2);
    let options = LocalOptions {
        threads: 2,
        record_final_trajectories: true,
    };
    let r = run_learning(&c, &options, &Silent);
    assert_eq!(r.trajectories.len(), 4);
    for t in &r.trajectories {
        assert_eq!(t.poses.len() as u64, c.final_ticks());
        assert!(t.poses.iter().all(|p| p.len() == 2));
    }
    // Recording does not change the result.
    let plain = run_learning(
        &c,
        &LocalOptions {
            threads: 2,
            ..LocalOptions::default()
        },
        &Silent,
    );
    assert_eq!(plain.final_fitness, r.final_fitness);
}
