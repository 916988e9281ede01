//! [`Swarm`]: the noise-resistant PSO with a ring topology of SPEC §5, for the
//! particles one agent holds, as a sans-IO state machine.
//!
//! The swarm is fed [`Input`]s (evaluation results, neighbours' personal bests) and
//! answers with [`Output`]s (evaluations to start, bests and states to publish,
//! iteration summaries). It never does I/O and never reads a clock; its randomness
//! is named by (seed, particle, iteration), so how the particles are split among
//! agents does not change the algorithm.
//!
//! Evaluation schedule (ARCHITECTURE.md): an iteration has `(Nre + 1)` phases of
//! `slots_per_phase` slots; the particle with local index j is evaluated in slot
//! `phase · slots_per_phase + j`. In iteration 1 phase 0 evaluates the initial
//! positions and the later phases re-evaluate the personal bests; in later
//! iterations the first `Nre` phases re-evaluate the personal bests and the last
//! evaluates the new positions. Results are applied in slot order once all are in.

use std::collections::BTreeMap;
use std::ops::Range;

use protocol::seed::{self, Stream};
use protocol::{ParticleBest, ParticleId, ParticleState, ParticleSummary};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The parameters of the optimiser (SPEC §5 table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PsoParams {
    /// Population Np.
    pub population: u32,
    /// Iterations Ni.
    pub iterations: u32,
    /// Re-evaluations of each personal best per iteration, Nre.
    pub reevals: u32,
    /// Dimension D.
    pub dim: usize,
    /// Inertia w.
    pub inertia: f64,
    /// Personal weight wp.
    pub personal_weight: f64,
    /// Neighbourhood weight wn.
    pub neighbour_weight: f64,
    /// Velocity clamp vmax.
    pub vmax: f64,
    /// Lower end of the initial position range.
    pub init_lo: f64,
    /// Upper end of the initial position range.
    pub init_hi: f64,
}

impl Default for PsoParams {
    fn default() -> Self {
        PsoParams::obstacle_avoidance()
    }
}

/// A parameter that the optimiser cannot run with, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid PSO parameter: `{field}` {problem}")]
pub struct ParamError {
    /// The field at fault.
    pub field: &'static str,
    /// What is wrong with it.
    pub problem: String,
}

impl PsoParams {
    /// The obstacle-avoidance column of SPEC §5.
    pub fn obstacle_avoidance() -> PsoParams {
        PsoParams {
            population: 100,
            iterations: 50,
            reevals: 1,
            dim: crate::WEIGHTS,
            inertia: 0.8,
            personal_weight: 2.0,
            neighbour_weight: 2.0,
            vmax: 20.0,
            init_lo: -20.0,
            init_hi: 20.0,
        }
    }

    /// The benchmark-function column of SPEC §5.
    pub fn benchmark() -> PsoParams {
        PsoParams {
            population: 100,
            iterations: 500,
            reevals: 0,
            dim: 24,
            inertia: 0.6,
            personal_weight: 2.0,
            neighbour_weight: 2.0,
            vmax: 5.12,
            init_lo: -5.12,
            init_hi: 5.12,
        }
    }

    /// Checks every value once.
    pub fn validate(&self) -> Result<(), ParamError> {
        let err = |field, problem: String| Err(ParamError { field, problem });
        if self.population == 0 {
            return err("population", "must be at least 1".into());
        }
        if self.iterations == 0 {
            return err("iterations", "must be at least 1".into());
        }
        if self.dim == 0 {
            return err("dim", "must be at least 1".into());
        }
        for (field, v) in [
            ("inertia", self.inertia),
            ("personal_weight", self.personal_weight),
            ("neighbour_weight", self.neighbour_weight),
            ("init_lo", self.init_lo),
            ("init_hi", self.init_hi),
        ] {
            if !v.is_finite() {
                return err(field, format!("must be a finite number, got {v}"));
            }
        }
        if !(self.vmax.is_finite() && self.vmax > 0.0) {
            return err(
                "vmax",
                format!("must be a positive number, got {}", self.vmax),
            );
        }
        if self.init_lo >= self.init_hi {
            return err(
                "init_lo",
                format!(
                    "must be below init_hi ({} ≥ {})",
                    self.init_lo, self.init_hi
                ),
            );
        }
        Ok(())
    }

    /// Evaluations in a whole run: Np · Ni · (Nre + 1).
    pub fn evaluations(&self) -> u64 {
        self.population as u64 * self.iterations as u64 * (self.reevals as u64 + 1)
    }
}

/// Particles held by agent `agent` of `agents`: the contiguous block
/// [a·k, min((a+1)·k, Np)) with k = ⌈Np / agents⌉ (may be empty).
pub fn block(population: u32, agents: u32, agent: u32) -> Range<u32> {
    let k = slots_per_phase(population, agents);
    let lo = (agent * k).min(population);
    let hi = ((agent + 1) * k).min(population);
    lo..hi
}

/// k = ⌈Np / agents⌉: slots in one phase of an iteration.
pub fn slots_per_phase(population: u32, agents: u32) -> u32 {
    population.div_ceil(agents.max(1))
}

/// The best personal best among `ids` (the first of equal ones), or `None` if
/// `lookup` does not know one of them yet.
fn best_of<'a>(
    ids: [u32; 3],
    lookup: impl FnMut(u32) -> Option<(&'a [f64], f64)>,
) -> Option<(Vec<f64>, f64)> {
    best_ref(ids, lookup).map(|(p, f)| (p.to_vec(), f))
}

/// [`best_of`], borrowed.
fn best_ref<'a>(
    ids: [u32; 3],
    mut lookup: impl FnMut(u32) -> Option<(&'a [f64], f64)>,
) -> Option<(&'a [f64], f64)> {
    let mut best: Option<(&[f64], f64)> = None;
    for j in ids {
        let (pos, fit) = lookup(j)?;
        if best.is_none_or(|(_, f)| fit > f) {
            best = Some((pos, fit));
        }
    }
    best
}

/// What the evaluation of `phase` (0..=Nre) of iteration `it` is of: in
/// iteration 1 the position first, then its re-evaluations; later the personal
/// best's re-evaluations first and the new position last.
fn job_kind(it: u32, phase: u32, reevals: u32) -> JobKind {
    match (it, phase) {
        (1, 0) => JobKind::Position,
        (1, _) => JobKind::PersonalBest,
        (_, ph) if ph < reevals => JobKind::PersonalBest,
        _ => JobKind::Position,
    }
}

/// The ring neighbourhood of particle i: {i−1, i, i+1} mod Np, in that order.
pub fn neighbourhood(population: u32, i: u32) -> [u32; 3] {
    [(i + population - 1) % population, i, (i + 1) % population]
}

/// One particle: position, velocity and personal best.
#[derive(Debug, Clone, PartialEq)]
pub struct Particle {
    /// Id (ring index).
    pub id: ParticleId,
    /// Current position x.
    pub position: Vec<f64>,
    /// Current velocity v.
    pub velocity: Vec<f64>,
    /// Personal best position.
    pub best_position: Vec<f64>,
    /// Mean fitness of all evaluations of the personal best.
    pub best_fitness: f64,
    /// Number of those evaluations.
    pub best_evaluations: u32,
}

/// What an evaluation is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum JobKind {
    /// The particle's current position, evaluated once.
    Position,
    /// A re-evaluation of the particle's personal best.
    PersonalBest,
}

