//! Robots that leave and come back (SPEC §9.3) through the whole system: a
//! scripted leave and rejoin is the same run in the local driver and in the
//! in-process mesh of the real nodes, bit for bit; a planned leave, a kill and
//! a restart with the same id keep the invariants (every particle held by one
//! agent at the end, the rejoiner holding its own again, the evaluation count
//! exact); and what cannot come back is refused with a clear error.

use std::time::Duration;

use coordinator::run::local::{run_learning, LocalOptions};
use coordinator::run::lockstep::{run_mesh, MeshResult, Scripted};
use coordinator::run::result::{RunResult, Silent};
use coordinator::RunConfig;
use protocol::ScriptedLeave;
use robot_agent::node::Leaving;
use robot_agent::swarm::{block, home};
use robot_agent::Schedule;

fn small(robots: usize, population: u32) -> RunConfig {
    small_in(robots, population, Schedule::Asynchronous)
}

/// Both schedules: leaves, rejoins and joins work in each (SPEC §9.3).
const SCHEDULES: [Schedule; 2] = [Schedule::Asynchronous, Schedule::Synchronous];

fn small_in(robots: usize, population: u32, schedule: Schedule) -> RunConfig {
    let mut c = RunConfig {
        seed: 23,
        robots,
        eval_span_s: 2.0,
        final_evaluations: 2,
        final_span_s: 2.0,
        ..RunConfig::default()
    };
    c.pso.population = population;
    c.pso.iterations = 5;
    c.pso.schedule = schedule;
    c.validate().unwrap();
    c
}

fn with_leave(mut c: RunConfig, robot: u16, at_s: f64, for_s: f64) -> RunConfig {
    c.leave = vec![ScriptedLeave { robot, at_s, for_s }];
    c.validate().unwrap();
    c
}

