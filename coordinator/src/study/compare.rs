//! Two tables of runs compared point by point: are the results of a changed
//! model (or binary, or machine) the same as before, statistically? For each
//! point both tables hold (a sweep's `point` column, or a benchmark's
//! `function`) and each measure both hold, the Mann-Whitney U test and the
//! two-sample Kolmogorov-Smirnov test of the one sample against the other.
//!
//! The tables are `runs.csv` files as `coordinator sweep` and `coordinator
//! benchmark` write them; runs of a point are independent (successive seeds),
//! so the tests apply. Nothing here reads a file: [`Table::parse`] takes the
//! text.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::stats::{ks_two_sample, mann_whitney_u, percentile};

/// The measures compared, in this order, where a table has them: what was
/// learned and what the learned controller does (SPEC §8), and a benchmark
/// function's best value (SPEC §6).
pub const MEASURES: [&str; 6] = [
    "final_fitness_mean",
    "best_fitness",
    "displacement_1s_m",
    "reversals_per_30s",
    "grid_coverage",
    "best_value",
];

/// The columns that name a point, the first one a table has.
const KEYS: [&str; 2] = ["point", "function"];

/// A table of runs: per point, per measure, the values of its runs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Which column named the points.
    pub key: String,
    /// Point → measure → values (empty cells left out).
    pub points: BTreeMap<String, BTreeMap<String, Vec<f64>>>,
}

impl Table {
    /// Reads a `runs.csv` text. Errors name the problem: no header, no column
    /// that names points, a value that is not a number.
    pub fn parse(text: &str) -> Result<Table, String> {
        let mut reader = csv::ReaderBuilder::new().from_reader(text.as_bytes());
        let header = reader
            .headers()
            .map_err(|e| format!("no header line: {e}"))?
            .clone();
        let column = |name: &str| header.iter().position(|h| h == name);
        let (key, key_at) = KEYS
            .iter()
            .find_map(|k| column(k).map(|i| (k.to_string(), i)))
            .ok_or_else(|| {
                format!("no column that names the points (one of {KEYS:?}) in the header")
            })?;
        let measures: Vec<(&str, usize)> = MEASURES
            .iter()
            .filter_map(|m| column(m).map(|i| (*m, i)))
            .collect();
        if measures.is_empty() {
            return Err(format!("none of the measures {MEASURES:?} is a column"));
        }
        let mut points: BTreeMap<String, BTreeMap<String, Vec<f64>>> = BTreeMap::new();
        for (line, record) in reader.records().enumerate() {
            let record = record.map_err(|e| format!("row {}: {e}", line + 1))?;
            let point = record.get(key_at).unwrap_or_default().to_string();
            let entry = points.entry(point).or_default();
            for (name, at) in &measures {
                let cell = record.get(*at).unwrap_or_default().trim();
                if cell.is_empty() {
                    continue;
                }
                let v: f64 = cell
                    .parse()
                    .map_err(|_| format!("row {}: `{name}` is {cell:?}, not a number", line + 1))?;
                if v.is_finite() {
                    entry.entry(name.to_string()).or_default().push(v);
                }
            }
        }
        Ok(Table { key, points })
    }
}

/// One measure of one point, compared.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// The point.
    pub point: String,
    /// The measure (a column of `runs.csv`).
    pub measure: String,
    /// Runs in the first table.
    pub n_a: usize,
    /// Runs in the second table.
    pub n_b: usize,
    /// Median of the first.
    pub median_a: f64,
    /// Median of the second.
    pub median_b: f64,
    /// Mann-Whitney U, two-sided p.
    pub mann_whitney_p: f64,
    /// Kolmogorov-Smirnov, two-sided p.
    pub ks_p: f64,
    /// Whether either test rejects "the same distribution" at the level asked.
    pub differs: bool,
}

