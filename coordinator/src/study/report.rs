//! Reports of sweeps: the study's figures (PNG or SVG), a table of means and
//! standard deviations, Mann-Whitney U tests, and the behaviour analysis, in a
//! markdown file beside the images.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::run::behaviour::Behaviour;
use crate::study::stats::{ks_two_sample, mann_whitney_u, mean_std};
use crate::study::sweep::{read_rows, run_dir, PlotKind, PlotX, Row, SweepSpec};

/// Image format of the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Bitmap.
    Png,
    /// Vector.
    Svg,
}

impl Format {
    fn ext(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Svg => "svg",
        }
    }
}

const FONT: &str = "sans-serif";
const SIZE: (u32, u32) = (960, 640);

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // DejaVu Sans ships with the binary, so plots need no system fonts.
        let bytes: &'static [u8] = include_bytes!("../../assets/DejaVuSans.ttf");
        plotters::style::register_font(FONT, FontStyle::Normal, bytes)
            .map_err(|_| ())
            .expect("the embedded font is a valid TrueType file");
    });
}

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
fn behaviour_means(rows: &[&Row]) -> Option<[f64; 3]> {
    let mut sums = [0.0; 3];
    for r in rows {
        let m = [r.displacement_1s_m?, r.reversals_per_30s?, r.grid_coverage?];
        for (s, v) in sums.iter_mut().zip(m) {
            *s += v;
        }
    }
    (!rows.is_empty()).then(|| sums.map(|s| s / rows.len() as f64))
}

fn x_of(row: &Row, column: PlotX) -> anyhow::Result<f64> {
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

/// The lower end of an error bar; on a log axis it stops at a tenth of the mean.
fn bar_low(mean: f64, std: f64, log: bool) -> f64 {
    if log {
        (mean - std).max(mean * 0.1)
    } else {
        mean - std
    }
}

fn plot_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing failed: {e:?}")
}

fn y_label(spec: &SweepSpec) -> &'static str {
    if spec.functions.is_empty() {
        "final fitness (mean ± std)"
    } else {
        "best f (mean ± std)"
    }
}

fn tr(v: f64, log: bool) -> f64 {
    if log {
        v.max(1e-300).log10()
    } else {
        v
    }
}

fn fmt_axis(v: f64, log: bool) -> String {
    if log {
        let p = 10f64.powf(v);
        if (1e-2..1e5).contains(&p) {
            format!("{}", (p * 100.0).round() / 100.0)
        } else {
            format!("{p:.0e}")
        }
    } else if v.abs() >= 1000.0 {
        format!("{v:.0}")
    } else {
        format!("{}", (v * 1000.0).round() / 1000.0)
    }
}

fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.06).max(1e-9);
    (lo - pad, hi + pad)
}

fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    spec: &SweepSpec,
    stats: &[PointStats],
) -> anyhow::Result<()> {
    let (lx, ly) = (spec.plot.log_x, spec.plot.log_y);
    root.fill(&WHITE).map_err(plot_err)?;
    let (x0, x1) = span(stats.iter().map(|s| tr(s.x, lx)));
    let (y0, y1) = span(stats.iter().flat_map(|s| {
        [
            tr(
                (s.mean - s.std).max(if ly { s.mean * 0.1 } else { f64::MIN }),
                ly,
            ),
            tr(s.mean + s.std, ly),
        ]
    }));
    let mut chart = ChartBuilder::on(root)
        .caption(&spec.title, (FONT, 24))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc(spec.plot.x.name().replace('_', " "))
        .y_desc(y_label(spec))
        .x_label_formatter(&|v| fmt_axis(*v, lx))
        .y_label_formatter(&|v| fmt_axis(*v, ly))
        .label_style((FONT, 14))
        .draw()
        .map_err(plot_err)?;
    // One line per (series, group), in the order they first appear.
    type Line<'a> = ((String, (usize, String)), Vec<&'a PointStats>);
    let mut lines: Vec<Line> = Vec::new();
    for s in stats {
        let key = (s.series.clone(), s.group_key.clone());
        match lines.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(s),
            None => lines.push((key, vec![s])),
        }
    }
    for (i, ((series, _), pts)) in lines.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let mut pts = pts.clone();
        pts.sort_by(|a, b| a.x.total_cmp(&b.x));
        let label = format!("{series}, {}", pts[0].group);
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (tr(p.x, lx), tr(p.mean, ly))),
                color.stroke_width(2),
            ))
            .map_err(plot_err)?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart
            .draw_series(pts.iter().map(|p| {
                ErrorBar::new_vertical(
                    tr(p.x, lx),
                    tr(bar_low(p.mean, p.std, ly), ly),
                    tr(p.mean, ly),
                    tr(p.mean + p.std, ly),
                    color.filled(),
                    8,
                )
            }))
            .map_err(plot_err)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 13))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

