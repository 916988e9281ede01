//! Validation of decoded messages against the limits of a run (ARCHITECTURE.md,
//! Faults). A message that fails is dropped and counted by the receiver; it never
//! enters the swarm.

use crate::agent_to_agent::{Joining, Leaving, ParticleBest, ParticleState};
use crate::agent_to_coordinator::{FinalReport, History, IterationReport};
use crate::agent_to_world::{Command, Intent};
use crate::coordinator_to_all::{Collected, Experiment, LeaveRequest, Limits};
use crate::world_to_agent::Observation;

/// How far above the top wheel speed a measured wheel speed may be, relative to
/// it: wheel encoders on a real robot overshoot the set point a little.
pub const WHEEL_SPEED_TOLERANCE: f64 = 0.05;

/// Why a message was rejected; the variant names the kind for counting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Invalid {
    /// A robot id outside 0..robots.
    #[error("robot id {0} out of range")]
    Robot(u16),
    /// A particle id outside 0..population.
    #[error("particle id {0} out of range")]
    Particle(u32),
    /// A vector of the wrong dimension.
    #[error("dimension {found}, expected {expected}")]
    Dimension {
        /// Length received.
        found: usize,
        /// Length expected.
        expected: usize,
    },
    /// A NaN or infinite number.
    #[error("non-finite number in {0}")]
    NotFinite(&'static str),
    /// An iteration outside the run.
    #[error("iteration {0} outside the run")]
    Iteration(u32),
    /// A value outside its physical range.
    #[error("{0} out of range")]
    Range(&'static str),
}

impl Invalid {
    /// A short stable name of the kind, for drop counters and logs.
    pub fn kind(&self) -> &'static str {
        match self {
            Invalid::Robot(_) => "robot-id",
            Invalid::Particle(_) => "particle-id",
            Invalid::Dimension { .. } => "dimension",
            Invalid::NotFinite(_) => "not-finite",
            Invalid::Iteration(_) => "iteration",
            Invalid::Range(_) => "range",
        }
    }
}

/// A message that can be checked against the run's limits.
pub trait Validate {
    /// `Ok` when the message may be used.
    fn validate(&self, limits: &Limits) -> Result<(), Invalid>;
}

fn finite(values: &[f64], what: &'static str) -> Result<(), Invalid> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Invalid::NotFinite(what))
    }
}

fn vector(values: &[f64], limits: &Limits, what: &'static str) -> Result<(), Invalid> {
    if values.len() != limits.dim {
        return Err(Invalid::Dimension {
            found: values.len(),
            expected: limits.dim,
        });
    }
    finite(values, what)
}

fn robot(id: u16, limits: &Limits) -> Result<(), Invalid> {
    if id < limits.robots {
        Ok(())
    } else {
        Err(Invalid::Robot(id))
    }
}

fn particle(id: u32, limits: &Limits) -> Result<(), Invalid> {
    if id < limits.population {
        Ok(())
    } else {
        Err(Invalid::Particle(id))
    }
}

fn iteration(it: u32, max: u32) -> Result<(), Invalid> {
    if (1..=max).contains(&it) {
        Ok(())
    } else {
        Err(Invalid::Iteration(it))
    }
}

impl Validate for Observation {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        robot(self.robot, limits)?;
        finite(&self.readings, "readings")?;
        finite(&self.wheel_speeds, "wheel speeds")?;
        if let Some(slot) = self.slot {
            iteration(slot.iteration, limits.iterations + 1)?;
        }
        if !self.readings.iter().all(|r| (0.0..=4095.0).contains(r)) {
            return Err(Invalid::Range("readings"));
        }
        let top = limits.max_wheel_speed * (1.0 + WHEEL_SPEED_TOLERANCE);
        if !self.wheel_speeds.iter().all(|v| v.abs() <= top) {
            return Err(Invalid::Range("wheel speeds"));
        }
        if self.records.len() > limits.robots as usize {
            return Err(Invalid::Range("record counts"));
        }
        for r in self.joined.iter().chain(&self.hears) {
            robot(*r, limits)?;
        }
        Ok(())
    }
}

impl Validate for Command {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        robot(self.robot, limits)?;
        finite(&[self.left, self.right], "wheel speeds")?;
        match self.intent {
            Intent::Place(slot) | Intent::Start(slot) | Intent::Wait { next: slot } => {
                iteration(slot.iteration, limits.iterations + 1)
            }
            Intent::Drive | Intent::Done | Intent::Leave => Ok(()),
        }
    }
}

impl Validate for ParticleBest {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        particle(self.particle, limits)?;
        robot(self.from, limits)?;
        iteration(self.iteration, limits.iterations)?;
        vector(&self.position, limits, "position")?;
        finite(&[self.fitness], "fitness")?;
        if self.evaluations == 0 {
            return Err(Invalid::Range("evaluation count"));
        }
        Ok(())
    }
}

