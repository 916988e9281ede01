//! One evaluation in progress: a controller with the weights under test and the
//! fitness accumulator, fed one observation per tick.

use crate::{Controller, Fitness, FitnessVariant};
use protocol::NUM_SENSORS;

/// A controller being evaluated.
#[derive(Debug, Clone)]
pub struct Evaluation {
    controller: Controller,
    fitness: Fitness,
    max_speed: f64,
}

impl Evaluation {
    /// Starts evaluating `weights` on wheels of top speed `max_speed`.
    pub fn new(weights: &[f64], max_speed: f64, variant: FitnessVariant) -> Evaluation {
        Evaluation {
            controller: Controller::new(weights, max_speed),
            fitness: Fitness::new(max_speed, variant),
            max_speed,
        }
    }

    /// One tick: the readings in, the clamped wheel command out (and accumulated).
    pub fn tick(&mut self, readings: &[f64; NUM_SENSORS]) -> (f64, f64) {
        let (l, r) = self.controller.step(readings);
        let (l, r) = (
            l.clamp(-self.max_speed, self.max_speed),
            r.clamp(-self.max_speed, self.max_speed),
        );
        self.fitness.add(l, r, readings);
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
