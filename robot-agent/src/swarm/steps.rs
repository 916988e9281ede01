//! The asynchronous schedule of SPEC §9.1: each particle runs its own loop of
//! steps, with no swarm-wide iteration. A particle's step k is what SPEC §5
//! calls its iteration k: the Nre re-evaluations of its personal best and one
//! evaluation of its new position (in step 1 the initial position first). When
//! it finishes step k it updates its personal best, publishes the record of
//! step k, and moves on into step k + 1 once it holds, from each neighbour
//! (the ring's two, or every particle with `global`), a record of step ≥ k − s
//! (s = `max_lag`, ∞ when unset); its neighbourhood best uses each neighbour's
//! newest record of step ≤ k + s (its own personal best is always current).
//! With `range` (SPEC §9.2) it never waits: its neighbours are the particles
//! its robot holds and those whose newest record was heard within the time to
//! live.
//!
//! The update itself is SPEC §5's ([`super::pso`]), with the particle's own
//! stream for each step, so that with s = 0 every move uses exactly the records
//! the synchronous schedule would (a test drives both).
//!
//! Robots come and go (SPEC §9.3): a particle is handed back to a robot that
//! came back at the end of the step it is in ([`Swarm::release`]), with one more
//! ownership epoch; the robot takes it ([`Input::TakeBack`]), re-evaluates its
//! personal best once, and carries on. Records of an older epoch than one seen
//! are ignored.
//!
//! Jobs: the evaluation of phase p (0..=Nre) of step k of particle i is the job
//! of iteration k and slot `p · Np + i`, so that an agent taking its jobs in
//! (iteration, slot) order evaluates them by step, then phase, then particle:
//! every particle's step before any's next, as a robot would. The
//! re-evaluation of a particle taken back is phase Nre + 1 of its last step.
//!
//! [`Input::TakeBack`]: super::Input::TakeBack

use std::collections::BTreeMap;

use protocol::{ParticleBest, ParticleId, ParticleState, RobotId};

use super::held::Particle;
use super::params::Topology;
use super::pso::{initial, move_particle, neighbours, personal_best};
use super::schedule::{job_kind, Job, JobKind};
use super::{IterationSummary, Output, Rejected, Swarm};

/// Where one held particle is in its own loop.
#[derive(Debug, Clone, PartialEq)]
struct Track {
    /// The step under way, or the one last finished once `waiting` or `done`.
    step: u32,
    /// The results of this step's evaluations, by phase (0..=Nre); for a
    /// particle taken back, of its one re-evaluation.
    results: Vec<Option<f64>>,
    /// The step under way is the re-evaluation of a particle taken back.
    reevaluating: bool,
    /// Step `step` is done: waiting for the neighbours' records to move on.
    waiting: bool,
    /// The last step is done.
    done: bool,
}

/// A personal best as the asynchronous schedule keeps it.
#[derive(Debug, Clone, PartialEq)]
struct Record {
    position: Vec<f64>,
    fitness: f64,
    evaluations: u32,
    epoch: u32,
    /// When it was heard, simulated s ([`Swarm::set_clock`]); own records at
    /// their step's end.
    heard: f64,
}

