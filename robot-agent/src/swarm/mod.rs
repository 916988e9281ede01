//! [`Swarm`]: the noise-resistant PSO of SPEC §5, for the particles one agent
//! holds, as a sans-IO state machine; its neighbourhoods are the ring of §5, the
//! whole swarm, or the robots in radio range (§9.2, `pso.topology`).
//!
//! The swarm is fed [`Input`]s (evaluation results, neighbours' personal bests) and
//! answers with [`Output`]s (evaluations to start, bests and states to publish,
//! iteration summaries). It never does I/O and never reads a clock; its randomness
//! is named by (seed, particle, iteration), so how the particles are split among
//! agents does not change the algorithm.
//!
//! The folder, by concern:
//! - [`params`]: [`PsoParams`], the SPEC §5 table, validated.
//! - [`pso`]: SPEC §5 itself: neighbourhood (ring or global), initial particle,
//!   move, personal best.
//! - [`schedule`]: blocks, slots and jobs of the synchronous schedule.
//! - `steps`: the asynchronous schedule of SPEC §9.1, each particle on its own
//!   loop of steps with a staleness bound (the synchronous schedule is its
//!   s = 0 with an iteration barrier per agent).
//! - `held`: the particles held ([`Particle`]).
//! - `adopt`: carrying on a dead agent's particles.
//! - `back`: handing particles back to a robot that came back, and taking
//!   them, in the synchronous schedule (SPEC §9.3).
//! - this file: the state machine that ties them together.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;

use protocol::{ParticleBest, ParticleId, ParticleState, ParticleSummary};

mod adopt;
mod back;
mod held;
pub mod params;
pub mod pso;
pub mod schedule;
mod steps;
#[cfg(test)]
mod tests;

use held::Held;
pub use held::Particle;
pub use params::{ParamError, PsoParams, Schedule, Topology};
use pso::{best_ref, initial, personal_best};
pub use pso::{neighbourhood, neighbourhood_size, neighbours, Neighbours};
use schedule::BySlot;
pub use schedule::{block, home, slots_per_phase, Job, JobKind};

/// What the swarm is told.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// The result of the job of `slot` in `iteration`.
    EvaluationDone {
        /// Iteration of the job.
        iteration: u32,
        /// Slot of the job.
        slot: u32,
        /// Its fitness (maximised).
        fitness: f64,
    },
    /// A personal best published by another agent.
    PeerBest(ParticleBest),
    /// Particles of a dead agent to carry on with, each from its last published
    /// state (`None`: it never published one, so it starts from its initial
    /// position). Evaluations the dead agent had in flight are redone here.
    Adopt(Vec<(ParticleId, Option<ParticleState>)>),
    /// Particles handed back to this agent, whose robot came back (SPEC §9.3):
    /// each is re-evaluated once, then carried on.
    TakeBack(Vec<ParticleState>),
    /// Hand these held particles back to robot `to`, which came back, each at
    /// the end of the step it is in (the asynchronous schedule) or of the
    /// iteration under way (the synchronous one).
    Release {
        /// The particles.
        particles: Vec<ParticleId>,
        /// The robot they go back to.
        to: protocol::RobotId,
    },
}

/// Summary of one finished iteration of this agent's particles.
#[derive(Debug, Clone, PartialEq)]
pub struct IterationSummary {
    /// Iteration just finished.
    pub iteration: u32,
    /// Evaluations this swarm has performed so far.
    pub evaluations: u64,
    /// The personal bests of its particles.
    pub particles: Vec<ParticleSummary>,
}

