//! The swarm's tests: the schedule, the PSO rules, adoption, and whole runs.

use super::*;
use crate::swarm::pso::{initial, personal_best};
use crate::swarm::schedule::*;
use crate::swarm::{Schedule, Topology};
use proptest::prelude::*;

fn small(population: u32, iterations: u32, reevals: u32) -> PsoParams {
    PsoParams {
        population,
        iterations,
        reevals,
        ..PsoParams::benchmark()
    }
}

fn jobs(out: &[Output]) -> Vec<Job> {
    out.iter()
        .filter_map(|o| match o {
            Output::StartEvaluation(j) => Some(j.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn blocks_are_contiguous_and_cover_the_population() {
    assert_eq!(block(10, 3, 0), 0..4);
    assert_eq!(block(10, 3, 1), 4..8);
    assert_eq!(block(10, 3, 2), 8..10);
    assert_eq!(block(5, 8, 6), 5..5);
    let total: u32 = (0..8).map(|a| block(100, 8, a).len() as u32).sum();
    assert_eq!(total, 100);
}

#[test]
fn the_homes_of_a_run_that_may_grow_split_the_population_once_and_evenly() {
    // Nobody may join: the blocks.
    for r in 0..3 {
        assert_eq!(home(10, 3, 3, r), block(10, 3, r).collect::<Vec<_>>());
    }
    // 24 particles on 8 robots, a 9th may join: it takes ⌊24 / 9⌋ = 2, the
    // last of blocks 0 and 1.
    assert_eq!(home(24, 8, 9, 8), [2, 5]);
    assert_eq!(home(24, 8, 9, 0), [0, 1]);
    assert_eq!(home(24, 8, 9, 2), [6, 7, 8]);
    for (np, robots, max) in [(24, 8, 9), (24, 8, 16), (10, 3, 7), (5, 2, 8), (100, 1, 4)] {
        let mut all: Vec<u32> = (0..max).flat_map(|r| home(np, robots, max, r)).collect();
        all.sort_unstable();
        assert_eq!(all, (0..np).collect::<Vec<_>>(), "{np} {robots} {max}");
        let sizes: Vec<usize> = (0..max).map(|r| home(np, robots, max, r).len()).collect();
        let share = (np / max) as usize;
        assert!(
            sizes[robots as usize..].iter().all(|s| *s == share),
            "{sizes:?}"
        );
        let most = *sizes.iter().max().unwrap();
        let least_start = *sizes[..robots as usize].iter().min().unwrap();
        assert!(
            most - least_start <= 1 || share == 0,
            "{np} {robots} {max}: {sizes:?}"
        );
    }
    // Past the run's robots: nothing.
    assert!(home(24, 8, 9, 9).is_empty());
}

#[test]
fn ring_neighbours_are_by_index_and_cross_agent_boundaries() {
    assert_eq!(neighbourhood(10, 0), [9, 0, 1]);
    assert_eq!(neighbourhood(10, 9), [8, 9, 0]);
    let s = Swarm::new(small(10, 3, 0), 1, block(10, 3, 1), 4);
    assert_eq!(s.remote_neighbours(), vec![3, 8]);
    let whole = Swarm::new(small(10, 3, 0), 1, 0..10, 10);
    assert!(whole.remote_neighbours().is_empty());
}

#[test]
fn an_agent_waits_for_its_neighbours_bests_before_moving() {
    let mut s = Swarm::new(small(10, 3, 0), 1, block(10, 3, 1), 4);
    let first = jobs(&s.start());
    assert_eq!(first.len(), 4);
    let mut out = Vec::new();
    for j in &first {
        out = s
            .handle(Input::EvaluationDone {
                iteration: 1,
                slot: j.slot,
                fitness: 0.5,
            })
            .unwrap();
    }
    assert!(out.iter().any(|o| matches!(o, Output::IterationDone(_))));
    assert!(jobs(&out).is_empty(), "moved without the neighbours' bests");
    let best = |particle| ParticleBest {
        iteration: 1,
        from: 0,
        seq: 0,
        epoch: 0,
        particle,
        position: vec![0.0; 24],
        fitness: 0.1,
        evaluations: 1,
    };
    assert!(jobs(&s.handle(Input::PeerBest(best(3))).unwrap()).is_empty());
    let next = jobs(&s.handle(Input::PeerBest(best(8))).unwrap());
    assert_eq!(next.len(), 4);
    assert!(next.iter().all(|j| j.iteration == 2));
    // The bests of iteration 1 are stale now.
    // Bests of the iteration just done are still kept (for adopters); far
    // future ones are refused.
    assert_eq!(s.handle(Input::PeerBest(best(3))), Ok(Vec::new()));
    let mut future = best(3);
    future.iteration = 9;
    assert!(matches!(
        s.handle(Input::PeerBest(future)),
        Err(Rejected::Stale { .. })
    ));
}

#[test]
fn an_agent_without_particles_finishes_without_evaluating() {
    let mut s = Swarm::new(small(5, 4, 1), 1, block(5, 8, 7), 1);
    let out = s.start();
    assert!(jobs(&out).is_empty());
    assert!(s.is_finished());
    assert_eq!(s.evaluations(), 0);
}

#[test]
fn the_personal_best_mean_includes_every_evaluation() {
    // One particle, Nre = 2: iteration 1 evaluates x once and re-evaluates it twice.
    let mut s = Swarm::new(small(1, 2, 2), 3, 0..1, 1);
    let first = jobs(&s.start());
    assert_eq!(
        first.iter().map(|j| j.kind).collect::<Vec<_>>(),
        vec![
            JobKind::Position,
            JobKind::PersonalBest,
            JobKind::PersonalBest
        ]
    );
    let mut out = Vec::new();
    for (j, f) in first.iter().zip([0.3, 0.6, 0.9]) {
        out = s
            .handle(Input::EvaluationDone {
                iteration: 1,
                slot: j.slot,
                fitness: f,
            })
            .unwrap();
    }
    let p = s.particles().next().unwrap().clone();
    assert_eq!(p.best_evaluations, 3);
    assert!((p.best_fitness - 0.6).abs() < 1e-12);
    // Iteration 2: two re-evaluations then the new position.
    let second = jobs(&out);
    assert_eq!(
        second.iter().map(|j| j.kind).collect::<Vec<_>>(),
        vec![
            JobKind::PersonalBest,
            JobKind::PersonalBest,
            JobKind::Position
        ]
    );
    assert_eq!(second[0].weights, p.best_position);
    // Re-evaluations 0.0 and 0.0 bring the mean to 1.8 / 5 = 0.36; the new
    // position's 0.4 beats that mean (not the old 0.6) and replaces the best.
    for (j, f) in second.iter().zip([0.0, 0.0, 0.4]) {
        s.handle(Input::EvaluationDone {
            iteration: 2,
            slot: j.slot,
            fitness: f,
        })
        .unwrap();
    }
    let q = s.particles().next().unwrap();
    assert_eq!(q.best_evaluations, 1);
    assert_eq!(q.best_fitness, 0.4);
    assert_eq!(q.best_position, second[2].weights);
    assert!(s.is_finished());
}

#[test]
fn a_worse_new_position_keeps_the_personal_best() {
    let mut s = Swarm::new(small(1, 2, 1), 3, 0..1, 1);
    let mut out = s.start();
    for f in [[0.5, 0.7], [0.9, 0.1]] {
        let js = jobs(&out);
        for (j, f) in js.iter().zip(f) {
            out = s
                .handle(Input::EvaluationDone {
                    iteration: j.iteration,
                    slot: j.slot,
                    fitness: f,
                })
                .unwrap();
        }
    }
    let p = s.particles().next().unwrap();
    // Mean of 0.5, 0.7 and 0.9 = 0.7 beats the new position's 0.1.
    assert_eq!(p.best_evaluations, 3);
    assert!((p.best_fitness - 0.7).abs() < 1e-12);
}

#[test]
fn a_swarm_without_adoption_moves_the_same_publishes_no_states_and_refuses_to_adopt() {
    let params = small(4, 5, 1);
    let mut with = Swarm::new(params.clone(), 9, 0..4, 4);
    let mut without = Swarm::new(params, 9, 0..4, 4).without_adoption();
    let (mut a, mut b) = (with.start(), without.start());
    let (mut states, mut bests_out) = (0, 0);
    while !with.is_finished() {
        assert_eq!(jobs(&a), jobs(&b));
        states += a
            .iter()
            .filter(|o| matches!(o, Output::PublishState(_)))
            .count();
        assert!(!b.iter().any(|o| matches!(o, Output::PublishState(_))));
        bests_out += a
            .iter()
            .filter(|o| matches!(o, Output::PublishBest(_)))
            .count();
        // It holds the whole ring: nobody else reads its bests.
        assert!(!b.iter().any(|o| matches!(o, Output::PublishBest(_))));
        let js = jobs(&a);
        let (mut next_a, mut next_b) = (Vec::new(), Vec::new());
        for j in &js {
            let done = Input::EvaluationDone {
                iteration: j.iteration,
                slot: j.slot,
                fitness: j.weights.iter().sum::<f64>().sin(),
            };
            next_a.extend(with.handle(done.clone()).unwrap());
            next_b.extend(without.handle(done).unwrap());
        }
        (a, b) = (next_a, next_b);
    }
    assert!(without.is_finished());
    assert!(states > 0, "the ordinary swarm publishes states");
    assert!(bests_out > 0, "the ordinary swarm publishes its bests");
    let bests = |s: &Swarm| -> Vec<(Vec<f64>, u64)> {
        s.particles()
            .map(|p| (p.best_position.clone(), p.best_fitness.to_bits()))
            .collect()
    };
    assert_eq!(bests(&with), bests(&without));
    assert!(matches!(
        without.handle(Input::Adopt(vec![(2, None)])),
        Err(Rejected::Unadoptable { .. })
    ));
}

#[test]
fn without_adoption_only_the_bests_a_neighbour_elsewhere_reads_are_published() {
    // Particles 0..5 of a ring of 10: 0 borders 9 and 4 borders 5.
    let params = small(10, 3, 0);
    let published = |mut s: Swarm| -> (Vec<u32>, Vec<u32>) {
        let jobs = jobs(&s.start());
        let mut out = Vec::new();
        for j in &jobs {
            out.extend(
                s.handle(Input::EvaluationDone {
                    iteration: j.iteration,
                    slot: j.slot,
                    fitness: j.particle as f64,
                })
                .unwrap(),
            );
        }
        let bests = out
            .iter()
            .filter_map(|o| match o {
                Output::PublishBest(b) => Some(b.particle),
                _ => None,
            })
            .collect();
        (bests, s.remote_neighbours())
    };
    let (all, _) = published(Swarm::new(params.clone(), 4, 0..5, 5));
    assert_eq!(all, vec![0, 1, 2, 3, 4]);
    let (read, remote) = published(Swarm::new(params, 4, 0..5, 5).without_adoption());
    assert_eq!(read, vec![0, 4]);
    assert_eq!(remote, vec![5, 9]);
}

#[test]
fn duplicate_late_and_non_finite_results_are_rejected() {
    let mut s = Swarm::new(small(2, 2, 0), 3, 0..2, 2);
    s.start();
    s.handle(Input::EvaluationDone {
        iteration: 1,
        slot: 0,
        fitness: 0.5,
    })
    .unwrap();
    assert!(s
        .handle(Input::EvaluationDone {
            iteration: 1,
            slot: 0,
            fitness: 0.5
        })
        .is_err());
    assert!(s
        .handle(Input::EvaluationDone {
            iteration: 1,
            slot: 7,
            fitness: 0.5
        })
        .is_err());
    assert!(s
        .handle(Input::EvaluationDone {
            iteration: 2,
            slot: 1,
            fitness: 0.5
        })
        .is_err());
    assert_eq!(
        s.handle(Input::EvaluationDone {
            iteration: 1,
            slot: 1,
            fitness: f64::NAN
        }),
        Err(Rejected::NotFinite)
    );
    assert_eq!(s.evaluations(), 0);
}

/// Drives several swarms on the sphere, passing every best to every agent;
/// `kill` = (agent, iteration, results it applies before dying).
fn run_split(agents: u32, kill: Option<(usize, u32, usize)>) -> Vec<Particle> {
    let params = small(10, 6, 1);
    let k = slots_per_phase(10, agents);
    let mut swarms: Vec<Swarm> = (0..agents)
        .map(|a| Swarm::new(params.clone(), 5, block(10, agents, a), k))
        .collect();
    let mut alive = vec![true; agents as usize];
    let mut jobs: Vec<Vec<Job>> = swarms.iter_mut().map(|s| jobs(&s.start())).collect();
    let mut states: BTreeMap<u32, ParticleState> = BTreeMap::new();
    let f = |w: &[f64]| -w.iter().map(|v| v * v).sum::<f64>();
    let mut guard = 0;
    while swarms
        .iter()
        .zip(&alive)
        .any(|(s, a)| *a && !s.is_finished())
    {
        guard += 1;
        assert!(guard < 1000, "stuck");
        let mut outs: Vec<(usize, Vec<Output>)> = Vec::new();
        for a in 0..agents as usize {
            if !alive[a] {
                continue;
            }
            let mine = std::mem::take(&mut jobs[a]);
            for (n, j) in mine.iter().enumerate() {
                if kill.is_some_and(|(ka, it, done)| ka == a && it == j.iteration && n == done) {
                    alive[a] = false;
                    break;
                }
                let out = swarms[a]
                    .handle(Input::EvaluationDone {
                        iteration: j.iteration,
                        slot: j.slot,
                        fitness: f(&j.weights),
                    })
                    .unwrap();
                outs.push((a, out));
            }
            if !alive[a] {
                // Its ring successor adopts its particles from their last states.
                let held: Vec<u32> = swarms[a].particles().map(|p| p.id).collect();
                let next = (a + 1..a + agents as usize)
                    .map(|b| b % agents as usize)
                    .find(|b| alive[*b])
                    .unwrap();
                let adopt = held
                    .iter()
                    .map(|id| (*id, states.get(id).cloned()))
                    .collect();
                outs.push((next, swarms[next].handle(Input::Adopt(adopt)).unwrap()));
            }
        }
        let mut queue = outs;
        while let Some((from, out)) = queue.pop() {
            for o in out {
                match o {
                    Output::StartEvaluation(j) => jobs[from].push(j),
                    Output::PublishState(s) => {
                        states.insert(s.particle, s);
                    }
                    Output::PublishBest(b) => {
                        for to in 0..agents as usize {
                            if to != from && alive[to] {
                                if let Ok(o) = swarms[to].handle(Input::PeerBest(b.clone())) {
                                    queue.push((to, o));
                                }
                            }
                        }
                    }
                    _ => {}
                }
            }
        }
        for j in &mut jobs {
            j.sort_by_key(|j| j.slot);
        }
    }
    let mut all: Vec<Particle> = swarms
        .iter()
        .zip(&alive)
        .filter(|(_, a)| **a)
        .flat_map(|(s, _)| s.particles().cloned())
        .collect();
    all.sort_by_key(|p| p.id);
    all
}

#[test]
fn an_adoption_takes_every_particle_and_says_which_state_did_not_fit() {
    let params = small(10, 6, 1);
    let mut s = Swarm::new(params.clone(), 5, block(10, 2, 0), slots_per_phase(10, 2));
    s.start();
    let other = Swarm::new(params, 5, block(10, 2, 1), slots_per_phase(10, 2));
    let state = |id: u32, iteration: u32| {
        let p = other.particles().find(|p| p.id == id).unwrap();
        ParticleState {
            iteration,
            from: 0,
            seq: 0,
            holder: 0,
            epoch: 0,
            particle: id,
            position: p.position.clone(),
            velocity: p.velocity.clone(),
            best_position: p.best_position.clone(),
            best_fitness: 0.5,
            best_evaluations: 2,
            evaluations: 4,
        }
    };
    // An id outside the population refuses the whole adoption.
    let before: Vec<Particle> = s.particles().cloned().collect();
    assert!(s.handle(Input::Adopt(vec![(5, None), (10, None)])).is_err());
    assert_eq!(s.particles().cloned().collect::<Vec<_>>(), before);
    // Particle 6's state is from iteration 4 while this swarm is in iteration 1:
    // it is carried on from there, and said so; 5 and 7 redo iteration 1.
    let adopt = vec![(5, None), (6, Some(state(6, 4))), (7, None)];
    let out = s.handle(Input::Adopt(adopt)).unwrap();
    assert!(out.contains(&Output::AdoptedStale {
        particle: 6,
        iteration: 4,
        now: 1
    }));
    assert_eq!(jobs(&out).len(), 2 * 2);
    assert_eq!(s.particles().count(), 8, "no particle is lost");
    // A particle adopted twice is taken once.
    assert!(s.handle(Input::Adopt(vec![(5, None)])).unwrap().is_empty());
    assert_eq!(s.particles().count(), 8);
}

#[test]
fn an_adopter_redoes_the_dead_agents_iteration_and_the_run_is_unchanged() {
    let whole = run_split(3, None);
    assert_eq!(whole.len(), 10);
    // Agent 1 dies in iteration 3 after 2 of its evaluations, and in iteration 1
    // before it ever published a state.
    for kill in [(1, 3, 2), (1, 1, 1), (2, 6, 3)] {
        let healed = run_split(3, Some(kill));
        for (a, b) in healed.iter().zip(&whole) {
            assert_eq!(a.id, b.id);
            assert!(
                a == b,
                "kill {kill:?}: particle {} differs: best {} ({} evals) vs {} ({})",
                a.id,
                a.best_fitness,
                a.best_evaluations,
                b.best_fitness,
                b.best_evaluations
            );
        }
    }
}

/// Runs a whole swarm held by one agent with fitness from `f`.
fn run_alone(params: PsoParams, seed: u64, f: impl Fn(&[f64]) -> f64) -> (Swarm, u64, f64) {
    let n = params.population;
    let mut s = Swarm::new(params, seed, 0..n, n);
    let mut out = s.start();
    let mut count = 0;
    let mut max_speed: f64 = 0.0;
    while !s.is_finished() {
        for j in jobs(&out) {
            count += 1;
            out = s
                .handle(Input::EvaluationDone {
                    iteration: j.iteration,
                    slot: j.slot,
                    fitness: f(&j.weights),
                })
                .unwrap();
        }
        for p in s.particles() {
            for v in &p.velocity {
                max_speed = max_speed.max(v.abs());
            }
        }
    }
    (s, count, max_speed)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn invariants_hold_for_any_small_run(np in 1u32..12, ni in 1u32..6, nre in 0u32..3, seed: u64) {
        let params = small(np, ni, nre);
        let vmax = params.vmax;
        let sphere = |x: &[f64]| -x.iter().map(|v| v * v).sum::<f64>();
        let (s, count, max_speed) = run_alone(params.clone(), seed, sphere);
        // Exactly Np · Ni · (Nre + 1) evaluations.
        prop_assert_eq!(count, params.evaluations());
        prop_assert_eq!(s.evaluations(), params.evaluations());
        prop_assert!(max_speed <= vmax);
        for p in s.particles() {
            // Each particle counts its own: Ni · (Nre + 1).
            prop_assert_eq!(p.evaluations, ni * (nre + 1));
            // Noise-free: the best's fitness is exactly its own value.
            prop_assert!((p.best_fitness - sphere(&p.best_position)).abs() < 1e-9);
            prop_assert!(p.best_evaluations >= 1);
        }
    }

    #[test]
    fn a_personal_best_never_gets_worse_without_noise(seed: u64) {
        let params = small(6, 8, 0);
        let n = params.population;
        let mut s = Swarm::new(params, seed, 0..n, n);
        let mut out = s.start();
        let mut last: BTreeMap<u32, f64> = BTreeMap::new();
        while !s.is_finished() {
            for j in jobs(&out) {
                let f = -j.weights.iter().map(|v| v.abs()).sum::<f64>();
                out = s.handle(Input::EvaluationDone { iteration: j.iteration, slot: j.slot, fitness: f }).unwrap();
            }
            for p in s.particles() {
                if let Some(prev) = last.get(&p.id) {
                    prop_assert!(p.best_fitness >= *prev);
                }
                last.insert(p.id, p.best_fitness);
            }
        }
    }
}

/// Agents of one swarm on a round clock, as the asynchronous schedule runs
/// them: in each round every agent not resting evaluates its next job (lowest
/// (iteration, slot)), and a record published in round r reaches the others
/// from round r + 1. Agent `a` works only in rounds that are multiples of
/// `pace[a]` (1: every round). Returns the swarms, the rounds taken, and each
/// agent's count of rounds it had nothing to do.
fn run_rounds(
    params: &PsoParams,
    seed: u64,
    agents: u32,
    pace: &[u64],
    f: impl Fn(&[f64]) -> f64,
) -> (Vec<Swarm>, u64, Vec<u64>) {
    let n = params.population;
    let k = slots_per_phase(n, agents);
    let mut swarms: Vec<Swarm> = (0..agents)
        .map(|a| Swarm::new(params.clone(), seed, block(n, agents, a), k))
        .collect();
    let mut queues: Vec<BTreeMap<(u32, u32), Job>> = vec![BTreeMap::new(); agents as usize];
    let mut mail: Vec<ParticleBest> = Vec::new();
    let route = |a: usize,
                 out: Vec<Output>,
                 queues: &mut Vec<BTreeMap<(u32, u32), Job>>,
                 mail: &mut Vec<ParticleBest>| {
        for o in out {
            match o {
                Output::StartEvaluation(j) => {
                    queues[a].insert((j.iteration, j.slot), j);
                }
                Output::PublishBest(b) => mail.push(b),
                _ => {}
            }
        }
    };
    for a in 0..agents as usize {
        let out = swarms[a].start();
        route(a, out, &mut queues, &mut mail);
    }
    let mut idle = vec![0u64; agents as usize];
    let mut round = 0u64;
    while !swarms.iter().all(Swarm::is_finished) {
        round += 1;
        assert!(round < 100_000, "no end");
        // What was published last round is held from now on, by every agent.
        let held = std::mem::take(&mut mail);
        for b in held {
            for (a, s) in swarms.iter_mut().enumerate() {
                let out = s.handle(Input::PeerBest(b.clone())).unwrap();
                route(a, out, &mut queues, &mut mail);
            }
        }
        for a in 0..agents as usize {
            if !round.is_multiple_of(pace[a]) {
                continue;
            }
            let Some((_, job)) = queues[a].pop_first() else {
                if !swarms[a].is_finished() {
                    idle[a] += 1;
                }
                continue;
            };
            let out = swarms[a]
                .handle(Input::EvaluationDone {
                    iteration: job.iteration,
                    slot: job.slot,
                    fitness: f(&job.weights),
                })
                .unwrap();
            route(a, out, &mut queues, &mut mail);
        }
    }
    (swarms, round, idle)
}

fn asynchronous(params: PsoParams, max_lag: Option<u32>) -> PsoParams {
    PsoParams {
        schedule: Schedule::Asynchronous,
        max_lag,
        ..params
    }
}

fn held_particles(swarms: &[Swarm]) -> Vec<Particle> {
    let mut all: Vec<Particle> = swarms.iter().flat_map(|s| s.particles().cloned()).collect();
    all.sort_by_key(|p| p.id);
    all
}

#[test]
fn the_asynchronous_schedule_with_a_staleness_bound_of_0_is_the_synchronous_algorithm_bit_for_bit()
{
    let rastrigin = |x: &[f64]| {
        -x.iter()
            .map(|v| v * v - 10.0 * (2.0 * std::f64::consts::PI * v).cos() + 10.0)
            .sum::<f64>()
    };
    // Uneven loads (7 particles on 3 agents) and a slow agent: the timing
    // differs, every move and every personal best must not.
    for (nre, pace) in [(0, [1, 1, 1]), (1, [1, 3, 1]), (2, [2, 1, 5])] {
        let params = small(7, 6, nre);
        let sync = run_split_sync(&params, 11, 3, rastrigin);
        let (swarms, _, _) = run_rounds(
            &asynchronous(params.clone(), Some(0)),
            11,
            3,
            &pace,
            rastrigin,
        );
        assert_eq!(held_particles(&swarms), sync, "Nre {nre}, pace {pace:?}");
        let evaluations: u64 = swarms.iter().map(Swarm::evaluations).sum();
        assert_eq!(evaluations, params.evaluations());
        // Every move used records of its own step.
        for s in &swarms {
            assert!(
                s.staleness().iter().skip(1).all(|c| *c == 0),
                "{:?}",
                s.staleness()
            );
        }
    }
}

/// The synchronous swarms of `params` split among `agents`, run to the end.
fn run_split_sync(
    params: &PsoParams,
    seed: u64,
    agents: u32,
    f: impl Fn(&[f64]) -> f64,
) -> Vec<Particle> {
    let (swarms, _, _) = run_rounds(params, seed, agents, &vec![1; agents as usize], f);
    held_particles(&swarms)
}

#[test]
fn without_a_staleness_bound_a_slow_robot_holds_nobody_back() {
    let sphere = |x: &[f64]| -x.iter().map(|v| v * v).sum::<f64>();
    let params = small(8, 10, 1);
    // Agent 0 evaluates one job in four rounds.
    let pace = [4, 1, 1, 1];
    let (bounded, rounds_bounded, idle_bounded) =
        run_rounds(&asynchronous(params.clone(), Some(0)), 5, 4, &pace, sphere);
    let (free, rounds_free, idle_free) =
        run_rounds(&asynchronous(params.clone(), None), 5, 4, &pace, sphere);
    for swarms in [&bounded, &free] {
        let evaluations: u64 = swarms.iter().map(Swarm::evaluations).sum();
        assert_eq!(evaluations, params.evaluations(), "every evaluation, once");
        let counted: u64 = swarms
            .iter()
            .flat_map(Swarm::particles)
            .map(|p| p.evaluations as u64)
            .sum();
        assert_eq!(counted, params.evaluations(), "and by each particle");
    }
    // Everyone waits for the slow one with s = 0, nobody with s = ∞; the slow
    // agent's own work sets the end in both.
    assert!(idle_free[1..].iter().all(|i| *i == 0), "{idle_free:?}");
    assert!(idle_bounded[1..].iter().all(|i| *i > 0), "{idle_bounded:?}");
    assert!(
        rounds_free <= rounds_bounded,
        "{rounds_free} > {rounds_bounded}"
    );
    // With s = ∞ the fast agents' particles moved on records many steps old.
    let stale: Vec<u64> = free
        .iter()
        .flat_map(|s| s.staleness().iter().copied())
        .collect();
    assert!(free.iter().any(|s| s.staleness().len() > 2), "{stale:?}");
}

#[test]
fn a_staleness_bound_of_s_keeps_every_record_used_within_s_steps() {
    let sphere = |x: &[f64]| -x.iter().map(|v| v * v).sum::<f64>();
    let params = small(9, 12, 0);
    for s in [1u32, 2] {
        let (swarms, _, _) = run_rounds(
            &asynchronous(params.clone(), Some(s)),
            2,
            3,
            &[3, 1, 2],
            sphere,
        );
        for sw in &swarms {
            assert!(
                sw.staleness().len() <= s as usize + 1,
                "s = {s}: {:?}",
                sw.staleness()
            );
            assert!(sw.is_finished());
        }
    }
}

#[test]
fn an_asynchronous_job_names_its_step_phase_and_particle() {
    let params = asynchronous(small(5, 3, 1), None);
    let mut s = Swarm::new(params, 1, 2..4, 2);
    let first = jobs(&s.start());
    // Step 1 of particles 2 and 3: phase 0 (the position), phase 1 (its re-evaluation).
    let keys: Vec<(u32, u32, u32, JobKind)> = first
        .iter()
        .map(|j| (j.iteration, j.slot, j.particle, j.kind))
        .collect();
    assert_eq!(
        keys,
        [
            (1, 2, 2, JobKind::Position),
            (1, 5 + 2, 2, JobKind::PersonalBest),
            (1, 3, 3, JobKind::Position),
            (1, 5 + 3, 3, JobKind::PersonalBest),
        ]
    );
    // A result for a phase not asked for, twice, or not finite is refused.
    let done = |slot, fitness| Input::EvaluationDone {
        iteration: 1,
        slot,
        fitness,
    };
    assert!(s.handle(done(4, 0.1)).is_err());
    assert!(s.handle(done(2, f64::NAN)).is_err());
    assert!(s.handle(done(2, 0.1)).unwrap().is_empty());
    assert!(s.handle(done(2, 0.1)).is_err());
}

#[test]
fn a_particle_goes_back_at_the_end_of_its_step_is_re_evaluated_once_and_old_epochs_are_refused() {
    // Np 4 on 2 robots, Nre 1; robot 0 holds robot 1's particles 2 and 3 (it
    // adopted them) and robot 1 comes back.
    let params = asynchronous(small(4, 3, 1), None);
    let mut holder = Swarm::new(params.clone(), 9, 0..4, 2);
    let first = jobs(&holder.start());
    let done = |job: &Job, fitness| Input::EvaluationDone {
        iteration: job.iteration,
        slot: job.slot,
        fitness,
    };
    // Particle 2 is half-way through step 1 (its position evaluated, not yet
    // its re-evaluation) when robot 1 comes back.
    let p2: Vec<&Job> = first.iter().filter(|j| j.particle == 2).collect();
    holder.handle(done(p2[0], 0.5)).unwrap();
    let out = holder
        .handle(Input::Release {
            particles: vec![2, 3],
            to: 1,
        })
        .unwrap();
    assert!(
        !out.iter().any(|o| matches!(o, Output::HandBack(_))),
        "nothing is handed back before the end of its step: {out:?}"
    );
    // The end of particle 2's step hands it back, as a state of epoch 1.
    let out = holder.handle(done(p2[1], 0.25)).unwrap();
    let handed: Vec<ParticleState> = out
        .iter()
        .filter_map(|o| match o {
            Output::HandBack(s) => Some(s.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(handed.len(), 1, "{out:?}");
    let state = handed[0].clone();
    assert_eq!((state.particle, state.holder, state.epoch), (2, 1, 1));
    assert_eq!(state.iteration, 1);
    assert!(!holder.particles().any(|p| p.id == 2), "no longer held");
    // The robot that came back takes it: one re-evaluation of its personal
    // best first (phase Nre + 1 of its step), then on into step 2.
    let mut back = Swarm::new(params.clone(), 9, 0..0, 2);
    back.start();
    let out = back.handle(Input::TakeBack(vec![state.clone()])).unwrap();
    let again = jobs(&out);
    assert_eq!(again.len(), 1, "{out:?}");
    assert_eq!((again[0].iteration, again[0].slot), (1, 2 * 4 + 2));
    assert_eq!(again[0].weights, state.best_position);
    let out = back.handle(done(&again[0], 0.75)).unwrap();
    let best = out
        .iter()
        .find_map(|o| match o {
            Output::PublishBest(b) => Some(b.clone()),
            _ => None,
        })
        .expect("its record after the re-evaluation");
    assert_eq!((best.particle, best.epoch, best.iteration), (2, 1, 1));
    // Its mean takes the new evaluation in.
    assert_eq!(best.evaluations, state.best_evaluations + 1);
    assert_eq!(back.evaluations(), 1);
    // A record of particle 2 from before the handover (a late one of its old
    // holder's, say) is refused by whoever saw the handover.
    let old = ParticleBest {
        iteration: 1,
        from: 0,
        seq: 7,
        epoch: 0,
        particle: 2,
        position: vec![0.0; params.dim],
        fitness: 1.0,
        evaluations: 2,
    };
    assert!(matches!(
        holder.handle(Input::PeerBest(old)),
        Err(Rejected::OldEpoch {
            particle: 2,
            epoch: 0
        })
    ));
}

fn handed_back(out: &[Output]) -> Vec<ParticleState> {
    out.iter()
        .filter_map(|o| match o {
            Output::HandBack(s) => Some(s.clone()),
            _ => None,
        })
        .collect()
}

fn bests(out: &[Output]) -> Vec<ParticleBest> {
    out.iter()
        .filter_map(|o| match o {
            Output::PublishBest(b) => Some(b.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn in_the_synchronous_schedule_a_particle_goes_back_at_the_end_of_the_iteration_and_is_re_evaluated_before_it_moves(
) {
    // Np 4 on 2 robots, Nre 1; robot 0 holds robot 1's particles 2 and 3 (it
    // adopted them) and robot 1 comes back in the middle of iteration 1.
    let params = small(4, 3, 1);
    let mut holder = Swarm::new(params.clone(), 9, 0..4, 2);
    let first = jobs(&holder.start());
    assert_eq!(first.len(), 8);
    let done = |job: &Job, fitness| Input::EvaluationDone {
        iteration: job.iteration,
        slot: job.slot,
        fitness,
    };
    let f = |j: &Job| 0.1 + 0.01 * (j.particle * 10 + j.slot) as f64;
    holder.handle(done(&first[0], f(&first[0]))).unwrap();
    let out = holder
        .handle(Input::Release {
            particles: vec![2, 3],
            to: 1,
        })
        .unwrap();
    assert!(
        handed_back(&out).is_empty(),
        "not before the iteration ends: {out:?}"
    );
    let mut out = Vec::new();
    for j in &first[1..] {
        out.extend(holder.handle(done(j, f(j))).unwrap());
    }
    // The end of iteration 1 publishes every best of it, then hands 2 and 3
    // back as their states after iteration 1, with one more epoch.
    let published: Vec<(u32, u32, u32)> = bests(&out)
        .iter()
        .map(|b| (b.particle, b.iteration, b.epoch))
        .collect();
    assert!(published.starts_with(&[(0, 1, 0), (1, 1, 0), (2, 1, 0), (3, 1, 0)]));
    let states = handed_back(&out);
    let ids: Vec<(u32, u16, u32, u32)> = (states.iter())
        .map(|s| (s.particle, s.holder, s.epoch, s.iteration))
        .collect();
    assert_eq!(ids, vec![(2, 1, 1, 1), (3, 1, 1, 1)]);
    let held: Vec<u32> = holder.particles().map(|p| p.id).collect();
    assert_eq!(held, vec![0, 1]);
    // Its own two move on into iteration 2 (the bests of 2 and 3 it handed
    // back are known to it): four jobs.
    let next = jobs(&out);
    assert_eq!(next.len(), 4, "{out:?}");
    assert!(next.iter().all(|j| j.iteration == 2 && j.particle < 2));
    assert_eq!(holder.evaluations(), 8);
    // A late record of particle 2 from before the hand-back is refused.
    let mut late = bests(&out)[2].clone();
    late.iteration = 2;
    assert_eq!(late.particle, 2);
    assert!(matches!(
        holder.handle(Input::PeerBest(late)),
        Err(Rejected::OldEpoch {
            particle: 2,
            epoch: 0
        })
    ));

    // The robot that came back: in no iteration, asking for nothing, until
    // its particles come; it keeps the bests published again for it.
    let mut back = Swarm::new(params.clone(), 9, 0..0, 2).come_back();
    assert!(back.start().is_empty());
    assert!(back.is_awaiting());
    for b in bests(&holder.republish()) {
        back.handle(Input::PeerBest(b)).unwrap();
    }
    let out = back.handle(Input::TakeBack(states.clone())).unwrap();
    assert!(!back.is_awaiting());
    // One re-evaluation of each personal best, as jobs of iteration 1 in
    // slots of their own.
    let again = jobs(&out);
    let slots: Vec<(u32, u32, JobKind)> = again
        .iter()
        .map(|j| (j.iteration, j.slot, j.kind))
        .collect();
    assert_eq!(
        slots,
        vec![
            (1, (1 << 30) + 2, JobKind::PersonalBest),
            (1, (1 << 30) + 3, JobKind::PersonalBest)
        ]
    );
    assert_eq!(again[0].weights, states[0].best_position);
    let mut out = back.handle(done(&again[0], 0.9)).unwrap();
    assert!(out.is_empty());
    out.extend(back.handle(done(&again[1], 0.8)).unwrap());
    // Its bests of iteration 1 are the re-evaluated ones, of the new epoch;
    // its report flags them as handed back.
    let re: Vec<(u32, u32, u32, u32)> = bests(&out)
        .iter()
        .map(|b| (b.particle, b.iteration, b.epoch, b.evaluations))
        .collect();
    assert_eq!(
        re,
        vec![
            (2, 1, 1, states[0].best_evaluations + 1),
            (3, 1, 1, states[1].best_evaluations + 1)
        ]
    );
    let report = out.iter().find_map(|o| match o {
        Output::IterationDone(s) => Some(s.clone()),
        _ => None,
    });
    let report = report.expect("the iteration's report");
    assert!(report.particles.iter().all(|p| p.handed_back));
    // Then it moves them into iteration 2 with the bests of iteration 1 and
    // evaluates them as any agent does.
    let moved = jobs(&out);
    let slots: Vec<(u32, u32, u32)> = moved
        .iter()
        .map(|j| (j.iteration, j.slot, j.particle))
        .collect();
    assert_eq!(slots, vec![(2, 0, 2), (2, 1, 3), (2, 2, 2), (2, 3, 3)]);
    assert_eq!(back.evaluations(), 2);
    // A robot that dies before its particles go keeps them at the holder.
    let mut h = Swarm::new(params, 9, 0..4, 2);
    let first = jobs(&h.start());
    h.handle(Input::Release {
        particles: vec![3],
        to: 1,
    })
    .unwrap();
    assert_eq!(h.cancel_releases(1), vec![3]);
    let mut out = Vec::new();
    for j in &first {
        out.extend(h.handle(done(j, f(j))).unwrap());
    }
    assert!(handed_back(&out).is_empty());
    assert_eq!(h.particles().count(), 4);
    // A swarm done with its iteration (waiting for its neighbours' bests)
    // hands a particle back at once, as its state after that iteration.
    let mut w = Swarm::new(small(4, 3, 1), 9, 0..2, 2);
    for j in jobs(&w.start()) {
        let out = w.handle(done(&j, f(&j))).unwrap();
        assert!(jobs(&out).is_empty(), "it waits for the bests of 2 and 3");
    }
    let out = w
        .handle(Input::Release {
            particles: vec![1],
            to: 1,
        })
        .unwrap();
    let states = handed_back(&out);
    assert_eq!(states.len(), 1, "{out:?}");
    assert_eq!(
        (states[0].particle, states[0].iteration, states[0].epoch),
        (1, 1, 1)
    );
    assert_eq!(w.particles().map(|p| p.id).collect::<Vec<_>>(), vec![0]);
}

fn topology(params: PsoParams, t: Topology) -> PsoParams {
    PsoParams {
        topology: t,
        ..params
    }
}

#[test]
fn global_neighbours_are_every_particle_in_the_split_swarm_and_the_whole() {
    let rastrigin = |x: &[f64]| {
        -x.iter()
            .map(|v| v * v - 10.0 * (2.0 * std::f64::consts::PI * v).cos() + 10.0)
            .sum::<f64>()
    };
    let params = topology(small(7, 6, 1), Topology::Global);
    assert_eq!(
        neighbours(&params, 3).collect::<Vec<_>>(),
        (0..7).collect::<Vec<_>>()
    );
    let split = Swarm::new(params.clone(), 1, block(7, 3, 1), 3);
    assert_eq!(split.remote_neighbours(), vec![0, 1, 2, 6]);
    // Split over 3 agents or whole in one, the same run; and not the ring's.
    let whole = run_split_sync(&params, 11, 1, rastrigin);
    assert_eq!(run_split_sync(&params, 11, 3, rastrigin), whole);
    let ring = run_split_sync(&small(7, 6, 1), 11, 1, rastrigin);
    assert_ne!(ring, whole, "the topology changed nothing");
    // Every particle moved towards the one best of the whole swarm: with
    // global neighbours the asynchronous schedule at s = 0 is it too.
    let (swarms, _, _) = run_rounds(
        &asynchronous(params.clone(), Some(0)),
        11,
        3,
        &[1, 3, 1],
        rastrigin,
    );
    assert_eq!(held_particles(&swarms), whole);
    let (moves, sizes): (u64, u64) = swarms
        .iter()
        .map(Swarm::neighbourhoods)
        .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    assert_eq!(
        moves,
        7 * 5,
        "one move per particle and step after the first"
    );
    assert_eq!(sizes, moves * 7, "every move saw the whole swarm");
}

fn range_params(ttl: Option<f64>) -> PsoParams {
    PsoParams {
        topology: Topology::Range,
        radio_range_m: Some(0.3),
        record_ttl_s: ttl,
        ..asynchronous(small(4, 3, 0), None)
    }
}

/// Runs step 1 of particles 0 and 1 (held) to the end with fitness 0 at
/// simulated time `finish_s`, after particle 3's record (fitness 10, all
/// positions 7) was heard at time 0; returns the held particles after their
/// move, and their neighbourhood sizes.
fn after_a_heard_record(ttl_s: f64, finish_s: f64) -> (Vec<Particle>, (u64, u64)) {
    let mut s = Swarm::new(range_params(Some(ttl_s)), 5, 0..2, 2).with_record_ttl(ttl_s);
    let first = jobs(&s.start());
    s.set_clock(0.0);
    s.handle(Input::PeerBest(ParticleBest {
        iteration: 1,
        from: 1,
        seq: 1,
        epoch: 0,
        particle: 3,
        position: vec![7.0; 24],
        fitness: 10.0,
        evaluations: 1,
    }))
    .unwrap();
    s.set_clock(finish_s);
    for j in &first {
        s.handle(Input::EvaluationDone {
            iteration: 1,
            slot: j.slot,
            fitness: 0.0,
        })
        .unwrap();
    }
    (s.particles().cloned().collect(), s.neighbourhoods())
}

#[test]
fn over_the_radio_a_heard_record_counts_until_its_time_to_live_is_over() {
    let params = range_params(Some(40.0));
    params.validate().unwrap();
    let expected = |nbest: &dyn Fn(&Particle) -> Vec<f64>| -> Vec<Particle> {
        (0..2)
            .map(|id| {
                let mut p = initial(&params, 5, id);
                personal_best(&mut p, JobKind::Position, 0.0);
                p.evaluations = 1;
                let nb = nbest(&p);
                pso::move_particle(&params, 5, &mut p, &nb, 2);
                p
            })
            .collect()
    };
    // Heard 40 s ago with a time to live of 40 s: particle 3's best leads.
    let (moved, sizes) = after_a_heard_record(40.0, 40.0);
    assert_eq!(moved, expected(&|_| vec![7.0; 24]));
    assert_eq!(sizes, (2, 2 * 3), "own two and the heard one");
    // Heard 40.1 s ago: gone; each moves towards the best its robot holds
    // (both 0: the first, particle 0's).
    let p0 = initial(&params, 5, 0).position;
    let (moved, sizes) = after_a_heard_record(40.0, 40.1);
    assert_eq!(moved, expected(&|_| p0.clone()));
    assert_eq!(sizes, (2, 2 * 2), "own two only");
}

#[test]
fn topology_fields_are_checked_and_name_the_field() {
    let field = |p: PsoParams| p.validate().unwrap_err().field;
    let ring = asynchronous(small(4, 3, 0), None);
    assert_eq!(
        field(PsoParams {
            radio_range_m: Some(0.2),
            ..ring.clone()
        }),
        "radio_range_m"
    );
    assert_eq!(
        field(PsoParams {
            record_ttl_s: Some(2.0),
            ..topology(ring.clone(), Topology::Global)
        }),
        "record_ttl_s"
    );
    let range = range_params(None);
    range.validate().unwrap();
    for bad in [-0.1, f64::NAN, f64::INFINITY] {
        assert_eq!(
            field(PsoParams {
                radio_range_m: Some(bad),
                ..range.clone()
            }),
            "radio_range_m"
        );
    }
    assert_eq!(
        field(PsoParams {
            radio_range_m: None,
            ..range.clone()
        }),
        "radio_range_m"
    );
    for bad in [0.0, -1.0, f64::NAN] {
        assert_eq!(
            field(PsoParams {
                record_ttl_s: Some(bad),
                ..range.clone()
            }),
            "record_ttl_s"
        );
    }
    assert_eq!(
        field(PsoParams {
            schedule: Schedule::Synchronous,
            ..range.clone()
        }),
        "topology"
    );
    assert_eq!(
        field(PsoParams {
            max_lag: Some(2),
            ..range.clone()
        }),
        "max_lag"
    );
    assert_eq!("global".parse::<Topology>(), Ok(Topology::Global));
    assert!("star".parse::<Topology>().unwrap_err().contains("ring"));
}

#[test]
fn a_neighbourhood_s_size_is_its_distinct_particles() {
    for topology in [Topology::Ring, Topology::Global] {
        for population in 1..12 {
            let params = PsoParams {
                population,
                topology,
                ..PsoParams::benchmark()
            };
            for i in 0..population {
                let mut ids: Vec<u32> = neighbours(&params, i).collect();
                ids.sort_unstable();
                ids.dedup();
                assert_eq!(
                    neighbourhood_size(&params),
                    ids.len(),
                    "{topology:?}, Np {population}, particle {i}"
                );
            }
        }
    }
}