fn draw_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    spec: &SweepSpec,
    stats: &[PointStats],
) -> anyhow::Result<()> {
    let ly = spec.plot.log_y;
    root.fill(&WHITE).map_err(plot_err)?;
    let mut groups: Vec<((usize, String), String)> = stats
        .iter()
        .map(|s| (s.group_key.clone(), s.group.clone()))
        .collect();
    groups.sort();
    groups.dedup();
    let mut series: Vec<String> = Vec::new();
    for s in stats {
        if !series.contains(&s.series) {
            series.push(s.series.clone());
        }
    }
    let (_, y1) = span(stats.iter().map(|s| tr(s.mean + s.std, ly)));
    let y0 = if ly {
        span(stats.iter().map(|s| tr(s.mean, ly))).0 - 1.0
    } else {
        0.0
    };
    let names: Vec<String> = groups.iter().map(|g| g.1.clone()).collect();
    let mut chart = ChartBuilder::on(root)
        .caption(&spec.title, (FONT, 24))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5f64..(groups.len() as f64 - 0.5), y0..y1)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(groups.len())
        .x_label_formatter(&|v| {
            let i = v.round();
            if (v - i).abs() < 0.01 && i >= 0.0 {
                names.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(y_label(spec))
        .y_label_formatter(&|v| fmt_axis(*v, ly))
        .label_style((FONT, 14))
        .draw()
        .map_err(plot_err)?;
    let width = 0.8 / series.len() as f64;
    for (j, name) in series.iter().enumerate() {
        let color = Palette99::pick(j).to_rgba();
        let pts: Vec<(f64, &PointStats)> = stats
            .iter()
            .filter(|s| &s.series == name)
            .map(|s| {
                let g = groups
                    .iter()
                    .position(|g| g.0 == s.group_key)
                    .expect("listed") as f64;
                (g - 0.4 + width * (j as f64 + 0.5), s)
            })
            .collect();
        chart
            .draw_series(pts.iter().map(|(c, s)| {
                Rectangle::new(
                    [(c - width * 0.45, y0), (c + width * 0.45, tr(s.mean, ly))],
                    color.filled(),
                )
            }))
            .map_err(plot_err)?
            .label(name.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
        chart
            .draw_series(pts.iter().map(|(c, s)| {
                ErrorBar::new_vertical(
                    *c,
                    tr(bar_low(s.mean, s.std, ly), ly),
                    tr(s.mean, ly),
                    tr(s.mean + s.std, ly),
                    BLACK.filled(),
                    8,
                )
            }))
            .map_err(plot_err)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 13))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

fn draw_distribution<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    x_desc: &str,
    curves: &[(String, Vec<f64>)],
) -> anyhow::Result<()> {
    root.fill(&WHITE).map_err(plot_err)?;
    let (x0, x1) = span(curves.iter().flat_map(|c| c.1.iter().copied()));
    let bins = 40usize;
    let w = (x1 - x0) / bins as f64;
    let densities: Vec<Vec<(f64, f64)>> = curves
        .iter()
        .map(|(_, v)| {
            let mut counts = vec![0usize; bins];
            for x in v {
                let b = (((x - x0) / w) as usize).min(bins - 1);
                counts[b] += 1;
            }
            let n = v.len().max(1) as f64;
            counts
                .iter()
                .enumerate()
                .map(|(i, c)| (x0 + (i as f64 + 0.5) * w, *c as f64 / n / w))
                .collect()
        })
        .collect();
    let ymax = densities
        .iter()
        .flatten()
        .map(|p| p.1)
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.08;
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT, 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, 0.0..ymax)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("density")
        .label_style((FONT, 14))
        .draw()
        .map_err(plot_err)?;
    for (i, ((name, _), d)) in curves.iter().zip(&densities).enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(d.iter().copied(), color.stroke_width(2)))
            .map_err(plot_err)?
            .label(name.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 13))
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

/// Poses of one final-test evaluation: `paths[robot]` = (x, y) per tick.
fn read_trajectory(file: &Path) -> anyhow::Result<Vec<Vec<(f64, f64)>>> {
    let mut r =
        csv::Reader::from_path(file).with_context(|| format!("reading {}", file.display()))?;
    let mut paths: Vec<Vec<(f64, f64)>> = Vec::new();
    for rec in r.records() {
        let rec = rec?;
        let robot: usize = rec[2].parse()?;
        let (x, y): (f64, f64) = (rec[3].parse()?, rec[4].parse()?);
        if paths.len() <= robot {
            paths.resize(robot + 1, Vec::new());
        }
        paths[robot].push((x, y));
    }
    Ok(paths)
}

fn draw_arena<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    side: f64,
    paths: &[Vec<(f64, f64)>],
) -> anyhow::Result<()> {
    root.fill(&WHITE).map_err(plot_err)?;
    let h = side / 2.0;
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT, 22))
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(-h..h, -h..h)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((FONT, 13))
        .draw()
        .map_err(plot_err)?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)],
            BLACK.stroke_width(3),
        )))
        .map_err(plot_err)?;
    for (r, p) in paths.iter().enumerate() {
        let color = Palette99::pick(r).to_rgba();
        chart
            .draw_series(LineSeries::new(p.iter().copied(), color.stroke_width(1)))
            .map_err(plot_err)?;
        if let Some(start) = p.first() {
            chart
                .draw_series(std::iter::once(Circle::new(*start, 5, color.filled())))
                .map_err(plot_err)?;
        }
    }
    root.present().map_err(plot_err)?;
    Ok(())
}

/// Draws `$draw` (an expression using `$root`) into `$path` in `$format`: one
/// drawing function serves both backends.
macro_rules! render {
    ($path:expr, $format:expr, $size:expr, |$root:ident| $draw:expr) => {
        match $format {
            Format::Png => {
                let $root = BitMapBackend::new($path, $size).into_drawing_area();
                $draw
            }
            Format::Svg => {
                let $root = SVGBackend::new($path, $size).into_drawing_area();
                $draw
            }
        }
    };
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

fn describe(p: &PointStats) -> String {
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
                s.name.replace(' ', "-")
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
