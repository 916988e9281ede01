//! Reports of sweeps: the study's figures (PNG or SVG), a table of means and
//! standard deviations, Mann-Whitney U tests, and the behaviour analysis, in a
//! markdown file beside the images.
//!
//! - this file: the markdown, section by section;
//! - [`points`]: the numbers (point statistics, tests), pure;
//! - [`plots`]: the images.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use crate::run::behaviour::Behaviour;
use crate::stats::ks_two_sample;
use crate::study::spec::{PlotKind, SweepSpec};
use crate::study::store::{read_rows, run_dir, Row};

#[macro_use]
pub mod plots;
pub mod points;

pub use plots::Format;
use plots::*;
pub use points::{point_stats, tests, PointStats, Test};

/// The sweeps of `dir`: itself if it is a sweep folder (it holds
/// `experiment.toml`), else each sweep folder directly in it, in name order.
pub fn sweeps_in(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if dir.join("experiment.toml").exists() {
        return Ok(vec![dir.to_path_buf()]);
    }
    let mut dirs = Vec::new();
    for e in fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let p = e?.path();
        if p.join("experiment.toml").exists() {
            dirs.push(p);
        }
    }
    dirs.sort();
    if dirs.is_empty() {
        bail!(
            "{} holds no sweep (no experiment.toml in it or its sub-folders)",
            dir.display()
        );
    }
    Ok(dirs)
}

fn read_behaviour(dir: &Path, row: &Row) -> Option<Behaviour> {
    let f = run_dir(dir, &row.point, row.run).join("behaviour.json");
    serde_json::from_slice(&fs::read(f).ok()?).ok()
}

/// Writes the report of the sweep in `dir` into `dir/report/`; returns the
/// markdown file. Fails if the folder holds no complete run.
pub fn report(dir: &Path, format: Format) -> anyhow::Result<PathBuf> {
    register_font();
    let file = dir.join("experiment.toml");
    let text = fs::read_to_string(&file).with_context(|| {
        format!(
            "{} is not a sweep folder (no experiment.toml)",
            dir.display()
        )
    })?;
    let spec = SweepSpec::from_toml_str(&text, &file.display().to_string())?;
    let rows = read_rows(dir)?;
    if rows.is_empty() {
        bail!(
            "{} holds no complete run yet: run `coordinator sweep` first",
            dir.display()
        );
    }
    let stats = point_stats(&spec, &rows)?;
    let out = dir.join("report");
    fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let ext = format.ext();
    let mut images: Vec<(String, String)> = Vec::new();

    let main = format!("{}.{ext}", spec.name);
    let main_path = out.join(&main);
    render!(
        &main_path,
        format,
        SIZE,
        |root| if spec.plot.kind == PlotKind::Bar {
            draw_bars(&root, &spec, &stats)
        } else {
            draw_lines(&root, &spec, &stats)
        }
    )?;
    images.push((spec.title.clone(), main));

    let mut md = String::new();
    let runs_per_point = stats.iter().map(|s| s.values.len()).max().unwrap_or(0);
    let _ = writeln!(
        md,
        "# {}\n",
        if spec.title.is_empty() {
            &spec.name
        } else {
            &spec.title
        }
    );
    if !spec.description.is_empty() {
        let _ = writeln!(md, "{}\n", spec.description.trim());
    }
    let _ = writeln!(
        md,
        "{} complete runs, up to {runs_per_point} per point (the experiment asks for {}). \
         Reproduce with `coordinator sweep experiments/{}.toml --runs {runs_per_point}` \
         then `coordinator report <out>`; every run's seed is in `runs.csv`.\n",
        rows.len(),
        spec.runs,
        spec.name
    );
    let _ = writeln!(md, "![{}]({})\n", images[0].0, images[0].1);

    let y = if spec.functions.is_empty() {
        "final fitness"
    } else {
        "best f"
    };
    let _ = writeln!(md, "## Means and standard deviations\n");
    let _ = writeln!(
        md,
        "| series | group | parameter | runs | mean {y} | std | t_tot (h) | t_wc (h) |"
    );
    let _ = writeln!(md, "|---|---|---|---:|---:|---:|---:|---:|");
    for s in &stats {
        let param = s
            .varied
            .as_ref()
            .map_or(String::new(), |(n, v)| format!("{n} = {v}"));
        let h = |v: Option<f64>| v.map_or(String::new(), |v| format!("{:.2}", v / 3600.0));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {:.4} | {:.4} | {} | {} |",
            s.series,
            s.group,
            param,
            s.values.len(),
            s.mean,
            s.std,
            h(s.t_tot),
            h(s.t_wc)
        );
    }
    behaviour_table(&stats, &mut md);
    let tests = tests(&spec, &stats);
    if !tests.is_empty() {
        let _ = writeln!(md, "\n## Mann-Whitney U tests (two-sided, 5 %)\n");
        let _ = writeln!(md, "| group | a | b | U | p | significant |");
        let _ = writeln!(md, "|---|---|---|---:|---:|---|");
        for t in &tests {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.1} | {:.4} | {} |",
                t.group,
                t.a,
                t.b,
                t.u,
                t.p,
                if t.p < 0.05 { "yes" } else { "no" }
            );
        }
    }

    if spec.schedule {
        schedule_section(dir, &spec, &stats, &rows, &mut md);
    }
    if spec.neighbourhoods {
        neighbourhood_section(dir, &stats, &rows, &mut md);
    }
    if spec.behaviour {
        behaviour_section(dir, &spec, &rows, &out, format, &mut md, &mut images)?;
    }

    let _ = writeln!(md, "\n## Plan your own budget\n");
    let _ = writeln!(
        md,
        "The study's guidelines give the population and iterations that fit a time budget: \
         `coordinator plan --budget 8h --robots 8 --eval-span 20` gives Np 24 and Ni 30 \
         (1 h wall-clock); add `--json` for scripts.\n"
    );
    let md_path = out.join("report.md");
    fs::write(&md_path, md).with_context(|| format!("writing {}", md_path.display()))?;
    Ok(md_path)
}

