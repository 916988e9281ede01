//! Adoption: a dead agent's particles carried on by the next live agent in ring
//! order, each from its last published state, redoing the iteration its old
//! holder had in flight once the bests it needs are known.

use protocol::{ParticleBest, ParticleId, ParticleState};

use super::back::REEVALUATION_SLOT;
use super::held::Particle;
use super::pso::{best_of, initial, neighbours};
use super::schedule::{BySlot, JobKind, Pending};
use super::{Output, Phase, Rejected, Swarm};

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
            let held =
                self.particles.contains_key(&id) || self.orphans.iter().any(|(p, _)| p.id == id);
            if !held {
                take.push((id, state));
            }
        }
        let mut out = Vec::new();
        let mut redo = Vec::new();
        for (id, state) in take {
            let (particle, done_iteration) = match state {
                Some(s) => {
                    let iteration = s.iteration;
                    (Particle::from(s), iteration)
                }
                None => (initial(&self.params, self.seed, id), 0),
            };
            if done_iteration + 1 == k {
                redo.push((particle, done_iteration));
            } else {
                if done_iteration != k {
                    // A state that does not fit where this swarm is (its holder was
                    // further behind or ahead than a ring neighbour can be): carry it
                    // on from there rather than lose it, and say so. Its neighbours
                    // would otherwise wait for its best forever.
                    out.push(Output::AdoptedStale {
                        particle: id,
                        iteration: done_iteration,
                        now: k,
                    });
                    out.extend(self.fill_in(&particle, done_iteration, k));
                }
                // It has done iteration k (or is carried on as if it had).
                self.particles.insert(particle);
            }
        }
        self.orphans.extend(redo);
        out.extend(self.retry_orphans());
        Ok(out)
    }

    /// The bests of the iterations a particle carried on from an older state
    /// skips (after `done`, up to `k`: the iteration this swarm is in, if it
    /// is done with it): its personal best did not change in them, and its
    /// neighbours wait for them (its last holder died in the middle of a
    /// redo, so nobody else will publish them).
    fn fill_in(&mut self, p: &Particle, done: u32, k: u32) -> Vec<Output> {
        if p.best_evaluations == 0 || done >= k {
            return Vec::new();
        }
        let upto = match self.phase {
            Phase::Evaluating { .. } => k - 1,
            _ => k,
        };
        let mut out = Vec::new();
        for iteration in done + 1..=upto {
            let best = ParticleBest {
                iteration,
                from: 0,
                seq: 0,
                epoch: self.epoch_of(p.id),
                particle: p.id,
                position: p.best_position.clone(),
                fitness: p.best_fitness,
                evaluations: p.best_evaluations,
            };
            self.own_bests.insert((iteration, p.id), best.clone());
            out.push(Output::PublishBest(best));
            out.push(Output::IterationDone(super::IterationSummary {
                iteration,
                evaluations: self.evaluations,
                particles: vec![p.summary()],
            }));
        }
        out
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
                let mut job = self.job(&p, k, 0, slot);
                job.kind = JobKind::PersonalBest;
                job.weights.clone_from(&p.best_position);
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