/// One evaluation to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// Iteration (1-based).
    pub iteration: u32,
    /// Slot of the iteration in which it runs.
    pub slot: u32,
    /// Particle it belongs to.
    pub particle: ParticleId,
    /// What is evaluated.
    pub kind: JobKind,
    /// The weights (position) to evaluate.
    pub weights: Vec<f64>,
}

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
    /// An adopted particle's last state did not fit this swarm's iteration: it
    /// was carried on from that state as if it had done iteration `now`, so the
    /// run is no longer the undisturbed one (a fault to report).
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
    /// A best from an iteration already past.
    #[error("best of particle {particle} from past iteration {iteration}")]
    Stale {
        /// Its particle.
        particle: ParticleId,
        /// Its iteration.
        iteration: u32,
    },
}

/// A job of the iteration under way as the swarm keeps it (its weights went
/// out with the job), with its result once in.
#[derive(Debug, Clone, PartialEq)]
struct Pending {
    slot: u32,
    particle: ParticleId,
    kind: JobKind,
    fitness: Option<f64>,
}

impl Pending {
    fn of(job: &Job) -> Pending {
        Pending {
            slot: job.slot,
            particle: job.particle,
            kind: job.kind,
            fitness: None,
        }
    }
}

/// The jobs of the iteration under way, in slot order. Slots are only ever
/// added above the highest one (a phase's slots in order, then an adopter's
/// extra ones after them), so a vector searched by slot serves where a map
/// would cost an allocation per job.
#[derive(Debug, Clone, PartialEq, Default)]
struct BySlot(Vec<Pending>);

