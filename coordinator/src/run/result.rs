//! What a learning run produces, whichever driver ran it ([`RunResult`], with
//! its final-test [`Trajectory`]s), and what it tells as it goes ([`Progress`]).

use protocol::{ParticleId, RobotId, SlotId};
use serde::Serialize;
use sim_world::{Pose, World};

use crate::run::config::RunConfig;
use crate::run::rows::IterationRow;

/// What happens as a run goes, for progress bars and logs.
pub trait Progress: Sync {
    /// Work of `total` slots is starting, described by `what`.
    fn start(&self, _total: u64, _what: &str) {}
    /// `n` more slots are done.
    fn advance(&self, _n: u64) {}
    /// An iteration finished.
    fn iteration(&self, _row: &IterationRow) {}
    /// The work is over.
    fn finish(&self) {}
    /// The world of slot `slot` after each of its ticks (the live view of a
    /// local run samples it; slots may run on several threads at once).
    fn world(&self, _slot: SlotId, _world: &World) {}
}

/// Reports nothing.
pub struct Silent;
impl Progress for Silent {}

/// Poses of every robot at every tick of one final-test evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct Trajectory {
    /// Final-test evaluation index.
    pub evaluation: u32,
    /// `poses[tick][robot]`.
    pub poses: Vec<Vec<Pose>>,
}

/// Everything a learning run produced.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The validated configuration it ran.
    pub config: RunConfig,
    /// Particle whose personal best won.
    pub best_particle: ParticleId,
    /// Its position: the learned controller's 24 weights.
    pub best_weights: Vec<f64>,
    /// Its mean fitness during learning.
    pub best_fitness: f64,
    /// Evaluations behind that mean.
    pub best_evaluations: u32,
    /// Every final-test fitness (evaluations × robots).
    pub final_fitness: Vec<f64>,
    /// One row per iteration.
    pub iterations: Vec<IterationRow>,
    /// Evaluations performed during learning.
    pub evaluations: u64,
    /// Arena time simulated, s (learning and final test).
    pub simulated_seconds: f64,
    /// Wall time of the run, s.
    pub wall_seconds: f64,
    /// Personal bests passed between agents.
    pub messages: u64,
    /// Final-test trajectories, if asked for.
    pub trajectories: Vec<Trajectory>,
    /// How each robot's schedule went, by robot (its learning's length, its
    /// idle and pause ticks, the staleness of its moves); robots whose agent
    /// died before the end are missing.
    pub schedule: std::collections::BTreeMap<protocol::RobotId, protocol::ScheduleStats>,
    /// Every leave and rejoin, in order.
    pub membership: Vec<Membership>,
}

/// A robot leaving the run or coming back to it (SPEC §9.3), as
/// `summary.json`'s `membership` lists it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Membership {
    /// `leave` (a planned leave), `rejoin` (a new process brought the robot
    /// back) or `join` (a robot not of the run's start came in, the first
    /// time; [`Membership::coming_in`]).
    pub event: String,
    /// The robot.
    pub robot: RobotId,
    /// The world tick it happened at.
    pub tick: u64,
    /// The same in simulated seconds.
    pub sim_s: f64,
    /// Wall-clock seconds since the run started, when the coordinator heard of
    /// it (`null`: it could not know, as after a re-attach).
    pub wall_s: Option<f64>,
    /// The particles that moved: adopted by the others at a leave, handed back
    /// at a rejoin.
    pub particles: Vec<u32>,
    /// Where `particles` (and a rejoin's tick) come from: `leave notice`;
    /// for a rejoin, the returning process's `final report` (exact), or, for
    /// one that died before its end, its `reports` (the personal bests it
    /// re-evaluated as handed back, each flagged in its report: exact too), or
    /// `none` (it died before it reported: tick 0, and no re-evaluation of
    /// its counts).
    pub particles_from: String,
}

impl Membership {
    /// The event of robot `robot` coming into a run that started with
    /// `robots` robots and has seen `before`: `join` the first time a robot
    /// not of the start comes in, otherwise `rejoin`.
    pub fn coming_in(robot: RobotId, robots: usize, before: &[Membership]) -> &'static str {
        let seen = before.iter().any(|m| m.robot == robot);
        if robot as usize >= robots && !seen {
            "join"
        } else {
            "rejoin"
        }
    }
}