fn assert_same(a: &RunResult, b: &RunResult, what: &str) {
    assert_eq!(a.best_particle, b.best_particle, "{what}");
    assert_eq!(a.best_weights, b.best_weights, "{what}");
    assert_eq!(a.final_fitness, b.final_fitness, "{what}");
    assert_eq!(a.iterations, b.iterations, "{what}");
    assert_eq!(a.schedule, b.schedule, "{what}");
    let events = |r: &RunResult| {
        r.membership
            .iter()
            .map(|m| (m.event.clone(), m.robot, m.tick, m.particles.clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(events(a), events(b), "{what}");
}

/// Every particle held by exactly one agent at the end, the robot that came
/// back holding its own block again, and every evaluation counted once: the
/// run's Np · Ni · (Nre + 1) plus one re-evaluation per particle handed back.
fn assert_invariants(c: &RunConfig, mesh: &MeshResult, robot: u16, what: &str) {
    let np = c.pso.population;
    assert_eq!(mesh.held(), (0..np).collect::<Vec<_>>(), "{what}");
    let own: Vec<u32> = block(np, c.robots as u32, robot as u32).collect();
    let back = &mesh.finals[&robot];
    assert_eq!(back.particles, own, "{what}: the rejoiner holds its block");
    let (_, taken) = back.rejoined.clone().expect("it came back");
    let mut taken = taken;
    taken.sort_unstable();
    assert_eq!(taken, own, "{what}: every particle of its block came back");
    let result = &mesh.outcome.result;
    assert_eq!(
        result.evaluations,
        c.pso.evaluations() + own.len() as u64,
        "{what}: each evaluation once, plus the re-evaluations of the particles taken back"
    );
    assert_eq!(result.iterations.len(), c.pso.iterations as usize, "{what}");
    assert!(mesh.alarms.is_empty(), "{what}: {:?}", mesh.alarms);
    assert_eq!(mesh.dropped, 0, "{what}");
}

#[test]
fn a_scripted_leave_and_rejoin_is_the_same_run_in_the_local_driver_and_the_mesh() {
    let cases = [
        (4, 8, 1, 10.0, 8.0),
        (3, 7, 2, 4.0, 20.0),
        (8, 16, 5, 6.0, 3.0),
    ];
    for (schedule, (robots, population, robot, at_s, for_s)) in
        SCHEDULES.into_iter().flat_map(|s| cases.map(|c| (s, c)))
    {
        let c = with_leave(small_in(robots, population, schedule), robot, at_s, for_s);
        let what = format!(
            "{schedule:?}: {robots} robots, robot {robot} away from {at_s} s for {for_s} s"
        );
        let local = run_learning(&c, &LocalOptions::default(), &Silent);
        let mesh = run_mesh(&c, &[]).unwrap();
        assert_same(&mesh.outcome.result, &local, &what);
        assert_invariants(&c, &mesh, robot, &what);
        // The leave and the return, at their ticks; the particles that moved.
        let period = c.world.control_period;
        let m = &local.membership;
        assert_eq!(m.len(), 2, "{what}: {m:?}");
        assert_eq!((m[0].event.as_str(), m[0].robot), ("leave", robot));
        assert_eq!(m[0].tick, (at_s / period).round() as u64, "{what}");
        assert_eq!((m[1].event.as_str(), m[1].robot), ("rejoin", robot));
        assert_eq!(
            m[1].tick,
            ((at_s + for_s) / period).round() as u64 + 1,
            "{what}: back at the end of the tick it is due, seen from the next"
        );
        assert!(!m[1].particles.is_empty(), "{what}");
        // The process that left said why; the new one finished the run.
        let left = &mesh.left[&robot];
        assert!(left.is_ok(), "{what}: {left:?}");
        assert!(
            mesh.outcome.faults.is_empty(),
            "{what}: {:?}",
            mesh.outcome.faults
        );
    }
}

#[test]
fn the_same_run_with_a_leave_differs_from_the_undisturbed_one_and_takes_longer() {
    for schedule in SCHEDULES {
        let plain = small_in(4, 8, schedule);
        let away = with_leave(plain.clone(), 1, 10.0, 8.0);
        let a = run_learning(&plain, &LocalOptions::default(), &Silent);
        let b = run_learning(&away, &LocalOptions::default(), &Silent);
        assert_ne!(
            a.iterations, b.iterations,
            "{schedule:?}: the leave changed the run"
        );
        let learning = |r: &RunResult| r.schedule.values().map(|s| s.learning_ticks).max();
        assert!(
            learning(&b) > learning(&a),
            "{schedule:?}: {:?} vs {:?}",
            learning(&b),
            learning(&a)
        );
    }
}

#[test]
fn a_planned_leave_by_sigterm_and_a_kill_then_a_restart_with_the_same_id_keep_the_invariants() {
    for (schedule, tick) in SCHEDULES
        .into_iter()
        .flat_map(|s| [40, 300, 700].map(|t| (s, t)))
    {
        let c = small_in(4, 8, schedule);
        // SIGTERM: a planned leave; a new process 100 ticks later.
        let script = [
            Scripted::Leave { robot: 2, tick },
            Scripted::Rejoin {
                robot: 2,
                tick: tick + 100,
            },
        ];
        let mesh = run_mesh(&c, &script).unwrap();
        assert_eq!(
            mesh.left[&2],
            Ok(Leaving::Collected),
            "the new process finished: {:?} {:?}",
            mesh.left,
            mesh.finals.keys()
        );
        assert_invariants(
            &c,
            &mesh,
            2,
            &format!("{schedule:?}: SIGTERM at tick {tick}"),
        );
        // SIGKILL, and the same id started again with --rejoin 100 ticks later.
        let script = [
            Scripted::Kill { robot: 2, tick },
            Scripted::Rejoin {
                robot: 2,
                tick: tick + 100,
            },
        ];
        let mesh = run_mesh(&c, &script).unwrap();
        assert_invariants(
            &c,
            &mesh,
            2,
            &format!("{schedule:?}: SIGKILL at tick {tick}"),
        );
        let lost = &mesh.outcome.faults;
        assert_eq!(lost.len(), 1, "the kill is a fault: {lost:?}");
    }
}

#[test]
fn a_leave_needs_a_robot_of_the_run_that_is_not_away() {
    let mut c = small(4, 8);
    c.leave = vec![ScriptedLeave {
        robot: 4,
        at_s: 10.0,
        for_s: 5.0,
    }];
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("robot 4") && e.contains("0..4"), "{e}");
    let mut c = small(4, 8);
    c.leave = vec![
        ScriptedLeave {
            robot: 1,
            at_s: 10.0,
            for_s: 5.0,
        },
        ScriptedLeave {
            robot: 1,
            at_s: 12.0,
            for_s: 5.0,
        },
    ];
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("still away"), "{e}");
}

#[test]
fn a_record_the_bus_lost_is_asked_for_again_and_the_run_is_the_same_bit_for_bit() {
    // A plain asynchronous run, and a leave and rejoin whose rejoiner loses a
    // record on its way back (the case zenoh showed: its publisher did not know
    // the new process's subscriptions yet).
    let plain = small(4, 8);
    let away = with_leave(small(4, 8), 1, 10.0, 8.0);
    let back = ((10.0 + 8.0) / away.world.control_period).round() as u64 + 1;
    let lose = |from, to, tick| Scripted::Lose { from, to, tick };
    for (c, script, what) in [
        (
            &plain,
            vec![lose(0, 1, 30), lose(2, 3, 200), lose(3, 0, 500)],
            "plain",
        ),
        (
            &away,
            vec![lose(2, 1, back), lose(3, 1, back), lose(1, 0, back + 50)],
            "leave and rejoin",
        ),
    ] {
        let local = run_learning(c, &LocalOptions::default(), &Silent);
        let mesh = run_mesh(c, &script).unwrap();
        assert_eq!(mesh.lost, 3, "{what}: the script lost three records");
        let (asked, answered) = mesh.fetched;
        assert!(asked >= 3, "{what}: each lost record asked for: {asked}");
        assert_eq!(answered, asked, "{what}: every one answered");
        assert_same(&mesh.outcome.result, &local, what);
        assert!(
            mesh.outcome.faults.is_empty(),
            "{what}: nobody declared dead: {:?}",
            mesh.outcome.faults
        );
        assert_eq!(mesh.held(), (0..8).collect::<Vec<_>>(), "{what}");
    }
}

#[test]
fn a_robot_brought_back_into_a_restarted_world_rejoins_and_the_run_ends() {
    // The world dies just after an agent did and a new world starts without
    // it (the soak's run: the new world never had the robot live). The new
    // process with --rejoin must come back through the rejoin, not be taken
    // for an agent of the run reconnecting late (it holds nothing, and the
    // run stalled in its final test waiting for bests nobody would send).
    let c = small(4, 8);
    for tick in [40, 300] {
        let script = [
            Scripted::Kill { robot: 2, tick },
            Scripted::WorldRestart {
                tick,
                down: std::time::Duration::from_millis(500),
            },
            // Ticks count from 0 in each world: this one is the new world's.
            Scripted::Rejoin {
                robot: 2,
                tick: tick + 30,
            },
        ];
        let mesh = run_mesh(&c, &script).unwrap();
        assert_eq!(mesh.left[&2], Ok(Leaving::Collected), "{:?}", mesh.left);
        assert_invariants(
            &c,
            &mesh,
            2,
            &format!("killed at tick {tick}, world restarted"),
        );
    }
}

#[test]
fn a_world_restarted_while_a_robot_is_coming_back_takes_it_back() {
    // A planned leave, the new process starts, and the world dies before it
    // has taken the robot back: the new world does not count it as an agent of
    // the run (it has no `started` token), and its notice reaches the new world.
    let c = small(4, 8);
    for tick in [40, 300] {
        let script = [
            Scripted::Leave { robot: 1, tick },
            Scripted::Rejoin {
                robot: 1,
                tick: tick + 20,
            },
            Scripted::WorldRestart {
                tick: tick + 20,
                down: std::time::Duration::from_millis(500),
            },
        ];
        let mesh = run_mesh(&c, &script).unwrap();
        assert_eq!(mesh.left[&1], Ok(Leaving::Collected), "{:?}", mesh.left);
        assert_invariants(
            &c,
            &mesh,
            1,
            &format!("left at tick {tick}, world restarted"),
        );
    }
}

#[test]
fn a_world_that_dies_at_any_moment_of_a_rejoin_leaves_every_invariant() {
    // The soak's finding, swept: a leave or a kill, the new process, and the
    // world killed and started again at its notice, at its return, or later.
    let c = small(4, 8);
    for tick in [50, 800] {
        for delay in [0, 100] {
            for after in [0, 1, 20] {
                for kill in [false, true] {
                    let first = if kill {
                        Scripted::Kill { robot: 1, tick }
                    } else {
                        Scripted::Leave { robot: 1, tick }
                    };
                    let back = tick + delay + 1;
                    let script = [
                        first,
                        Scripted::Rejoin {
                            robot: 1,
                            tick: back,
                        },
                        Scripted::WorldRestart {
                            tick: back + after,
                            down: std::time::Duration::from_millis(300),
                        },
                    ];
                    let what = format!("{script:?}");
                    let mesh = run_mesh(&c, &script).expect(&what);
                    assert_invariants(&c, &mesh, 1, &what);
                }
            }
        }
    }
}

#[test]
fn a_leave_just_after_a_robot_came_back_is_adopted_once() {
    // The soak's second finding: robot 6 back, then its ring neighbour 5
    // leaves before every holder has handed 6's block over. The holders and
    // the rejoiner chose different adopters, and 5's block was held twice.
    let c = small(8, 24);
    for kill in [false, true] {
        for after in [0, 1, 2, 10, 40] {
            let first = if kill {
                Scripted::Kill { robot: 6, tick: 50 }
            } else {
                Scripted::Leave { robot: 6, tick: 50 }
            };
            let script = [
                first,
                Scripted::Rejoin { robot: 6, tick: 81 },
                Scripted::Leave {
                    robot: 5,
                    tick: 81 + after,
                },
            ];
            let what = format!("{script:?}");
            let mesh = run_mesh(&c, &script).expect(&what);
            assert_invariants(&c, &mesh, 6, &what);
        }
    }
}

#[test]
fn a_rejoiner_no_link_reaches_gives_up_before_its_wait_stops_the_run() {
    // The soak's case: the robot comes back, and one agent (a holder of its
    // particles) cannot reach the new process at all. The world counts that
    // agent's records for the rejoiner, which asks for them again every
    // second and never gets them, while the world waits for its command and
    // the other agents for the world. It must give up first, with an error
    // that says why, so that the others adopt its particles and go on (they
    // would leave, one after the other, after 10 s of a silent world).
    let c = with_leave(small(4, 8), 1, 10.0, 8.0);
    let back = ((10.0 + 8.0) / c.world.control_period).round() as u64 + 1;
    for from in [0, 3] {
        let what = format!("agent {from} cannot reach the rejoiner");
        let script = [Scripted::Unreachable {
            from,
            to: 1,
            tick: back,
        }];
        let mesh = run_mesh(&c, &script).unwrap_or_else(|e| panic!("{what}: {e}"));
        let why = mesh.left[&1].clone().unwrap_err();
        assert!(why.contains("there is no link to them"), "{what}: {why}");
        assert!(why.contains(&format!("[{from}]")), "{what}: {why}");
        for r in [0u16, 2, 3] {
            assert!(
                mesh.left[&r].is_ok(),
                "{what}: agent {r}: {:?}",
                mesh.left[&r]
            );
        }
        assert_eq!(mesh.held(), (0..8).collect::<Vec<_>>(), "{what}");
        let result = &mesh.outcome.result;
        assert_eq!(result.iterations.len(), 5, "{what}");
        let lost: Vec<_> = mesh
            .outcome
            .faults
            .iter()
            .filter(|f| {
                matches!(
                    f.kind,
                    coordinator::run::output::FaultKind::AgentLost { .. }
                )
            })
            .collect();
        assert_eq!(lost.len(), 1, "{what}: {:?}", mesh.outcome.faults);
        assert!(mesh.lost > 0, "{what}: the script cut some records");
    }
}

/// A run of 4 robots that may grow to 5 (`max_robots`).
fn joinable() -> RunConfig {
    joinable_in(Schedule::Asynchronous)
}

fn joinable_in(schedule: Schedule) -> RunConfig {
    let mut c = small_in(4, 12, schedule);
    c.max_robots = Some(5);
    c.validate().unwrap();
    c
}

#[test]
fn a_robot_that_was_not_in_the_start_joins_and_takes_its_share_of_the_particles() {
    for (schedule, tick) in SCHEDULES
        .into_iter()
        .flat_map(|s| [0, 300, 900].map(|t| (s, t)))
    {
        let c = joinable_in(schedule);
        let np = c.pso.population;
        // The joiner's share: ⌊12 / 5⌋ = 2, the last particle of blocks 0 and 1.
        let share = home(np, 4, 5, 4);
        assert_eq!(share, [2, 5]);
        let what = format!("{schedule:?}: a join at tick {tick}");
        let mesh = run_mesh(&c, &[Scripted::Rejoin { robot: 4, tick }]).unwrap();
        assert_eq!(mesh.held(), (0..np).collect::<Vec<_>>(), "{what}");
        let joiner = &mesh.finals[&4];
        assert_eq!(
            joiner.particles, share,
            "{what}: the joiner holds its share"
        );
        for r in 0..4u16 {
            assert_eq!(
                mesh.finals[&r].particles,
                home(np, 4, 5, r as u32),
                "{what}: robot {r} holds its block but for what it handed over"
            );
        }
        let result = &mesh.outcome.result;
        assert_eq!(
            result.evaluations,
            c.pso.evaluations() + share.len() as u64,
            "{what}: each evaluation once, plus the re-evaluations of the particles handed over"
        );
        let joins: Vec<_> = result
            .membership
            .iter()
            .map(|m| (m.event.as_str(), m.robot, m.particles.clone()))
            .collect();
        assert_eq!(joins, [("join", 4, share.clone())], "{what}");
        assert!(
            result.membership[0].tick > 0,
            "{what}: it came in during the run"
        );
        assert!(mesh.alarms.is_empty(), "{what}: {:?}", mesh.alarms);
        assert_eq!(mesh.dropped, 0, "{what}");
    }
}

#[test]
fn a_run_that_may_grow_and_nobody_joins_is_the_run_of_its_start() {
    // Nobody joins: the robot that might is parked out of the arena, and the
    // run is the 4-robot run bit for bit (the same placements, the same blocks).
    for schedule in SCHEDULES {
        let alone = run_mesh(&small_in(4, 12, schedule), &[]).unwrap();
        let joinable = run_mesh(&joinable_in(schedule), &[]).unwrap();
        let what = format!("{schedule:?}: nobody joined");
        assert_same(&alone.outcome.result, &joinable.outcome.result, &what);
        assert!(!joinable.finals.contains_key(&4));
        // And the local driver runs it as the mesh does.
        let local = run_learning(&joinable_in(schedule), &LocalOptions::default(), &Silent);
        assert_same(&local, &joinable.outcome.result, &what);
    }
}

#[test]
fn a_joiner_that_dies_is_adopted_and_one_that_comes_back_takes_its_share_again() {
    let c = joinable();
    let np = c.pso.population;
    let script = [
        Scripted::Rejoin {
            robot: 4,
            tick: 200,
        },
        Scripted::Kill {
            robot: 4,
            tick: 600,
        },
        Scripted::Rejoin {
            robot: 4,
            tick: 800,
        },
    ];
    let mesh = run_mesh(&c, &script).unwrap();
    assert_eq!(mesh.held(), (0..np).collect::<Vec<_>>());
    assert_eq!(mesh.finals[&4].particles, home(np, 4, 5, 4));
    let events: Vec<&str> = mesh
        .outcome
        .result
        .membership
        .iter()
        .map(|m| m.event.as_str())
        .collect();
    assert_eq!(events, ["join", "rejoin"]);
    assert_eq!(
        mesh.outcome.result.evaluations,
        c.pso.evaluations() + 2 * home(np, 4, 5, 4).len() as u64
    );
}

#[test]
fn a_run_grows_only_up_to_max_robots() {
    let mut c = small(4, 12);
    c.max_robots = Some(3);
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("`max_robots`") && e.contains("between"), "{e}");
    // An id past `max_robots` is no robot of the run.
    let c = joinable();
    let e = robot_agent::config::AgentConfig::from_experiment(5, &c.experiment("t"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no robot 5") && e.contains("1 that may join"),
        "{e}"
    );
}

#[test]
fn a_scripted_join_is_the_same_run_in_the_local_driver_and_the_mesh() {
    let cases = [(6.0, 4u16), (20.0, 4)];
    for (schedule, (at_s, robot)) in SCHEDULES.into_iter().flat_map(|s| cases.map(|c| (s, c))) {
        let mut c = joinable_in(schedule);
        c.join = vec![protocol::ScriptedJoin { robot, at_s }];
        c.validate().unwrap();
        let what = format!("{schedule:?}: robot {robot} joins at {at_s} s");
        let local = run_learning(&c, &LocalOptions::default(), &Silent);
        let mesh = run_mesh(&c, &[]).unwrap();
        assert_same(&mesh.outcome.result, &local, &what);
        let m = &local.membership;
        assert_eq!(m.len(), 1, "{what}: {m:?}");
        assert_eq!((m[0].event.as_str(), m[0].robot), ("join", robot), "{what}");
        let period = c.world.control_period;
        assert_eq!(
            m[0].tick,
            (at_s / period).round() as u64 + 1,
            "{what}: in at the end of the tick it is due, seen from the next"
        );
        assert_eq!(m[0].particles, home(12, 4, 5, 4), "{what}");
        assert_eq!(
            local.evaluations,
            c.pso.evaluations() + 2,
            "{what}: plus the re-evaluations of the two particles handed over"
        );
        assert_eq!(mesh.finals[&robot].particles, home(12, 4, 5, 4), "{what}");
        assert!(mesh.outcome.faults.is_empty(), "{what}");
    }
    // A join of a robot of the start, or of one past `max_robots`, is refused.
    for robot in [2u16, 5] {
        let mut c = joinable();
        c.join = vec![protocol::ScriptedJoin { robot, at_s: 5.0 }];
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("`join`") && e.contains("4..5"), "{e}");
    }
}

