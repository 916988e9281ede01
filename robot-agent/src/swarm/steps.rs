//! The asynchronous schedule of SPEC §9.1: each particle runs its own loop of
//! steps, with no swarm-wide iteration. A particle's step k is what SPEC §5
//! calls its iteration k: the Nre re-evaluations of its personal best and one
//! evaluation of its new position (in step 1 the initial position first). When
//! it finishes step k it updates its personal best, publishes the record of
//! step k, and moves on into step k + 1 once it holds, from each ring
//! neighbour, a record of step ≥ k − s (s = `max_lag`, ∞ when unset); its
//! neighbourhood best uses each neighbour's newest record of step ≤ k + s (its
//! own personal best is always current).
//!
//! The update itself is SPEC §5's ([`super::pso`]), with the particle's own
//! stream for each step, so that with s = 0 every move uses exactly the records
//! the synchronous schedule would (a test drives both).
//!
//! Jobs: the evaluation of phase p (0..=Nre) of step k of particle i is the job
//! of iteration k and slot `p · Np + i`, so that an agent taking its jobs in
//! (iteration, slot) order evaluates them by step, then phase, then particle:
//! every particle's step before any's next, as a robot would.

use std::collections::BTreeMap;

use protocol::{ParticleBest, ParticleId, ParticleState, ParticleSummary};

use super::held::Particle;
use super::pso::{initial, move_particle, neighbourhood, personal_best};
use super::schedule::{job_kind, Job, JobKind};
use super::{IterationSummary, Output, Rejected, Swarm};

/// Where one held particle is in its own loop.
#[derive(Debug, Clone, PartialEq)]
struct Track {
    /// The step under way, or the one last finished once `moving` or `done`.
    step: u32,
    /// The results of this step's evaluations, by phase (0..=Nre).
    results: Vec<Option<f64>>,
    /// Step `step` is done: waiting for the neighbours' records to move on.
    waiting: bool,
    /// The last step is done.
    done: bool,
}

/// The state of the asynchronous schedule in a swarm.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Steps {
    /// Each held particle's loop, by id.
    tracks: BTreeMap<ParticleId, Track>,
    /// The records of every particle, own and peers', by step: (personal best
    /// position, its mean fitness).
    records: BTreeMap<ParticleId, BTreeMap<u32, (Vec<f64>, f64)>>,
    /// `staleness[d]`: moves that used a neighbour's record `d` steps behind.
    staleness: Vec<u64>,
}

impl Steps {
    /// The lowest step under way or last finished among the held particles.
    pub(super) fn lowest_step(&self) -> u32 {
        self.tracks.values().map(|t| t.step).min().unwrap_or(0)
    }

    /// Whether every held particle has done its last step.
    pub(super) fn is_finished(&self) -> bool {
        self.tracks.values().all(|t| t.done)
    }

    /// The staleness histogram of the moves so far.
    pub(super) fn staleness(&self) -> &[u64] {
        &self.staleness
    }
}

impl Swarm {
    fn steps(&mut self) -> &mut Steps {
        self.steps
            .as_mut()
            .expect("only the asynchronous schedule keeps steps")
    }

    /// Step 1 of every held particle.
    pub(super) fn steps_start(&mut self) -> Vec<Output> {
        let ids: Vec<ParticleId> = self.particles.keys().copied().collect();
        let mut out = Vec::new();
        for id in ids {
            out.extend(self.begin_step(id, 1));
        }
        // A swarm holding no particle has nothing to do: it is done at once.
        if self.particles.len() == 0 {
            out.push(Output::Finished);
        }
        out
    }

    /// Asks for the evaluations of step `k` of particle `id`.
    fn begin_step(&mut self, id: ParticleId, k: u32) -> Vec<Output> {
        let (nre, np) = (self.params.reevals, self.params.population);
        let p = self.particles.get(&id).expect("held");
        let jobs: Vec<Output> = (0..=nre)
            .map(|phase| {
                let kind = job_kind(k, phase, nre);
                let weights = match kind {
                    JobKind::Position => p.position.clone(),
                    JobKind::PersonalBest => p.best_position.clone(),
                };
                Output::StartEvaluation(Job {
                    iteration: k,
                    slot: phase * np + id,
                    particle: id,
                    kind,
                    weights,
                })
            })
            .collect();
        self.steps().tracks.insert(
            id,
            Track {
                step: k,
                results: vec![None; nre as usize + 1],
                waiting: false,
                done: false,
            },
        );
        jobs
    }

