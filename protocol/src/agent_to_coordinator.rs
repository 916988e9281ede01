//! Messages from robot agents to the coordinator (bookkeeping only).

use serde::{Deserialize, Serialize};

use crate::{ParticleId, RobotId};

/// The personal best of one particle, as reported for bookkeeping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParticleSummary {
    /// Particle id.
    pub particle: ParticleId,
    /// Mean fitness of its personal best.
    pub best_fitness: f64,
    /// Evaluations behind that mean.
    pub best_evaluations: u32,
}

/// What one agent reports after each iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationReport {
    /// Reporting robot.
    pub robot: RobotId,
    /// Iteration just finished (1-based).
    pub iteration: u32,
    /// Evaluations this agent has performed in the run so far.
    pub evaluations: u64,
    /// The personal bests of the particles it holds.
    pub particles: Vec<ParticleSummary>,
}
