//! The grid of a sweep: every [`Point`] an experiment file expands to (robot
//! counts or benchmark functions × series × varied values), validated, and the
//! seed of each of its runs ([`run_seed`]).

use std::collections::BTreeSet;

use anyhow::{bail, Context};
use robot_agent::PsoParams;

use crate::run::config::{Overrides, RunConfig};
use crate::study::functions::Function;
use crate::study::spec::{Parameter, SweepSpec};

/// What a point is run on.
#[derive(Debug, Clone, PartialEq)]
pub enum Group {
    /// This many robots in one arena.
    Robots(usize),
    /// A benchmark function.
    Function(Function),
}

impl Group {
    /// `robots-4` or `sphere`.
    pub fn label(&self) -> String {
        match self {
            Group::Robots(n) => format!("robots-{n}"),
            Group::Function(f) => f.name().to_string(),
        }
    }
}

/// One point of the grid.
#[derive(Debug, Clone)]
pub struct Point {
    /// Stable id, also its folder under `points/`.
    pub id: String,
    /// Series name.
    pub series: String,
    /// Robots or function.
    pub group: Group,
    /// The varied parameter and its value, if any.
    pub varied: Option<(Parameter, f64)>,
    /// The run (robot experiments), validated; the seed is set per run.
    pub run: Option<RunConfig>,
    /// The optimiser parameters (function experiments), validated.
    pub pso: Option<PsoParams>,
}

impl Point {
    /// The varied parameter's name and value, as the columns of `runs.csv`.
    pub fn varied_column(&self) -> (Option<String>, Option<f64>) {
        match self.varied {
            Some((p, v)) => (Some(p.name().to_string()), Some(v)),
            None => (None, None),
        }
    }
}

pub(crate) fn slug(s: &str) -> String {
    let mut out: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect();
    while out.contains("--") {
        out = out.replace("--", "-");
    }
    out.trim_matches('-').to_string()
}

fn set_value(p: Parameter, v: f64) -> Result<Overrides, String> {
    let whole = || {
        if v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64 {
            Ok(v as u32)
        } else {
            Err(format!("{} takes whole numbers, got {v}", p.name()))
        }
    };
    let mut o = Overrides::default();
    match p {
        Parameter::Population => o.population = Some(whole()?),
        Parameter::Iterations => o.iterations = Some(whole()?),
        Parameter::Reevals => o.reevals = Some(whole()?),
        Parameter::EvalSpanS => o.eval_span_s = Some(v),
        Parameter::ArenaSide => o.arena_side = Some(v),
    }
    Ok(o)
}

impl SweepSpec {
    /// Every point of the grid, validated, in file order.
    pub fn points(&self) -> anyhow::Result<Vec<Point>> {
        if slug(&self.name) != self.name {
            bail!(
                "`name` must be lowercase letters, digits and `-`, got `{}`",
                self.name
            );
        }
        if self.runs == 0 {
            bail!("`runs` must be at least 1");
        }
        let functions = !self.functions.is_empty();
        let robots = !self.robots.is_empty() || self.series.iter().any(|s| s.robots.is_some());
        if functions == robots {
            bail!("give either `robots` (robot experiments) or `functions` (benchmark functions)");
        }
        if self.series.is_empty() {
            bail!("an experiment needs at least one [[series]]");
        }
        let mut names = BTreeSet::new();
        let mut points = Vec::new();
        for s in &self.series {
            if !names.insert(slug(&s.name)) {
                bail!("two series are named `{}`", s.name);
            }
            let fixed = s.set.grid_fields();
            if !fixed.is_empty() {
                bail!(
                    "series `{}`: `set` gives {}, which the grid sets itself (robot counts in \
                     `robots`, seeds and names per run)",
                    s.name,
                    fixed.join(", ")
                );
            }
            if s.vary.is_some() == s.values.is_empty() {
                bail!(
                    "series `{}`: give `vary` together with its `values`",
                    s.name
                );
            }
            let groups: Vec<Group> = if functions {
                self.functions.iter().map(|f| Group::Function(*f)).collect()
            } else {
                s.robots
                    .clone()
                    .unwrap_or_else(|| self.robots.clone())
                    .into_iter()
                    .map(Group::Robots)
                    .collect()
            };
            let values: Vec<Option<f64>> = if s.values.is_empty() {
                vec![None]
            } else {
                s.values.iter().copied().map(Some).collect()
            };
            for g in &groups {
                for v in &values {
                    let varied = s.vary.zip(*v);
                    let mut id = format!("{}/{}", slug(&s.name), g.label());
                    if let Some((p, v)) = varied {
                        id.push_str(&format!("/{}-{}", p.name(), v));
                    }
                    let extra = match varied {
                        Some((p, v)) => set_value(p, v)
                            .map_err(|e| anyhow::anyhow!("series `{}`: {e}", s.name))?,
                        None => Overrides::default(),
                    };
                    let point = match g {
                        Group::Robots(n) => {
                            let mut run = self.base.clone();
                            run.robots = *n;
                            run.apply(&s.set);
                            run.apply(&extra);
                            run.name = slug(&format!("{}-{}", self.name, id));
                            run.validate()
                                .with_context(|| format!("point `{id}` of series `{}`", s.name))?;
                            Point {
                                id,
                                series: s.name.clone(),
                                group: g.clone(),
                                varied,
                                run: Some(run),
                                pso: None,
                            }
                        }
                        Group::Function(_) => {
                            let mut pso = PsoParams::benchmark();
                            s.set.apply_pso(&mut pso);
                            extra.apply_pso(&mut pso);
                            pso.validate().map_err(|e| {
                                anyhow::anyhow!("point `{id}` of series `{}`: {e}", s.name)
                            })?;
                            Point {
                                id,
                                series: s.name.clone(),
                                group: g.clone(),
                                varied,
                                run: None,
                                pso: Some(pso),
                            }
                        }
                    };
                    points.push(point);
                }
            }
        }
        for c in &self.compare {
            for n in [&c.a, &c.b] {
                if !self.series.iter().any(|s| &s.name == n) {
                    bail!("[[compare]] names `{n}`, which is no series");
                }
            }
        }
        Ok(points)
    }
}