/// Every measure of every point in both tables, compared at level `alpha`;
/// points or measures only one table has are left out (the caller may list
/// them with [`only_in`]).
pub fn compare(a: &Table, b: &Table, alpha: f64) -> Vec<Row> {
    let mut rows = Vec::new();
    for (point, ma) in &a.points {
        let Some(mb) = b.points.get(point) else {
            continue;
        };
        for measure in MEASURES {
            let (Some(xa), Some(xb)) = (ma.get(measure), mb.get(measure)) else {
                continue;
            };
            let (Some(mw), Some(ks)) = (mann_whitney_u(xa, xb), ks_two_sample(xa, xb)) else {
                continue;
            };
            rows.push(Row {
                point: point.clone(),
                measure: measure.to_string(),
                n_a: xa.len(),
                n_b: xb.len(),
                median_a: percentile(xa, 0.5),
                median_b: percentile(xb, 0.5),
                mann_whitney_p: mw.p,
                ks_p: ks.p,
                differs: mw.p < alpha || ks.p < alpha,
            });
        }
    }
    rows
}

/// The points of `a` that `b` does not have.
pub fn only_in(a: &Table, b: &Table) -> Vec<String> {
    a.points
        .keys()
        .filter(|p| !b.points.contains_key(*p))
        .cloned()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(rows: &[(&str, f64, f64)]) -> String {
        let mut s = String::from("experiment,point,final_fitness_mean,grid_coverage\n");
        for (p, f, g) in rows {
            s.push_str(&format!("x,{p},{f},{g}\n"));
        }
        s
    }

    #[test]
    fn samples_of_one_distribution_compare_the_same_and_a_shifted_one_differs() {
        // Two interleaved halves of one sequence against each other, and
        // against the same values shifted by more than their spread.
        let same_a: Vec<(&str, f64, f64)> =
            (0..30).map(|i| ("p", (2 * i) as f64 / 60.0, 0.5)).collect();
        let same_b: Vec<(&str, f64, f64)> = (0..30)
            .map(|i| ("p", (2 * i + 1) as f64 / 60.0, 0.5))
            .collect();
        let shifted: Vec<(&str, f64, f64)> = (0..30)
            .map(|i| ("p", 0.6 + (2 * i + 1) as f64 / 60.0, 0.5))
            .collect();
        let a = Table::parse(&table(&same_a)).unwrap();
        let b = Table::parse(&table(&same_b)).unwrap();
        let c = Table::parse(&table(&shifted)).unwrap();
        let rows = compare(&a, &b, 0.05);
        assert_eq!(rows.len(), 2, "{rows:?}");
        assert!(rows.iter().all(|r| !r.differs), "{rows:?}");
        // Every value tied: no evidence of a difference.
        assert_eq!(rows[1].measure, "grid_coverage");
        assert_eq!(rows[1].mann_whitney_p, 1.0);
        let rows = compare(&a, &c, 0.05);
        let fitness = &rows[0];
        assert_eq!(fitness.measure, "final_fitness_mean");
        assert!(
            fitness.differs && fitness.mann_whitney_p < 1e-6,
            "{fitness:?}"
        );
        assert!((fitness.median_b - fitness.median_a - 0.6 - 1.0 / 60.0).abs() < 1e-9);
    }

    #[test]
    fn only_points_and_measures_both_tables_hold_are_compared() {
        let a = Table::parse(&table(&[("p", 0.1, 0.2), ("q", 0.3, 0.4)])).unwrap();
        let b =
            Table::parse("experiment,point,final_fitness_mean,best_value\nx,p,0.2,\nx,r,0.1,\n")
                .unwrap();
        let rows = compare(&a, &b, 0.05);
        assert_eq!(rows.len(), 1);
        assert_eq!((rows[0].point.as_str(), rows[0].n_b), ("p", 1));
        assert_eq!(only_in(&a, &b), ["q"]);
        assert_eq!(only_in(&b, &a), ["r"]);
        // Empty cells are no run: best_value is in no row of b.
        assert!(!b.points["p"].contains_key("best_value"));
    }

    #[test]
    fn a_benchmark_table_is_keyed_by_function_and_bad_tables_say_why() {
        let t = Table::parse(
            "function,run,seed,population,iterations,best_value\nsphere,0,1,10,5,0.25\n",
        )
        .unwrap();
        assert_eq!(t.key, "function");
        assert_eq!(t.points["sphere"]["best_value"], [0.25]);
        let e = Table::parse("run,best_value\n0,1\n").unwrap_err();
        assert!(e.contains("names the points"), "{e}");
        let e = Table::parse("point,seed\np,1\n").unwrap_err();
        assert!(e.contains("none of the measures"), "{e}");
        let e = Table::parse("point,best_value\np,abc\n").unwrap_err();
        assert!(e.contains("row 1") && e.contains("abc"), "{e}");
    }
}
