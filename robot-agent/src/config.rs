//! What an agent needs to know of the run: [`AgentConfig`], made from the
//! experiment the coordinator hands out ([`protocol::Experiment`]) and checked
//! against the body the agent drives; [`LearningConfig`], the agents' own section
//! of that experiment, validated here once for every crate that builds one.

use protocol::RobotId;
use serde::{Deserialize, Serialize};

use crate::fitness::FitnessConfig;
use crate::swarm::PsoParams;

/// What an agent needs to know of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    /// This robot.
    pub robot: RobotId,
    /// Robots in the run at its start, ids `0..robots`.
    pub robots: u16,
    /// Robots that may join the run after its start (SPEC §9.3), ids
    /// `robots..robots + joiners` (the experiment's `max_robots`).
    #[serde(default)]
    pub joiners: u16,
    /// Run seed.
    pub seed: u64,
    /// Optimiser parameters (validated).
    pub pso: PsoParams,
    /// Ticks of one learning evaluation.
    pub eval_ticks: u64,
    /// Final-test evaluations.
    pub final_evaluations: u32,
    /// Ticks of one final-test evaluation.
    pub final_ticks: u64,
    /// Top wheel speed, m/s.
    pub max_wheel_speed: f64,
    /// How the fitness is computed.
    pub fitness: FitnessConfig,
    /// IR sensors of the body (9 in the simulated world and on a Khepera III, 8
    /// on a Khepera IV): the controller has 2·(sensors + 3) weights.
    pub sensors: usize,
    /// The control period, s.
    pub control_period_s: f64,
    /// The run's bodies.
    pub body: crate::body::BodyConfig,
    /// This robot's scripted leaves, as world ticks: it leaves at the first and
    /// is back at the second (the experiment's `[[leave]]`).
    #[serde(default)]
    pub leaves: Vec<(u64, u64)>,
}

impl AgentConfig {
    /// Robots the run may hold: those of its start and those that may join.
    pub fn max_robots(&self) -> u16 {
        self.robots + self.joiners
    }

    /// Whether this robot is not one of the run's start but may join it.
    pub fn is_joiner(&self) -> bool {
        self.robot >= self.robots
    }

    /// How long a heard record stays in a neighbourhood (`topology = "range"`),
    /// s: `pso.record_ttl_s`, by default twice the evaluation span (SPEC §9.2).
    pub fn record_ttl_s(&self) -> f64 {
        self.pso
            .record_ttl_s
            .unwrap_or(2.0 * self.eval_ticks as f64 * self.control_period_s)
    }
}

/// The agents' section of an experiment ([`protocol::Experiment::agent`]): what
/// learning needs beyond the typed fields of the contract.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearningConfig {
    /// Optimiser parameters.
    pub pso: PsoParams,
    /// How the fitness is computed.
    #[serde(default)]
    pub fitness: FitnessConfig,
    /// Top wheel speed of the robots, m/s: the controller's output scale.
    pub max_wheel_speed: f64,
    /// The control period, s (a real-time body ticks at it).
    pub control_period_s: f64,
    /// The run's bodies.
    #[serde(default)]
    pub body: crate::body::BodyConfig,
    /// Scripted leaves (the experiment's `[[leave]]`; the asynchronous
    /// schedule only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub leaves: Vec<protocol::ScriptedLeave>,
}

impl LearningConfig {
    /// The section as handed out (TOML).
    pub fn to_section(&self) -> String {
        toml::to_string(self).expect("a learning configuration encodes as TOML")
    }

    /// Parses a section (unknown fields refused).
    pub fn from_section(text: &str) -> Result<LearningConfig, ExperimentError> {
        toml::from_str(text).map_err(|e| ExperimentError {
            field: "agent".into(),
            problem: format!("cannot be read: {}", e.message()),
        })
    }

    /// Checks every value once, for the run's bodies (`body.kind`): the
    /// optimiser's parameters, the controller's weights against the body's IR
    /// sensors, the control period and the recovery time. The field named in an
    /// error is relative to this section (`pso.dim`, `body.recovery_s`).
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let bad = |field: &str, problem: String| {
            Err(ExperimentError {
                field: field.into(),
                problem,
            })
        };
        if let Err(err) = self.pso.validate() {
            return bad(&format!("pso.{}", err.field), err.problem);
        }
        let sensors = self.body.kind.sensors();
        let weights = crate::body::weights_for(sensors);
        if self.pso.dim != weights {
            return bad(
                "pso.dim",
                format!(
                    "is {}, but a `{}` body has {sensors} IR sensors, so its controller has \
                     {weights} weights (set `pso.dim = {weights}`, or another body)",
                    self.pso.dim, self.body.kind
                ),
            );
        }
        if !(self.max_wheel_speed.is_finite() && self.max_wheel_speed > 0.0) {
            return bad(
                "max_wheel_speed",
                format!("must be a positive number, got {}", self.max_wheel_speed),
            );
        }
        if !(self.control_period_s.is_finite() && self.control_period_s > 0.0) {
            return bad(
                "control_period_s",
                format!(
                    "must be a positive number of seconds, got {}",
                    self.control_period_s
                ),
            );
        }
        if self.pso.topology == crate::swarm::Topology::Range
            && self.body.kind != crate::body::Kind::Sim
        {
            return bad(
                "pso.topology",
                format!(
                    "is `range`, but a `{}` body has no radio to tell who hears whom yet \
                     (in simulation the world is the radio): `range` runs only in simulation; \
                     use `ring` or `global` on a robot",
                    self.body.kind
                ),
            );
        }
        if !(self.body.recovery_s.is_finite() && self.body.recovery_s >= 0.0) {
            return bad(
                "body.recovery_s",
                format!(
                    "must be 0 or a positive number of seconds, got {}",
                    self.body.recovery_s
                ),
            );
        }
        Ok(())
    }
}

