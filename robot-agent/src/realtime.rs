//! [`RealtimeAgent`]: the body adapter that runs a [`Learner`] on a real body
//! at the control period of the wall clock, sans-IO. The edge calls
//! [`RealtimeAgent::tick`] once per period with what the body read and how late
//! the tick started, and drives the wheels with the answer.
//!
//! Evaluations run back to back where the robot stands: real robots are not
//! placed. Before each one, an optional recovery phase of a fixed obstacle
//! avoider ([`crate::controller::braitenberg_for`] the body's sensors) drives the robot off
//! whatever the last controller pressed it against. While the learner waits for
//! its neighbours' bests the robot stands still.
//!
//! A failed read is counted and the last readings are used once more; a second
//! failure in a row abandons the evaluation in progress (it is done again) and
//! stops the wheels; `max_bus_failures` failed ticks in a row end the run for
//! this agent with [`BodyFailure`], and the edge stops the wheels.

use std::time::Duration;

use protocol::validate::WHEEL_SPEED_TOLERANCE;
use protocol::{ScheduleStats, TickTiming};

use crate::body::Reading;
use crate::config::AgentConfig;
use crate::controller::Controller;
use crate::evaluation::Evaluation;
use crate::learner::{Assignment, Learner, Next, Outgoing};

/// How a real-time agent handles its body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealtimeConfig {
    /// Ticks of the recovery avoider before each evaluation (0: none).
    pub recovery_ticks: u64,
    /// Failed ticks in a row after which the agent gives up.
    pub max_bus_failures: u32,
}

/// Why a real-time agent stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BodyFailure {
    /// The body failed this many ticks in a row.
    #[error("the body failed {ticks} ticks in a row (last: {last}); wheels stopped")]
    Bus {
        /// Failed ticks in a row.
        ticks: u32,
        /// The last error.
        last: String,
    },
}

/// What one tick asks of the body, and what to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// Wheel speeds to set, m/s.
    pub drive: (f64, f64),
    /// Messages to send.
    pub out: Vec<Outgoing>,
}

#[derive(Debug, Clone)]
enum Phase {
    Idle,
    Recovery {
        assignment: Assignment,
        left: u64,
    },
    Evaluating {
        assignment: Assignment,
        eval: Box<Evaluation>,
    },
    Finished,
}

/// One agent on a real body.
#[derive(Debug, Clone)]
pub struct RealtimeAgent {
    learner: Learner,
    config: RealtimeConfig,
    phase: Phase,
    avoider: Controller,
    last: Option<Reading>,
    reused: bool,
    failures: u32,
    timing: TickTiming,
    late_sum: f64,
    /// How the schedule goes: ticks of learning, standing still with nothing
    /// to evaluate (idle), and in the recovery before an evaluation (pause).
    schedule: ScheduleStats,
}

impl RealtimeAgent {
    /// The agent of `cfg.robot`, with what it publishes first.
    pub fn new(cfg: AgentConfig, config: RealtimeConfig) -> (RealtimeAgent, Vec<Outgoing>) {
        let sensors = cfg.sensors;
        let avoider_weights = crate::controller::braitenberg_for(sensors).unwrap_or_default();
        let avoider = Controller::for_sensors(sensors, &avoider_weights, cfg.max_wheel_speed);
        let period_s = cfg.control_period_s;
        let (learner, out) = Learner::new(cfg);
        let agent = RealtimeAgent {
            learner,
            config,
            phase: Phase::Idle,
            avoider,
            last: None,
            reused: false,
            failures: 0,
            timing: TickTiming {
                period_s,
                ..TickTiming::default()
            },
            late_sum: 0.0,
            schedule: ScheduleStats::default(),
        };
        (agent, out)
    }

    /// A new agent of `cfg.robot` on a real body, bringing the robot back into
    /// a run in progress (SPEC §9.3: after a battery swap), with its notice;
    /// `process` tells this process from the one before it (and counts its
    /// evaluations apart). The agents holding its particles hand them back as
    /// their notice arrives: with no world, records count when they arrive.
    pub fn rejoining(
        cfg: AgentConfig,
        config: RealtimeConfig,
        process: u64,
    ) -> Result<(RealtimeAgent, Vec<Outgoing>), crate::config::ExperimentError> {
        let robot = cfg.robot;
        let (mut agent, _) = RealtimeAgent::new(cfg.clone(), config);
        agent.learner = Learner::rejoining(cfg)?;
        agent.learner.on_joined(robot, process.max(1));
        let joining = agent.learner.joining(process);
        Ok((agent, vec![Outgoing::Joining(joining)]))
    }

