//! The benchmark functions of SPEC §6 ([`Function`], minimised) and their runs:
//! the robots' own swarm code, with f evaluated directly instead of in a robot
//! (maximising −f).

use std::f64::consts::PI;

use robot_agent::PsoParams;
use serde::{Deserialize, Serialize};

use crate::run::local::LocalSwarms;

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

/// The result of one benchmark run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FunctionRun {
    /// Function minimised.
    pub function: &'static str,
    /// Run index (0-based).
    pub run: u32,
    /// Seed of this run.
    pub seed: u64,
    /// Population.
    pub population: u32,
    /// Iterations.
    pub iterations: u32,
    /// Best f among the personal bests at the end.
    pub best_value: f64,
}

/// Minimises `function` with `params`, the population split among `agents` agents.
/// Returns the best f among the personal bests and its position.
pub fn minimise(function: Function, params: &PsoParams, seed: u64, agents: u32) -> (f64, Vec<f64>) {
    let mut swarms = LocalSwarms::new(params, seed, agents);
    while !swarms.is_finished() {
        let fitness: Vec<Vec<f64>> = swarms
            .jobs()
            .iter()
            .map(|jobs| jobs.iter().map(|j| -function.value(&j.weights)).collect())
            .collect();
        swarms.complete(&fitness);
    }
    let (_, position, fitness, _) = swarms.best();
    (-fitness, position)
}

/// `runs` independent runs of `function` with `params`, seeds `seed`, `seed +
/// 1`, …, the population split among `agents` agents, `jobs` at once; in run order.
pub fn run_benchmarks(
    function: Function,
    params: &PsoParams,
    seed: u64,
    runs: u32,
    agents: u32,
    jobs: usize,
) -> Vec<FunctionRun> {
    let indices: Vec<u32> = (0..runs).collect();
    crate::pool::map(
        &indices,
        jobs,
        || (),
        |_, &run| {
            let seed = seed + run as u64;
            let (best_value, _) = minimise(function, params, seed, agents);
            FunctionRun {
                function: function.name(),
                run,
                seed,
                population: params.population,
                iterations: params.iterations,
                best_value,
            }
        },
    )
}

/// Writes `runs` as `dir/runs.csv` (the folder made if needed).
pub fn write_runs_csv(dir: &std::path::Path, runs: &[FunctionRun]) -> anyhow::Result<()> {
    use anyhow::Context;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in runs {
        w.serialize(r)?;
    }
    crate::run::output::write_atomic(&dir.join("runs.csv"), &w.into_inner()?)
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

    fn small() -> PsoParams {
        PsoParams {
            population: 17,
            iterations: 40,
            ..PsoParams::benchmark()
        }
    }

    #[test]
    fn splitting_among_agents_does_not_change_the_algorithm() {
        for f in Function::ALL {
            let (alone, pos) = minimise(f, &small(), 11, 1);
            for agents in [3, 8] {
                let (split, pos2) = minimise(f, &small(), 11, agents);
                assert_eq!(
                    alone.to_bits(),
                    split.to_bits(),
                    "{} with {agents} agents",
                    f.name()
                );
                assert_eq!(pos, pos2);
            }
        }
    }

    #[test]
    fn the_swarm_improves_on_the_sphere() {
        let (v, _) = minimise(Function::Sphere, &small(), 3, 1);
        // After iteration 1 the best of 17 random points of [−5.12, 5.12]^24 has
        // f ≈ 130 (the mean is 210); 40 iterations must cut that several-fold.
        let mut first = LocalSwarms::new(
            &PsoParams {
                iterations: 1,
                ..small()
            },
            3,
            1,
        );
        let fitness: Vec<Vec<f64>> = first
            .jobs()
            .iter()
            .map(|jobs| {
                jobs.iter()
                    .map(|j| -Function::Sphere.value(&j.weights))
                    .collect()
            })
            .collect();
        first.complete(&fitness);
        let initial = -first.rows()[0].best_fitness;
        assert!(
            v < initial / 3.0,
            "sphere {initial} → {v} after 40 iterations"
        );
        let (other, _) = minimise(Function::Sphere, &small(), 4, 1);
        assert_ne!(v, other, "another seed should give another run");
    }
}
