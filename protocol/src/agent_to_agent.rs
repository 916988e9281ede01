//! Messages between robot agents: personal bests for ring neighbours and full particle
//! states for adoption after a fault.

use serde::{Deserialize, Serialize};

use crate::{ParticleId, RobotId};

/// The personal best of one particle after an iteration (its step, in the
/// asynchronous schedule), sent to the agents holding its ring neighbours: a
/// record of SPEC §9.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParticleBest {
    /// Iteration (step) after which this is the personal best (1-based).
    pub iteration: u32,
    /// The agent that published it.
    pub from: RobotId,
    /// Its number among that agent's records in the asynchronous schedule
    /// (1, 2, …; 0 in the synchronous schedule).
    pub seq: u32,
    /// Particle the best belongs to.
    pub particle: ParticleId,
    /// Position of the personal best.
    pub position: Vec<f64>,
    /// Mean fitness of all its evaluations (maximised).
    pub fitness: f64,
    /// Number of evaluations behind that mean.
    pub evaluations: u32,
}

/// Everything needed to carry on with a particle elsewhere: published after every
/// iteration so that another agent can adopt it if its holder dies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParticleState {
    /// Iteration this state is the end of (1-based).
    pub iteration: u32,
    /// Particle id.
    pub particle: ParticleId,
    /// Current position.
    pub position: Vec<f64>,
    /// Current velocity.
    pub velocity: Vec<f64>,
    /// Personal best position.
    pub best_position: Vec<f64>,
    /// Mean fitness of the personal best.
    pub best_fitness: f64,
    /// Evaluations behind that mean.
    pub best_evaluations: u32,
}
