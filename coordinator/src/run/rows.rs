//! The rows of `iterations.csv`: the learning curve, built by one function from
//! the personal bests of the whole population, whichever driver ran the run.

use std::collections::BTreeMap;

use protocol::{IterationReport, RobotId};
use serde::Serialize;

/// One row of `iterations.csv`: the personal bests of the whole population after
/// an iteration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IterationRow {
    /// Iteration (1-based).
    pub iteration: u32,
    /// Evaluations performed so far, all agents together.
    pub evaluations: u64,
    /// Highest personal-best fitness.
    pub best_fitness: f64,
    /// Mean personal-best fitness.
    pub mean_fitness: f64,
    /// Lowest personal-best fitness.
    pub worst_fitness: f64,
}

impl IterationRow {
    /// The columns of `iterations.csv`, in order.
    pub const COLUMNS: [&'static str; 5] = [
        "iteration",
        "evaluations",
        "best_fitness",
        "mean_fitness",
        "worst_fitness",
    ];

    /// The row of `iteration` from every particle's personal-best fitness, in
    /// particle order, after `evaluations` evaluations.
    pub fn of(iteration: u32, evaluations: u64, fitness: &[f64]) -> IterationRow {
        IterationRow {
            iteration,
            evaluations,
            best_fitness: fitness.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            mean_fitness: fitness.iter().sum::<f64>() / fitness.len() as f64,
            worst_fitness: fitness.iter().copied().fold(f64::INFINITY, f64::min),
        }
    }
}

/// Rows from iteration reports: an iteration's row is complete when the reports
/// received for it cover the whole population (an adopter's report of a redone
/// iteration may come after the others').
///
/// A row's evaluations add up, particle by particle, the count each
/// particle's state carries at that iteration (the highest reported for it: a
/// rejoiner's re-evaluation of a personal best adds one). An evaluation that
/// did not reach the particle's state (in flight when its agent died, or done
/// by a stopped agent whose particles were adopted meanwhile) is not counted,
/// and one redone by an adopter is counted once (SPEC §9.3).
pub fn rows_from_reports(reports: &[IterationReport], population: u32) -> Vec<IterationRow> {
    let mut by_iteration: BTreeMap<u32, Vec<&IterationReport>> = BTreeMap::new();
    for r in reports {
        by_iteration.entry(r.iteration).or_default().push(r);
    }
    // Per particle, its count at the latest iteration reported so far.
    let mut counts: BTreeMap<u32, u32> = BTreeMap::new();
    let mut rows = Vec::new();
    for (it, rs) in by_iteration {
        let mut fitness: BTreeMap<u32, f64> = BTreeMap::new();
        let mut now: BTreeMap<u32, u32> = BTreeMap::new();
        for r in &rs {
            for p in &r.particles {
                fitness.insert(p.particle, p.best_fitness);
                let n = now.entry(p.particle).or_insert(0);
                *n = (*n).max(p.evaluations);
            }
        }
        counts.extend(now);
        if fitness.len() != population as usize {
            continue;
        }
        let v: Vec<f64> = fitness.into_values().collect();
        let evaluations = counts.values().map(|&n| n as u64).sum();
        rows.push(IterationRow::of(it, evaluations, &v));
    }
    rows
}

