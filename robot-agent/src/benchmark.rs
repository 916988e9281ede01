//! The benchmark functions of SPEC §6 (minimised; the swarm maximises −f).

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A benchmark function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Function {
    /// f1(x) = Σ x_i².
    Sphere,
    /// f2(x) = Σ_{i<D} [100 (x_{i+1} − x_i²)² + (1 − x_i)²].
    Rosenbrock,
    /// f3(x) = 10 D + Σ [x_i² − 10 cos(2π x_i)].
    Rastrigin,
    /// f4(x) = 1 + Σ x_i²/4000 − Π cos(x_i / √i), i from 1.
    Griewank,
}

impl Function {
    /// Every function, in SPEC order.
    pub const ALL: [Function; 4] = [
        Function::Sphere,
        Function::Rosenbrock,
        Function::Rastrigin,
        Function::Griewank,
    ];

    /// Its lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Function::Sphere => "sphere",
            Function::Rosenbrock => "rosenbrock",
            Function::Rastrigin => "rastrigin",
            Function::Griewank => "griewank",
        }
    }

    /// Where the minimum (0) is, in `dim` dimensions.
    pub fn minimum(self, dim: usize) -> Vec<f64> {
        match self {
            Function::Rosenbrock => vec![1.0; dim],
            _ => vec![0.0; dim],
        }
    }

    /// f(x).
    pub fn value(self, x: &[f64]) -> f64 {
        match self {
            Function::Sphere => x.iter().map(|v| v * v).sum(),
            Function::Rosenbrock => x
                .windows(2)
                .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
                .sum(),
            Function::Rastrigin => {
                10.0 * x.len() as f64
                    + x.iter()
                        .map(|v| v * v - 10.0 * (2.0 * PI * v).cos())
                        .sum::<f64>()
            }
            Function::Griewank => {
                let sum: f64 = x.iter().map(|v| v * v / 4000.0).sum();
                let prod: f64 = x
                    .iter()
                    .enumerate()
                    .map(|(i, v)| (v / ((i + 1) as f64).sqrt()).cos())
                    .product();
                1.0 + sum - prod
            }
        }
    }
}

impl std::str::FromStr for Function {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Function::ALL
            .into_iter()
            .find(|f| f.name() == s.to_ascii_lowercase())
            .ok_or_else(|| {
                format!(
                    "unknown function `{s}`: expected sphere, rosenbrock, rastrigin or griewank"
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_function_is_zero_at_its_minimum() {
        for f in Function::ALL {
            let v = f.value(&f.minimum(24));
            assert!(v.abs() < 1e-12, "{} at its minimum is {v}", f.name());
        }
    }

    #[test]
    fn known_values_away_from_the_minimum() {
        let ones = vec![1.0; 24];
        assert_eq!(Function::Sphere.value(&ones), 24.0);
        assert_eq!(Function::Rosenbrock.value(&[0.0, 0.0]), 1.0);
        assert!((Function::Rastrigin.value(&ones) - 24.0).abs() < 1e-9);
        assert!(Function::Griewank.value(&ones) > 0.0);
        assert!("Sphere".parse::<Function>().is_ok());
        assert!("cube"
            .parse::<Function>()
            .unwrap_err()
            .contains("unknown function"));
    }
}
