//! The report's images: the figure of a sweep (lines or bars with
//! standard-deviation error bars), step-length and turning-angle distributions,
//! and an arena picture of a trajectory, each as PNG or SVG.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::study::report::points::PointStats;
use anyhow::Context;

use crate::study::spec::SweepSpec;

/// Image format of the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Bitmap.
    Png,
    /// Vector.
    Svg,
}

impl Format {
    /// The file extension of the format.
    pub fn ext(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Svg => "svg",
        }
    }
}

pub(super) const FONT: &str = "sans-serif";

pub(super) const SIZE: (u32, u32) = (960, 640);

pub(super) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // DejaVu Sans ships with the binary, so plots need no system fonts.
        let bytes: &'static [u8] = include_bytes!("../../../assets/DejaVuSans.ttf");
        plotters::style::register_font(FONT, FontStyle::Normal, bytes)
            .map_err(|_| ())
            .expect("the embedded font is a valid TrueType file");
    });
}

/// The lower end of an error bar; on a log axis it stops at a tenth of the mean.
pub(super) fn bar_low(mean: f64, std: f64, log: bool) -> f64 {
    if log {
        (mean - std).max(mean * 0.1)
    } else {
        mean - std
    }
}

pub(super) fn plot_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing failed: {e:?}")
}

pub(super) fn y_label(spec: &SweepSpec) -> &'static str {
    if spec.functions.is_empty() {
        "final fitness (mean ± std)"
    } else {
        "best f (mean ± std)"
    }
}

pub(super) fn tr(v: f64, log: bool) -> f64 {
    if log {
        v.max(1e-300).log10()
    } else {
        v
    }
}

pub(super) fn fmt_axis(v: f64, log: bool) -> String {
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

pub(super) fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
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

pub(super) fn draw_lines<DB: DrawingBackend>(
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

pub(super) fn draw_bars<DB: DrawingBackend>(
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
    let (_, top) = span(stats.iter().map(|s| tr(s.mean + s.std, ly)));
    let y0 = if ly {
        span(stats.iter().map(|s| tr(s.mean, ly))).0 - 1.0
    } else {
        0.0
    };
    // Headroom above the bars for the legend (about 18 px a series of a plot
    // area about 480 px high), so that it covers none.
    let legend = ((series.len() as f64 * 18.0 + 16.0) / 480.0).min(0.6);
    let y1 = y0 + (top - y0) / (1.0 - legend);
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

pub(super) fn draw_distribution<DB: DrawingBackend>(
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
pub(super) fn read_trajectory(file: &Path) -> anyhow::Result<Vec<Vec<(f64, f64)>>> {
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

pub(super) fn draw_arena<DB: DrawingBackend>(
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
    ($path:expr, $format:expr, $size:expr, |$root:ident| $draw:expr) => {{
        use plotters::prelude::IntoDrawingArea as _;
        match $format {
            $crate::study::report::plots::Format::Png => {
                let $root = plotters::prelude::BitMapBackend::new($path, $size).into_drawing_area();
                $draw
            }
            $crate::study::report::plots::Format::Svg => {
                let $root = plotters::prelude::SVGBackend::new($path, $size).into_drawing_area();
                $draw
            }
        }
    }};
}
