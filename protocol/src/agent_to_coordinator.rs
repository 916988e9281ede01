//! Messages from robot agents to the coordinator (bookkeeping only).

use serde::{Deserialize, Serialize};

use crate::ids::{ParticleId, RobotId};

/// The personal best of one particle, as reported for bookkeeping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParticleSummary {
    /// Particle id.
    pub particle: ParticleId,
    /// Mean fitness of its personal best.
    pub best_fitness: f64,
    /// Evaluations behind that mean.
    pub best_evaluations: u32,
    /// Evaluations of this particle so far, by whichever agents held it: the
    /// count its state carries from holder to holder, so an evaluation redone
    /// after a death (or done by a stopped agent after its particles were
    /// adopted) is counted once.
    pub evaluations: u32,
    /// Whether this report ends the re-evaluation of a personal best handed
    /// back to a robot that came back (SPEC §9.3): the coordinator lists the
    /// particles of a rejoin from these.
    pub handed_back: bool,
}

/// What one agent reports after each iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationReport {
    /// Reporting robot.
    pub robot: RobotId,
    /// Iteration just finished (1-based).
    pub iteration: u32,
    /// Evaluations this agent process has performed in the run so far.
    pub evaluations: u64,
    /// The world tick this agent process came into the run at: 0 from the
    /// start; a process that brought its robot back (SPEC §9.3) counts its
    /// evaluations apart from the one before it.
    pub since: u64,
    /// The personal bests of the particles it holds.
    pub particles: Vec<ParticleSummary>,
}

/// What one agent reports at the end of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinalReport {
    /// Reporting robot.
    pub robot: RobotId,
    /// Particle whose personal best won (the same on every agent).
    pub best_particle: ParticleId,
    /// Its mean fitness.
    pub best_fitness: f64,
    /// Evaluations behind it.
    pub best_evaluations: u32,
    /// Its position, the learned controller.
    pub best_weights: Vec<f64>,
    /// This robot's final-test fitness values, in evaluation order.
    pub final_fitness: Vec<f64>,
    /// Particles this agent held at the end (its own and adopted ones).
    pub particles: Vec<ParticleId>,
    /// Evaluations this agent performed.
    pub evaluations: u64,
    /// Peer bests its particles used (each iteration's best of a needed
    /// neighbour once): summed over the agents, the run's swarm messages.
    pub bests_used: u64,
    /// Invalid messages it dropped.
    pub dropped: u64,
    /// How its control ticks kept time, for an agent that drove a body in real
    /// time (`None` in the lockstep with a simulated world).
    pub timing: Option<TickTiming>,
    /// How its schedule went.
    pub schedule: ScheduleStats,
    /// The world tick at which this agent's robot came back into the run (a
    /// rejoin), if it did; and the particles it took back.
    pub rejoined: Option<(u64, Vec<ParticleId>)>,
}

/// How an agent's schedule went: when its learning ended, how much of it the
/// robot stood still, and how stale the records its particles moved on were.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ScheduleStats {
    /// Ticks from the start of the run to the end of this agent's last learning
    /// evaluation.
    pub learning_ticks: u64,
    /// Of those, ticks its robot stood still with nothing to evaluate (waiting
    /// for its neighbours' records or for its slot).
    pub idle_ticks: u64,
    /// Of those, ticks its robot paused before an evaluation (`pause_s`).
    pub pause_ticks: u64,
    /// `staleness[d]`: how many of its moves used a neighbour's record `d`
    /// steps behind the moving particle (SPEC §9.1; always 0 in the
    /// synchronous schedule).
    pub staleness: Vec<u64>,
    /// Moves of its particles, and the sum of their neighbourhoods' sizes
    /// (the moving particle counted): the mean neighbourhood size is their
    /// ratio.
    pub moves: u64,
    /// See `moves`.
    pub neighbourhood_sum: u64,
    /// Other robots' personal-best records that came its way (in simulation:
    /// that the world counted for it), and of those the ones its radio heard
    /// (all of them unless `pso.topology = "range"`).
    pub records_counted: u64,
    /// See `records_counted`.
    pub records_heard: u64,
}

/// How an agent's control ticks kept time on the wall clock, and how its body
/// answered.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TickTiming {
    /// The control period, s.
    pub period_s: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Mean lateness of a tick's start after its deadline, s.
    pub mean_late_s: f64,
    /// Largest lateness, s.
    pub max_late_s: f64,
    /// Ticks that started more than one period late.
    pub over_period: u64,
    /// Deadlines skipped because an earlier tick ran past them (the time base
    /// is kept; nothing is skipped silently).
    pub skipped: u64,
    /// Ticks whose body read or drive failed (the previous readings were used
    /// once).
    pub bus_errors: u64,
    /// Ticks of the recovery phases before the evaluations.
    pub recovery_ticks: u64,
}

/// What one agent knows of the run's bookkeeping, served on its history
/// queryable so that a coordinator attaching to a run in progress catches up:
/// every iteration report it sent or heard (so those of agents that died since
/// are kept too) and its own final report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct History {
    /// Reporting robot.
    pub robot: RobotId,
    /// Iteration reports of every agent, in the order this one had them.
    pub reports: Vec<IterationReport>,
    /// Its final report, once the run is over for it.
    pub final_report: Option<FinalReport>,
    /// The times the world was gone while this agent was learning.
    pub outages: Vec<Outage>,
}

/// A time the world was gone, as one agent saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outage {
    /// The agent's iteration under way when the world went.
    pub iteration: u32,
    /// Seconds until it was back.
    pub seconds: f64,
}
