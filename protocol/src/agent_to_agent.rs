//! Messages between robot agents: personal bests for ring neighbours, full particle
//! states for adoption after a fault and for handing particles back, and the
//! notices of a robot that leaves the run or comes back to it (SPEC §9.3).

use serde::{Deserialize, Serialize};

use crate::ids::{ParticleId, RobotId};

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
    /// The particle's ownership epoch: 0 until a robot that came back took it
    /// back, one more at each such handover. A record of an older epoch than
    /// one seen is ignored.
    pub epoch: u32,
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
    /// The agent that published it.
    pub from: RobotId,
    /// Its number among that agent's records in the asynchronous schedule (0
    /// in the synchronous schedule).
    pub seq: u32,
    /// The robot that holds the particle from this state on: its publisher,
    /// or the robot it is handed back to.
    pub holder: RobotId,
    /// The particle's ownership epoch ([`ParticleBest::epoch`]).
    pub epoch: u32,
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
    /// Evaluations of this particle so far, by every agent that held it
    /// (what the run's evaluation count adds up, particle by particle).
    pub evaluations: u32,
}

/// A planned leave (SPEC §9.3): the agent has published the state of every
/// particle it held and stops; the others adopt its particles at once, and the
/// world takes its robot out of the arena.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Leaving {
    /// The robot that leaves.
    pub robot: RobotId,
    /// Its number among that agent's records (asynchronous schedule; 0 in the
    /// synchronous one): the notice counts after the states it follows.
    pub seq: u32,
    /// The world tick at which it leaves (0 on a real body: no world).
    pub tick: u64,
    /// The particles it held: the others adopt them.
    pub particles: Vec<ParticleId>,
}

/// A robot coming back (SPEC §9.3): a new agent process with the id of one that
/// left or died. The world puts the robot back at tick `at_tick` (or at once),
/// and the agents holding the particles of its block hand them back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Joining {
    /// The robot.
    pub robot: RobotId,
    /// The new process's own number (another for every process).
    pub epoch: u64,
    /// The earliest world tick to take it back at (0: as soon as the world
    /// can, or at the return its script names).
    pub at_tick: u64,
    /// The body kind it drives (`sim`, `khepera3`, `khepera4`): a world takes
    /// back only a simulated robot.
    pub body: String,
    /// The dimension of its controller: it must be the run's.
    pub dim: u32,
}

/// A scripted leave (the experiment's `[[leave]]`, SPEC §9.3): robot `robot`'s
/// agent leaves the run at `at_s` simulated seconds (a planned leave), and a new
/// process brings the robot back `for_s` seconds later (a rejoin).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedLeave {
    /// The robot.
    pub robot: RobotId,
    /// When it leaves, simulated seconds from the start of the run.
    pub at_s: f64,
    /// How long it is away, simulated seconds.
    pub for_s: f64,
}

impl ScriptedLeave {
    /// The world tick it leaves at, with control period `period` s.
    pub fn at_tick(&self, period: f64) -> u64 {
        (self.at_s / period).round() as u64
    }

    /// The world tick it comes back at, with control period `period` s.
    pub fn back_tick(&self, period: f64) -> u64 {
        ((self.at_s + self.for_s) / period).round() as u64
    }

    /// Checks a script for `robots` robots: each entry in range and finite,
    /// and a robot's leaves one after the other (it is back before it leaves
    /// again). The error names the entry (1-based) and what is wrong.
    pub fn check(script: &[ScriptedLeave], robots: usize) -> Result<(), String> {
        for (i, l) in script.iter().enumerate() {
            let n = i + 1;
            if l.robot as usize >= robots {
                return Err(format!(
                    "leave {n}: robot {} is not one of the run's {robots} robots (0..{robots})",
                    l.robot
                ));
            }
            if !(l.at_s.is_finite() && l.at_s > 0.0) {
                return Err(format!(
                    "leave {n}: `at_s` must be a positive number of simulated seconds, got {}",
                    l.at_s
                ));
            }
            if !(l.for_s.is_finite() && l.for_s > 0.0) {
                return Err(format!(
                    "leave {n}: `for_s` must be a positive number of simulated seconds, got {}",
                    l.for_s
                ));
            }
            for (j, m) in script.iter().enumerate().take(i) {
                let overlap =
                    m.robot == l.robot && l.at_s < m.at_s + m.for_s && m.at_s < l.at_s + l.for_s;
                if overlap {
                    return Err(format!(
                        "leave {n}: robot {} is still away from leave {} then",
                        l.robot,
                        j + 1
                    ));
                }
            }
        }
        Ok(())
    }
}

/// A scripted join (the experiment's `[[join]]`, SPEC §9.3): robot `robot`, not
/// one of the run's start (an id from `robots` up to `max_robots`), comes into
/// the run at `at_s` simulated seconds; the world waits for its agent there, so
/// that the run is the same whichever process comes in how fast.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedJoin {
    /// The robot.
    pub robot: RobotId,
    /// When it comes in, simulated seconds from the start of the run.
    pub at_s: f64,
}

impl ScriptedJoin {
    /// The world tick it comes in at, with control period `period` s.
    pub fn at_tick(&self, period: f64) -> u64 {
        (self.at_s / period).round() as u64
    }

    /// Checks a script for a run of `robots` robots at its start that may hold
    /// `max_robots`: each entry a robot that may join, once, at a positive
    /// finite time. The error names the entry (1-based) and what is wrong.
    pub fn check(script: &[ScriptedJoin], robots: usize, max_robots: usize) -> Result<(), String> {
        for (i, j) in script.iter().enumerate() {
            let n = i + 1;
            let r = j.robot as usize;
            if r < robots || r >= max_robots {
                return Err(format!(
                    "join {n}: robot {r} is not one that may join the run (ids {robots}..{max_robots}: \
                     from `robots` up to `max_robots`)"
                ));
            }
            if !(j.at_s.is_finite() && j.at_s > 0.0) {
                return Err(format!(
                    "join {n}: `at_s` must be a positive number of simulated seconds, got {}",
                    j.at_s
                ));
            }
            if script[..i].iter().any(|k| k.robot == j.robot) {
                return Err(format!(
                    "join {n}: robot {r} joins once (it is in the run after)"
                ));
            }
        }
        Ok(())
    }
}