impl Validate for ParticleState {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        particle(self.particle, limits)?;
        robot(self.from, limits)?;
        robot(self.holder, limits)?;
        iteration(self.iteration, limits.iterations)?;
        vector(&self.position, limits, "position")?;
        vector(&self.velocity, limits, "velocity")?;
        vector(&self.best_position, limits, "best position")?;
        finite(&[self.best_fitness], "fitness")?;
        if self.best_evaluations == 0 {
            return Err(Invalid::Range("evaluation count"));
        }
        Ok(())
    }
}

impl Validate for Leaving {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        robot(self.robot, limits)?;
        for p in &self.particles {
            particle(*p, limits)?;
        }
        Ok(())
    }
}

impl Validate for LeaveRequest {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        robot(self.robot, limits)
    }
}

impl Validate for Joining {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        robot(self.robot, limits)?;
        // A body kind's name, not a payload.
        if self.body.len() > 32 {
            return Err(Invalid::Range("body kind"));
        }
        Ok(())
    }
}

impl Validate for IterationReport {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        robot(self.robot, limits)?;
        iteration(self.iteration, limits.iterations)?;
        for p in &self.particles {
            particle(p.particle, limits)?;
            finite(&[p.best_fitness], "fitness")?;
        }
        Ok(())
    }
}

impl Validate for FinalReport {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        robot(self.robot, limits)?;
        particle(self.best_particle, limits)?;
        vector(&self.best_weights, limits, "best weights")?;
        finite(&[self.best_fitness], "fitness")?;
        finite(&self.final_fitness, "final fitness")?;
        for p in &self.particles {
            particle(*p, limits)?;
        }
        if let Some((_, ps)) = &self.rejoined {
            for p in ps {
                particle(*p, limits)?;
            }
        }
        if let Some(t) = &self.timing {
            finite(&[t.period_s, t.mean_late_s, t.max_late_s], "tick timing")?;
        }
        Ok(())
    }
}

impl Validate for History {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        robot(self.robot, limits)?;
        for r in &self.reports {
            r.validate(limits)?;
        }
        if let Some(f) = &self.final_report {
            f.validate(limits)?;
            if f.robot != self.robot {
                return Err(Invalid::Robot(f.robot));
            }
        }
        for o in &self.outages {
            iteration(o.iteration.max(1), limits.iterations + 1)?;
            finite(&[o.seconds], "outage")?;
            if o.seconds < 0.0 {
                return Err(Invalid::Range("outage"));
            }
        }
        Ok(())
    }
}

/// Whether `name` can be a run name: it is one chunk of every key.
pub fn is_run_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl Validate for Experiment {
    /// Checks the experiment against its own limits (`limits` is ignored: the
    /// experiment is where the limits come from).
    fn validate(&self, _: &Limits) -> Result<(), Invalid> {
        let l = &self.limits;
        if !is_run_name(&self.run) {
            return Err(Invalid::Range("run name"));
        }
        // The limits' robots are those the run may hold: its start's and
        // those that may join it (`max_robots`).
        if self.robots == 0 || l.robots < self.robots {
            return Err(Invalid::Robot(self.robots));
        }
        if l.population == 0 {
            return Err(Invalid::Particle(0));
        }
        if l.dim == 0 {
            return Err(Invalid::Dimension {
                found: 0,
                expected: 1,
            });
        }
        if l.iterations == 0 || l.iterations == u32::MAX {
            return Err(Invalid::Iteration(l.iterations));
        }
        if !(l.max_wheel_speed.is_finite() && l.max_wheel_speed > 0.0) {
            return Err(Invalid::Range("max wheel speed"));
        }
        if self.eval_ticks == 0 || self.final_ticks == 0 {
            return Err(Invalid::Range("evaluation ticks"));
        }
        if self
            .radio_range_m
            .is_some_and(|r| !(r.is_finite() && r >= 0.0))
        {
            return Err(Invalid::Range("radio range"));
        }
        Ok(())
    }
}

