//! Adoption: a dead agent's particles carried on by the next live agent in ring
//! order, each from its last published state, redoing the iteration its old
//! holder had in flight once the bests it needs are known. A particle two
//! iterations or more behind (its holders died one after the other, each in
//! the middle of a redo) first catches up, one iteration at a time, in slots
//! of their own ([`CATCH_UP_SLOT`]).

use protocol::{ParticleId, ParticleState};

use super::back::{reevaluation, REEVALUATION_SLOT};
use super::held::Particle;
use super::pso::{best_of, initial, neighbours, personal_best};
use super::schedule::{job_kind, BySlot, Pending};
use super::{Output, Phase, Rejected, Swarm};

/// The first slot of a catch-up's jobs: particle i's of phase p is this plus
/// i · (Nre + 1) + p, apart from every slot an iteration lays out and below
/// the re-evaluations of particles taken back.
pub(super) const CATCH_UP_SLOT: u32 = 1 << 29;

/// A particle catching up: the iteration it is evaluated in, and its results
/// by phase.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct CatchUp {
    pub(super) particle: Particle,
    pub(super) iteration: u32,
    pub(super) results: Vec<Option<f64>>,
}

impl Swarm {
    /// The personal best of any particle after `iteration`, own or a peer's, if known.
    pub(super) fn best_at(&self, iteration: u32, j: ParticleId) -> Option<(&[f64], f64)> {
        if let Some(b) = self.peer_bests.get(&(iteration, j)) {
            return Some((b.position.as_slice(), b.fitness));
        }
        self.own_bests
            .get(&(iteration, j))
            .map(|b| (b.position.as_slice(), b.fitness))
    }

    pub(super) fn adopt(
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
        let n = self.params.population;
        // A swarm that came back and holds nothing yet takes its place in
        // the run from the newest of the states.
        if self.awaiting {
            let newest = states
                .iter()
                .filter_map(|(_, s)| s.as_ref())
                .map(|s| s.iteration);
            self.settle(newest.max().unwrap_or(0));
        }
        // This swarm is evaluating iteration k, or done with k and waiting.
        let k = self.iteration.max(1);
        // All or nothing: every id is checked before any particle is taken, so a
        // refused adoption leaves the swarm as it was.
        if let Some(&(id, _)) = states.iter().find(|(id, _)| *id >= n) {
            return Err(Rejected::Unadoptable {
                particle: id,
                iteration: 0,
            });
        }
        let mut take = Vec::new();
        for (id, state) in states {
            if !self.holds(id) {
                take.push((id, state));
            }
        }
        let mut out = Vec::new();
        let mut redo = Vec::new();
        for (id, state) in take {
            let (particle, done_iteration) = match state {
                Some(s) => {
                    let iteration = s.iteration;
                    // Its records carry on the ownership epoch of the state.
                    let epoch = self.epoch_of(id).max(s.epoch);
                    if epoch > 0 {
                        self.epochs.insert(id, epoch);
                    }
                    (Particle::from(s), iteration)
                }
                None => (initial(&self.params, self.seed, id), 0),
            };
            if done_iteration + 1 == k {
                redo.push((particle, done_iteration));
            } else if done_iteration + 1 < k {
                // Two iterations or more behind this swarm (its holders died
                // one after the other, each in the middle of a redo): it
                // catches up here, iteration by iteration, before its redo of
                // k. Its neighbours wait for its bests of those iterations.
                out.push(Output::AdoptedStale {
                    particle: id,
                    iteration: done_iteration,
                    now: k,
                });
                out.extend(self.begin_catch_up(particle, done_iteration));
            } else {
                if done_iteration != k {
                    // A state ahead of this swarm (its holder was further
                    // ahead than a ring neighbour can be): carried on as if
                    // it had done k rather than lost, and said so.
                    out.push(Output::AdoptedStale {
                        particle: id,
                        iteration: done_iteration,
                        now: k,
                    });
                }
                // It has done iteration k (or is carried on as if it had).
                self.particles.insert(particle);
            }
        }
        self.orphans.extend(redo);
        out.extend(self.retry_orphans());
        Ok(out)
    }