/// What the robots did at every point, with a warning for points whose learned
/// controllers do not move (SPEC §4: such a score is a bug in the model).
/// How the schedule went at every point (SPEC §9.1): the learning's length as
/// run (t_wc with pauses and waits), each robot's idle share, the staleness of
/// the moves pooled over the runs (from each run's `summary.json`), and the
/// Mann-Whitney tests of the learning's length between the compared series.
fn schedule_section(
    dir: &Path,
    spec: &SweepSpec,
    stats: &[PointStats],
    rows: &[Row],
    md: &mut String,
) {
    let _ = writeln!(md, "\n## How the schedule went\n");
    let _ = writeln!(
        md,
        "Per point, over its runs: the simulated time until the last learning evaluation \
         ended (t_wc as the run went, pauses and waits included; SPEC §7's formula is the \
         t_wc column above), the share of its learning each robot stood still with nothing \
         to evaluate (waiting for its neighbours' records or for its slot; mean over the \
         robots, and the robot that idled most), the share it paused before evaluations, \
         and how many steps behind the moving particle the neighbours' records it moved \
         on were (0: of its own step or newer), pooled over every move of every run.\n"
    );
    let _ = writeln!(
        md,
        "| series | group | learning (min) | std | idle share | most idle robot | pause share | staleness 0 / 1 / 2 / ≥3 |"
    );
    let _ = writeln!(md, "|---|---|---:|---:|---:|---:|---:|---|");
    for p in stats {
        let runs: Vec<&Row> = rows.iter().filter(|r| r.point == p.point).collect();
        let learning: Vec<f64> = runs.iter().filter_map(|r| r.learning_s).collect();
        let (mean, std) = crate::stats::mean_std(&learning);
        let mut idle = Vec::new();
        let mut worst = Vec::new();
        let mut pause = Vec::new();
        let mut stale = [0u64; 4];
        for r in &runs {
            let Some(s) = read_summary(dir, r) else {
                continue;
            };
            let shares = |key: &str| -> Vec<f64> {
                s["schedule"][key]
                    .as_object()
                    .map(|m| m.values().filter_map(|v| v.as_f64()).collect())
                    .unwrap_or_default()
            };
            let i = shares("idle_share");
            if !i.is_empty() {
                idle.push(i.iter().sum::<f64>() / i.len() as f64);
                worst.push(i.iter().copied().fold(0.0, f64::max));
            }
            let ps = shares("pause_share");
            if !ps.is_empty() {
                pause.push(ps.iter().sum::<f64>() / ps.len() as f64);
            }
            if let Some(h) = s["schedule"]["staleness"].as_array() {
                for (d, n) in h.iter().enumerate() {
                    stale[d.min(3)] += n.as_u64().unwrap_or(0);
                }
            }
        }
        let pct = |v: &[f64]| {
            if v.is_empty() {
                "–".to_string()
            } else {
                format!("{:.1} %", 100.0 * v.iter().sum::<f64>() / v.len() as f64)
            }
        };
        let moves: u64 = stale.iter().sum();
        let staleness = if moves == 0 {
            "–".to_string()
        } else {
            stale
                .iter()
                .map(|n| format!("{:.1} %", 100.0 * *n as f64 / moves as f64))
                .collect::<Vec<_>>()
                .join(" / ")
        };
        let _ = writeln!(
            md,
            "| {} | {} | {:.1} | {:.1} | {} | {} | {} | {} |",
            p.series,
            p.group,
            mean / 60.0,
            std / 60.0,
            pct(&idle),
            pct(&worst),
            pct(&pause),
            staleness
        );
    }
    // The learning's length, between the series the experiment compares.
    let mut lines = Vec::new();
    for c in &spec.compare {
        for a in stats.iter().filter(|p| p.series == c.a) {
            for b in stats
                .iter()
                .filter(|p| p.series == c.b && p.group_key == a.group_key)
            {
                let of = |p: &PointStats| -> Vec<f64> {
                    rows.iter()
                        .filter(|r| r.point == p.point)
                        .filter_map(|r| r.learning_s)
                        .collect()
                };
                if let Some(t) = crate::stats::mann_whitney_u(&of(a), &of(b)) {
                    lines.push(format!(
                        "| {} | {} | {} | {:.1} | {:.4} | {} |",
                        a.group,
                        a.series,
                        b.series,
                        t.u,
                        t.p,
                        if t.p < 0.05 { "yes" } else { "no" }
                    ));
                }
            }
        }
    }
    if !lines.is_empty() {
        let _ = writeln!(
            md,
            "\nMann-Whitney U tests of the learning's length (two-sided, 5 %):\n"
        );
        let _ = writeln!(md, "| group | a | b | U | p | different |");
        let _ = writeln!(md, "|---|---|---|---:|---:|---|");
        for l in lines {
            let _ = writeln!(md, "{l}");
        }
    }
}