impl BySlot {
    /// Adds `job`, whose slot must be above every slot held.
    fn push(&mut self, job: Pending) {
        debug_assert!(self.last_slot().is_none_or(|last| job.slot > last));
        self.0.push(job);
    }

    fn get_mut(&mut self, slot: &u32) -> Option<&mut Pending> {
        let i = self.0.binary_search_by_key(slot, |p| p.slot).ok()?;
        Some(&mut self.0[i])
    }

    fn last_slot(&self) -> Option<u32> {
        self.0.last().map(|p| p.slot)
    }

    fn values(&self) -> impl Iterator<Item = &Pending> {
        self.0.iter()
    }

    fn len(&self) -> usize {
        self.0.len()
    }

    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// The particles a swarm holds, in id order. Its own block is contiguous, so a
/// particle is found at `id − first id` without a search; an adopted one is
/// found by binary search.
#[derive(Debug, Clone, PartialEq, Default)]
struct Held(Vec<Particle>);

impl Held {
    fn index(&self, id: ParticleId) -> Result<usize, usize> {
        let first = self.0.first().map_or(0, |p| p.id);
        let guess = id.wrapping_sub(first) as usize;
        match self.0.get(guess) {
            Some(p) if p.id == id => Ok(guess),
            _ => self.0.binary_search_by_key(&id, |p| p.id),
        }
    }

    fn get(&self, id: &ParticleId) -> Option<&Particle> {
        self.index(*id).ok().map(|i| &self.0[i])
    }

    fn get_mut(&mut self, id: &ParticleId) -> Option<&mut Particle> {
        self.index(*id).ok().map(|i| &mut self.0[i])
    }

    fn contains_key(&self, id: &ParticleId) -> bool {
        self.index(*id).is_ok()
    }

    /// Adds `p`, replacing the particle held under its id.
    fn insert(&mut self, p: Particle) {
        match self.index(p.id) {
            Ok(i) => self.0[i] = p,
            Err(i) => self.0.insert(i, p),
        }
    }

    fn keys(&self) -> impl Iterator<Item = &ParticleId> {
        self.0.iter().map(|p| &p.id)
    }

    fn values(&self) -> std::slice::Iter<'_, Particle> {
        self.0.iter()
    }

    fn values_mut(&mut self) -> std::slice::IterMut<'_, Particle> {
        self.0.iter_mut()
    }

    fn len(&self) -> usize {
        self.0.len()
    }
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
    evaluations: u64,
    /// Peer bests taken that a particle held here needed (each (iteration,
    /// particle) once): the swarm messages of the run, counted the same way by
    /// every driver.
    bests_used: u64,
    /// Whether an agent may die and its particles be adopted: only then are
    /// particle states published and our own bests kept for the adopter.
    adoption: bool,
}