    pub(super) fn steps_evaluation_done(
        &mut self,
        iteration: u32,
        slot: u32,
        fitness: f64,
    ) -> Result<Vec<Output>, Rejected> {
        let unknown = Rejected::UnknownJob { iteration, slot };
        let np = self.params.population;
        let (phase, id) = ((slot / np) as usize, slot % np);
        let track = self.steps().tracks.get_mut(&id).ok_or(unknown.clone())?;
        if track.step != iteration || track.waiting || track.done {
            return Err(unknown);
        }
        if !fitness.is_finite() {
            return Err(Rejected::NotFinite);
        }
        match track.results.get_mut(phase) {
            Some(r @ None) => *r = Some(fitness),
            _ => return Err(unknown),
        }
        if track.results.iter().any(Option::is_none) {
            return Ok(Vec::new());
        }
        Ok(self.finish_step(id))
    }

    /// Applies the step's results in phase order, publishes its record, and
    /// moves on whatever can.
    fn finish_step(&mut self, id: ParticleId) -> Vec<Output> {
        let (nre, last) = (self.params.reevals, self.params.iterations);
        let track = self.steps().tracks.get(&id).expect("held").clone();
        let k = track.step;
        let p = self.particles.get_mut(&id).expect("held");
        for (phase, f) in track.results.iter().enumerate() {
            let f = f.expect("a step finishes once every result is in");
            personal_best(p, job_kind(k, phase as u32, nre), f);
        }
        self.evaluations += track.results.len() as u64;
        let p = self.particles.get(&id).expect("held").clone();
        let mut out = Vec::new();
        let n = self.params.population;
        let read_elsewhere = neighbourhood(n, id)
            .iter()
            .any(|j| !self.particles.contains_key(j));
        if self.adoption || read_elsewhere {
            out.push(Output::PublishBest(ParticleBest {
                iteration: k,
                from: 0,
                seq: 0,
                particle: id,
                position: p.best_position.clone(),
                fitness: p.best_fitness,
                evaluations: p.best_evaluations,
            }));
        }
        if self.adoption {
            out.push(Output::PublishState(p.state(k)));
        }
        let steps = self.steps();
        steps
            .records
            .entry(id)
            .or_default()
            .insert(k, (p.best_position.clone(), p.best_fitness));
        let t = steps.tracks.get_mut(&id).expect("held");
        if k >= last {
            t.done = true;
        } else {
            t.waiting = true;
        }
        // Each particle's step is reported as it ends: an agent's particles end
        // their steps at different times, and one adopted later carries on from
        // where its state was (the coordinator's rows take the latest of each).
        out.push(Output::IterationDone(IterationSummary {
            iteration: k,
            evaluations: self.evaluations,
            particles: vec![ParticleSummary {
                particle: id,
                best_fitness: p.best_fitness,
                best_evaluations: p.best_evaluations,
            }],
        }));
        out.extend(self.advance_waiting());
        if self.steps().is_finished() {
            out.push(Output::Finished);
        }
        out
    }

    /// Moves every waiting particle whose neighbours' records allow it, in id
    /// order, into its next step.
    fn advance_waiting(&mut self) -> Vec<Output> {
        let waiting: Vec<(ParticleId, u32)> = self
            .steps()
            .tracks
            .iter()
            .filter(|(_, t)| t.waiting)
            .map(|(id, t)| (*id, t.step))
            .collect();
        let mut out = Vec::new();
        for (id, k) in waiting {
            let Some((nbest, stale)) = self.neighbourhood_best(id, k) else {
                continue;
            };
            let mut p = self.particles.get(&id).expect("held").clone();
            move_particle(&self.params, self.seed, &mut p, &nbest, k + 1);
            self.particles.insert(p);
            let steps = self.steps();
            for d in stale {
                if steps.staleness.len() <= d {
                    steps.staleness.resize(d + 1, 0);
                }
                steps.staleness[d] += 1;
            }
            out.extend(self.begin_step(id, k + 1));
        }
        self.prune_records();
        out
    }