/// Who was whose neighbour at every point (SPEC §9.2), from each run's
/// `summary.json`: the topology and radio range, the mean neighbourhood size
/// of the moves (mean over the runs), and the personal-best records the world
/// counted for another robot and the share of them its radio heard.
fn neighbourhood_section(dir: &Path, stats: &[PointStats], rows: &[Row], md: &mut String) {
    let _ = writeln!(
        md,
        "
## Who was whose neighbour
"
    );
    let _ = writeln!(
        md,
        "Per point, over its runs: the mean neighbourhood size of a move (the moving \
         particle counted; a ring's is 3 once every neighbour has a record, global's Np), \
         the records sent per run (a personal best counted once for each other robot) and \
         the share the receivers' radios heard (all of them unless the topology is \
         `range`).\n"
    );
    let _ = writeln!(
        md,
        "| series | group | topology | range (m) | mean neighbourhood | std | records sent per run | delivered |"
    );
    let _ = writeln!(md, "|---|---|---|---:|---:|---:|---:|---:|");
    for p in stats {
        let mut sizes = Vec::new();
        let (mut sent, mut delivered, mut runs) = (0u64, 0u64, 0u64);
        let (mut topology, mut range) = (String::from("–"), String::from("–"));
        for r in rows.iter().filter(|r| r.point == p.point) {
            let Some(s) = read_summary(dir, r) else {
                continue;
            };
            let n = &s["neighbourhood"];
            if let Some(t) = n["topology"].as_str() {
                topology = t.to_string();
            }
            if let Some(m) = n["radio_range_m"].as_f64() {
                range = format!("{m}");
            }
            if let Some(m) = n["mean_size"].as_f64() {
                sizes.push(m);
            }
            if let (Some(a), Some(b)) =
                (n["records_sent"].as_u64(), n["records_delivered"].as_u64())
            {
                sent += a;
                delivered += b;
                runs += 1;
            }
        }
        let (mean, std) = crate::stats::mean_std(&sizes);
        let (per_run, share) = if runs == 0 {
            ("–".to_string(), "–".to_string())
        } else {
            (
                format!("{:.0}", sent as f64 / runs as f64),
                format!("{:.1} %", 100.0 * delivered as f64 / sent.max(1) as f64),
            )
        };
        let _ = writeln!(
            md,
            "| {} | {} | {topology} | {range} | {mean:.2} | {std:.2} | {per_run} | {share} |",
            p.series, p.group
        );
    }
}

