//! [`PsoParams`]: the optimiser's parameters (SPEC §5 table), validated once.

use serde::{Deserialize, Serialize};

/// The parameters of the optimiser (SPEC §5 table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PsoParams {
    /// Population Np.
    pub population: u32,
    /// Iterations Ni.
    pub iterations: u32,
    /// Re-evaluations of each personal best per iteration, Nre.
    pub reevals: u32,
    /// Dimension D.
    pub dim: usize,
    /// Inertia w.
    pub inertia: f64,
    /// Personal weight wp.
    pub personal_weight: f64,
    /// Neighbourhood weight wn.
    pub neighbour_weight: f64,
    /// Velocity clamp vmax.
    pub vmax: f64,
    /// Lower end of the initial position range.
    pub init_lo: f64,
    /// Upper end of the initial position range.
    pub init_hi: f64,
}

impl Default for PsoParams {
    fn default() -> Self {
        PsoParams::obstacle_avoidance()
    }
}

/// A parameter that the optimiser cannot run with, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid PSO parameter: `{field}` {problem}")]
pub struct ParamError {
    /// The field at fault.
    pub field: &'static str,
    /// What is wrong with it.
    pub problem: String,
}

impl PsoParams {
    /// The obstacle-avoidance column of SPEC §5.
    pub fn obstacle_avoidance() -> PsoParams {
        PsoParams {
            population: 100,
            iterations: 50,
            reevals: 1,
            dim: crate::controller::WEIGHTS,
            inertia: 0.8,
            personal_weight: 2.0,
            neighbour_weight: 2.0,
            vmax: 20.0,
            init_lo: -20.0,
            init_hi: 20.0,
        }
    }

    /// The benchmark-function column of SPEC §5.
    pub fn benchmark() -> PsoParams {
        PsoParams {
            population: 100,
            iterations: 500,
            reevals: 0,
            dim: 24,
            inertia: 0.6,
            personal_weight: 2.0,
            neighbour_weight: 2.0,
            vmax: 5.12,
            init_lo: -5.12,
            init_hi: 5.12,
        }
    }

    /// Checks every value once.
    pub fn validate(&self) -> Result<(), ParamError> {
        let err = |field, problem: String| Err(ParamError { field, problem });
        if self.population == 0 {
            return err("population", "must be at least 1".into());
        }
        if self.iterations == 0 {
            return err("iterations", "must be at least 1".into());
        }
        if self.dim == 0 {
            return err("dim", "must be at least 1".into());
        }
        for (field, v) in [
            ("inertia", self.inertia),
            ("personal_weight", self.personal_weight),
            ("neighbour_weight", self.neighbour_weight),
            ("init_lo", self.init_lo),
            ("init_hi", self.init_hi),
        ] {
            if !v.is_finite() {
                return err(field, format!("must be a finite number, got {v}"));
            }
        }
        if !(self.vmax.is_finite() && self.vmax > 0.0) {
            return err(
                "vmax",
                format!("must be a positive number, got {}", self.vmax),
            );
        }
        if self.init_lo >= self.init_hi {
            return err(
                "init_lo",
                format!(
                    "must be below init_hi ({} ≥ {})",
                    self.init_lo, self.init_hi
                ),
            );
        }
        Ok(())
    }

    /// Evaluations in a whole run: Np · Ni · (Nre + 1).
    pub fn evaluations(&self) -> u64 {
        self.population as u64 * self.iterations as u64 * (self.reevals as u64 + 1)
    }
}
