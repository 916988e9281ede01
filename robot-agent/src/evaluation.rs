//! One evaluation in progress: a controller with the weights under test and the
//! fitness accumulator, fed one observation per tick.

use crate::controller::Controller;
use crate::fitness::Fitness;
use crate::fitness::{FitnessConfig, SpeedSource};

/// A controller being evaluated.
#[derive(Debug, Clone)]
pub struct Evaluation {
    controller: Controller,
    fitness: Fitness,
    max_speed: f64,
    source: SpeedSource,
}

impl Evaluation {
    /// Starts evaluating `weights` on the 9 sensors of a Khepera III, wheels of
    /// top speed `max_speed`.
    pub fn new(weights: &[f64], max_speed: f64, fitness: FitnessConfig) -> Evaluation {
        Evaluation::for_sensors(protocol::NUM_SENSORS, weights, max_speed, fitness)
    }

    /// Starts evaluating `weights` on a ring of `sensors` IR sensors.
    pub fn for_sensors(
        sensors: usize,
        weights: &[f64],
        max_speed: f64,
        fitness: FitnessConfig,
    ) -> Evaluation {
        Evaluation {
            controller: Controller::for_sensors(sensors, weights, max_speed),
            fitness: Fitness::new(max_speed, fitness.variant),
            max_speed,
            source: fitness.speed_source,
        }
    }

    /// One tick: the readings and the measured wheel speeds `[left, right]` of the
    /// period that ended with them in, the clamped wheel command out. The fitness
    /// accumulates the readings with the measured speeds, or with this command
    /// under [`SpeedSource::Commanded`].
    pub fn tick(&mut self, readings: &[f64], measured: [f64; 2]) -> (f64, f64) {
        let (l, r) = self.controller.step(readings);
        let (l, r) = (
            l.clamp(-self.max_speed, self.max_speed),
            r.clamp(-self.max_speed, self.max_speed),
        );
        match self.source {
            SpeedSource::Measured => self.fitness.add(measured[0], measured[1], readings),
            SpeedSource::Commanded => self.fitness.add(l, r, readings),
        }
        (l, r)
    }

    /// The fitness so far.
    pub fn fitness(&self) -> f64 {
        self.fitness.value()
    }

    /// Ticks done.
    pub fn ticks(&self) -> u64 {
        self.fitness.ticks()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive_flat_out(source: SpeedSource, measured: [f64; 2]) -> f64 {
        let mut w = [0.0; crate::WEIGHTS];
        w[9] = 50.0; // both biases: full speed ahead
        w[12 + 9] = 50.0;
        let cfg = FitnessConfig {
            speed_source: source,
            ..FitnessConfig::default()
        };
        let mut e = Evaluation::new(&w, 0.25, cfg);
        for _ in 0..10 {
            e.tick(&[7.0; 9], measured);
        }
        e.fitness()
    }

    #[test]
    fn the_measured_speeds_are_scored_not_the_command() {
        // The controller asks for full speed but the wheels are held at rest.
        assert_eq!(drive_flat_out(SpeedSource::Measured, [0.0, 0.0]), 0.0);
        assert!(drive_flat_out(SpeedSource::Commanded, [0.0, 0.0]) > 0.99);
        // Wheels that do turn at full speed score the same either way.
        let a = drive_flat_out(SpeedSource::Measured, [0.25, 0.25]);
        let b = drive_flat_out(SpeedSource::Commanded, [0.0, 0.0]);
        assert!((a - b).abs() < 1e-12, "{a} {b}");
    }
}
