//! The distributed protocol (world lockstep and agent cores, every message through
//! the codec) against the local driver, with and without killed agents.

use coordinator::run::local::{run_learning, LocalOptions, Silent};
use coordinator::run::lockstep::{run_lockstep, Kill};
use coordinator::RunConfig;

fn small(robots: usize, population: u32) -> RunConfig {
    let mut c = RunConfig {
        seed: 21,
        robots,
        eval_span_s: 3.0,
        final_evaluations: 3,
        final_span_s: 2.0,
        ..RunConfig::default()
    };
    c.pso.population = population;
    c.pso.iterations = 4;
    c.validate().unwrap();
    c
}

#[test]
fn the_lockstep_protocol_gives_the_local_result_bit_for_bit() {
    // (8, 16): eight robots in the 1 m arena, with contacts in most slots.
    for (robots, population) in [(1, 5), (3, 7), (4, 3), (8, 16)] {
        let c = small(robots, population);
        let local = run_learning(&c, &LocalOptions::default(), &Silent);
        let dist = run_lockstep(&c, &[]).unwrap();
        assert_eq!(dist.finals.len(), robots);
        for f in dist.finals.values() {
            assert_eq!(f.best_particle, local.best_particle, "{robots} robots");
            assert_eq!(f.best_weights, local.best_weights, "{robots} robots");
            assert_eq!(f.best_fitness.to_bits(), local.best_fitness.to_bits());
        }
        // Local final values are slot-major (evaluation, robot); compare per robot.
        for (r, f) in &dist.finals {
            let mine: Vec<f64> = local
                .final_fitness
                .iter()
                .skip(*r as usize)
                .step_by(robots)
                .copied()
                .collect();
            assert_eq!(f.final_fitness, mine, "robot {r}");
        }
        assert_eq!(dist.iterations, local.iterations);
        let slots = 4 * population.div_ceil(robots as u32) as u64 * 2 + 3;
        assert_eq!(dist.slots, slots);
    }
}

#[test]
fn killed_agents_leave_no_particle_behind_and_the_run_finishes() {
    let c = small(8, 20);
    // Three of eight agents die at different moments: mid-evaluation in
    // iteration 1, mid-run, and near the end.
    let ticks_per_iteration = (20u64.div_ceil(8) * 2) * (c.eval_ticks() + 1);
    let kills = [
        Kill { robot: 2, tick: 30 },
        Kill {
            robot: 5,
            tick: ticks_per_iteration * 2 + 17,
        },
        Kill {
            robot: 6,
            tick: ticks_per_iteration * 3 + 40,
        },
    ];
    let dist = run_lockstep(&c, &kills).unwrap();
    assert_eq!(dist.finals.len(), 5);
    assert_eq!(
        held(&dist),
        (0..20).collect::<Vec<_>>(),
        "every particle held exactly once"
    );
    // The next live agent holding particles adopts: 3 takes 2's; 6 took 5's, and
    // with 6 gone robot 7 holds none (20 particles over 8 robots), so 0 takes them.
    assert_eq!(dist.finals[&3].particles, (6..12).collect::<Vec<_>>());
    assert_eq!(dist.finals[&0].particles, [0, 1, 2, 15, 16, 17, 18, 19]);
    assert!(dist.finals[&7].particles.is_empty());
    let first = dist.finals.values().next().unwrap();
    assert!(dist
        .finals
        .values()
        .all(|f| f.best_weights == first.best_weights));
    assert!(dist.finals.values().all(|f| f.final_fitness.len() == 3));
    assert_eq!(dist.iterations.len(), 4, "a row for every iteration");
}

#[test]
fn kills_at_any_moment_heal_even_when_adopters_are_still_redoing_work() {
    // Three deaths close together or far apart, at many moments of a run: an
    // adopter may have to wait for bests that another adopter is still redoing.
    let mut c = small(8, 16);
    c.pso.iterations = 10;
    c.eval_span_s = 4.0;
    c.validate().unwrap();
    for first in (100..2500).step_by(197) {
        for gap in [50u64, 300, 900] {
            let kills = [
                Kill {
                    robot: 1,
                    tick: first,
                },
                Kill {
                    robot: 4,
                    tick: first + gap,
                },
                Kill {
                    robot: 6,
                    tick: first + 2 * gap,
                },
            ];
            let dist = run_lockstep(&c, &kills)
                .unwrap_or_else(|e| panic!("kills at {first} + {gap}: {e}"));
            assert_eq!(
                held(&dist),
                (0..16).collect::<Vec<_>>(),
                "kills at {first} + {gap}"
            );
            assert_eq!(dist.iterations.len(), 10);
        }
    }
}

/// Every particle the surviving agents held at the end, sorted.
fn held(dist: &coordinator::run::lockstep::LockstepResult) -> Vec<u32> {
    let mut held: Vec<u32> = dist
        .finals
        .values()
        .flat_map(|f| f.particles.clone())
        .collect();
    held.sort_unstable();
    held
}
