//! Neighbourhoods (SPEC §9.2) through the whole system: `global` and `range`
//! in the local driver against the in-process mesh of the real nodes, bit for
//! bit; a range that covers the arena (and records that never expire) is
//! `global` exactly; a short range delivers fewer records and shrinks the
//! neighbourhoods; robots that die keep no particle out of the run.

use coordinator::run::local::{run_learning, LocalOptions};
use coordinator::run::lockstep::{run_mesh, Scripted};
use coordinator::run::output::NeighbourhoodSummary;
use coordinator::run::result::{RunResult, Silent};
use coordinator::RunConfig;
use robot_agent::swarm::Topology;
use robot_agent::Schedule;

fn small(robots: usize, topology: Topology, range: Option<f64>, ttl: Option<f64>) -> RunConfig {
    let mut c = RunConfig {
        seed: 23,
        robots,
        eval_span_s: 2.0,
        final_evaluations: 2,
        final_span_s: 2.0,
        ..RunConfig::default()
    };
    c.pso.population = 2 * robots as u32;
    c.pso.iterations = 6;
    c.pso.schedule = Schedule::Asynchronous;
    c.pso.topology = topology;
    c.pso.radio_range_m = range;
    c.pso.record_ttl_s = ttl;
    c.world.robot.pause_s = [0.0, 1.0];
    c.validate().unwrap();
    c
}

fn local(c: &RunConfig) -> RunResult {
    run_learning(c, &LocalOptions::default(), &Silent)
}

fn assert_same(a: &RunResult, b: &RunResult, what: &str) {
    assert_eq!(a.best_weights, b.best_weights, "{what}");
    assert_eq!(a.best_fitness.to_bits(), b.best_fitness.to_bits(), "{what}");
    assert_eq!(a.final_fitness, b.final_fitness, "{what}");
    assert_eq!(a.iterations, b.iterations, "{what}");
}

#[test]
fn global_and_range_runs_are_the_same_in_the_local_driver_and_the_mesh_of_the_nodes() {
    for (topology, range) in [
        (Topology::Global, None),
        (Topology::Range, Some(0.25)),
        (Topology::Range, Some(0.0)),
    ] {
        let c = small(4, topology, range, None);
        let what = format!("{topology} {range:?}");
        let l = local(&c);
        let mesh = run_mesh(&c, &[]).unwrap();
        assert_same(&mesh.outcome.result, &l, &what);
        assert_eq!(mesh.outcome.result.schedule, l.schedule, "{what}");
        assert_eq!(l.evaluations, c.pso.evaluations(), "{what}");
    }
}

#[test]
fn global_neighbours_in_the_synchronous_schedule_are_the_same_in_the_local_driver_and_the_mesh() {
    let mut c = small(4, Topology::Global, None, None);
    c.pso.schedule = Schedule::Synchronous;
    c.world.robot.pause_s = [0.0, 0.0];
    c.validate().unwrap();
    let l = local(&c);
    let mesh = run_mesh(&c, &[]).unwrap();
    assert_same(&mesh.outcome.result, &l, "global, synchronous");
    let n = NeighbourhoodSummary::of(&l);
    assert_eq!(n.mean_size, Some(8.0), "every move saw the whole swarm");
    assert_eq!(n.moves, 8 * 5);
    assert_eq!(
        n.records_sent, None,
        "the synchronous schedule's bests are not counted"
    );
}

#[test]
fn a_robot_that_leaves_and_comes_back_in_a_range_run_is_the_same_run_in_the_local_driver_and_the_mesh(
) {
    let mut c = small(4, Topology::Range, Some(0.3), None);
    c.leave = vec![protocol::ScriptedLeave {
        robot: 1,
        at_s: 10.0,
        for_s: 8.0,
    }];
    c.validate().unwrap();
    let l = local(&c);
    let mesh = run_mesh(&c, &[]).unwrap();
    assert_same(&mesh.outcome.result, &l, "range, robot 1 away");
    assert_eq!(mesh.outcome.result.schedule, l.schedule);
    assert_eq!(mesh.held(), (0..8).collect::<Vec<_>>());
    let events: Vec<&str> = l.membership.iter().map(|m| m.event.as_str()).collect();
    assert_eq!(events, ["leave", "rejoin"]);
}

#[test]
fn a_range_that_covers_the_arena_with_records_that_never_expire_is_global_exactly() {
    let global = local(&small(4, Topology::Global, None, None));
    // r/L = 1.5: everyone hears everyone, every record is delivered.
    let covering = local(&small(4, Topology::Range, Some(1.5), Some(1e9)));
    assert_same(&covering, &global, "range 1.5 m, records kept for ever");
    let n = NeighbourhoodSummary::of(&covering);
    assert_eq!(n.records_sent, n.records_delivered);
    assert!(n.records_sent.unwrap() > 0);
    // The ring is another run.
    let ring = local(&small(4, Topology::Ring, None, None));
    assert_ne!(ring.best_weights, global.best_weights);
}

#[test]
fn a_short_range_delivers_fewer_records_and_shrinks_the_neighbourhoods() {
    let sizes: Vec<NeighbourhoodSummary> = [0.0, 0.2, 0.5, 1.5]
        .iter()
        .map(|r| NeighbourhoodSummary::of(&local(&small(4, Topology::Range, Some(*r), None))))
        .collect();
    for s in &sizes {
        assert!(s.moves > 0, "{s:?}");
        // Twice the 2 s evaluation span, as the world runs it (63 ticks).
        assert_eq!(s.record_ttl_s, Some(2.0 * 63.0 * 0.032));
    }
    // No range: nobody hears anybody; each particle sees its own robot's two.
    assert_eq!(sizes[0].records_delivered, Some(0));
    assert_eq!(sizes[0].mean_size, Some(2.0));
    // Covering the arena: every record delivered.
    assert_eq!(sizes[3].records_delivered, sizes[3].records_sent);
    for w in sizes.windows(2) {
        assert!(
            w[0].records_delivered <= w[1].records_delivered,
            "{sizes:?}"
        );
        assert!(w[0].mean_size <= w[1].mean_size, "{sizes:?}");
    }
    assert!(sizes[1].records_delivered > Some(0), "{sizes:?}");
    assert!(
        sizes[1].records_delivered < sizes[1].records_sent,
        "{sizes:?}"
    );
}

#[test]
fn a_killed_agent_in_a_range_run_leaves_no_particle_behind() {
    let c = small(4, Topology::Range, Some(0.3), None);
    for tick in [60, 300] {
        let mesh = run_mesh(&c, &[Scripted::Kill { robot: 1, tick }]).unwrap();
        assert_eq!(mesh.held(), (0..8).collect::<Vec<_>>(), "kill at {tick}");
        assert_eq!(mesh.outcome.result.iterations.len(), 6, "kill at {tick}");
    }
}