/// The `summary.json` of a run of a sweep, if it can be read.
fn read_summary(dir: &Path, row: &Row) -> Option<serde_json::Value> {
    let text = fs::read_to_string(run_dir(dir, &row.point, row.run).join("summary.json")).ok()?;
    serde_json::from_str(&text).ok()
}

fn behaviour_table(stats: &[PointStats], md: &mut String) {
    if stats.iter().all(|s| s.behaviour.is_none()) {
        return;
    }
    let _ = writeln!(md, "\n## What the robots did in the final tests\n");
    let _ = writeln!(
        md,
        "Means over the runs of each point: displacement over 1 s windows, direction \
         reversals per 30 s, and the share of a 10 × 10 grid over the arena visited per \
         evaluation (`behaviour.json` of each run has the measures and the speed along \
         the heading).\n"
    );
    let _ = writeln!(
        md,
        "| series | group | parameter | displacement over 1 s (m) | reversals per 30 s | cells visited |"
    );
    let _ = writeln!(md, "|---|---|---|---:|---:|---:|");
    let mut still = Vec::new();
    for s in stats {
        let Some([d, rev, cov]) = s.behaviour else {
            continue;
        };
        let param = s
            .varied
            .as_ref()
            .map_or(String::new(), |(n, v)| format!("{n} = {v}"));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.3} | {:.1} | {:.0} % |",
            s.series,
            s.group,
            param,
            d,
            rev,
            100.0 * cov
        );
        if d < crate::run::behaviour::MIN_MOVING_DISPLACEMENT_M {
            still.push(
                format!("{} {} {}", s.series, s.group, param)
                    .trim()
                    .to_string(),
            );
        }
    }
    for p in still {
        let _ = writeln!(
            md,
            "\n**Warning: the learned controller does not move** at `{p}`: its robots' mean \
             displacement over 1 s is below {:.0} mm. A fitness that rewards this is a bug in \
             the model, not a result.",
            crate::run::behaviour::MIN_MOVING_DISPLACEMENT_M * 1e3
        );
    }
}

