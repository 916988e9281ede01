//! The distributed run's nodes in one process (`run::lockstep`, the mesh: the
//! world, agent and coordinator nodes the binaries run, every message through
//! the codec, its key and `protocol::receive`, on a virtual clock) against the
//! local driver, undisturbed and under every fault of the multi-process tests
//! (`tests/tests/distributed.rs`): each test here is the twin of one there, and
//! runs in milliseconds instead of seconds.

use std::time::Duration;

use coordinator::run::local::{run_learning, LocalOptions};
use coordinator::run::lockstep::{run_mesh, MeshResult, Scripted};
use coordinator::run::output::FaultKind;
use coordinator::run::result::{RunResult, Silent};
use coordinator::RunConfig;
use protocol::keys::Who;
use robot_agent::node::Leaving;

/// The small runs of the multi-process tests (`e2e::run_args`): seed 11, three
/// final evaluations of 2 s.
fn small(robots: usize, population: u32, iterations: u32, span: f64) -> RunConfig {
    let mut c = RunConfig {
        seed: 11,
        robots,
        eval_span_s: span,
        final_evaluations: 3,
        final_span_s: 2.0,
        ..RunConfig::default()
    };
    c.pso.population = population;
    c.pso.iterations = iterations;
    c.validate().unwrap();
    c
}

fn local(c: &RunConfig) -> RunResult {
    run_learning(c, &LocalOptions::default(), &Silent)
}

/// The mesh's result is the local driver's, bit for bit.
fn assert_same_run(mesh: &MeshResult, local: &RunResult, what: &str) {
    let r = &mesh.outcome.result;
    assert_eq!(r.best_particle, local.best_particle, "{what}");
    assert_eq!(r.best_weights, local.best_weights, "{what}");
    assert_eq!(
        r.best_fitness.to_bits(),
        local.best_fitness.to_bits(),
        "{what}"
    );
    assert_eq!(r.final_fitness, local.final_fitness, "{what}");
    assert_eq!(r.iterations, local.iterations, "{what}");
    assert_eq!(r.evaluations, local.evaluations, "{what}");
    assert_eq!(r.messages, local.messages, "{what}");
}

fn kinds(mesh: &MeshResult) -> Vec<(String, &'static str)> {
    mesh.outcome
        .faults
        .iter()
        .map(|f| {
            let who = f.who.map_or("swarm".to_string(), |w| w.to_string());
            (who, f.kind.name())
        })
        .collect()
}

/// The ticks of one iteration of a run where no fault intervenes: its slots
/// (⌈Np/N⌉ × (Nre + 1)), each an evaluation plus the tick that places it.
fn ticks_per_iteration(c: &RunConfig) -> u64 {
    let k = c.pso.population.div_ceil(c.robots as u32) as u64;
    k * (c.pso.reevals as u64 + 1) * (c.eval_ticks() + 1)
}

#[test]
fn the_mesh_of_the_real_nodes_gives_the_local_result_bit_for_bit() {
    // (8, 16): eight robots in the 1 m arena, with contacts in most slots.
    for (robots, population) in [(1, 5), (3, 7), (4, 3), (8, 16)] {
        let c = small(robots, population, 4, 3.0);
        let mesh = run_mesh(&c, &[]).unwrap();
        let what = format!("{robots} robots, Np {population}");
        assert_same_run(&mesh, &local(&c), &what);
        assert_eq!(mesh.finals.len(), robots, "{what}");
        assert!(mesh.outcome.faults.is_empty(), "{what}: {:?}", kinds(&mesh));
        assert_eq!(mesh.dropped, 0, "{what}");
        // Every agent left once its results were collected, the world after them.
        assert!(
            mesh.left.values().all(|l| *l == Ok(Leaving::Collected)),
            "{what}"
        );
        let slots = 4 * population.div_ceil(robots as u32) as u64 * 2 + 3;
        assert_eq!(mesh.worlds.last().unwrap().slots, slots, "{what}");
    }
}