/// The seed of run `run` of `point` in `experiment`: a stable hash, so a run can be
/// redone alone and does not depend on shards, jobs or order.
pub fn run_seed(experiment: &str, point: &str, run: u32) -> u64 {
    // FNV-1a over the names, then SplitMix64 with the run index.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in experiment.bytes().chain([b'/']).chain(point.bytes()) {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    let mut z = h ^ (run as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_stable_and_distinct() {
        assert_eq!(
            run_seed("fig1", "a/robots-1", 0),
            run_seed("fig1", "a/robots-1", 0)
        );
        assert_ne!(
            run_seed("fig1", "a/robots-1", 0),
            run_seed("fig1", "a/robots-1", 1)
        );
        assert_ne!(
            run_seed("fig1", "a/robots-1", 0),
            run_seed("fig1", "a/robots-2", 0)
        );
        assert_ne!(
            run_seed("fig1", "a/robots-1", 0),
            run_seed("fig2", "a/robots-1", 0)
        );
    }

    #[test]
    fn a_grid_expands_into_points_with_the_varied_values() {
        let text = r#"
            name = "t"
            runs = 2
            robots = [1, 4]
            [base]
            eval_span_s = 10.0
            [[series]]
            name = "population"
            vary = "population"
            values = [10, 5]
            [[series]]
            name = "standard"
            robots = [2]
            set = { reevals = 0, iterations = 100 }
            [plot]
            x = "population"
        "#;
        let spec = SweepSpec::from_toml_str(text, "t").unwrap();
        let points = spec.points().unwrap();
        let ids: Vec<&str> = points.iter().map(|p| p.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "population/robots-1/population-10",
                "population/robots-1/population-5",
                "population/robots-4/population-10",
                "population/robots-4/population-5",
                "standard/robots-2"
            ]
        );
        let run = points[3].run.as_ref().unwrap();
        assert_eq!(
            (run.robots, run.pso.population, run.eval_span_s),
            (4, 5, 10.0)
        );
        let std = points[4].run.as_ref().unwrap();
        assert_eq!((std.pso.reevals, std.pso.iterations), (0, 100));
    }

    #[test]
    fn bad_grids_are_refused_with_the_reason() {
        let bad = |text: &str| {
            SweepSpec::from_toml_str(text, "t")
                .and_then(|s| s.points().map(|_| ()))
                .unwrap_err()
                .to_string()
        };
        let head = "name = \"t\"\nrobots = [1]\n[plot]\nx = \"robots\"\n";
        assert!(bad(&format!(
            "{head}[[series]]\nname = \"a\"\nvary = \"population\"\nvalues = [0]\n"
        ))
        .contains("population"));
        assert!(bad(&format!(
            "{head}[[series]]\nname = \"a\"\nvary = \"population\"\nvalues = [2.5]\n"
        ))
        .contains("whole numbers"));
        assert!(bad(&format!(
            "{head}[[series]]\nname = \"a\"\nvary = \"speed\"\nvalues = [1]\n"
        ))
        .contains("speed"));
        assert!(bad(&format!(
            "{head}[[series]]\nname = \"a\"\n[[compare]]\na = \"a\"\nb = \"z\"\n"
        ))
        .contains("no series"));
        assert!(bad(&format!(
            "{head}[[series]]\nname = \"a\"\nset = {{ robots = 4, seed = 3 }}\n"
        ))
        .contains("`set` gives seed, robots, which the grid sets itself"));
    }
}