impl Swarm {
    /// A swarm holding `particles` (ids of the run's population), evaluated in
    /// phases of `slots_per_phase` slots. `params` must have been validated.
    pub fn new(params: PsoParams, seed: u64, particles: Range<u32>, slots_per_phase: u32) -> Swarm {
        let held = particles.len() as u32;
        let particles = Held(
            particles
                .map(|id| Self::initial(&params, seed, id))
                .collect(),
        );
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
            evaluations: 0,
            bests_used: 0,
            adoption: true,
        }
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

    fn initial(params: &PsoParams, seed: u64, id: ParticleId) -> Particle {
        let mut rng = seed::rng(seed, Stream::ParticleInit, &[id as u64]);
        let position: Vec<f64> = (0..params.dim)
            .map(|_| rng.random_range(params.init_lo..params.init_hi))
            .collect();
        let velocity = (0..params.dim)
            .map(|_| rng.random_range(-params.vmax..params.vmax))
            .collect();
        Particle {
            id,
            best_position: position.clone(),
            position,
            velocity,
            best_fitness: f64::NEG_INFINITY,
            best_evaluations: 0,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &PsoParams {
        &self.params
    }

    /// The particles held, by id.
    pub fn particles(&self) -> impl Iterator<Item = &Particle> {
        self.particles.values()
    }

    /// The iteration under way (or last finished).
    pub fn iteration(&self) -> u32 {
        self.iteration
    }

    /// The iteration whose evaluations are under way or next: after the last,
    /// Ni + 1 (the final test).
    pub fn iteration_under_way(&self) -> u32 {
        match self.phase {
            Phase::Evaluating { .. } => self.iteration.max(1),
            _ => self.iteration + 1,
        }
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
        self.phase == Phase::Finished && self.orphans.is_empty()
    }

    /// Particles this swarm needs bests of from other agents each iteration.
    pub fn remote_neighbours(&self) -> Vec<ParticleId> {
        let mut out: Vec<ParticleId> = self
            .particles
            .keys()
            .flat_map(|&i| neighbourhood(self.params.population, i))
            .filter(|j| !self.particles.contains_key(j))
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Starts iteration 1: the jobs that evaluate the initial positions.
    pub fn start(&mut self) -> Vec<Output> {
        if self.iteration != 0 {
            return Vec::new();
        }
        self.iteration = 1;
        self.begin_evaluations()
    }

    /// Handles one input; returns what to do next, or why the input was dropped.
    pub fn handle(&mut self, input: Input) -> Result<Vec<Output>, Rejected> {
        match input {
            Input::EvaluationDone {
                iteration,
                slot,
                fitness,
            } => self.evaluation_done(iteration, slot, fitness),
            Input::PeerBest(best) => self.peer_best(best),
            Input::Adopt(states) => self.adopt(states),
        }
    }

    /// The personal best of any particle after `iteration`, own or a peer's, if known.
    fn best_at(&self, iteration: u32, j: ParticleId) -> Option<(&[f64], f64)> {
        if let Some(b) = self.peer_bests.get(&(iteration, j)) {
            return Some((b.position.as_slice(), b.fitness));
        }
        self.own_bests
            .get(&(iteration, j))
            .map(|b| (b.position.as_slice(), b.fitness))
    }

    fn adopt(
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
                Some(s) => (
                    Particle {
                        id,
                        position: s.position,
                        velocity: s.velocity,
                        best_position: s.best_position,
                        best_fitness: s.best_fitness,
                        best_evaluations: s.best_evaluations,
                    },
                    s.iteration,
                ),
                None => (Self::initial(&self.params, self.seed, id), 0),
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
                }
                // It has done iteration k (or is carried on as if it had).
                self.particles.insert(particle);
            }
        }
        self.orphans.extend(redo);
        out.extend(self.retry_orphans());
        Ok(out)
    }