fn behaviour_section(
    dir: &Path,
    spec: &SweepSpec,
    rows: &[Row],
    out: &Path,
    format: Format,
    md: &mut String,
    images: &mut Vec<(String, String)>,
) -> anyhow::Result<()> {
    let ext = format.ext();
    let _ = writeln!(md, "\n## Behaviour of the learned controllers\n");
    let _ = writeln!(
        md,
        "Step lengths and turning angles of every robot during the final tests, sampled \
         every {} s, pooled over the runs of each point; two-sample Kolmogorov-Smirnov \
         tests between series.\n",
        spec.behaviour_interval_s
    );
    let mut groups: Vec<usize> = rows.iter().filter_map(|r| r.robots).collect();
    groups.sort_unstable();
    groups.dedup();
    let mut ks_lines = Vec::new();
    for n in groups {
        let mut pooled: Vec<(String, Behaviour)> = Vec::new();
        for s in &spec.series {
            let mut b = Behaviour::default();
            for r in rows
                .iter()
                .filter(|r| r.robots == Some(n) && r.series == s.name)
            {
                if let Some(rb) = read_behaviour(dir, r) {
                    b.step_lengths.extend(rb.step_lengths);
                    b.turning_angles.extend(rb.turning_angles);
                }
            }
            if !b.step_lengths.is_empty() {
                pooled.push((s.name.clone(), b));
            }
        }
        if pooled.is_empty() {
            continue;
        }
        for (what, pick, unit) in [
            ("step length", 0, "m per interval"),
            ("turning angle", 1, "rad per interval"),
        ] {
            let curves: Vec<(String, Vec<f64>)> = pooled
                .iter()
                .map(|(name, b)| {
                    let v = if pick == 0 {
                        &b.step_lengths
                    } else {
                        &b.turning_angles
                    };
                    (name.clone(), v.clone())
                })
                .collect();
            let name = format!("{}-{}-robots-{n}.{ext}", spec.name, what.replace(' ', "-"));
            let title = format!("{what}, {n} robot{}", if n == 1 { "" } else { "s" });
            let path = out.join(&name);
            render!(&path, format, SIZE, |root| draw_distribution(
                &root, &title, unit, &curves
            ))?;
            let _ = writeln!(md, "![{title}]({name})\n");
            images.push((title, name));
            for i in 0..curves.len() {
                for j in i + 1..curves.len() {
                    if let Some(k) = ks_two_sample(&curves[i].1, &curves[j].1) {
                        ks_lines.push(format!(
                            "| {n} | {what} | {} | {} | {:.4} | {:.3e} | {} |",
                            curves[i].0,
                            curves[j].0,
                            k.d,
                            k.p,
                            if k.p < 0.05 { "yes" } else { "no" }
                        ));
                    }
                }
            }
        }
        // One arena picture per series: run 0's first final-test evaluation.
        for s in &spec.series {
            let Some(r) = rows
                .iter()
                .find(|r| r.robots == Some(n) && r.series == s.name && r.run == 0)
            else {
                continue;
            };
            let file = run_dir(dir, &r.point, 0).join("trajectories.csv");
            if !file.exists() {
                continue;
            }
            let paths = read_trajectory(&file)?;
            let name = format!(
                "{}-trajectory-{}-robots-{n}.{ext}",
                spec.name,
                // A series name may hold a `/` (`range r/L 0.1`): not a folder.
                s.name.replace([' ', '/', '\\'], "-")
            );
            let title = format!(
                "{}, {n} robot{}: final test",
                s.name,
                if n == 1 { "" } else { "s" }
            );
            let side = r.arena_m.unwrap_or(1.0);
            let path = out.join(&name);
            render!(&path, format, (700, 700), |root| draw_arena(
                &root, &title, side, &paths
            ))?;
            let _ = writeln!(md, "![{title}]({name})\n");
            images.push((title, name));
        }
    }
    if !ks_lines.is_empty() {
        let _ = writeln!(
            md,
            "| robots | measure | a | b | D | p | different at 5 % |"
        );
        let _ = writeln!(md, "|---:|---|---|---|---:|---:|---|");
        for l in ks_lines {
            let _ = writeln!(md, "{l}");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(series: &str, behaviour: Option<[f64; 3]>) -> PointStats {
        PointStats {
            series: series.into(),
            group: "8 robots".into(),
            group_key: (8, String::new()),
            point: format!("{series}/robots-8"),
            varied: None,
            x: 8.0,
            values: vec![0.5],
            mean: 0.5,
            std: 0.0,
            t_tot: None,
            t_wc: None,
            behaviour,
        }
    }

    #[test]
    fn the_behaviour_table_warns_at_points_whose_robots_do_not_move() {
        let stats = [
            point("limited time", Some([0.15, 27.7, 0.29])),
            point("old model", Some([0.008, 930.0, 0.01])),
        ];
        let mut md = String::new();
        behaviour_table(&stats, &mut md);
        assert!(
            md.contains("| limited time | 8 robots |  | 0.150 | 27.7 | 29 % |"),
            "{md}"
        );
        assert!(
            md.contains("| old model | 8 robots |  | 0.008 | 930.0 | 1 % |"),
            "{md}"
        );
        assert_eq!(md.matches("does not move").count(), 1, "{md}");
        assert!(md.contains("at `old model 8 robots`"), "{md}");
    }

    #[test]
    fn runs_without_behaviour_measures_give_no_table() {
        let mut md = String::new();
        behaviour_table(&[point("a", None)], &mut md);
        assert!(md.is_empty());
    }
}