/// Twin of `killing_three_of_eight_agents_still_ends_in_a_summary_with_the_faults`.
#[test]
fn killed_agents_leave_no_particle_behind_and_the_run_finishes() {
    let c = small(8, 20, 4, 3.0);
    // Three of eight agents die at different moments: mid-evaluation in
    // iteration 1, mid-run, and near the end.
    let t = ticks_per_iteration(&c);
    let kill = |robot, tick| Scripted::Kill { robot, tick };
    let script = [kill(2, 30), kill(5, t * 2 + 17), kill(6, t * 3 + 40)];
    let mesh = run_mesh(&c, &script).unwrap();
    assert_eq!(mesh.finals.len(), 5);
    assert_eq!(
        mesh.held(),
        (0..20).collect::<Vec<_>>(),
        "every particle held once"
    );
    // The next live agent holding particles adopts: 3 takes 2's; 6 took 5's, and
    // with 6 gone robot 7 holds none (20 particles over 8 robots), so 0 takes them.
    assert_eq!(mesh.finals[&3].particles, (6..12).collect::<Vec<_>>());
    assert_eq!(mesh.finals[&0].particles, [0, 1, 2, 15, 16, 17, 18, 19]);
    assert!(mesh.finals[&7].particles.is_empty());
    let o = &mesh.outcome;
    assert_eq!(
        kinds(&mesh),
        [
            ("agent/2".into(), "agent_lost"),
            ("agent/5".into(), "agent_lost"),
            ("agent/6".into(), "agent_lost")
        ]
    );
    // Where each dead agent's block went, as summary.json says it.
    assert_eq!(
        o.faults[0].what(),
        "died; particles [6, 7, 8] adopted by agent 3"
    );
    assert_eq!(o.result.evaluations, 20 * 4 * 2);
    assert_eq!(o.result.final_fitness.len(), 3 * 5);
    assert_eq!(o.result.iterations.len(), 4, "a row for every iteration");
    for r in [2, 5, 6] {
        assert_eq!(mesh.left[&r], Err("killed".to_string()));
    }
}

#[test]
fn kills_at_any_moment_heal_even_when_adopters_are_still_redoing_work() {
    // Three deaths close together or far apart, at many moments of a run: an
    // adopter may have to wait for bests that another adopter is still redoing.
    let mut c = small(8, 16, 10, 4.0);
    c.seed = 21;
    c.validate().unwrap();
    for first in (100..2500).step_by(197) {
        for gap in [50u64, 300, 900] {
            let script = [
                Scripted::Kill {
                    robot: 1,
                    tick: first,
                },
                Scripted::Kill {
                    robot: 4,
                    tick: first + gap,
                },
                Scripted::Kill {
                    robot: 6,
                    tick: first + 2 * gap,
                },
            ];
            let mesh =
                run_mesh(&c, &script).unwrap_or_else(|e| panic!("kills at {first} + {gap}: {e}"));
            assert_eq!(
                mesh.held(),
                (0..16).collect::<Vec<_>>(),
                "kills at {first} + {gap}"
            );
            assert_eq!(mesh.outcome.result.iterations.len(), 10);
            assert_eq!(mesh.outcome.result.evaluations, 16 * 10 * 2);
        }
    }
}

/// Twin of `a_hung_agent_is_declared_dead_after_its_lease_and_leaves_when_it_wakes`.
#[test]
fn a_hung_agent_is_declared_dead_after_its_lease_and_leaves_when_it_wakes() {
    let c = small(4, 8, 12, 4.0);
    let script = [Scripted::Hang {
        robot: 2,
        tick: 700,
        duration: Duration::from_secs(3),
    }];
    let mesh = run_mesh(&c, &script).unwrap();
    let left = mesh.left[&2].as_ref().unwrap_err();
    assert!(left.contains("longer than its lease"), "{left}");
    assert_eq!(kinds(&mesh), [("agent/2".into(), "agent_lost")]);
    let o = &mesh.outcome;
    assert_eq!(o.result.evaluations, 8 * 12 * 2);
    assert_eq!(mesh.held(), (0..8).collect::<Vec<_>>());
    // The world waited one lease for it (resending its observation), then went on.
    assert!(mesh.seconds >= 1.0, "{}", mesh.seconds);
}