/// The state of the asynchronous schedule in a swarm.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Steps {
    /// Each held particle's loop, by id.
    tracks: BTreeMap<ParticleId, Track>,
    /// The records of every particle, own and peers', by step.
    records: BTreeMap<ParticleId, BTreeMap<u32, Record>>,
    /// The newest ownership epoch seen of each particle.
    epochs: BTreeMap<ParticleId, u32>,
    /// Held particles to hand back at the end of their step, and to whom.
    releasing: BTreeMap<ParticleId, RobotId>,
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
                reevaluating: false,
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
        let (np, nre) = (self.params.population, self.params.reevals);
        let (phase, id) = (slot / np, slot % np);
        let track = self.steps().tracks.get_mut(&id).ok_or(unknown.clone())?;
        if track.step != iteration || track.waiting || track.done {
            return Err(unknown);
        }
        if !fitness.is_finite() {
            return Err(Rejected::NotFinite);
        }
        let index = match (track.reevaluating, phase) {
            (true, p) if p == nre + 1 => 0,
            (false, p) if p <= nre => p as usize,
            _ => return Err(unknown),
        };
        match track.results.get_mut(index) {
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
            let kind = if track.reevaluating {
                JobKind::PersonalBest
            } else {
                job_kind(k, phase as u32, nre)
            };
            personal_best(p, kind, f);
        }
        p.evaluations += track.results.len() as u32;
        self.evaluations += track.results.len() as u64;
        let mut out = self.publish(id, k, track.reevaluating);
        let steps = self.steps();
        let t = steps.tracks.get_mut(&id).expect("held");
        t.reevaluating = false;
        if k >= last {
            t.done = true;
        } else {
            t.waiting = true;
        }
        if let Some(to) = self.steps().releasing.remove(&id) {
            out.extend(self.release_now(id, to));
        }
        out.extend(self.advance_waiting());
        if self.steps().is_finished() {
            out.push(Output::Finished);
        }
        out
    }

    /// The record (and, for adopters, the state) of held particle `id` after
    /// step `k`, and its report: each particle's step is reported as it ends
    /// (an agent's particles end their steps at different times, and one
    /// taken over later carries on from where its state was; the
    /// coordinator's rows take the latest of each).
    fn publish(&mut self, id: ParticleId, k: u32, handed_back: bool) -> Vec<Output> {
        let p = self.particles.get(&id).expect("held").clone();
        let epoch = self.steps().epochs.get(&id).copied().unwrap_or(0);
        let mut out = Vec::new();
        if self.adoption || self.read_elsewhere(id) {
            out.push(Output::PublishBest(p.best(k, epoch)));
        }
        if self.adoption {
            let mut state = p.state(k);
            state.epoch = epoch;
            out.push(Output::PublishState(state));
        }
        let heard = self.now;
        self.steps().records.entry(id).or_default().insert(
            k,
            Record {
                position: p.best_position.clone(),
                fitness: p.best_fitness,
                evaluations: p.best_evaluations,
                epoch,
                heard,
            },
        );
        out.push(Output::IterationDone(IterationSummary {
            iteration: k,
            evaluations: self.evaluations,
            particles: vec![protocol::ParticleSummary {
                handed_back,
                ..p.summary()
            }],
        }));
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
            let found = match self.params.topology {
                Topology::Range => Some(self.heard_best(id, k)),
                Topology::Ring | Topology::Global => self.neighbourhood_best(id, k),
            };
            let Some((nbest, stale, size)) = found else {
                continue;
            };
            let mut p = self.particles.get(&id).expect("held").clone();
            move_particle(&self.params, self.seed, &mut p, &nbest, k + 1);
            self.particles.insert(p);
            self.count_move(id, size);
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
    fn neighbourhood_best(&self, id: ParticleId, k: u32) -> Option<(Vec<f64>, Vec<usize>, usize)> {
        let lag = self.params.staleness_bound();
        let steps = self.steps.as_ref().expect("asynchronous");
        let mut best: Option<(&[f64], f64)> = None;
        let mut stale = Vec::new();
        let mut size = 0;
        for j in neighbours(&self.params, id) {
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
                    (Some((step, r)), _) => {
                        stale.push(k.saturating_sub(*step) as usize);
                        (r.position.as_slice(), r.fitness)
                    }
                }
            };
            size += 1;
            if best.is_none_or(|(_, f)| fitness > f) {
                best = Some((position, fitness));
            }
        }
        best.map(|(position, _)| (position.to_vec(), stale, size))
    }

    /// The neighbourhood best of particle `id` after its step `k` over the
    /// radio (SPEC §9.2): among every particle held here (their personal bests
    /// are current) and the newest record of each other particle, if it was
    /// heard within the time to live; it never waits. With the staleness of
    /// each record taken (held particles are not counted).
    fn heard_best(&self, id: ParticleId, k: u32) -> (Vec<f64>, Vec<usize>, usize) {
        let steps = self.steps.as_ref().expect("asynchronous");
        let since = self.now - self.record_ttl_s;
        let mut best: Option<(&[f64], f64)> = None;
        let mut stale = Vec::new();
        for j in 0..self.params.population {
            let (position, fitness) = match self.particles.get(&j) {
                Some(p) => (p.best_position.as_slice(), p.best_fitness),
                None => match steps.records.get(&j).and_then(|r| r.iter().next_back()) {
                    Some((step, r)) if r.heard >= since => {
                        stale.push(k.saturating_sub(*step) as usize);
                        (r.position.as_slice(), r.fitness)
                    }
                    _ => continue,
                },
            };
            if best.is_none_or(|(_, f)| fitness > f) {
                best = Some((position, fitness));
            }
        }
        let size = self.particles.len() + stale.len();
        let position = best.map_or_else(Vec::new, |(p, _)| p.to_vec());
        debug_assert!(
            self.particles.contains_key(&id),
            "moves are of held particles"
        );
        (position, stale, size)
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

    /// A peer's record: kept (the first of each step and epoch; one of a newer
    /// epoch replaces it, one of an older epoch than seen is dropped), and
    /// whatever it lets move, moved.
    pub(super) fn steps_peer_best(&mut self, best: ParticleBest) -> Result<Vec<Output>, Rejected> {
        if self.particles.contains_key(&best.particle) {
            // One of ours: our own copy is the truth.
            return Ok(Vec::new());
        }
        let needed = self.needs(best.particle);
        let heard = self.now;
        let steps = self.steps();
        let seen = steps.epochs.entry(best.particle).or_insert(0);
        if best.epoch < *seen {
            return Err(Rejected::OldEpoch {
                particle: best.particle,
                epoch: best.epoch,
            });
        }
        *seen = best.epoch;
        let records = steps.records.entry(best.particle).or_default();
        let record = Record {
            position: best.position,
            fitness: best.fitness,
            evaluations: best.evaluations,
            epoch: best.epoch,
            heard,
        };
        match records.entry(best.iteration) {
            std::collections::btree_map::Entry::Vacant(e) => {
                e.insert(record);
                if needed {
                    self.bests_used += 1;
                }
            }
            std::collections::btree_map::Entry::Occupied(mut e) => {
                if e.get().epoch < record.epoch {
                    e.insert(record);
                }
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
                Some(s) => out.extend(self.take_state(s, false)),
            }
        }
        out.extend(self.advance_waiting());
        Ok(out)
    }

    /// Particles handed back to this agent (its robot came back, SPEC §9.3):
    /// each carried on from its state after one re-evaluation of its personal
    /// best, which the running mean absorbs (a new battery changes the motors).
    pub(super) fn steps_take_back(&mut self, states: Vec<ParticleState>) -> Vec<Output> {
        let mut out = Vec::new();
        for s in states {
            if !self.particles.contains_key(&s.particle) {
                out.extend(self.take_state(s, true));
            }
        }
        out.extend(self.advance_waiting());
        out
    }

    /// Holds the particle of state `s` from now on, finished with the step of
    /// the state; with `reevaluate`, its personal best is evaluated once more
    /// first.
    fn take_state(&mut self, s: ParticleState, reevaluate: bool) -> Vec<Output> {
        let (last, np, nre) = (
            self.params.iterations,
            self.params.population,
            self.params.reevals,
        );
        let (k, id, epoch) = (s.iteration, s.particle, s.epoch);
        let p = Particle::from(s);
        let mut out = Vec::new();
        let heard = self.now;
        let steps = self.steps();
        let seen = steps.epochs.entry(id).or_insert(0);
        *seen = (*seen).max(epoch);
        steps.records.entry(id).or_default().insert(
            k,
            Record {
                position: p.best_position.clone(),
                fitness: p.best_fitness,
                evaluations: p.best_evaluations,
                epoch,
                heard,
            },
        );
        let weights = p.best_position.clone();
        let summary = p.summary();
        self.particles.insert(p);
        if reevaluate {
            self.steps().tracks.insert(
                id,
                Track {
                    step: k,
                    results: vec![None],
                    reevaluating: true,
                    waiting: false,
                    done: false,
                },
            );
            out.push(Output::StartEvaluation(Job {
                iteration: k,
                slot: (nre + 1) * np + id,
                particle: id,
                kind: JobKind::PersonalBest,
                weights,
            }));
            return out;
        }
        // Its old holder may not have reported the step of this state yet: this
        // agent does, with the state's values.
        out.push(Output::IterationDone(IterationSummary {
            iteration: k,
            evaluations: self.evaluations,
            particles: vec![summary],
        }));
        self.steps().tracks.insert(
            id,
            Track {
                step: k,
                results: Vec::new(),
                reevaluating: false,
                waiting: k < last,
                done: k >= last,
            },
        );
        out
    }

    /// Hands the held particles `ids` back to robot `to` (it came back): each
    /// at the end of the step it is in, as a state of the next ownership epoch
    /// addressed to `to`; from then on this agent no longer holds it.
    pub(super) fn steps_release(&mut self, ids: &[ParticleId], to: RobotId) -> Vec<Output> {
        let mut out = Vec::new();
        for &id in ids {
            let Some(t) = self.steps().tracks.get(&id) else {
                continue;
            };
            if t.waiting || t.done {
                out.extend(self.release_now(id, to));
            } else {
                self.steps().releasing.insert(id, to);
            }
        }
        out
    }

    /// Keeps the particles still waiting to be handed back to robot `to` (it
    /// died before their step ended: it never had them); returns them.
    pub(super) fn steps_cancel_releases(&mut self, to: RobotId) -> Vec<ParticleId> {
        let steps = self.steps();
        let kept: Vec<ParticleId> = steps
            .releasing
            .iter()
            .filter(|(_, r)| **r == to)
            .map(|(id, _)| *id)
            .collect();
        steps.releasing.retain(|_, r| *r != to);
        kept
    }

    fn release_now(&mut self, id: ParticleId, to: RobotId) -> Vec<Output> {
        let steps = self.steps();
        let Some(t) = steps.tracks.remove(&id) else {
            return Vec::new();
        };
        let epoch = steps.epochs.get(&id).copied().unwrap_or(0) + 1;
        steps.epochs.insert(id, epoch);
        let p = self
            .particles
            .remove(&id)
            .expect("tracked particles are held");
        let mut state = p.state(t.step);
        state.holder = to;
        state.epoch = epoch;
        vec![Output::HandBack(state)]
    }

    /// The newest record of every held particle, published again (a robot came
    /// back and knows none of them yet).
    pub(super) fn steps_republish(&mut self) -> Vec<Output> {
        let ids: Vec<ParticleId> = self.particles.keys().copied().collect();
        let mut out = Vec::new();
        for id in ids {
            let Some((k, r)) = self
                .steps()
                .records
                .get(&id)
                .and_then(|r| r.iter().next_back())
                .map(|(k, r)| (*k, r.clone()))
            else {
                continue;
            };
            out.push(Output::PublishBest(ParticleBest {
                iteration: k,
                from: 0,
                seq: 0,
                epoch: r.epoch,
                particle: id,
                position: r.position,
                fitness: r.fitness,
                evaluations: r.evaluations,
            }));
        }
        out
    }
}
