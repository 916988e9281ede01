//! The numbers of a report, all pure: each point's mean and standard deviation
//! with its t_tot and t_wc and behaviour means ([`PointStats`]), and the
//! Mann-Whitney U tests the experiment names ([`Test`]).

use std::collections::BTreeMap;

use anyhow::Context;

use crate::stats::{mann_whitney_u, mean_std};
use crate::study::spec::{PlotX, SweepSpec};
use crate::study::store::Row;

/// The statistics of one point.
#[derive(Debug, Clone)]
pub struct PointStats {
    /// Series.
    pub series: String,
    /// Group label: `4 robots` or a function name.
    pub group: String,
    /// Sort key of the group.
    pub group_key: (usize, String),
    /// Point id.
    pub point: String,
    /// Varied parameter and value.
    pub varied: Option<(String, f64)>,
    /// The x value for the plot.
    pub x: f64,
    /// y of every run.
    pub values: Vec<f64>,
    /// Mean of y.
    pub mean: f64,
    /// Sample standard deviation of y.
    pub std: f64,
    /// t_tot, s (robot experiments).
    pub t_tot: Option<f64>,
    /// t_wc, s.
    pub t_wc: Option<f64>,
    /// Means over the runs of the final test's behaviour measures (robot
    /// experiments whose runs measured them): displacement over 1 s (m),
    /// reversals per 30 s, share of the arena's cells visited.
    pub behaviour: Option<[f64; 3]>,
}

/// The mean of the runs' behaviour measures, if every run has them.
pub(super) fn behaviour_means(rows: &[&Row]) -> Option<[f64; 3]> {
    let mut sums = [0.0; 3];
    for r in rows {
        let m = [r.displacement_1s_m?, r.reversals_per_30s?, r.grid_coverage?];
        for (s, v) in sums.iter_mut().zip(m) {
            *s += v;
        }
    }
    (!rows.is_empty()).then(|| sums.map(|s| s / rows.len() as f64))
}

pub(super) fn x_of(row: &Row, column: PlotX) -> anyhow::Result<f64> {
    let v = match column {
        PlotX::Robots => row.robots.map(|r| r as f64),
        PlotX::Population => Some(row.population as f64),
        PlotX::Iterations => Some(row.iterations as f64),
        PlotX::Reevals => Some(row.reevals as f64),
        PlotX::EvalSpanS => row.eval_span_s,
        PlotX::ArenaM => row.arena_m,
        PlotX::TotalEvaluationTimeS => row.total_evaluation_time_s,
        PlotX::WallClockEvaluationTimeS => row.wall_clock_evaluation_time_s,
    };
    v.with_context(|| {
        format!(
            "column `{}` is empty for point `{}`",
            column.name(),
            row.point
        )
    })
}

/// Groups the rows by point, in the order of the experiment file.
pub fn point_stats(spec: &SweepSpec, rows: &[Row]) -> anyhow::Result<Vec<PointStats>> {
    let order: BTreeMap<String, usize> = spec
        .points()?
        .into_iter()
        .enumerate()
        .map(|(i, p)| (p.id, i))
        .collect();
    let mut by_point: BTreeMap<usize, Vec<&Row>> = BTreeMap::new();
    for r in rows {
        if let Some(i) = order.get(&r.point) {
            by_point.entry(*i).or_default().push(r);
        }
    }
    let mut out = Vec::new();
    for rs in by_point.values() {
        let first = rs[0];
        let values: Vec<f64> = rs.iter().filter_map(|r| r.y()).collect();
        let (mean, std) = mean_std(&values);
        let (group, group_key) = match (&first.robots, &first.function) {
            (Some(n), _) => (
                format!("{n} robot{}", if *n == 1 { "" } else { "s" }),
                (*n, String::new()),
            ),
            (None, Some(f)) => (f.clone(), (0, f.clone())),
            _ => ("?".into(), (0, String::new())),
        };
        out.push(PointStats {
            series: first.series.clone(),
            group,
            group_key,
            point: first.point.clone(),
            varied: first.parameter.clone().zip(first.value),
            x: x_of(first, spec.plot.x)?,
            values,
            mean,
            std,
            t_tot: first.total_evaluation_time_s,
            t_wc: first.wall_clock_evaluation_time_s,
            behaviour: behaviour_means(rs),
        });
    }
    Ok(out)
}

/// One Mann-Whitney line of the report.
#[derive(Debug, Clone)]
pub struct Test {
    /// Group (robots or function).
    pub group: String,
    /// First point.
    pub a: String,
    /// Second point.
    pub b: String,
    /// U of the first.
    pub u: f64,
    /// Two-sided p.
    pub p: f64,
}

pub(super) fn describe(p: &PointStats) -> String {
    match &p.varied {
        Some((name, v)) => format!("{} ({name} = {v})", p.series),
        None => p.series.clone(),
    }
}

/// The Mann-Whitney tests the experiment asks for.
pub fn tests(spec: &SweepSpec, stats: &[PointStats]) -> Vec<Test> {
    let mut out = Vec::new();
    let mut push = |a: &PointStats, b: &PointStats| {
        if let Some(r) = mann_whitney_u(&a.values, &b.values) {
            out.push(Test {
                group: a.group.clone(),
                a: describe(a),
                b: describe(b),
                u: r.u,
                p: r.p,
            });
        }
    };
    for s in spec.series.iter().filter(|s| s.compare_to_first) {
        let pts: Vec<&PointStats> = stats.iter().filter(|p| p.series == s.name).collect();
        for p in &pts {
            let first = pts.iter().find(|q| q.group_key == p.group_key);
            if let Some(first) = first {
                if first.point != p.point {
                    push(p, first);
                }
            }
        }
    }
    for c in &spec.compare {
        for a in stats.iter().filter(|p| p.series == c.a) {
            for b in stats
                .iter()
                .filter(|p| p.series == c.b && p.group_key == a.group_key)
            {
                push(a, b);
            }
        }
    }
    out
}
