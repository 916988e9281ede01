//! What the coordinator hands out: the experiment contract, and the word that
//! the results are collected.

use serde::{Deserialize, Serialize};

use crate::ids::RobotId;

/// The experiment of a run, served on `swarm/<run>/config` by the coordinator
/// (and, once they have it, by every agent).
///
/// The fields every process needs are typed here and computed once by the
/// coordinator: the seed, the robot count, the validation [`Limits`] and the
/// schedule's tick counts. The rest comes as one section per crate, each the TOML
/// of a type that crate owns and parses itself (with unknown fields refused), so
/// that no crate decodes another crate's configuration:
/// - [`Experiment::world`]: `sim_world::WorldConfig` (arena, robot model, physics);
/// - [`Experiment::agent`]: `robot_agent::LearningConfig` (optimiser, fitness,
///   top wheel speed);
/// - [`Experiment::coordinator`]: the coordinator's run description, for a
///   coordinator that attaches to the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Experiment {
    /// Run name: the key prefix `swarm/<run>/`.
    pub run: String,
    /// Run seed: every random stream derives from it.
    pub seed: u64,
    /// Robots (and agents) of the run's start, ids `0..robots`; robots with
    /// ids from here up to [`Limits::robots`] may join it while it runs.
    pub robots: RobotId,
    /// What every message of the run must respect.
    pub limits: Limits,
    /// Control ticks of one learning evaluation.
    pub eval_ticks: u64,
    /// Final-test evaluations of the best controller.
    pub final_evaluations: u32,
    /// Control ticks of one final-test evaluation.
    pub final_ticks: u64,
    /// The world's section (TOML), parsed by `sim-world`.
    pub world: String,
    /// The agents' section (TOML), parsed by `robot-agent`.
    pub agent: String,
    /// The coordinator's section (TOML), parsed by `coordinator`.
    pub coordinator: String,
    /// The radio's range, m, when neighbours are those in radio range
    /// (`pso.topology = "range"`, SPEC §9.2): the world, which knows where the
    /// robots are, tells each robot whom it hears. `None`: no radio.
    pub radio_range_m: Option<f64>,
}

/// The coordinator has the final reports of these robots (and written the
/// results): a finished agent that is listed may leave.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Collected {
    /// Robots whose final report the coordinator holds.
    pub robots: Vec<RobotId>,
}

/// A request to robot `robot`'s agent to leave the run as a planned leave (as
/// SIGTERM does): sent by `coordinator leave` on `swarm/<run>/robot/<id>/leave`,
/// answered by the robot's leaving notice. An agent that has left, or is
/// leaving, ignores it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeaveRequest {
    /// The robot asked to leave.
    pub robot: RobotId,
}

/// The limits of one run that every message must respect. The coordinator
/// computes them once and hands them out in the [`Experiment`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Number of robots the run may hold: robot ids are below it (those of
    /// its start, [`Experiment::robots`], and those that may join it).
    pub robots: u16,
    /// Population: particle ids are below it.
    pub population: u32,
    /// Dimension of positions and velocities.
    pub dim: usize,
    /// Iterations of the run: iteration numbers are in 1..=iterations
    /// (observations and commands may also carry the final-test iteration, one more).
    pub iterations: u32,
    /// Top wheel speed, m/s: measured wheel speeds are within it, give or take
    /// [`crate::validate::WHEEL_SPEED_TOLERANCE`].
    pub max_wheel_speed: f64,
}
