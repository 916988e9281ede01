//! `coordinator compare`: two tables of runs, point by point, by the
//! Mann-Whitney U and Kolmogorov-Smirnov tests.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::Args;

use crate::study::compare::{compare, only_in, Table};

/// Flags of `coordinator compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The first table: a `runs.csv`, or a sweep or benchmark folder holding one
    /// (before a change, say).
    #[arg(value_name = "A")]
    pub a: PathBuf,
    /// The second table (after it).
    #[arg(value_name = "B")]
    pub b: PathBuf,
    /// Level of the tests: a measure differs where either p is below it.
    #[arg(long, default_value_t = 0.05)]
    pub alpha: f64,
    /// Exit with status 1 when any measure differs.
    #[arg(long)]
    pub fail_on_difference: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

fn read(path: &Path) -> anyhow::Result<Table> {
    let file = if path.is_dir() {
        path.join("runs.csv")
    } else {
        path.to_path_buf()
    };
    let text =
        std::fs::read_to_string(&file).with_context(|| format!("reading {}", file.display()))?;
    Table::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))
}

impl CompareArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            bail!("`--alpha` must be between 0 and 1, not {}", self.alpha);
        }
        let (a, b) = (read(&self.a)?, read(&self.b)?);
        if a.key != b.key {
            bail!(
                "the tables name their points by different columns (`{}` and `{}`): \
                 a sweep's table and a benchmark's cannot be compared",
                a.key,
                b.key
            );
        }
        let rows = compare(&a, &b, self.alpha);
        let differ = rows.iter().filter(|r| r.differs).count();
        if self.json {
            println!(
                "{}",
                serde_json::json!({
                    "alpha": self.alpha,
                    "rows": rows,
                    "differ": differ,
                    "only_in_a": only_in(&a, &b),
                    "only_in_b": only_in(&b, &a),
                })
            );
        } else {
            println!(
                "{:<28} {:<20} {:>4} {:>4} {:>12} {:>12} {:>9} {:>9}",
                "point", "measure", "n A", "n B", "median A", "median B", "MW p", "KS p"
            );
            for r in &rows {
                println!(
                    "{:<28} {:<20} {:>4} {:>4} {:>12.5} {:>12.5} {:>9.4} {:>9.4}{}",
                    r.point,
                    r.measure,
                    r.n_a,
                    r.n_b,
                    r.median_a,
                    r.median_b,
                    r.mann_whitney_p,
                    r.ks_p,
                    if r.differs { "  differs" } else { "" }
                );
            }
            for (p, which) in only_in(&a, &b)
                .into_iter()
                .map(|p| (p, "A"))
                .chain(only_in(&b, &a).into_iter().map(|p| (p, "B")))
            {
                println!("{p}: only in {which}, not compared");
            }
            // Each row is two tests: by chance alone about 2·α of the rows
            // differ where nothing changed.
            println!(
                "{differ} of {} measure(s) differ at α = {} (by chance alone, about {:.1} \
                 would: each row is two tests)",
                rows.len(),
                self.alpha,
                2.0 * self.alpha * rows.len() as f64
            );
        }
        if rows.is_empty() {
            bail!("the tables have no point and measure in common");
        }
        if self.fail_on_difference && differ > 0 {
            std::process::exit(1);
        }
        Ok(())
    }
}