#[test]
fn a_coordinator_that_attaches_after_a_join_and_a_rejoin_lists_both_from_the_reports() {
    // The first coordinator dies after robot 4 joined and robot 1 came back;
    // the one that attaches never had their notices: it hears both from the
    // histories' reports (their `since`) and the final reports.
    let c = joinable();
    let np = c.pso.population;
    let script = [
        Scripted::Rejoin {
            robot: 4,
            tick: 150,
        },
        Scripted::Kill {
            robot: 1,
            tick: 300,
        },
        Scripted::Rejoin {
            robot: 1,
            tick: 400,
        },
        Scripted::Attach {
            tick: 700,
            after: Duration::from_secs(2),
        },
    ];
    let mesh = run_mesh(&c, &script).unwrap();
    let r = &mesh.outcome.result;
    assert_eq!(mesh.held(), (0..np).collect::<Vec<_>>());
    let mut m: Vec<(&str, u16, Vec<u32>)> = r
        .membership
        .iter()
        .map(|e| {
            let mut ps = e.particles.clone();
            ps.sort_unstable();
            (e.event.as_str(), e.robot, ps)
        })
        .collect();
    m.sort_by_key(|e| e.1);
    assert_eq!(
        m,
        [
            ("rejoin", 1, home(np, 4, 5, 1)),
            ("join", 4, home(np, 4, 5, 4))
        ],
        "{:?}",
        r.membership
    );
    assert!(
        r.membership.iter().all(|e| e.tick > 0),
        "{:?}",
        r.membership
    );
    assert_eq!(r.evaluations, c.pso.evaluations() + 2 + 2);
    let kinds: Vec<String> = mesh
        .outcome
        .faults
        .iter()
        .map(|f| format!("{:?}", f.kind))
        .collect();
    // The kill before the attach is not known to the new coordinator: the
    // histories carry the reports, not the deaths of a process replaced since.
    assert_eq!(kinds, ["Reattached"]);
}