    /// Whether this swarm holds particle `id` (among its particles, its
    /// adopted ones waiting to be redone, or those catching up).
    pub(super) fn holds(&self, id: ParticleId) -> bool {
        self.particles.contains_key(&id)
            || self.orphans.iter().any(|(p, _)| p.id == id)
            || self.catch_up.iter().any(|c| c.particle.id == id)
    }

    /// The personal best of particle `j` as this swarm knows it after
    /// `iteration`, or, where that is gone (a catch-up's old iterations),
    /// the newest it knows: its own copy if it holds it, else the newest
    /// best heard.
    fn best_known(&self, iteration: u32, j: ParticleId) -> Option<(&[f64], f64)> {
        if let Some(b) = self.best_at(iteration, j) {
            return Some(b);
        }
        let held = (self.particles.get(&j))
            .or_else(|| self.orphans.iter().map(|(q, _)| q).find(|q| q.id == j))
            .or_else(|| {
                self.catch_up
                    .iter()
                    .map(|c| &c.particle)
                    .find(|q| q.id == j)
            });
        if let Some(q) = held {
            return Some((q.best_position.as_slice(), q.best_fitness));
        }
        (self.peer_bests.iter())
            .filter(|((_, q), _)| *q == j)
            .max_by_key(|((it, _), _)| *it)
            .map(|(_, b)| (b.position.as_slice(), b.fitness))
    }

    /// Starts particle `p`, done with iteration `done`, on its next iteration
    /// as a catch-up: moved on the bests known of its neighbours after
    /// `done` (not moved if it was never evaluated), then evaluated in slots
    /// of its own of that iteration, which the world starts before any slot
    /// of the iterations after it.
    fn begin_catch_up(&mut self, mut p: Particle, done: u32) -> Vec<Output> {
        let it = done + 1;
        if done > 0 {
            let mut nbest: Option<(Vec<f64>, f64)> = None;
            for j in neighbours(&self.params, p.id) {
                let known = if j == p.id {
                    Some((p.best_position.as_slice(), p.best_fitness))
                } else {
                    self.best_known(done, j)
                };
                if let Some((pos, f)) = known {
                    if nbest.as_ref().is_none_or(|(_, b)| f > *b) {
                        nbest = Some((pos.to_vec(), f));
                    }
                }
            }
            let nbest = nbest.map_or_else(|| p.best_position.clone(), |(pos, _)| pos);
            self.move_particle(&mut p, &nbest, it);
        }
        let nre = self.params.reevals;
        let mut out = Vec::new();
        for phase in 0..=nre {
            let slot = CATCH_UP_SLOT + p.id * (nre + 1) + phase;
            out.push(Output::StartEvaluation(self.job(&p, it, phase, slot)));
        }
        self.catch_up.push(CatchUp {
            particle: p,
            iteration: it,
            results: vec![None; nre as usize + 1],
        });
        out
    }

