//! [`AgentCore`]: one robot agent of the distributed swarm in the lockstep of a
//! simulated world, sans-IO; and what every agent needs to know of the run
//! ([`AgentConfig`]) and sends ([`Outgoing`]).
//!
//! The learning itself (the swarm share, the evaluation schedule, bests, states,
//! adoption, the final test) is the [`Learner`]'s. `AgentCore` is its body
//! adapter for `sim-world`: it runs the controller of the evaluation in progress
//! on each observation, and answers every observation with exactly one
//! [`Command`] whose [`Intent`] drives the world's lockstep (see
//! `sim_world::lockstep`). [`crate::realtime::RealtimeAgent`] is the other one.
//!
//! The zenoh edge of the `robot-agent` binary only moves these values on and off
//! the bus; a driver in one process can run the same cores and must get the local
//! driver's result bit for bit.

use protocol::{
    Command, FinalReport, Intent, IterationReport, Observation, ParticleBest, ParticleState,
    RobotId, SlotId,
};
use serde::{Deserialize, Serialize};

use crate::learner::{Assignment, Learner, Next};
use crate::{Evaluation, FitnessConfig, PsoParams, Swarm};

/// What an agent needs to know of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    /// This robot.
    pub robot: RobotId,
    /// Robots in the run.
    pub robots: u16,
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
        let sensors = body.sensors();
        let bad = |field: &str, problem: String| {
            Err(ExperimentError {
                field: field.into(),
                problem,
            })
        };
        let v = LearningConfig::from_section(&e.agent)?;
        if let Err(err) = v.pso.validate() {
            return bad(&format!("agent.pso.{}", err.field), err.problem);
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
        if !(v.control_period_s.is_finite() && v.control_period_s > 0.0) {
            return bad(
                "agent.control_period_s",
                format!(
                    "must be a positive number of seconds, got {}",
                    v.control_period_s
                ),
            );
        }
        if !(v.body.recovery_s.is_finite() && v.body.recovery_s >= 0.0) {
            return bad(
                "agent.body.recovery_s",
                format!(
                    "must be 0 or a positive number of seconds, got {}",
                    v.body.recovery_s
                ),
            );
        }
        let weights = crate::body::weights_for(sensors);
        if v.pso.dim != weights {
            return bad(
                "agent.pso.dim",
                format!(
                    "is {}, but this robot's body has {sensors} IR sensors, so its controller has \
                     {weights} weights (set `pso.dim = {weights}` and the body in the run's \
                     configuration)",
                    v.pso.dim
                ),
            );
        }
        if robot >= e.robots {
            return bad(
                "robots",
                format!(
                    "is {}, so there is no robot {robot} (ids 0..{})",
                    e.robots,
                    e.robots.saturating_sub(1)
                ),
            );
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
            seed: e.seed,
            pso: v.pso,
            eval_ticks: e.eval_ticks,
            final_evaluations: e.final_evaluations,
            final_ticks: e.final_ticks,
            max_wheel_speed: v.max_wheel_speed,
            fitness: v.fitness,
            sensors,
            control_period_s: v.control_period_s,
            body: v.body,
        })
    }
}

/// What the agent sends.
#[derive(Debug, Clone, PartialEq)]
pub enum Outgoing {
    /// To the world: the answer to an observation.
    Command(Command),
    /// To every agent: a personal best.
    Best(ParticleBest),
    /// To every agent: a particle state, for adoption.
    State(ParticleState),
    /// To the coordinator: an iteration finished.
    Report(IterationReport),
    /// To the coordinator: the run is over for this agent.
    Final(FinalReport),
    /// To the operator: something went wrong that loses work (an adoption
    /// refused); the edge logs it as an error.
    Alarm(String),
}

#[derive(Debug, Clone)]
struct Running {
    epoch: u64,
    assignment: Assignment,
    eval: Evaluation,
    ticks: u64,
}

/// One agent in the lockstep of `sim-world`: the body adapter that maps a
/// [`Learner`] onto the world's vocabulary (Place, Wait, Drive, Done).
#[derive(Debug, Clone)]
pub struct AgentCore {
    learner: Learner,
    current: Option<Running>,
    /// The last intent sent, to know that a placement was ours.
    asked: Option<SlotId>,
    /// The last command sent and the (epoch, tick) it answered.
    last: Option<((u64, u64), Command)>,
}

impl AgentCore {
    /// The agent of `cfg.robot`, with the jobs of iteration 1 queued.
    pub fn new(cfg: AgentConfig) -> (AgentCore, Vec<Outgoing>) {
        let (learner, out) = Learner::new(cfg);
        let core = AgentCore {
            learner,
            current: None,
            asked: None,
            last: None,
        };
        (core, out)
    }

    /// The learning inside.
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// The learning inside, for the messages of the other agents.
    pub fn learner_mut(&mut self) -> &mut Learner {
        &mut self.learner
    }