/// What the swarm asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Run this evaluation in its slot.
    StartEvaluation(Job),
    /// Publish this personal best to the ring neighbours.
    PublishBest(ParticleBest),
    /// Publish this particle state for possible adopters.
    PublishState(ParticleState),
    /// An iteration finished.
    IterationDone(IterationSummary),
    /// The last iteration finished: the run is over for this swarm.
    Finished,
    /// Publish this state of a particle handed back to its holder-to-be
    /// (`holder`, which came back): this swarm no longer holds it.
    HandBack(ParticleState),
    /// An adopted particle's last state did not fit this swarm's iteration:
    /// two iterations or more behind it catches up (its iterations up to
    /// `now` evaluated here, moved on the bests still known), ahead it is
    /// carried on as if it had done iteration `now`; either way the run is no
    /// longer the undisturbed one (a fault to report).
    AdoptedStale {
        /// The particle.
        particle: ParticleId,
        /// The iteration its state was the end of.
        iteration: u32,
        /// This swarm's iteration.
        now: u32,
    },
}

/// Why an input was not used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Rejected {
    /// A result for a job that is not pending (a duplicate or from another iteration).
    #[error("no pending evaluation for iteration {iteration} slot {slot}")]
    UnknownJob {
        /// Its iteration.
        iteration: u32,
        /// Its slot.
        slot: u32,
    },
    /// A fitness that is NaN or infinite.
    #[error("non-finite fitness")]
    NotFinite,
    /// An adopted state that does not fit where this swarm is.
    #[error("cannot adopt particle {particle} at iteration {iteration}")]
    Unadoptable {
        /// Its particle.
        particle: ParticleId,
        /// The iteration of its state.
        iteration: u32,
    },
    /// A record of an older ownership epoch than one already seen: its
    /// publisher no longer holds the particle.
    #[error("record of particle {particle} from old ownership epoch {epoch}")]
    OldEpoch {
        /// Its particle.
        particle: ParticleId,
        /// Its epoch.
        epoch: u32,
    },
    /// A best from an iteration already past.
    #[error("best of particle {particle} from past iteration {iteration}")]
    Stale {
        /// Its particle.
        particle: ParticleId,
        /// Its iteration.
        iteration: u32,
    },
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    /// Waiting for the results of these jobs (by slot); `done` of them are in.
    Evaluating { pending: BySlot, done: usize },
    /// Iteration `iteration` is done; waiting for the neighbours' bests.
    WaitingForNeighbours,
    /// All iterations done.
    Finished,
}

/// The particles one agent holds and the PSO that moves them.
#[derive(Debug, Clone)]
pub struct Swarm {
    params: PsoParams,
    seed: u64,
    slots_per_phase: u32,
    particles: Held,
    iteration: u32,
    phase: Phase,
    /// Bests from other agents, by (iteration, particle).
    peer_bests: BTreeMap<(u32, ParticleId), ParticleBest>,
    /// Our own published bests of the last iterations, for adoption.
    own_bests: BTreeMap<(u32, ParticleId), ParticleBest>,
    /// Adopted particles waiting for their neighbours' bests before they can redo
    /// their iteration, with the iteration their state ends.
    orphans: Vec<(Particle, u32)>,
    /// Adopted particles two iterations or more behind, catching up.
    catch_up: Vec<adopt::CatchUp>,
    evaluations: u64,
    /// Peer bests taken that a particle held here needed (each (iteration,
    /// particle) once): the swarm messages of the run, counted the same way by
    /// every driver.
    bests_used: u64,
    /// Whether an agent may die and its particles be adopted: only then are
    /// particle states published and our own bests kept for the adopter.
    adoption: bool,
    /// The synchronous schedule's hand-backs ([`back`]): held particles to
    /// hand back at the end of the iteration under way, and to whom.
    releasing: BTreeMap<ParticleId, protocol::RobotId>,
    /// The synchronous schedule: each particle's ownership epoch as last
    /// seen (0 until a particle is handed back).
    epochs: BTreeMap<ParticleId, u32>,
    /// A swarm of a robot that came back, holding nothing and in no
    /// iteration yet (the synchronous schedule: [`Swarm::come_back`]).
    awaiting: bool,
    /// Particles taken back whose re-evaluation is in the iteration under
    /// way: its report says so.
    taken_back: BTreeSet<ParticleId>,
    /// Particles taken back one iteration behind, to redo with their
    /// re-evaluation first.
    reevaluate_first: BTreeSet<ParticleId>,
    /// The asynchronous schedule's state; `None` in the synchronous one.
    steps: Option<steps::Steps>,
    /// The simulated time, s, as the driver last told it ([`Swarm::set_clock`]):
    /// when records are heard, for the time to live of `topology = "range"`.
    now: f64,
    /// How long a heard record stays in a neighbourhood (`range`), s.
    record_ttl_s: f64,
    /// Moves made, and the sum of their neighbourhoods' sizes (the moving
    /// particle counted).
    moves: u64,
    neighbourhood_sum: u64,
    /// Each held particle's neighbourhood size at its last move.
    last_sizes: BTreeMap<ParticleId, u32>,
}