    /// Leaves the run (a planned leave: SIGTERM before a battery swap): the
    /// evaluation in progress is dropped, the wheels are to stop (every tick
    /// from now on drives 0), and the notice is to be published.
    pub fn leave(&mut self) -> Vec<Outgoing> {
        match std::mem::replace(&mut self.phase, Phase::Finished) {
            Phase::Recovery { assignment, .. } | Phase::Evaluating { assignment, .. } => {
                self.learner.abandon(assignment)
            }
            Phase::Idle | Phase::Finished => {}
        }
        vec![self.learner.leave(0)]
    }

    /// The learning inside.
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// The learning inside, for the messages of the other agents.
    pub fn learner_mut(&mut self) -> &mut Learner {
        &mut self.learner
    }

    /// Whether the run is over for this agent (its final report sent).
    pub fn is_done(&self) -> bool {
        self.learner.is_done()
    }

    /// The evaluation in progress or about to start, and whether the robot is
    /// still in the recovery phase before it.
    pub fn assignment(&self) -> (Option<&Assignment>, bool) {
        match &self.phase {
            Phase::Recovery { assignment, .. } => (Some(assignment), true),
            Phase::Evaluating { assignment, .. } => (Some(assignment), false),
            Phase::Idle | Phase::Finished => (None, false),
        }
    }

    /// How the ticks have kept time so far.
    pub fn timing(&self) -> TickTiming {
        let mut t = self.timing.clone();
        t.mean_late_s = if t.ticks == 0 {
            0.0
        } else {
            self.late_sum / t.ticks as f64
        };
        t
    }

    /// Whether an evaluation (or its recovery phase) is in progress.
    pub fn evaluating(&self) -> bool {
        matches!(
            self.phase,
            Phase::Recovery { .. } | Phase::Evaluating { .. }
        )
    }

    /// The wheels could not be set this tick: counted as a failed tick.
    pub fn drive_failed(&mut self, why: &str) -> Result<(), BodyFailure> {
        self.timing.bus_errors += 1;
        self.failed(why)
    }

    fn failed(&mut self, why: &str) -> Result<(), BodyFailure> {
        self.failures += 1;
        if self.failures >= self.config.max_bus_failures.max(1) {
            return Err(BodyFailure::Bus {
                ticks: self.failures,
                last: why.to_string(),
            });
        }
        Ok(())
    }

    /// One control tick: what the body read (or why it could not), how late
    /// the tick started after its deadline, and how many deadlines were skipped
    /// before it because an earlier tick ran past them.
    pub fn tick(
        &mut self,
        reading: Result<Reading, String>,
        late: Duration,
        skipped: u64,
    ) -> Result<Tick, BodyFailure> {
        let late_s = late.as_secs_f64();
        self.timing.ticks += 1;
        self.timing.skipped += skipped;
        self.late_sum += late_s;
        self.timing.max_late_s = self.timing.max_late_s.max(late_s);
        if late_s > self.timing.period_s {
            self.timing.over_period += 1;
        }
        let reading = match reading {
            Ok(r) => {
                self.failures = 0;
                self.reused = false;
                let r = self.sanitize(r);
                self.last = Some(r.clone());
                Some(r)
            }
            Err(why) => {
                self.timing.bus_errors += 1;
                self.failed(&why)?;
                match (&self.last, self.reused) {
                    (Some(last), false) => {
                        self.reused = true;
                        Some(last.clone())
                    }
                    _ => None,
                }
            }
        };
        let Some(reading) = reading else {
            // No reading to act on: stop, and redo the evaluation in progress.
            match std::mem::replace(&mut self.phase, Phase::Idle) {
                Phase::Recovery { assignment, .. } | Phase::Evaluating { assignment, .. } => {
                    self.learner.abandon(assignment)
                }
                Phase::Finished => self.phase = Phase::Finished,
                Phase::Idle => {}
            }
            return Ok(Tick {
                drive: (0.0, 0.0),
                out: Vec::new(),
            });
        };
        let mut out = Vec::new();
        let learning = !self.learner.learning_done();
        let drive = self.step(&reading, &mut out);
        if learning {
            self.schedule.learning_ticks += 1;
            match self.phase {
                Phase::Idle => self.schedule.idle_ticks += 1,
                Phase::Recovery { .. } => self.schedule.pause_ticks += 1,
                _ => {}
            }
        }
        Ok(Tick { drive, out })
    }

    /// Readings on the scale the controller and the fitness expect: IR values in
    /// 0..4095 (a NaN reads 0), measured speeds within the top speed and the
    /// encoders' tolerance.
    fn sanitize(&self, mut r: Reading) -> Reading {
        let n = self.learner.config().sensors;
        r.ir.resize(n, 0.0);
        for v in &mut r.ir {
            *v = if v.is_nan() {
                0.0
            } else {
                v.clamp(0.0, 4095.0)
            };
        }
        let max = self.learner.config().max_wheel_speed * (1.0 + WHEEL_SPEED_TOLERANCE);
        for v in &mut r.wheel_speeds {
            *v = if v.is_nan() { 0.0 } else { v.clamp(-max, max) };
        }
        r
    }