    /// The swarm share this agent holds.
    pub fn swarm(&self) -> &Swarm {
        self.learner.swarm()
    }

    /// Whether the agent has finished the run and sent its final report.
    pub fn is_done(&self) -> bool {
        self.learner.is_done()
    }

    /// The evaluation in progress.
    pub fn assignment(&self) -> Option<&Assignment> {
        self.current.as_ref().map(|r| &r.assignment)
    }

    /// Inputs the swarm refused (counted, never applied).
    pub fn rejected(&self) -> u64 {
        self.learner.rejected()
    }

    /// A personal best from another agent.
    pub fn on_best(&mut self, best: ParticleBest) -> Vec<Outgoing> {
        self.learner.on_best(best)
    }

    /// A particle state from another agent.
    pub fn on_state(&mut self, state: ParticleState) {
        self.learner.on_state(state)
    }

    /// Another agent died: its particles go to the next live agent in ring order;
    /// if that is this one, it adopts them.
    pub fn on_agent_lost(&mut self, robot: RobotId) -> Vec<Outgoing> {
        self.learner.on_agent_lost(robot)
    }

    /// What to ask of the world when no evaluation is in progress.
    fn intent(&mut self) -> Intent {
        match self.learner.what_next() {
            Next::Evaluate(s) => Intent::Place(s),
            Next::Wait { next } => Intent::Wait { next },
            Next::Done => Intent::Done,
        }
    }

    /// Answers one observation: exactly one command, plus what to publish. An
    /// observation seen before (the world sends it again when an answer is late)
    /// gets the same command again and changes nothing.
    pub fn on_observation(&mut self, obs: &Observation) -> Vec<Outgoing> {
        if let Some((seen, cmd)) = &self.last {
            if *seen == (obs.epoch, obs.tick) {
                return vec![Outgoing::Command(cmd.clone())];
            }
        }
        let out = self.answer(obs);
        if let Some(Outgoing::Command(c)) = out.iter().find(|o| matches!(o, Outgoing::Command(_))) {
            self.last = Some(((obs.epoch, obs.tick), c.clone()));
        }
        out
    }

    fn answer(&mut self, obs: &Observation) -> Vec<Outgoing> {
        let mut out = Vec::new();
        if let Some(run) = &mut self.current {
            if obs.slot == Some(run.assignment.slot) && obs.epoch == run.epoch {
                let (left, right) = run.eval.tick(&obs.readings, obs.wheel_speeds);
                run.ticks += 1;
                let finished = run.ticks >= run.assignment.ticks;
                out.push(self.command(obs, left, right, Intent::Drive));
                if finished {
                    out.extend(self.finish_evaluation());
                }
                return out;
            }
            // The world restarted or moved on under us: redo this evaluation.
            let run = self.current.take().expect("checked above");
            self.learner.abandon(run.assignment);
        }
        let intent = self.intent();
        if let Intent::Place(s) = intent {
            if obs.slot == Some(s) && self.asked == Some(s) {
                // Our slot has just been placed: start it with these readings.
                let assignment = self.learner.start(s).expect("the slot just named");
                let mut eval = self.learner.evaluation(&assignment);
                let (left, right) = eval.tick(&obs.readings, obs.wheel_speeds);
                let total = assignment.ticks;
                self.current = Some(Running {
                    epoch: obs.epoch,
                    assignment,
                    eval,
                    ticks: 1,
                });
                self.asked = None;
                out.push(self.command(obs, left, right, Intent::Drive));
                if total <= 1 {
                    out.extend(self.finish_evaluation());
                }
                return out;
            }
        }
        self.asked = match intent {
            Intent::Place(s) => Some(s),
            _ => None,
        };
        if intent == Intent::Done {
            out.extend(self.learner.report());
        }
        out.insert(0, self.command(obs, 0.0, 0.0, intent));
        out
    }

    fn command(&self, obs: &Observation, left: f64, right: f64, intent: Intent) -> Outgoing {
        Outgoing::Command(Command {
            tick: obs.tick,
            robot: self.learner.config().robot,
            left,
            right,
            intent,
        })
    }

