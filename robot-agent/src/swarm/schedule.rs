//! The synchronous evaluation schedule (ARCHITECTURE.md): which particles an
//! agent holds ([`block`]), the slots of an iteration ([`slots_per_phase`]), what
//! each evaluation is of ([`JobKind`]), the jobs of the iteration under way
//! (`BySlot`), and how a swarm lays them out.
//!
//! An iteration has `(Nre + 1)` phases of `slots_per_phase` slots; the particle
//! with local index j is evaluated in slot `phase · slots_per_phase + j`. In
//! iteration 1 phase 0 evaluates the initial positions and the later phases
//! re-evaluate the personal bests; in later iterations the first `Nre` phases
//! re-evaluate the personal bests and the last evaluates the new positions.

use std::ops::Range;

use protocol::ParticleId;
use serde::{Deserialize, Serialize};

use super::held::Particle;
use super::{Output, Phase, Swarm};

/// Particles held by agent `agent` of `agents`: the contiguous block
/// [a·k, min((a+1)·k, Np)) with k = ⌈Np / agents⌉ (may be empty).
pub fn block(population: u32, agents: u32, agent: u32) -> Range<u32> {
    let k = slots_per_phase(population, agents);
    let lo = (agent * k).min(population);
    let hi = ((agent + 1) * k).min(population);
    lo..hi
}

/// The particles robot `robot` holds when every robot of a run that starts
/// with `robots` and may grow to `max_robots` is in it (SPEC §9.3): a robot
/// of the start holds its [`block`] but for the particles the robots that may
/// join take; a robot that joins (id `robots..max_robots`) takes ⌊Np /
/// max_robots⌋, one at a time from the end of the largest block left (the
/// lowest robot on a tie), the first joiner first. The particles are handed
/// to it when it joins, and back to it when it comes back: a fixed rule of
/// (Np, robots, max_robots), so every agent agrees on it whatever it heard.
/// With `max_robots == robots` it is the block.
pub fn home(population: u32, robots: u32, max_robots: u32, robot: u32) -> Vec<u32> {
    let mut blocks: Vec<Vec<u32>> = (0..robots)
        .map(|r| block(population, robots, r).collect())
        .collect();
    let share = population / max_robots.max(1);
    let mut joined: Vec<Vec<u32>> = Vec::new();
    for _ in robots..max_robots {
        let mut mine = Vec::new();
        for _ in 0..share {
            let largest = (0..blocks.len())
                .max_by_key(|r| (blocks[*r].len(), std::cmp::Reverse(*r)))
                .filter(|r| !blocks[*r].is_empty());
            if let Some(r) = largest {
                mine.extend(blocks[r].pop());
            }
        }
        mine.sort_unstable();
        joined.push(mine);
    }
    match robot.checked_sub(robots) {
        None => blocks.get(robot as usize).cloned().unwrap_or_default(),
        Some(j) => joined.get(j as usize).cloned().unwrap_or_default(),
    }
}

/// k = ⌈Np / agents⌉: slots in one phase of an iteration.
pub fn slots_per_phase(population: u32, agents: u32) -> u32 {
    population.div_ceil(agents.max(1))
}

/// What the evaluation of `phase` (0..=Nre) of iteration `it` is of: in
/// iteration 1 the position first, then its re-evaluations; later the personal
/// best's re-evaluations first and the new position last.
pub(super) fn job_kind(it: u32, phase: u32, reevals: u32) -> JobKind {
    match (it, phase) {
        (1, 0) => JobKind::Position,
        (1, _) => JobKind::PersonalBest,
        (_, ph) if ph < reevals => JobKind::PersonalBest,
        _ => JobKind::Position,
    }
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

/// A job of the iteration under way as the swarm keeps it (its weights went
/// out with the job), with its result once in.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Pending {
    pub(super) slot: u32,
    pub(super) particle: ParticleId,
    pub(super) kind: JobKind,
    pub(super) fitness: Option<f64>,
}

impl Pending {
    pub(super) fn of(job: &Job) -> Pending {
        Pending {
            slot: job.slot,
            particle: job.particle,
            kind: job.kind,
            fitness: None,
        }
    }
}

/// The jobs of the iteration under way, in slot order. Slots are almost
/// always added above the highest one (a phase's slots in order, then an
/// adopter's extra ones after them; a particle taken back has its own, far
/// above: [`super::back::REEVALUATION_SLOT`]), so a vector searched by slot
/// serves where a map would cost an allocation per job.
#[derive(Debug, Clone, PartialEq, Default)]
pub(super) struct BySlot(Vec<Pending>);

impl BySlot {
    /// Adds `job`, whose slot must not be held yet.
    pub(super) fn push(&mut self, job: Pending) {
        if self.last_slot().is_none_or(|last| job.slot > last) {
            self.0.push(job);
            return;
        }
        let i = self.0.partition_point(|p| p.slot < job.slot);
        debug_assert!(self.0.get(i).is_none_or(|p| p.slot != job.slot));
        self.0.insert(i, job);
    }

    pub(super) fn get_mut(&mut self, slot: &u32) -> Option<&mut Pending> {
        let i = self.0.binary_search_by_key(slot, |p| p.slot).ok()?;
        Some(&mut self.0[i])
    }

    pub(super) fn last_slot(&self) -> Option<u32> {
        self.0.last().map(|p| p.slot)
    }

    /// The highest slot held below `limit`.
    pub(super) fn last_slot_below(&self, limit: u32) -> Option<u32> {
        self.0.iter().rev().map(|p| p.slot).find(|s| *s < limit)
    }

    pub(super) fn values(&self) -> impl Iterator<Item = &Pending> {
        self.0.iter()
    }

    pub(super) fn len(&self) -> usize {
        self.0.len()
    }

    pub(super) fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl Swarm {
    /// The job of evaluation `phase` (0..=Nre) of iteration `it` for particle
    /// `p`, in slot `slot`.
    pub(super) fn job(&self, p: &Particle, it: u32, phase: u32, slot: u32) -> Job {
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

    /// Lays out the jobs of the current iteration and asks for them.
    pub(super) fn begin_evaluations(&mut self) -> Vec<Output> {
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