    fn step(&mut self, reading: &Reading, out: &mut Vec<Outgoing>) -> (f64, f64) {
        loop {
            match &mut self.phase {
                Phase::Finished => return (0.0, 0.0),
                Phase::Idle => match self.learner.what_next() {
                    Next::Evaluate(slot) => {
                        let assignment = self.learner.start(slot).expect("the slot just named");
                        self.phase = if self.config.recovery_ticks > 0 {
                            self.avoider.reset();
                            Phase::Recovery {
                                assignment,
                                left: self.config.recovery_ticks,
                            }
                        } else {
                            let eval = Box::new(self.learner.evaluation(&assignment));
                            Phase::Evaluating { assignment, eval }
                        };
                    }
                    Next::Wait { .. } => return (0.0, 0.0),
                    Next::Done => {
                        let mut schedule = self.schedule.clone();
                        schedule.staleness = self.learner.swarm().staleness().to_vec();
                        (schedule.moves, schedule.neighbourhood_sum) =
                            self.learner.swarm().neighbourhoods();
                        if let Some(Outgoing::Final(mut f)) = self.learner.report(schedule) {
                            f.timing = Some(self.timing());
                            out.push(Outgoing::Final(f));
                        }
                        self.phase = Phase::Finished;
                        return (0.0, 0.0);
                    }
                },
                Phase::Recovery { left, .. } => {
                    self.timing.recovery_ticks += 1;
                    *left -= 1;
                    let drive = self.avoider.step(&reading.ir);
                    if *left == 0 {
                        let Phase::Recovery { assignment, .. } =
                            std::mem::replace(&mut self.phase, Phase::Idle)
                        else {
                            unreachable!("matched above")
                        };
                        let eval = Box::new(self.learner.evaluation(&assignment));
                        self.phase = Phase::Evaluating { assignment, eval };
                    }
                    return drive;
                }
                Phase::Evaluating { assignment, eval } => {
                    let drive = eval.tick(&reading.ir, reading.wheel_speeds);
                    if eval.ticks() >= assignment.ticks {
                        let fitness = eval.fitness();
                        let Phase::Evaluating { assignment, .. } =
                            std::mem::replace(&mut self.phase, Phase::Idle)
                        else {
                            unreachable!("matched above")
                        };
                        out.extend(self.learner.finish(assignment, fitness));
                    }
                    return drive;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PsoParams;
    use protocol::RobotId;

    fn config(robot: RobotId, robots: u16, sensors: usize) -> AgentConfig {
        AgentConfig {
            robot,
            robots,
            joiners: 0,
            seed: 5,
            pso: PsoParams {
                population: 2 * robots as u32,
                iterations: 2,
                reevals: 1,
                dim: crate::body::weights_for(sensors),
                ..PsoParams::obstacle_avoidance()
            },
            eval_ticks: 5,
            final_evaluations: 2,
            final_ticks: 3,
            max_wheel_speed: 0.25,
            fitness: Default::default(),
            sensors,
            control_period_s: 0.032,
            body: Default::default(),
            leaves: Vec::new(),
        }
    }

    fn reading(sensors: usize) -> Reading {
        Reading {
            ir: vec![100.0; sensors],
            wheel_speeds: [0.1, 0.12],
        }
    }

    fn run(agent: &mut RealtimeAgent, sensors: usize) -> (u64, Vec<Outgoing>) {
        let mut all = Vec::new();
        for tick in 1..10_000 {
            let t = agent
                .tick(Ok(reading(sensors)), Duration::from_millis(1), 0)
                .unwrap();
            all.extend(t.out);
            if agent.is_done() {
                return (tick, all);
            }
        }
        panic!("no end");
    }

    #[test]
    fn a_lone_agent_runs_recovery_then_every_evaluation_back_to_back() {
        let rt = RealtimeConfig {
            recovery_ticks: 2,
            max_bus_failures: 3,
        };
        for sensors in [9, 8] {
            let (mut a, _) = RealtimeAgent::new(config(0, 1, sensors), rt);
            let (ticks, out) = run(&mut a, sensors);
            // Np 2 × Ni 2 × (Nre + 1) = 8 evaluations of 5 ticks and 2 final
            // ones of 3, each after 2 recovery ticks, then the tick that reports.
            assert_eq!(ticks, 8 * (2 + 5) + 2 * (2 + 3) + 1);
            let fin = out
                .iter()
                .find_map(|o| match o {
                    Outgoing::Final(f) => Some(f.clone()),
                    _ => None,
                })
                .unwrap();
            assert_eq!(fin.best_weights.len(), 2 * (sensors + 3));
            let t = fin.timing.expect("a real-time agent reports its timing");
            assert_eq!(t.ticks, ticks);
            assert_eq!(t.recovery_ticks, 10 * 2);
            assert!((t.mean_late_s - 0.001).abs() < 1e-12);
        }
    }

    #[test]
    fn a_failed_read_reuses_the_last_readings_once_then_redoes_the_evaluation() {
        let rt = RealtimeConfig {
            recovery_ticks: 0,
            max_bus_failures: 3,
        };
        let (mut a, _) = RealtimeAgent::new(config(0, 1, 9), rt);
        let ms = Duration::from_millis(1);
        let go = a.tick(Ok(reading(9)), ms, 0).unwrap().drive;
        assert!(a.evaluating());
        // The same readings again: the same kind of answer, still evaluating.
        let again = a.tick(Err("nack".into()), ms, 0).unwrap().drive;
        assert_ne!(again, (0.0, 0.0));
        assert!(a.evaluating());
        // A second failure in a row: stop, and the evaluation goes back.
        assert_eq!(a.tick(Err("nack".into()), ms, 0).unwrap().drive, (0.0, 0.0));
        assert!(!a.evaluating());
        // A third: the agent gives up.
        assert!(matches!(
            a.tick(Err("nack".into()), ms, 0),
            Err(BodyFailure::Bus { ticks: 3, .. })
        ));
        assert_eq!(a.timing().bus_errors, 3);
        let _ = go;
        // A good tick in between resets the count.
        let (mut b, _) = RealtimeAgent::new(config(0, 1, 9), rt);
        for _ in 0..10 {
            b.tick(Err("nack".into()), ms, 0).unwrap();
            b.tick(Err("nack".into()), ms, 0).unwrap();
            b.tick(Ok(reading(9)), ms, 0).unwrap();
        }
    }

    #[test]
    fn an_undisturbed_run_does_not_depend_on_lateness_and_failed_reads_only_delay_it() {
        let rt = RealtimeConfig {
            recovery_ticks: 1,
            max_bus_failures: 5,
        };
        let (mut a, _) = RealtimeAgent::new(config(0, 1, 9), rt);
        let (mut b, _) = RealtimeAgent::new(config(0, 1, 9), rt);
        let (_, out_a) = run(&mut a, 9);
        // b is late and loses whole evaluations to double failures now and then.
        let mut out_b = Vec::new();
        let mut k = 0u64;
        while !b.is_done() {
            k += 1;
            let r = if k % 13 < 2 {
                Err("nack".to_string())
            } else {
                Ok(reading(9))
            };
            out_b.extend(b.tick(r, Duration::from_millis(k % 40), 1).unwrap().out);
        }
        let fin = |out: &[Outgoing]| {
            out.iter()
                .find_map(|o| match o {
                    Outgoing::Final(f) => Some((f.best_weights.clone(), f.best_fitness)),
                    _ => None,
                })
                .unwrap()
        };
        assert_eq!(fin(&out_a), fin(&out_b));
        let t = b.timing();
        assert!(t.over_period > 0 && t.skipped == t.ticks && t.max_late_s >= 0.039);
    }

    #[test]
    fn a_planned_leave_stops_the_wheels_drops_the_evaluation_and_names_the_particles() {
        let rt = RealtimeConfig {
            recovery_ticks: 0,
            max_bus_failures: 3,
        };
        let mut cfg = config(1, 2, 9);
        cfg.pso.schedule = crate::Schedule::Asynchronous;
        let (mut a, _) = RealtimeAgent::new(cfg.clone(), rt);
        let ms = Duration::from_millis(1);
        let drive = a.tick(Ok(reading(9)), ms, 0).unwrap().drive;
        assert_ne!(drive, (0.0, 0.0), "evaluating");
        let out = a.leave();
        let [Outgoing::Leaving(l)] = &out[..] else {
            panic!("{out:?}")
        };
        assert_eq!((l.robot, l.particles.clone()), (1, vec![2, 3]));
        // From now on every tick drives 0 and nothing is evaluated.
        for _ in 0..20 {
            let t = a.tick(Ok(reading(9)), ms, 0).unwrap();
            assert_eq!(t.drive, (0.0, 0.0));
            assert!(t.out.is_empty());
        }
        assert!(!a.evaluating());
        // A new process of the same robot comes back holding nothing, until
        // its particles are handed back.
        let (b, first) = RealtimeAgent::rejoining(cfg, rt, 7).unwrap();
        assert!(matches!(&first[..], [Outgoing::Joining(j)] if j.robot == 1 && j.body == "sim"));
        assert_eq!(b.learner().swarm().particles().count(), 0);
        assert!(!b.learner().learning_done());
    }
}