impl Validate for Collected {
    fn validate(&self, limits: &Limits) -> Result<(), Invalid> {
        for r in &self.robots {
            robot(*r, limits)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: Limits = Limits {
        robots: 4,
        population: 10,
        dim: 24,
        iterations: 5,
        max_wheel_speed: 0.25,
    };

    fn best() -> ParticleBest {
        ParticleBest {
            iteration: 2,
            from: 0,
            seq: 0,
            epoch: 0,
            particle: 3,
            position: vec![0.5; 24],
            fitness: 0.3,
            evaluations: 2,
        }
    }

    #[test]
    fn a_well_formed_best_passes() {
        assert_eq!(best().validate(&LIMITS), Ok(()));
    }

    #[test]
    fn each_kind_of_bad_best_is_named() {
        let mut b = best();
        b.fitness = f64::NAN;
        assert_eq!(b.validate(&LIMITS).unwrap_err().kind(), "not-finite");
        let mut b = best();
        b.position.push(0.0);
        assert_eq!(b.validate(&LIMITS).unwrap_err().kind(), "dimension");
        let mut b = best();
        b.particle = 10;
        assert_eq!(b.validate(&LIMITS).unwrap_err().kind(), "particle-id");
        let mut b = best();
        b.iteration = 1_000_000;
        assert_eq!(b.validate(&LIMITS).unwrap_err().kind(), "iteration");
        let mut b = best();
        b.position[5] = f64::INFINITY;
        assert_eq!(b.validate(&LIMITS).unwrap_err().kind(), "not-finite");
    }

    #[test]
    fn a_history_is_checked_report_by_report_and_outage_by_outage() {
        let report = IterationReport {
            robot: 2,
            iteration: 3,
            evaluations: 6,
            since: 0,
            particles: vec![crate::ParticleSummary {
                particle: 4,
                best_fitness: 0.5,
                best_evaluations: 2,
                evaluations: 4,
                handed_back: false,
            }],
        };
        let mut h = History {
            robot: 1,
            reports: vec![report.clone()],
            final_report: None,
            outages: vec![crate::Outage {
                iteration: 3,
                seconds: 1.5,
            }],
        };
        assert_eq!(h.validate(&LIMITS), Ok(()));
        h.outages[0].seconds = f64::NAN;
        assert_eq!(h.validate(&LIMITS).unwrap_err().kind(), "not-finite");
        h.outages[0].seconds = -1.0;
        assert_eq!(h.validate(&LIMITS), Err(Invalid::Range("outage")));
        h.outages.clear();
        h.reports[0].particles[0].particle = 10;
        assert_eq!(h.validate(&LIMITS).unwrap_err().kind(), "particle-id");
        h.reports[0] = report;
        h.robot = 4;
        assert_eq!(h.validate(&LIMITS), Err(Invalid::Robot(4)));
    }

    fn experiment() -> Experiment {
        Experiment {
            run: "r-1".into(),
            seed: 3,
            robots: 4,
            limits: LIMITS,
            eval_ticks: 625,
            final_evaluations: 40,
            final_ticks: 938,
            world: String::new(),
            agent: String::new(),
            coordinator: String::new(),
            radio_range_m: None,
        }
    }

    #[test]
    fn an_experiment_is_checked_against_its_own_limits() {
        let any = Limits {
            robots: 1,
            ..LIMITS
        };
        assert_eq!(experiment().validate(&any), Ok(()));
        let bad = |f: fn(&mut Experiment)| {
            let mut e = experiment();
            f(&mut e);
            e.validate(&any).unwrap_err()
        };
        assert_eq!(bad(|e| e.robots = 5), Invalid::Robot(5));
        assert_eq!(bad(|e| e.run = "a/b".into()), Invalid::Range("run name"));
        assert_eq!(bad(|e| e.limits.iterations = 0), Invalid::Iteration(0));
        assert_eq!(
            bad(|e| e.limits.max_wheel_speed = f64::NAN),
            Invalid::Range("max wheel speed")
        );
        assert_eq!(
            bad(|e| e.eval_ticks = 0),
            Invalid::Range("evaluation ticks")
        );
    }

    #[test]
    fn measured_wheel_speeds_beyond_the_top_speed_or_not_finite_are_rejected() {
        let mut o = Observation {
            tick: 0,
            robot: 1,
            epoch: 0,
            slot: None,
            readings: [10.0; 9],
            wheel_speeds: [0.26, -0.26],
            pausing: false,
            records: Vec::new(),
            joined: Vec::new(),
            hears: Vec::new(),
        };
        // Within the encoders' tolerance of 5 %.
        assert_eq!(o.validate(&LIMITS), Ok(()));
        o.wheel_speeds[1] = -0.27;
        assert_eq!(o.validate(&LIMITS), Err(Invalid::Range("wheel speeds")));
        o.wheel_speeds[1] = f64::NAN;
        assert_eq!(o.validate(&LIMITS), Err(Invalid::NotFinite("wheel speeds")));
        o.wheel_speeds = [f64::INFINITY, 0.0];
        assert_eq!(o.validate(&LIMITS).unwrap_err().kind(), "not-finite");
    }

    #[test]
    fn observations_outside_the_sensor_range_are_rejected() {
        let mut o = Observation {
            tick: 0,
            robot: 1,
            epoch: 0,
            slot: None,
            readings: [10.0; 9],
            wheel_speeds: [0.25, -0.25],
            pausing: false,
            records: Vec::new(),
            joined: Vec::new(),
            hears: Vec::new(),
        };
        assert_eq!(o.validate(&LIMITS), Ok(()));
        o.readings[2] = 5000.0;
        assert_eq!(o.validate(&LIMITS), Err(Invalid::Range("readings")));
        o.robot = 9;
        assert_eq!(o.validate(&LIMITS), Err(Invalid::Robot(9)));
    }
}