#[test]
fn an_agent_hung_for_less_than_its_lease_changes_nothing() {
    // A busy machine can hold a process for a while: the world waits, resends
    // the observation, and the run is the undisturbed one.
    let c = small(3, 7, 6, 3.0);
    let script = [Scripted::Hang {
        robot: 1,
        tick: 400,
        duration: Duration::from_millis(700),
    }];
    let mesh = run_mesh(&c, &script).unwrap();
    assert!(mesh.outcome.faults.is_empty(), "{:?}", kinds(&mesh));
    assert_same_run(&mesh, &local(&c), "hung for 0.7 s");
    assert_eq!(mesh.left[&1], Ok(Leaving::Collected));
}

/// Twin of `a_killed_world_restarted_resumes_the_run_and_changes_nothing`.
#[test]
fn a_killed_world_restarted_resumes_the_run_and_changes_nothing() {
    let c = small(3, 7, 12, 4.0);
    let script = [Scripted::WorldRestart {
        tick: 1000,
        down: Duration::from_millis(500),
    }];
    let mesh = run_mesh(&c, &script).unwrap();
    assert_eq!(kinds(&mesh), [("world/0".into(), "world_back")]);
    match mesh.outcome.faults[0].kind {
        FaultKind::WorldBack { seconds } => assert!((seconds - 0.5).abs() < 1e-9, "{seconds}"),
        ref k => panic!("{k:?}"),
    }
    let end = mesh.worlds.last().unwrap();
    assert!(end.restart, "the second world resumed the run");
    // Every slot is placed from its own seed, so the evaluations redone in the
    // restarted world are those the first would have run.
    assert_same_run(&mesh, &local(&c), "world restarted");
}

/// Twin of `a_killed_coordinator_stops_no_learning_and_attach_collects_the_same_result`.
#[test]
fn a_killed_coordinator_stops_no_learning_and_attach_collects_the_same_result() {
    let c = small(4, 8, 12, 4.0);
    let script = [Scripted::Attach {
        tick: 800,
        after: Duration::from_secs(2),
    }];
    let mesh = run_mesh(&c, &script).unwrap();
    assert_eq!(kinds(&mesh), [("coordinator/0".into(), "reattached")]);
    assert_same_run(&mesh, &local(&c), "coordinator re-attached");
}

/// Twin of `attach_after_an_agent_and_the_world_died_still_counts_every_evaluation_and_fault`.
#[test]
fn attach_after_an_agent_and_the_world_died_still_counts_every_evaluation_and_fault() {
    let c = small(4, 8, 12, 4.0);
    let script = [
        Scripted::Attach {
            tick: 600,
            after: Duration::from_secs(3),
        },
        Scripted::Kill {
            robot: 1,
            tick: 700,
        },
        Scripted::WorldRestart {
            tick: 900,
            down: Duration::from_millis(300),
        },
    ];
    let mesh = run_mesh(&c, &script).unwrap();
    let o = &mesh.outcome;
    // The dead agent's reports reached the attached coordinator through the others.
    assert_eq!(o.result.evaluations, 8 * 12 * 2);
    assert_eq!(o.result.iterations.len(), 12);
    assert_eq!(mesh.held(), (0..8).collect::<Vec<_>>());
    // The world's outage, seen by the first coordinator only, came from the agents.
    assert_eq!(
        kinds(&mesh),
        [
            ("world/0".into(), "world_back"),
            ("coordinator/0".into(), "reattached"),
            ("agent/1".into(), "agent_lost")
        ]
    );
    assert_eq!(o.faults[2].who, Some(Who::agent(1)));
    assert_eq!(
        o.faults[2].what(),
        "died before the coordinator re-attached; particles [2, 3] adopted by agent 2"
    );
    assert!(o.faults[2].iteration >= 1);
    assert_eq!(o.result.final_fitness.len(), 3 * 3);
}