    /// The result of a catch-up's job, if `(iteration, slot)` is one: once
    /// all of its iteration's are in, the particle publishes its best and
    /// state of it and goes on (to its next catch-up, or to its redo of the
    /// iteration this swarm is in).
    pub(super) fn catch_up_done(
        &mut self,
        iteration: u32,
        slot: u32,
        fitness: f64,
    ) -> Option<Result<Vec<Output>, Rejected>> {
        let nre = self.params.reevals;
        let first = |c: &CatchUp| CATCH_UP_SLOT + c.particle.id * (nre + 1);
        let i = (self.catch_up.iter()).position(|c| {
            c.iteration == iteration && (first(c)..=first(c) + nre).contains(&slot)
        })?;
        if !fitness.is_finite() {
            return Some(Err(Rejected::NotFinite));
        }
        let phase = (slot - first(&self.catch_up[i])) as usize;
        let c = &mut self.catch_up[i];
        if c.results[phase].is_some() {
            return Some(Err(Rejected::UnknownJob { iteration, slot }));
        }
        c.results[phase] = Some(fitness);
        if c.results.iter().any(Option::is_none) {
            return Some(Ok(Vec::new()));
        }
        let CatchUp {
            particle: mut p,
            iteration: it,
            results,
        } = self.catch_up.remove(i);
        for (phase, f) in results.into_iter().enumerate() {
            let f = f.expect("every result is in");
            personal_best(&mut p, job_kind(it, phase as u32, nre), f);
            p.evaluations += 1;
            self.evaluations += 1;
        }
        let epoch = self.epoch_of(p.id);
        let best = p.best(it, epoch);
        self.own_bests.insert((it, p.id), best.clone());
        let mut state = p.state(it);
        state.epoch = epoch;
        let mut out = vec![
            Output::PublishBest(best),
            Output::PublishState(state),
            Output::IterationDone(super::IterationSummary {
                iteration: it,
                evaluations: self.evaluations,
                particles: vec![p.summary()],
            }),
        ];
        if it + 1 < self.iteration.max(1) {
            out.extend(self.begin_catch_up(p, it));
        } else {
            // One behind: redone in the iteration this swarm is in, as an
            // adopted particle is.
            self.orphans.push((p, it));
            out.extend(self.retry_orphans());
        }
        Some(Ok(out))
    }

    /// Redoes iteration k for the adopted particles whose neighbours' bests after
    /// k − 1 are all known: moves them as their old holder would have (same random
    /// stream, same nbest) and queues their evaluations. The others wait for those
    /// bests (their holders may still be redoing an earlier adoption).
    pub(super) fn retry_orphans(&mut self) -> Vec<Output> {
        if self.orphans.is_empty() {
            return self.try_advance();
        }
        let k = self.iteration.max(1);
        let mut ready = Vec::new();
        let mut waiting = Vec::new();
        let orphans = std::mem::take(&mut self.orphans);
        for (p, done) in orphans.iter().cloned() {
            if done == 0 {
                ready.push(p);
                continue;
            }
            let best = best_of(neighbours(&self.params, p.id), |j| {
                if j == p.id {
                    return Some((p.best_position.as_slice(), p.best_fitness));
                }
                // A neighbour adopted here too, from a state older than this
                // one's (its holder died in the middle of a redo): nobody
                // will publish its best of `done` any more, so its personal
                // best as held here stands in (else this particle would wait
                // for ever).
                let here = || {
                    let held = (self.particles.get(&j))
                        .or_else(|| orphans.iter().map(|(q, _)| q).find(|q| q.id == j));
                    held.map(|q| (q.best_position.as_slice(), q.best_fitness))
                };
                self.best_at(done, j).or_else(here)
            });
            match best {
                Some((nbest, _)) => {
                    let mut p = p;
                    self.move_particle(&mut p, &nbest, k);
                    ready.push(p);
                }
                None => waiting.push((p, done)),
            }
        }
        self.orphans = waiting;
        if ready.is_empty() {
            return Vec::new();
        }
        let base = self.slots_per_phase * (self.params.reevals + 1);
        let (mut pending, done) = match std::mem::replace(&mut self.phase, Phase::Finished) {
            Phase::Evaluating { pending, done } => (pending, done),
            _ => (BySlot::default(), 0),
        };
        let mut slot =
            (pending.last_slot_below(REEVALUATION_SLOT)).map_or(base, |s| (s + 1).max(base));
        let mut out = Vec::new();
        for p in ready {
            if self.reevaluate_first.remove(&p.id) {
                // Taken back (SPEC §9.3): its personal best once more first.
                let job = reevaluation(&p, k, slot);
                pending.push(Pending::of(&job));
                out.push(Output::StartEvaluation(job));
                self.taken_back.insert(p.id);
                slot += 1;
            }
            for phase in 0..=self.params.reevals {
                let job = self.job(&p, k, phase, slot);
                pending.push(Pending::of(&job));
                out.push(Output::StartEvaluation(job));
                slot += 1;
            }
            self.particles.insert(p);
        }
        self.iteration = k;
        self.phase = Phase::Evaluating { pending, done };
        out
    }
}