impl Swarm {
    /// A swarm holding `particles` (ids of the run's population), evaluated in
    /// phases of `slots_per_phase` slots. `params` must have been validated.
    pub fn new(params: PsoParams, seed: u64, particles: Range<u32>, slots_per_phase: u32) -> Swarm {
        let held = particles.len() as u32;
        let particles = Held(particles.map(|id| initial(&params, seed, id)).collect());
        let params_schedule = params.schedule;
        Swarm {
            params,
            seed,
            slots_per_phase: slots_per_phase.max(held),
            particles,
            iteration: 0,
            phase: Phase::WaitingForNeighbours,
            peer_bests: BTreeMap::new(),
            own_bests: BTreeMap::new(),
            orphans: Vec::new(),
            catch_up: Vec::new(),
            evaluations: 0,
            bests_used: 0,
            adoption: true,
            releasing: BTreeMap::new(),
            epochs: BTreeMap::new(),
            awaiting: false,
            taken_back: BTreeSet::new(),
            reevaluate_first: BTreeSet::new(),
            steps: (params_schedule == Schedule::Asynchronous).then(steps::Steps::default),
            now: 0.0,
            record_ttl_s: f64::INFINITY,
            moves: 0,
            neighbourhood_sum: 0,
            last_sizes: BTreeMap::new(),
        }
    }

    /// This swarm with heard records kept for `seconds` of simulated time
    /// (`topology = "range"`; the driver resolves the default, twice the
    /// evaluation span). Without it they never expire.
    pub fn with_record_ttl(mut self, seconds: f64) -> Swarm {
        self.record_ttl_s = seconds;
        self
    }

    /// Tells the swarm the simulated time, s: records it takes from now on
    /// are heard then, and moves drop those heard more than the time to live
    /// before. Only `topology = "range"` reads it.
    pub fn set_clock(&mut self, now_s: f64) {
        self.now = now_s;
    }

    /// Moves made so far and the sum of their neighbourhoods' sizes (the
    /// moving particle counted): the mean neighbourhood size is their ratio
    pub fn neighbourhoods(&self) -> (u64, u64) {
        (self.moves, self.neighbourhood_sum)
    }

    /// Each held particle's neighbourhood size at its last move (the
    /// particle counted); particles not moved yet are not listed.
    pub fn neighbourhood_sizes(&self) -> &BTreeMap<ParticleId, u32> {
        &self.last_sizes
    }

    /// Counts one move of `id` with a neighbourhood of `size`.
    fn count_move(&mut self, id: ParticleId, size: usize) {
        self.moves += 1;
        self.neighbourhood_sum += size as u64;
        self.last_sizes.insert(id, size as u32);
    }

    /// This swarm for a driver where no agent can die (the local driver, the
    /// benchmark functions): it publishes no particle states and keeps none of
    /// its own past bests, which only an adopter uses, and publishes the bests
    /// of only the particles with a ring neighbour held by another agent. None
    /// of these feeds back into the swarm's own moves, so the run is the same,
    /// bit for bit.
    pub fn without_adoption(mut self) -> Swarm {
        self.adoption = false;
        self
    }