    /// The neighbourhood best of particle `id` after its step `k` (SPEC §9.1),
    /// with the staleness of each neighbour's record it took; `None` while a
    /// neighbour has no record of step ≥ k − s.
    fn neighbourhood_best(&self, id: ParticleId, k: u32) -> Option<(Vec<f64>, Vec<usize>)> {
        let lag = self.params.staleness_bound();
        let steps = self.steps.as_ref().expect("asynchronous");
        let mut best: Option<(&[f64], f64)> = None;
        let mut stale = Vec::new();
        for j in neighbourhood(self.params.population, id) {
            let (position, fitness) = if j == id {
                let p = self.particles.get(&id).expect("held");
                (p.best_position.as_slice(), p.best_fitness)
            } else {
                let records = steps.records.get(&j);
                let newest = match lag {
                    Some(s) => records.and_then(|r| r.range(..=k + s).next_back()),
                    None => records.and_then(|r| r.iter().next_back()),
                };
                match (newest, lag) {
                    (Some((step, _)), Some(s)) if *step + s < k => return None,
                    (None, Some(_)) => return None,
                    // No record at all and no bound: the neighbour is left out.
                    (None, None) => continue,
                    (Some((step, (position, fitness))), _) => {
                        stale.push(k.saturating_sub(*step) as usize);
                        (position.as_slice(), *fitness)
                    }
                }
            };
            if best.is_none_or(|(_, f)| fitness > f) {
                best = Some((position, fitness));
            }
        }
        best.map(|(position, _)| (position.to_vec(), stale))
    }

    /// Forgets the records no held particle can use any more: older than the
    /// lowest step under way minus s, which no gate accepts (with s = ∞, all but
    /// the newest, the only one a move takes).
    fn prune_records(&mut self) {
        let lag = self.params.staleness_bound();
        let steps = self.steps();
        let lowest = steps
            .tracks
            .values()
            .filter(|t| !t.done)
            .map(|t| t.step)
            .min();
        let Some(lowest) = lowest else {
            return;
        };
        for records in steps.records.values_mut() {
            match lag {
                Some(s) => records.retain(|k, _| *k + s >= lowest),
                None => {
                    while records.len() > 1 {
                        records.pop_first();
                    }
                }
            }
        }
    }

    /// A peer's record: kept (the first of each step), and whatever it lets
    /// move, moved.
    pub(super) fn steps_peer_best(&mut self, best: ParticleBest) -> Result<Vec<Output>, Rejected> {
        if self.particles.contains_key(&best.particle) {
            // One of ours: our own copy is the truth.
            return Ok(Vec::new());
        }
        let n = self.params.population;
        let needed = self
            .particles
            .keys()
            .any(|i| neighbourhood(n, *i).contains(&best.particle));
        let steps = self.steps();
        let records = steps.records.entry(best.particle).or_default();
        if let std::collections::btree_map::Entry::Vacant(e) = records.entry(best.iteration) {
            e.insert((best.position, best.fitness));
            if needed {
                self.bests_used += 1;
            }
        }
        Ok(self.advance_waiting())
    }

    /// Particles of an agent that died or left, each carried on from its last
    /// published state: it has finished the step of that state and moves on as
    /// soon as its neighbours' records allow; a particle with no state starts
    /// its step 1. Evaluations its old holder had in flight are done here again.
    pub(super) fn steps_adopt(
        &mut self,
        states: Vec<(ParticleId, Option<ParticleState>)>,
    ) -> Result<Vec<Output>, Rejected> {
        if !self.adoption {
            // Made for a driver where no agent dies: it kept nothing to adopt with.
            return Err(Rejected::Unadoptable {
                particle: states.first().map_or(0, |(id, _)| *id),
                iteration: 0,
            });
        }
        let last = self.params.iterations;
        let mut out = Vec::new();
        for (id, state) in states {
            if self.particles.contains_key(&id) {
                continue;
            }
            match state {
                None => {
                    self.particles.insert(initial(&self.params, self.seed, id));
                    out.extend(self.begin_step(id, 1));
                }
                Some(s) => {
                    let k = s.iteration;
                    let p = Particle::from(s);
                    // Its old holder may not have reported the step of this
                    // state yet: this agent does, with the state's values.
                    out.push(Output::IterationDone(IterationSummary {
                        iteration: k,
                        evaluations: self.evaluations,
                        particles: vec![ParticleSummary {
                            particle: id,
                            best_fitness: p.best_fitness,
                            best_evaluations: p.best_evaluations,
                        }],
                    }));
                    let steps = self.steps();
                    steps
                        .records
                        .entry(id)
                        .or_default()
                        .insert(k, (p.best_position.clone(), p.best_fitness));
                    steps.tracks.insert(
                        id,
                        Track {
                            step: k,
                            results: Vec::new(),
                            waiting: k < last,
                            done: k >= last,
                        },
                    );
                    self.particles.insert(p);
                }
            }
        }
        out.extend(self.advance_waiting());
        Ok(out)
    }
}
