//! Floreano & Mondada's obstacle-avoidance fitness (SPEC §4), accumulated per
//! control tick and computed at the end of an evaluation.
//!
//! The wheel speeds it scores are, by default, the **measured** ones that arrive
//! with each observation (a simulator's motor model or a robot's encoders): the
//! fitness scores what the wheels did, so a controller that flips its command
//! every tick cannot pass for one that drives.

use serde::{Deserialize, Serialize};

const READING_SCALE: f64 = 4096.0;

/// How the three terms are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FitnessVariant {
    /// F = V · (1 − √Δv) · (1 − i) of the three time averages (the study's).
    #[default]
    MeanTerms,
    /// The per-step product averaged over time (a known variant).
    PerStepProduct,
}

/// Which wheel speeds V and Δv are computed from (SPEC §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SpeedSource {
    /// The measured wheel speeds of each observation: the wheels' own speeds (the
    /// motor model's, or the encoders'), which a command flipping every tick
    /// cannot fake. A wheel that turns against a wall still counts as speed; the
    /// IR term is what penalises it.
    #[default]
    Measured,
    /// The commanded speeds after clamping: what the controller asked for. An
    /// oscillation in place can max this out; kept as an ablation.
    Commanded,
}

/// How the fitness of an evaluation is computed: `[fitness]` of an experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitnessConfig {
    /// How the three terms are combined.
    pub variant: FitnessVariant,
    /// Which wheel speeds V and Δv come from.
    pub speed_source: SpeedSource,
}

/// The fitness accumulator of one evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct Fitness {
    max_speed: f64,
    variant: FitnessVariant,
    ticks: u64,
    speed: f64,
    difference: f64,
    activity: f64,
    product: f64,
}

impl Fitness {
    /// An empty accumulator for wheels of top speed `max_speed`.
    pub fn new(max_speed: f64, variant: FitnessVariant) -> Fitness {
        Fitness {
            max_speed,
            variant,
            ticks: 0,
            speed: 0.0,
            difference: 0.0,
            activity: 0.0,
            product: 0.0,
        }
    }

    /// Adds one tick: the wheel speeds (m/s) and the readings of one observation.
    /// Measured speeds are those of the period that ended with the readings, so
    /// the first tick after a placement adds 0 (V is at most (T − 1)/T of an
    /// evaluation of T ticks); commanded speeds are the command computed from
    /// the readings.
    pub fn add(&mut self, left: f64, right: f64, readings: &[f64]) {
        let v = (left.abs() + right.abs()) / (2.0 * self.max_speed);
        let dv = (left - right).abs() / (2.0 * self.max_speed);
        let i = readings.iter().fold(0.0f64, |m, r| m.max(*r)) / READING_SCALE;
        self.ticks += 1;
        self.speed += v;
        self.difference += dv;
        self.activity += i;
        if self.variant == FitnessVariant::PerStepProduct {
            self.product += v * (1.0 - dv.sqrt()) * (1.0 - i);
        }
    }

    /// Ticks accumulated so far.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// F in [0, 1]; 0 for an evaluation of no ticks.
    pub fn value(&self) -> f64 {
        if self.ticks == 0 {
            return 0.0;
        }
        let n = self.ticks as f64;
        let f = match self.variant {
            FitnessVariant::MeanTerms => {
                let (v, dv, i) = (self.speed / n, self.difference / n, self.activity / n);
                v * (1.0 - dv.sqrt()) * (1.0 - i)
            }
            FitnessVariant::PerStepProduct => self.product / n,
        };
        f.clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn constant(left: f64, right: f64, reading: f64, variant: FitnessVariant) -> f64 {
        let mut f = Fitness::new(0.25, variant);
        for _ in 0..100 {
            f.add(left, right, &[reading; 9]);
        }
        f.value()
    }

    #[test]
    fn straight_at_full_speed_far_from_walls_is_almost_one() {
        let f = constant(0.25, 0.25, 7.0, FitnessVariant::MeanTerms);
        assert!((f - (1.0 - 7.0 / 4096.0)).abs() < 1e-12, "{f}");
        assert!((constant(-0.25, -0.25, 7.0, FitnessVariant::MeanTerms) - f).abs() < 1e-12);
    }

    #[test]
    fn spinning_in_place_at_full_speed_is_zero() {
        assert_eq!(constant(0.25, -0.25, 7.0, FitnessVariant::MeanTerms), 0.0);
        assert_eq!(
            constant(-0.25, 0.25, 7.0, FitnessVariant::PerStepProduct),
            0.0
        );
    }

    #[test]
    fn touching_a_wall_drives_it_towards_zero() {
        let f = constant(0.25, 0.25, 3983.0, FitnessVariant::MeanTerms);
        assert!((f - (1.0 - 3983.0 / 4096.0)).abs() < 1e-12);
        assert!(f < 0.03);
    }

    #[test]
    fn half_speed_with_a_difference_matches_the_hand_computed_value() {
        // l = 0.1, r = 0.05: V = 0.3, Δv = 0.1, i = 1000/4096.
        let f = constant(0.1, 0.05, 1000.0, FitnessVariant::MeanTerms);
        let expected = 0.3 * (1.0 - 0.1f64.sqrt()) * (1.0 - 1000.0 / 4096.0);
        assert!((f - expected).abs() < 1e-12);
    }

    #[test]
    fn the_variants_differ_when_terms_vary_over_time() {
        let mut a = Fitness::new(0.25, FitnessVariant::MeanTerms);
        let mut b = Fitness::new(0.25, FitnessVariant::PerStepProduct);
        for (l, r, s) in [(0.25, 0.25, 7.0), (0.25, -0.25, 3000.0)] {
            a.add(l, r, &[s; 9]);
            b.add(l, r, &[s; 9]);
        }
        assert!((a.value() - b.value()).abs() > 0.05);
    }
}
