//! Benchmark-function runs (SPEC §6): the same swarm code, with f evaluated
//! directly instead of in a robot (maximising −f).

use robot_agent::{Function, PsoParams};
use serde::Serialize;

use crate::run::local::LocalSwarms;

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

/// Linear-interpolated percentile `q` in [0, 1] of `values`.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (pos - lo as f64) * (v[hi] - v[lo])
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn percentiles_interpolate() {
        let v = [4.0, 1.0, 3.0, 2.0, 5.0];
        assert_eq!(percentile(&v, 0.5), 3.0);
        assert_eq!(percentile(&v, 0.1), 1.4);
        assert_eq!(percentile(&v, 1.0), 5.0);
    }
}