    /// Redoes iteration k for the adopted particles whose neighbours' bests after
    /// k − 1 are all known: moves them as their old holder would have (same random
    /// stream, same nbest) and queues their evaluations. The others wait for those
    /// bests (their holders may still be redoing an earlier adoption).
    fn retry_orphans(&mut self) -> Vec<Output> {
        if self.orphans.is_empty() {
            return self.try_advance();
        }
        let n = self.params.population;
        let k = self.iteration.max(1);
        let mut ready = Vec::new();
        let mut waiting = Vec::new();
        for (p, done) in std::mem::take(&mut self.orphans) {
            if done == 0 {
                ready.push(p);
                continue;
            }
            let best = best_of(neighbourhood(n, p.id), |j| {
                if j == p.id {
                    Some((p.best_position.as_slice(), p.best_fitness))
                } else {
                    self.best_at(done, j)
                }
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
        let first_extra = pending.last_slot().map_or(base, |s| (s + 1).max(base));
        let mut out = Vec::new();
        for (m, p) in ready.into_iter().enumerate() {
            for phase in 0..=self.params.reevals {
                let slot = first_extra + (m as u32) * (self.params.reevals + 1) + phase;
                let job = self.job(&p, k, phase, slot);
                pending.push(Pending::of(&job));
                out.push(Output::StartEvaluation(job));
            }
            self.particles.insert(p);
        }
        self.iteration = k;
        self.phase = Phase::Evaluating { pending, done };
        out
    }

    /// The job of evaluation `phase` (0..=Nre) of iteration `it` for particle
    /// `p`, in slot `slot`.
    fn job(&self, p: &Particle, it: u32, phase: u32, slot: u32) -> Job {
        let kind = job_kind(it, phase, self.params.reevals);
        let weights = match kind {
            JobKind::Position => p.position.clone(),
            JobKind::PersonalBest => p.best_position.clone(),
        };
        Job {
            iteration: it,
            slot,
            particle: p.id,
            kind,
            weights,
        }
    }

    /// The velocity and position update of SPEC §5 for iteration `it`.
    fn move_particle(&self, p: &mut Particle, nbest: &[f64], it: u32) {
        let pr = &self.params;
        let ids = [p.id as u64, it as u64];
        seed::unit_pairs(
            self.seed,
            Stream::ParticleMove,
            &ids,
            pr.dim,
            |d, r1, r2| {
                let v = pr.inertia * p.velocity[d]
                    + pr.personal_weight * r1 * (p.best_position[d] - p.position[d])
                    + pr.neighbour_weight * r2 * (nbest[d] - p.position[d]);
                p.velocity[d] = v.clamp(-pr.vmax, pr.vmax);
                p.position[d] += p.velocity[d];
            },
        );
    }

    fn evaluation_done(
        &mut self,
        iteration: u32,
        slot: u32,
        fitness: f64,
    ) -> Result<Vec<Output>, Rejected> {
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
        if best.iteration + 1 < self.iteration.max(1) || best.iteration > self.iteration + 1 {
            return Err(Rejected::Stale {
                particle: best.particle,
                iteration: best.iteration,
            });
        }
        if self.particles.contains_key(&best.particle) {
            // One of ours: our own copy is the truth.
            return Ok(Vec::new());
        }
        // The first best of a (iteration, particle) is kept; a repeat changes nothing.
        let n = self.params.population;
        let needed = self
            .particles
            .keys()
            .any(|i| neighbourhood(n, *i).contains(&best.particle));
        if let std::collections::btree_map::Entry::Vacant(slot) =
            self.peer_bests.entry((best.iteration, best.particle))
        {
            if needed {
                self.bests_used += 1;
            }
            slot.insert(best);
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
            match job.kind {
                JobKind::PersonalBest => {
                    // Running mean of all evaluations of this personal best (SPEC §5).
                    p.best_evaluations += 1;
                    p.best_fitness += (f - p.best_fitness) / p.best_evaluations as f64;
                }
                JobKind::Position => {
                    if p.best_evaluations == 0 || f > p.best_fitness {
                        p.best_position.clone_from(&p.position);
                        p.best_fitness = f;
                        p.best_evaluations = 1;
                    }
                }
            }
            self.evaluations += 1;
        }
        let mut out = Vec::new();
        let n = self.params.population;
        for p in self.particles.values() {
            // Without adoption a best is only for the ring neighbours held
            // elsewhere; a particle whose neighbours are all here has none.
            let read_elsewhere = || {
                neighbourhood(n, p.id)
                    .iter()
                    .any(|j| !self.particles.contains_key(j))
            };
            if !self.adoption && !read_elsewhere() {
                continue;
            }
            let best = ParticleBest {
                iteration: self.iteration,
                particle: p.id,
                position: p.best_position.clone(),
                fitness: p.best_fitness,
                evaluations: p.best_evaluations,
            };
            if self.adoption {
                self.own_bests.insert((self.iteration, p.id), best.clone());
            }
            out.push(Output::PublishBest(best));
        }
        for p in self.particles.values().filter(|_| self.adoption) {
            out.push(Output::PublishState(ParticleState {
                iteration: self.iteration,
                particle: p.id,
                position: p.position.clone(),
                velocity: p.velocity.clone(),
                best_position: p.best_position.clone(),
                best_fitness: p.best_fitness,
                best_evaluations: p.best_evaluations,
            }));
        }
        out.push(Output::IterationDone(IterationSummary {
            iteration: self.iteration,
            evaluations: self.evaluations,
            particles: self
                .particles
                .values()
                .map(|p| ParticleSummary {
                    particle: p.id,
                    best_fitness: p.best_fitness,
                    best_evaluations: p.best_evaluations,
                })
                .collect(),
        }));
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
    fn best_among(&self, ids: [u32; 3]) -> Option<(&[f64], f64)> {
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
        let n = self.params.population;
        let dim = self.params.dim;
        // Every particle's nbest, one after the other (one allocation).
        let mut nbests = Vec::with_capacity(self.particles.len() * dim);
        for &i in self.particles.keys() {
            match self.best_among(neighbourhood(n, i)) {
                Some((pos, _)) if pos.len() == dim => nbests.extend_from_slice(pos),
                _ => return Vec::new(),
            }
        }
        let next = self.iteration + 1;
        let mut particles = std::mem::take(&mut self.particles);
        for (p, nbest) in particles.values_mut().zip(nbests.chunks_exact(dim)) {
            self.move_particle(p, nbest, next);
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

    /// Lays out the jobs of the current iteration and asks for them.
    fn begin_evaluations(&mut self) -> Vec<Output> {
        // After an adoption an agent may hold more particles than a phase has slots.
        let k = self.slots_per_phase.max(self.particles.len() as u32);
        let nre = self.params.reevals;
        let it = self.iteration;
        let mut pending = BySlot::default();
        let mut out = Vec::with_capacity(self.particles.len() * (nre as usize + 1));
        // Phase by phase, particle by particle: slot order (phase · k + j, j < k).
        for phase in 0..=nre {
            for (j, p) in self.particles.values().enumerate() {
                let job = self.job(p, it, phase, phase * k + j as u32);
                pending.push(Pending::of(&job));
                out.push(Output::StartEvaluation(job));
            }
        }
        let empty = pending.is_empty();
        self.phase = Phase::Evaluating { pending, done: 0 };
        if empty {
            // An agent holding no particle (more robots than particles) has nothing
            // to evaluate: its iterations end at once.
            return self.finish_iteration();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
                    if kill.is_some_and(|(ka, it, done)| ka == a && it == j.iteration && n == done)
                    {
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
                particle: id,
                position: p.position.clone(),
                velocity: p.velocity.clone(),
                best_position: p.best_position.clone(),
                best_fitness: 0.5,
                best_evaluations: 2,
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
}