    /// The parameters.
    pub fn params(&self) -> &PsoParams {
        &self.params
    }

    /// The particles held, by id.
    pub fn particles(&self) -> impl Iterator<Item = &Particle> {
        self.particles.values()
    }

    /// The iteration under way (or last finished); in the asynchronous
    /// schedule, the lowest step of its particles.
    pub fn iteration(&self) -> u32 {
        match &self.steps {
            Some(steps) => steps.lowest_step(),
            None => self.iteration,
        }
    }

    /// The iteration whose evaluations are under way or next (in the
    /// asynchronous schedule, the lowest step under way): after the last,
    /// Ni + 1 (the final test).
    pub fn iteration_under_way(&self) -> u32 {
        if let Some(steps) = &self.steps {
            return if steps.is_finished() {
                self.params.iterations + 1
            } else {
                steps.lowest_step().max(1)
            };
        }
        match self.phase {
            Phase::Evaluating { .. } => self.iteration.max(1),
            _ => self.iteration + 1,
        }
    }

    /// `staleness[d]`: how many moves used a neighbour's record `d` steps
    /// behind the moving particle (the asynchronous schedule; empty in the
    /// synchronous one, where every record used is of the same iteration).
    pub fn staleness(&self) -> &[u64] {
        self.steps.as_ref().map_or(&[], |s| s.staleness())
    }

    /// Peer bests this swarm took that one of its particles needed, each
    /// (iteration, particle) once: the swarm messages of the run.
    pub fn bests_used(&self) -> u64 {
        self.bests_used
    }

    /// Evaluations whose results this swarm has used.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// Whether the last iteration is done.
    pub fn is_finished(&self) -> bool {
        match &self.steps {
            Some(steps) => self.iteration != 0 && steps.is_finished(),
            None => {
                self.phase == Phase::Finished && self.orphans.is_empty() && self.catch_up.is_empty()
            }
        }
    }

