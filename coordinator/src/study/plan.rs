//! The guidelines of SPEC §7: choose Np and Ni so that learning fits a time budget.

use serde::Serialize;

/// What the guidelines give.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    /// Np = max(D, N_rob).
    pub population: u32,
    /// Ni = ⌊t_budget_wc / (te · ⌈Np / N_rob⌉ · (Nre + 1))⌋.
    pub iterations: u32,
    /// t_tot of the plan, s.
    pub total_evaluation_time_s: f64,
    /// t_wc of the plan, s.
    pub wall_clock_evaluation_time_s: f64,
}

/// Why no plan fits.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A value out of range.
    #[error("`{0}` must be positive")]
    NotPositive(&'static str),
    /// Not even one iteration fits.
    #[error("the budget ({budget_s} s wall-clock) is shorter than one iteration ({iteration_s} s): raise the budget, add robots or shorten the evaluation span")]
    TooShort {
        /// Wall-clock budget, s.
        budget_s: f64,
        /// One iteration, s.
        iteration_s: f64,
    },
}

/// Applies the guidelines. `budget_s` is the total evaluation time over all
/// robots, or the wall-clock time when `wall_clock` is set.
pub fn plan(
    budget_s: f64,
    wall_clock: bool,
    robots: u32,
    dim: u32,
    eval_span_s: f64,
    reevals: u32,
) -> Result<Plan, PlanError> {
    if !(budget_s.is_finite() && budget_s > 0.0) {
        return Err(PlanError::NotPositive("budget"));
    }
    if robots == 0 {
        return Err(PlanError::NotPositive("robots"));
    }
    if dim == 0 {
        return Err(PlanError::NotPositive("dim"));
    }
    if !(eval_span_s.is_finite() && eval_span_s > 0.0) {
        return Err(PlanError::NotPositive("eval-span"));
    }
    let population = dim.max(robots);
    let budget_wc = if wall_clock {
        budget_s
    } else {
        budget_s / robots as f64
    };
    let per_robot = population.div_ceil(robots) as f64;
    let iteration_s = eval_span_s * per_robot * (reevals as f64 + 1.0);
    // A small tolerance so that 3600 / 120 is 30, not 29.999….
    let iterations = (budget_wc / iteration_s + 1e-9).floor();
    if iterations < 1.0 {
        return Err(PlanError::TooShort {
            budget_s: budget_wc,
            iteration_s,
        });
    }
    let iterations = iterations.min(u32::MAX as f64) as u32;
    Ok(Plan {
        population,
        iterations,
        total_evaluation_time_s: eval_span_s
            * population as f64
            * iterations as f64
            * (reevals as f64 + 1.0),
        wall_clock_evaluation_time_s: iteration_s * iterations as f64,
    })
}

impl Plan {
    /// What a user should know of a plan's choices, beyond the numbers: an
    /// evaluation span too short for a robot to cross an `arena` m arena at
    /// `max_speed` (it may never meet an obstacle), and no re-evaluation with
    /// several robots sharing the arena (SPEC §7).
    pub fn advice(
        arena: f64,
        max_speed: f64,
        eval_span_s: f64,
        robots: u32,
        reevals: u32,
    ) -> Vec<String> {
        let mut out = Vec::new();
        let cross = arena / max_speed;
        if eval_span_s < cross {
            out.push(format!(
                "warning: te = {eval_span_s} s is shorter than the {cross:.1} s a robot needs to cross a \
                 {arena} m arena at top speed; it may never meet an obstacle during an evaluation"
            ));
        }
        if robots > 1 && reevals == 0 {
            out.push(
                "note: with several robots sharing the arena the study advises --reevals 1".into(),
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spec_example_gives_24_particles_and_30_iterations() {
        let p = plan(8.0 * 3600.0, false, 8, 24, 20.0, 1).unwrap();
        assert_eq!((p.population, p.iterations), (24, 30));
        assert_eq!(p.total_evaluation_time_s, 28800.0);
        assert_eq!(p.wall_clock_evaluation_time_s, 3600.0);
        let same = plan(3600.0, true, 8, 24, 20.0, 1).unwrap();
        assert_eq!(same, p);
    }

    #[test]
    fn more_robots_than_dimensions_sets_the_population() {
        let p = plan(36000.0, true, 32, 24, 20.0, 1).unwrap();
        assert_eq!(p.population, 32);
        assert_eq!(p.iterations, 900);
    }

    #[test]
    fn advice_warns_of_a_span_too_short_to_cross_the_arena_and_of_no_reevaluation() {
        let a = Plan::advice(1.0, 0.25, 20.0, 8, 1);
        assert!(a.is_empty(), "{a:?}");
        let a = Plan::advice(8.0, 0.25, 20.0, 8, 0);
        assert_eq!(a.len(), 2, "{a:?}");
        assert!(
            a[0].contains("32.0 s a robot needs to cross a 8 m arena"),
            "{}",
            a[0]
        );
        assert!(a[1].contains("--reevals 1"), "{}", a[1]);
    }

    #[test]
    fn a_budget_below_one_iteration_is_an_error() {
        assert!(matches!(
            plan(60.0, true, 1, 24, 20.0, 1),
            Err(PlanError::TooShort { .. })
        ));
    }
}