    fn finish_evaluation(&mut self) -> Vec<Outgoing> {
        let run = self.current.take().expect("an evaluation is in progress");
        let fitness = run.eval.fitness();
        self.learner.finish(run.assignment, fitness)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(robot: RobotId, robots: u16) -> AgentConfig {
        AgentConfig {
            robot,
            robots,
            seed: 3,
            pso: PsoParams {
                population: 2 * robots as u32,
                iterations: 2,
                reevals: 1,
                ..PsoParams::obstacle_avoidance()
            },
            eval_ticks: 4,
            final_evaluations: 2,
            final_ticks: 3,
            max_wheel_speed: 0.25,
            fitness: FitnessConfig::default(),
            sensors: 9,
            control_period_s: 0.032,
            body: Default::default(),
        }
    }

    fn obs(tick: u64, epoch: u64, slot: Option<SlotId>) -> Observation {
        Observation {
            tick,
            robot: 0,
            epoch,
            slot,
            readings: [50.0; 9],
            wheel_speeds: [0.1, 0.1],
        }
    }

    fn command(out: &[Outgoing]) -> Command {
        out.iter()
            .find_map(|o| match o {
                Outgoing::Command(c) => Some(c.clone()),
                _ => None,
            })
            .expect("every observation gets a command")
    }

    /// Plays a world for a lone agent: places each slot it asks for, counts the
    /// ticks it drives, until it says Done.
    fn play(core: &mut AgentCore, epoch: u64) -> (u64, Vec<Outgoing>) {
        let (mut slot, mut driven, mut all) = (None, 0, Vec::new());
        for tick in 0..10_000 {
            let out = core.on_observation(&obs(tick, epoch, slot));
            let c = command(&out);
            assert_eq!(c.tick, tick);
            all.extend(out);
            match c.intent {
                Intent::Place(s) => slot = Some(s),
                Intent::Drive => driven += 1,
                Intent::Done => return (driven, all),
                Intent::Wait { .. } => {}
            }
        }
        panic!("no end");
    }

    #[test]
    fn a_lone_agent_runs_every_evaluation_then_the_final_test_then_is_done() {
        let (mut core, _) = AgentCore::new(config(0, 1));
        let (driven, out) = play(&mut core, 1);
        // Np 2 × Ni 2 × (Nre + 1) evaluations of 4 ticks, then 2 of 3 ticks.
        assert_eq!(driven, 2 * 2 * 2 * 4 + 2 * 3);
        assert!(core.is_done());
        let fin = out
            .iter()
            .find_map(|o| match o {
                Outgoing::Final(f) => Some(f.clone()),
                _ => None,
            })
            .expect("a final report");
        assert_eq!(fin.final_fitness.len(), 2);
        assert_eq!(fin.evaluations, 8);
        assert_eq!(fin.particles, vec![0, 1]);
        let reports = out
            .iter()
            .filter(|o| matches!(o, Outgoing::Report(_)))
            .count();
        assert_eq!(reports, 2);
    }

    #[test]
    fn an_observation_seen_before_gets_the_same_command_and_changes_nothing() {
        let (mut core, _) = AgentCore::new(config(0, 1));
        let first = command(&core.on_observation(&obs(0, 1, None)));
        let Intent::Place(s) = first.intent else {
            panic!("{first:?}")
        };
        let drive = command(&core.on_observation(&obs(1, 1, Some(s))));
        assert_eq!(drive.intent, Intent::Drive);
        let again = core.on_observation(&obs(1, 1, Some(s)));
        assert_eq!(again, vec![Outgoing::Command(drive)]);
    }

    #[test]
    fn a_new_epoch_redoes_the_evaluation_in_flight() {
        let (mut a, _) = AgentCore::new(config(0, 1));
        let (mut b, _) = AgentCore::new(config(0, 1));
        // `a` starts its first evaluation, then its world restarts (epoch 2).
        let Intent::Place(s) = command(&a.on_observation(&obs(0, 1, None))).intent else {
            panic!()
        };
        a.on_observation(&obs(1, 1, Some(s)));
        a.on_observation(&obs(2, 1, Some(s)));
        assert_eq!(
            command(&a.on_observation(&obs(0, 2, None))).intent,
            Intent::Place(s)
        );
        // From there it does what an undisturbed agent does.
        let (_, out_a) = play(&mut a, 2);
        let (_, out_b) = play(&mut b, 1);
        let finals = |out: &[Outgoing]| {
            out.iter()
                .filter_map(|o| match o {
                    Outgoing::Final(f) => Some(f.clone()),
                    _ => None,
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(finals(&out_a), finals(&out_b));
    }

    #[test]
    fn the_next_live_agent_in_ring_order_adopts_a_dead_agents_particles() {
        let (mut a0, _) = AgentCore::new(config(0, 3));
        let (mut a2, _) = AgentCore::new(config(2, 3));
        // Agent 1 dies: agent 2 is next in ring order and adopts particles 2 and 3.
        assert!(a0.on_agent_lost(1).is_empty());
        a2.on_agent_lost(1);
        let held = |c: &AgentCore| c.swarm().particles().map(|p| p.id).collect::<Vec<_>>();
        assert_eq!(held(&a0), vec![0, 1]);
        assert_eq!(held(&a2), vec![2, 3, 4, 5]);
        // Then agent 2 dies: agent 0 takes every particle agent 2 held.
        a0.on_agent_lost(2);
        assert_eq!(held(&a0), (0..6).collect::<Vec<_>>());
        // A death heard twice changes nothing.
        assert!(a0.on_agent_lost(2).is_empty());
    }
}