    /// Particles this swarm needs bests of from other agents each iteration.
    pub fn remote_neighbours(&self) -> Vec<ParticleId> {
        let mut out: Vec<ParticleId> = self
            .particles
            .keys()
            .flat_map(|&i| neighbours(&self.params, i))
            .filter(|j| !self.particles.contains_key(j))
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Whether a particle held here has `particle`, held elsewhere, among its
    /// neighbours.
    fn needs(&self, particle: ParticleId) -> bool {
        self.particles
            .keys()
            .any(|&i| neighbours(&self.params, i).any(|j| j == particle))
    }

    /// Whether held particle `id` is a neighbour of a particle held elsewhere.
    fn read_elsewhere(&self, id: ParticleId) -> bool {
        neighbours(&self.params, id).any(|j| !self.particles.contains_key(&j))
    }

    /// Starts iteration 1: the jobs that evaluate the initial positions.
    pub fn start(&mut self) -> Vec<Output> {
        if self.iteration != 0 || self.awaiting {
            return Vec::new();
        }
        self.iteration = 1;
        if self.steps.is_some() {
            return self.steps_start();
        }
        self.begin_evaluations()
    }

    /// Handles one input; returns what to do next, or why the input was dropped.
    pub fn handle(&mut self, input: Input) -> Result<Vec<Output>, Rejected> {
        if self.steps.is_some() {
            return match input {
                Input::EvaluationDone {
                    iteration,
                    slot,
                    fitness,
                } => self.steps_evaluation_done(iteration, slot, fitness),
                Input::PeerBest(best) => self.steps_peer_best(best),
                Input::Adopt(states) => self.steps_adopt(states),
                Input::TakeBack(states) => Ok(self.steps_take_back(states)),
                Input::Release { particles, to } => Ok(self.steps_release(&particles, to)),
            };
        }
        match input {
            Input::EvaluationDone {
                iteration,
                slot,
                fitness,
            } => self.evaluation_done(iteration, slot, fitness),
            Input::PeerBest(best) => self.peer_best(best),
            Input::Adopt(states) => self.adopt(states),
            Input::TakeBack(states) => self.sync_take_back(states),
            Input::Release { particles, to } => Ok(self.sync_release(&particles, to)),
        }
    }

    /// Robot `to` died: the particles this swarm was to hand back to it at the
    /// end of their step or iteration stay here (it never had them). Returns
    /// them.
    pub fn cancel_releases(&mut self, to: protocol::RobotId) -> Vec<ParticleId> {
        if self.steps.is_some() {
            self.steps_cancel_releases(to)
        } else {
            self.sync_cancel_releases(to)
        }
    }

    /// The newest records of the held particles, to publish again for a
    /// robot that came back and knows none of them: in the synchronous
    /// schedule, the bests of the iteration last done and the one before (an
    /// adopter's redo may need those).
    pub fn republish(&mut self) -> Vec<Output> {
        if self.steps.is_some() {
            self.steps_republish()
        } else {
            (self.own_bests.values())
                .filter(|b| self.particles.contains_key(&b.particle))
                .map(|b| Output::PublishBest(b.clone()))
                .collect()
        }
    }

    /// The velocity and position update of SPEC §5 for iteration `it`.
    fn move_particle(&self, p: &mut Particle, nbest: &[f64], it: u32) {
        pso::move_particle(&self.params, self.seed, p, nbest, it);
    }

    fn evaluation_done(
        &mut self,
        iteration: u32,
        slot: u32,
        fitness: f64,
    ) -> Result<Vec<Output>, Rejected> {
        if let Some(done) = self.catch_up_done(iteration, slot, fitness) {
            return done;
        }
        let unknown = Rejected::UnknownJob { iteration, slot };
        if iteration != self.iteration {
            return Err(unknown);
        }
        let Phase::Evaluating { pending, done } = &mut self.phase else {
            return Err(unknown);
        };
        if !fitness.is_finite() {
            return Err(Rejected::NotFinite);
        }
        match pending.get_mut(&slot) {
            Some(job) if job.fitness.is_none() => job.fitness = Some(fitness),
            _ => return Err(unknown),
        }
        *done += 1;
        if *done < pending.len() {
            return Ok(Vec::new());
        }
        Ok(self.finish_iteration())
    }

    fn peer_best(&mut self, best: ParticleBest) -> Result<Vec<Output>, Rejected> {
        // A correct peer is never more than one iteration ahead (it needs our bests
        // to move on). Bests of the iteration before ours are kept too: an adopter
        // needs them to redo that iteration's move for a dead agent's particles.
        // A swarm that came back keeps every best until it knows where it is.
        let stale =
            best.iteration + 1 < self.iteration.max(1) || best.iteration > self.iteration + 1;
        if stale && !self.awaiting {
            return Err(Rejected::Stale {
                particle: best.particle,
                iteration: best.iteration,
            });
        }
        if self.particles.contains_key(&best.particle) {
            // One of ours: our own copy is the truth.
            return Ok(Vec::new());
        }
        // A record of an older owner than one seen (SPEC §9.3) is refused.
        let seen = self.epoch_of(best.particle);
        if best.epoch < seen {
            return Err(Rejected::OldEpoch {
                particle: best.particle,
                epoch: best.epoch,
            });
        }
        if best.epoch > seen {
            self.epochs.insert(best.particle, best.epoch);
        }
        // The first best of a (iteration, particle) is kept, but for one of a
        // newer owner (a robot that came back re-evaluated it); a repeat
        // changes nothing.
        let needed = self.needs(best.particle);
        match self.peer_bests.entry((best.iteration, best.particle)) {
            std::collections::btree_map::Entry::Vacant(slot) => {
                if needed {
                    self.bests_used += 1;
                }
                slot.insert(best);
            }
            std::collections::btree_map::Entry::Occupied(mut slot) => {
                if slot.get().epoch < best.epoch {
                    slot.insert(best);
                }
            }
        }
        Ok(self.retry_orphans())
    }

    /// Applies the results of the iteration in slot order, publishes, and moves on
    /// if the neighbours' bests are already in.
    fn finish_iteration(&mut self) -> Vec<Output> {
        let Phase::Evaluating { pending, .. } =
            std::mem::replace(&mut self.phase, Phase::WaitingForNeighbours)
        else {
            unreachable!("finish_iteration is only called while evaluating");
        };
        for job in pending.values() {
            let f = job
                .fitness
                .expect("an iteration finishes once every result is in");
            let p = self
                .particles
                .get_mut(&job.particle)
                .expect("jobs are only made for held particles");
            personal_best(p, job.kind, f);
            p.evaluations += 1;
            self.evaluations += 1;
        }
        let mut out = Vec::new();
        for p in self.particles.values() {
            // Without adoption a best is only for the neighbours held
            // elsewhere; a particle whose neighbours are all here has none.
            if !self.adoption && !self.read_elsewhere(p.id) {
                continue;
            }
            let best = p.best(self.iteration, self.epoch_of(p.id));
            if self.adoption {
                self.own_bests.insert((self.iteration, p.id), best.clone());
            }
            out.push(Output::PublishBest(best));
        }
        for p in self.particles.values().filter(|_| self.adoption) {
            let mut state = p.state(self.iteration);
            state.epoch = self.epoch_of(p.id);
            out.push(Output::PublishState(state));
        }
        let taken_back = std::mem::take(&mut self.taken_back);
        out.push(Output::IterationDone(IterationSummary {
            iteration: self.iteration,
            evaluations: self.evaluations,
            particles: (self.particles.values())
                .map(|p| ParticleSummary {
                    handed_back: taken_back.contains(&p.id),
                    ..p.summary()
                })
                .collect(),
        }));
        out.extend(self.hand_back_released());
        if self.iteration >= self.params.iterations {
            self.phase = Phase::Finished;
            out.push(Output::Finished);
            return out;
        }
        out.extend(self.try_advance());
        out
    }

    /// The best (position, fitness) among `ids`, local or from peers, for the
    /// iteration just finished; `None` if a peer's best is missing.
    fn best_among(&self, ids: impl IntoIterator<Item = u32>) -> Option<(&[f64], f64)> {
        best_ref(ids, |j| match self.particles.get(&j) {
            Some(p) => Some((p.best_position.as_slice(), p.best_fitness)),
            None => self
                .peer_bests
                .get(&(self.iteration, j))
                .map(|b| (b.position.as_slice(), b.fitness)),
        })
    }

    /// When waiting and every neighbour's best is in: moves every particle and
    /// starts the next iteration.
    fn try_advance(&mut self) -> Vec<Output> {
        if self.phase != Phase::WaitingForNeighbours || self.iteration == 0 {
            return Vec::new();
        }
        let dim = self.params.dim;
        // Every particle's nbest, one after the other (one allocation).
        let mut nbests = Vec::with_capacity(self.particles.len() * dim);
        for &i in self.particles.keys() {
            match self.best_among(neighbours(&self.params, i)) {
                Some((pos, _)) if pos.len() == dim => nbests.extend_from_slice(pos),
                _ => return Vec::new(),
            }
        }
        let next = self.iteration + 1;
        let mut particles = std::mem::take(&mut self.particles);
        for (p, nbest) in particles.values_mut().zip(nbests.chunks_exact(dim)) {
            self.move_particle(p, nbest, next);
        }
        let size = neighbourhood_size(&self.params);
        for &id in particles.keys() {
            self.count_move(id, size);
        }
        self.particles = particles;
        // Keep the bests after the iteration just done: an adopter may need them to
        // redo the next iteration of a dead agent's particles.
        let done = self.iteration;
        self.peer_bests.retain(|(it, _), _| *it >= done);
        self.own_bests.retain(|(it, _), _| *it >= done);
        self.iteration = next;
        self.begin_evaluations()
    }
}