/// A row as telemetry ([`protocol::telemetry::CurveRow`]): with the best of
/// every row so far and who reported which particles for its iteration (the
/// last report of a particle wins, as in the row itself).
pub fn curve_row(
    row: &IterationRow,
    best_so_far: f64,
    reports: &[IterationReport],
) -> protocol::telemetry::CurveRow {
    let mut holder: BTreeMap<u32, RobotId> = BTreeMap::new();
    for r in reports.iter().filter(|r| r.iteration == row.iteration) {
        for p in &r.particles {
            holder.insert(p.particle, r.robot);
        }
    }
    let mut holders: BTreeMap<RobotId, Vec<u32>> = BTreeMap::new();
    for (particle, robot) in holder {
        holders.entry(robot).or_default().push(particle);
    }
    protocol::telemetry::CurveRow {
        v: protocol::telemetry::TELEMETRY_VERSION,
        iteration: row.iteration,
        evaluations: row.evaluations,
        best: row.best_fitness,
        mean: row.mean_fitness,
        worst: row.worst_fitness,
        best_so_far: best_so_far.max(row.best_fitness),
        holders,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::ParticleSummary;

    fn report(
        robot: RobotId,
        iteration: u32,
        evaluations: u64,
        ps: &[(u32, f64)],
    ) -> IterationReport {
        IterationReport {
            robot,
            iteration,
            evaluations,
            since: 0,
            particles: ps
                .iter()
                .map(|&(particle, best_fitness)| ParticleSummary {
                    particle,
                    best_fitness,
                    best_evaluations: 1,
                    // Nre = 1: two evaluations per iteration.
                    evaluations: 2 * iteration,
                    handed_back: false,
                })
                .collect(),
        }
    }

    #[test]
    fn a_curve_row_names_who_reported_each_particle_last() {
        let reports = vec![
            report(0, 1, 5, &[(0, 0.5), (1, 0.25)]),
            report(1, 1, 5, &[(2, 0.75), (3, 0.0)]),
            // Agent 1 died; agent 0 redid its iteration-2 jobs after adopting.
            report(0, 2, 9, &[(0, 0.5), (1, 0.5)]),
            report(0, 2, 12, &[(2, 0.75), (3, 0.25)]),
        ];
        let rows = rows_from_reports(&reports, 4);
        let first = curve_row(&rows[0], f64::NEG_INFINITY, &reports);
        assert_eq!(
            first.holders,
            BTreeMap::from([(0, vec![0, 1]), (1, vec![2, 3])])
        );
        assert_eq!(first.best_so_far, 0.75);
        let second = curve_row(&rows[1], 0.9, &reports);
        assert_eq!(second.holders, BTreeMap::from([(0, vec![0, 1, 2, 3])]));
        assert_eq!((second.best, second.best_so_far), (0.75, 0.9));
        assert_eq!(second.iteration, 2);
    }

    #[test]
    fn an_evaluation_redone_by_an_adopter_or_a_stopped_agent_counts_once() {
        let mut reports = vec![
            report(0, 1, 4, &[(0, 0.1), (1, 0.2)]),
            report(1, 1, 4, &[(2, 0.3), (3, 0.4)]),
            // Agent 1 was stopped past its lease: agent 0 adopted its particles
            // and redid their second iteration, and agent 1, woken, reported
            // its own second iteration of them too.
            report(0, 2, 8, &[(0, 0.5), (1, 0.6)]),
            report(0, 2, 12, &[(2, 0.7), (3, 0.8)]),
            report(1, 2, 8, &[(2, 0.7), (3, 0.8)]),
        ];
        let rows = rows_from_reports(&reports, 4);
        assert_eq!(rows[1].evaluations, 4 * 2 * 2, "each particle's two steps");
        // A rejoiner re-evaluated particle 3's personal best once.
        reports.push(report(1, 2, 1, &[]));
        reports.last_mut().unwrap().particles = vec![ParticleSummary {
            particle: 3,
            best_fitness: 0.8,
            best_evaluations: 2,
            evaluations: 5,
            handed_back: false,
        }];
        assert_eq!(rows_from_reports(&reports, 4)[1].evaluations, 17);
    }

    #[test]
    fn a_row_is_the_best_mean_and_worst_personal_best() {
        let r = IterationRow::of(3, 12, &[0.5, 0.25, 0.75]);
        assert_eq!(
            r,
            IterationRow {
                iteration: 3,
                evaluations: 12,
                best_fitness: 0.75,
                mean_fitness: 0.5,
                worst_fitness: 0.25
            }
        );
    }

    #[test]
    fn an_iteration_waits_for_reports_covering_the_whole_population() {
        let reports = [
            report(0, 1, 4, &[(0, 0.1), (1, 0.2)]),
            report(1, 1, 4, &[(2, 0.3), (3, 0.4)]),
            report(0, 2, 8, &[(0, 0.5), (1, 0.6)]),
        ];
        let rows = rows_from_reports(&reports, 4);
        assert_eq!(rows.len(), 1, "iteration 2 lacks particles 2 and 3");
        assert_eq!(rows[0], IterationRow::of(1, 8, &[0.1, 0.2, 0.3, 0.4]));
    }
}
