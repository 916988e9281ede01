//! Robots that come back in the synchronous schedule (SPEC §9.3): a holder
//! hands a particle back to the robot whose block it is at the end of the
//! iteration it is in ([`Swarm::sync_release`]), with one more ownership epoch;
//! the robot takes it ([`Swarm::sync_take_back`]), re-evaluates its personal
//! best once before moving it, and goes on with the swarm's iterations.
//!
//! A swarm of a robot that came back holds nothing at first and is in no
//! iteration ([`Swarm::come_back`]): it keeps every best it hears (the holders
//! publish theirs again for it), and the first particle it takes (or adopts)
//! sets where it is: done with that particle's iteration. The re-evaluations of
//! the particles it takes are the jobs of that iteration, in slots of their own
//! (`REEVALUATION_SLOT + particle`, after every slot of the iteration), so
//! that the bests it then publishes for that iteration are the re-evaluated
//! ones, and its next iteration moves them as their old holder would have.
//! A particle whose state is one iteration behind the swarm's is redone as an
//! adopted one is, its re-evaluation first.

use protocol::{ParticleId, ParticleState, RobotId};

use super::held::Particle;
use super::schedule::{BySlot, Job, JobKind, Pending};
use super::{Output, Phase, Rejected, Swarm};

/// The first slot of the re-evaluations of particles taken back: particle i's
/// is this plus i, above any slot an iteration lays out.
pub(super) const REEVALUATION_SLOT: u32 = 1 << 30;

impl Swarm {
    /// This swarm for a robot that comes back into a run in progress (the
    /// synchronous schedule): it holds nothing and waits, in no iteration,
    /// for the particles handed back to it ([`super::Input::TakeBack`]) or
    /// adopted. Not started ([`Swarm::start`] does nothing to it).
    pub fn come_back(mut self) -> Swarm {
        self.awaiting = self.steps.is_none();
        self
    }

    /// Whether this swarm is of a robot that came back and holds nothing yet
    /// (the synchronous schedule): it asks for no slot.
    pub fn is_awaiting(&self) -> bool {
        self.awaiting
    }

    /// A swarm that came back takes its place in the run: done with iteration
    /// `done` (0: not started), as the first particles it takes are.
    pub(super) fn settle(&mut self, done: u32) {
        if !self.awaiting {
            return;
        }
        self.awaiting = false;
        self.iteration = done;
        self.phase = super::Phase::WaitingForNeighbours;
        // The bests it kept while it waited: those an adopter's redo may
        // need (the iteration before) and after.
        self.peer_bests.retain(|(it, _), _| *it + 1 >= done);
    }

    /// The epoch of particle `id` as this swarm last saw it.
    pub(super) fn epoch_of(&self, id: ParticleId) -> u32 {
        self.epochs.get(&id).copied().unwrap_or(0)
    }

    /// Hands the held particles of `ids` back to robot `to` at the end of the
    /// iteration under way (at once if none is under way: their state is the
    /// end of the iteration last done). An adopted particle not yet redone
    /// goes once it has been.
    pub(super) fn sync_release(&mut self, ids: &[ParticleId], to: RobotId) -> Vec<Output> {
        let evaluating = matches!(self.phase, Phase::Evaluating { .. });
        let mut out = Vec::new();
        for &id in ids {
            if !self.holds(id) {
                continue;
            }
            if evaluating || !self.particles.contains_key(&id) {
                self.releasing.insert(id, to);
            } else {
                out.extend(self.hand_back(id, to));
            }
        }
        out
    }

    /// Keeps the particles waiting to be handed back to robot `to` (it died
    /// first); returns them.
    pub(super) fn sync_cancel_releases(&mut self, to: RobotId) -> Vec<ParticleId> {
        let kept: Vec<ParticleId> = (self.releasing.iter())
            .filter(|(_, r)| **r == to)
            .map(|(id, _)| *id)
            .collect();
        self.releasing.retain(|_, r| *r != to);
        kept
    }

    /// At the end of an iteration: hands back the held particles due to go.
    pub(super) fn hand_back_released(&mut self) -> Vec<Output> {
        let due: Vec<(ParticleId, RobotId)> = (self.releasing.iter())
            .filter(|(id, _)| self.particles.contains_key(id))
            .map(|(id, to)| (*id, *to))
            .collect();
        let mut out = Vec::new();
        for (id, to) in due {
            self.releasing.remove(&id);
            out.extend(self.hand_back(id, to));
        }
        out
    }

    /// Particle `id` goes to robot `to` now, as its state after the iteration
    /// last done, with one more ownership epoch. Its best of that iteration
    /// stays known here, for the moves of the particles left.
    fn hand_back(&mut self, id: ParticleId, to: RobotId) -> Vec<Output> {
        let Some(p) = self.particles.remove(&id) else {
            return Vec::new();
        };
        let it = self.iteration;
        let epoch = self.epoch_of(id) + 1;
        self.epochs.insert(id, epoch);
        self.peer_bests.insert((it, id), p.best(it, epoch));
        self.own_bests.remove(&(it, id));
        let mut state = p.state(it);
        state.holder = to;
        state.epoch = epoch;
        vec![Output::HandBack(state)]
    }

    /// Particles handed back to this swarm (its robot came back): each
    /// carried on from its state after one re-evaluation of its personal
    /// best.
    pub(super) fn sync_take_back(
        &mut self,
        states: Vec<ParticleState>,
    ) -> Result<Vec<Output>, Rejected> {
        let n = self.params.population;
        if let Some(s) = states.iter().find(|s| s.particle >= n) {
            return Err(Rejected::Unadoptable {
                particle: s.particle,
                iteration: s.iteration,
            });
        }
        if let Some(done) = states.iter().map(|s| s.iteration).max() {
            self.settle(done);
        }
        let mut out = Vec::new();
        let mut redo = Vec::new();
        for s in states {
            let id = s.particle;
            if self.holds(id) {
                continue;
            }
            let (done, epoch) = (s.iteration, s.epoch);
            self.epochs.insert(id, self.epoch_of(id).max(epoch));
            let k = self.iteration.max(1);
            let p = Particle::from(s);
            if done + 1 == k {
                // Its old holder was an iteration behind this swarm: redone
                // here as an adopted particle is, re-evaluated first.
                self.reevaluate_first.insert(id);
                redo.push((p, done));
                continue;
            }
            if done != k {
                out.push(Output::AdoptedStale {
                    particle: id,
                    iteration: done,
                    now: k,
                });
            }
            // It has done iteration k (or is carried on as if it had): its
            // re-evaluation is one more job of k.
            let job = reevaluation(&p, k, REEVALUATION_SLOT + id);
            self.particles.insert(p);
            self.taken_back.insert(id);
            self.iteration = k;
            match &mut self.phase {
                Phase::Evaluating { pending, .. } => pending.push(Pending::of(&job)),
                _ => {
                    let mut pending = BySlot::default();
                    pending.push(Pending::of(&job));
                    self.phase = Phase::Evaluating { pending, done: 0 };
                }
            }
            out.push(Output::StartEvaluation(job));
        }
        self.orphans.extend(redo);
        out.extend(self.retry_orphans());
        Ok(out)
    }
}

/// The re-evaluation of taken-back particle `p`'s personal best in slot
/// `slot` of iteration `it`.
pub(super) fn reevaluation(p: &Particle, it: u32, slot: u32) -> Job {
    Job {
        iteration: it,
        slot,
        particle: p.id,
        kind: JobKind::PersonalBest,
        weights: p.best_position.clone(),
    }
}