/// An experiment this agent cannot run, naming the field at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("experiment: `{field}` {problem}")]
pub struct ExperimentError {
    /// The field, dotted (`agent.pso.population`, `robots`).
    pub field: String,
    /// What is wrong with it.
    pub problem: String,
}

impl AgentConfig {
    /// The configuration of robot `robot` in the experiment handed out by the
    /// coordinator, for a simulated body: [`AgentConfig::for_body`].
    pub fn from_experiment(
        robot: RobotId,
        e: &protocol::Experiment,
    ) -> Result<AgentConfig, ExperimentError> {
        AgentConfig::for_body(robot, e, crate::body::Kind::Sim)
    }

    /// The configuration of robot `robot` driving a body of kind `body` in the
    /// experiment handed out by the coordinator: its own section, checked
    /// against the typed fields and against the body (the run's bodies must be
    /// of that kind, and the controller's weights are the search's dimension).
    pub fn for_body(
        robot: RobotId,
        e: &protocol::Experiment,
        body: crate::body::Kind,
    ) -> Result<AgentConfig, ExperimentError> {
        let bad = |field: &str, problem: String| {
            Err(ExperimentError {
                field: field.into(),
                problem,
            })
        };
        let v = LearningConfig::from_section(&e.agent)?;
        if v.body.kind != body {
            return bad(
                "agent.body.kind",
                format!(
                    "is `{}` (the run's bodies), but this agent drives a `{body}` body: start it \
                     with `--body {}`, or set `[body] kind = \"{body}\"` in the run's configuration",
                    v.body.kind, v.body.kind
                ),
            );
        }
        if let Err(err) = v.validate() {
            return bad(&format!("agent.{}", err.field), err.problem);
        }
        let l = &e.limits;
        for (field, ours, theirs) in [
            ("population", v.pso.population as u64, l.population as u64),
            ("iterations", v.pso.iterations as u64, l.iterations as u64),
            ("dim", v.pso.dim as u64, l.dim as u64),
        ] {
            if ours != theirs {
                return bad(
                    &format!("agent.pso.{field}"),
                    format!("is {ours} but the experiment's limits say {theirs}"),
                );
            }
        }
        // Ids from `robots` on are of robots that may join (`max_robots`).
        let max_robots = l.robots.max(e.robots);
        if robot >= max_robots {
            let may_join = if max_robots > e.robots {
                format!(" and {} that may join", max_robots - e.robots)
            } else {
                String::new()
            };
            return bad(
                "robots",
                format!(
                    "is {}{may_join}, so there is no robot {robot} (ids 0..{})",
                    e.robots,
                    max_robots.saturating_sub(1)
                ),
            );
        }
        if let Err(problem) = protocol::ScriptedLeave::check(&v.leaves, e.robots as usize) {
            return bad("agent.leaves", problem);
        }
        if v.max_wheel_speed != l.max_wheel_speed {
            return bad(
                "agent.max_wheel_speed",
                format!(
                    "is {} but the experiment's limits say {}",
                    v.max_wheel_speed, l.max_wheel_speed
                ),
            );
        }
        Ok(AgentConfig {
            robot,
            robots: e.robots,
            joiners: max_robots - e.robots,
            seed: e.seed,
            pso: v.pso,
            eval_ticks: e.eval_ticks,
            final_evaluations: e.final_evaluations,
            final_ticks: e.final_ticks,
            max_wheel_speed: v.max_wheel_speed,
            fitness: v.fitness,
            sensors: body.sensors(),
            control_period_s: v.control_period_s,
            leaves: v
                .leaves
                .iter()
                .filter(|l| l.robot == robot)
                .map(|l| {
                    (
                        l.at_tick(v.control_period_s),
                        l.back_tick(v.control_period_s),
                    )
                })
                .collect(),
            body: v.body,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::Kind;
    use crate::swarm::{Schedule, Topology};

    fn learning(kind: Kind, topology: Topology) -> LearningConfig {
        let mut pso = PsoParams {
            schedule: Schedule::Asynchronous,
            topology,
            ..PsoParams::obstacle_avoidance()
        };
        if topology == Topology::Range {
            pso.radio_range_m = Some(0.3);
        }
        pso.dim = crate::body::weights_for(kind.sensors());
        LearningConfig {
            pso,
            fitness: FitnessConfig::default(),
            max_wheel_speed: 0.25,
            control_period_s: 0.032,
            body: crate::body::BodyConfig {
                kind,
                ..Default::default()
            },
            leaves: Vec::new(),
        }
    }

    #[test]
    fn a_body_refuses_a_radio_range_it_has_no_radio_for_and_takes_ring_and_global() {
        for kind in [Kind::Khepera3, Kind::Khepera4] {
            let err = learning(kind, Topology::Range).validate().unwrap_err();
            assert_eq!(err.field, "pso.topology");
            assert!(err.problem.contains("only in simulation"), "{err}");
            for ok in [Topology::Ring, Topology::Global] {
                learning(kind, ok).validate().unwrap();
            }
        }
        learning(Kind::Sim, Topology::Range).validate().unwrap();
    }
}
