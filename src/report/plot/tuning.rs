//! Figures of a tuning run: convergence, Pareto fronts and hypervolume.

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

use super::legend::draw_legend;
use super::reduce::{LIMIT, LOG_DECADES, axis_range, finite2, log_range};
use super::style::{colour, darker, stroke, tick_labels};
use super::{Drawn, FONT_FAMILY, SINGLE, render, titled};
use crate::report::{Front, ReportError};

/// Writes the convergence of a tuning run to `path` (a `.png`): the cost of
/// every evaluation as a dot and the best cost so far as a line, against the
/// evaluation index (from 0).
///
/// The y axis is logarithmic when every finite cost is positive, since costs
/// of diverged runs (about 1e6) and of good runs (about 1e-2) differ by
/// orders of magnitude; otherwise it is linear. Non-finite costs are skipped.
pub fn plot_convergence(path: &Path, title: &str, costs: &[f64]) -> Result<(), ReportError> {
    let dots: Vec<(f64, f64)> = costs
        .iter()
        .enumerate()
        .filter_map(|(i, &c)| finite2(i as f64, c))
        .collect();
    // Best so far as a staircase: it only moves down where a new best is found.
    let mut best: Vec<(f64, f64)> = Vec::new();
    for &(i, c) in &dots {
        match best.last() {
            None => best.push((i, c)),
            Some(&(_, b)) if c < b => best.extend([(i, b), (i, c)]),
            Some(_) => {}
        }
    }
    if let (Some(&(_, b)), Some(last)) = (best.last(), costs.len().checked_sub(1)) {
        best.push((last as f64, b));
    }
    let (x0, x1) = axis_range((0..costs.len().max(1)).map(|i| i as f64));
    let log = !dots.is_empty() && dots.iter().all(|&(_, c)| c > 0.0);
    render(path, SINGLE, |root| {
        if log {
            // At most LOG_DECADES decades, within [1/LIMIT, LIMIT]: plotters
            // divides the ends of a log axis, and loops for ever placing
            // ticks when that ratio overflows.
            let tiny = 1.0 / LIMIT;
            let hi = dots.iter().map(|p| p.1).fold(tiny, f64::max);
            let lo = dots
                .iter()
                .map(|p| p.1)
                .fold(f64::INFINITY, f64::min)
                .max(hi * 10f64.powi(-LOG_DECADES))
                .max(tiny);
            // Half a decade of margin either side; a decade when flat.
            let (lo, hi) = if hi > lo * 1.0001 {
                (lo / 10f64.sqrt(), hi * 10f64.sqrt())
            } else {
                (lo / 10.0, hi * 10.0)
            };
            // Costs below the axis sit on its bottom edge rather than vanish.
            let floor = |p: &[(f64, f64)]| -> Vec<(f64, f64)> {
                p.iter().map(|&(i, c)| (i, c.max(lo))).collect()
            };
            let (dots, best) = (floor(&dots), floor(&best));
            let decades = |v: &f64| format!("{v:e}");
            let y = CostAxis {
                range: (lo..hi).log_scale(),
                desc: "cost (log scale)",
                labels: &decades,
            };
            draw_convergence(root, title, x0..x1, y, &dots, &best)
        } else {
            let (y0, y1) = axis_range(dots.iter().map(|p| p.1));
            let labels = tick_labels(y0, y1);
            let y = CostAxis {
                range: y0..y1,
                desc: "cost",
                labels: &labels,
            };
            draw_convergence(root, title, x0..x1, y, &dots, &best)
        }
    })
}

/// The cost axis of a convergence plot: logarithmic or linear.
pub(super) struct CostAxis<'f, Y> {
    range: Y,
    desc: &'f str,
    labels: &'f dyn Fn(&f64) -> String,
}

pub(super) fn draw_convergence<Y>(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    x: std::ops::Range<f64>,
    y: CostAxis<'_, Y>,
    dots: &[(f64, f64)],
    best: &[(f64, f64)],
) -> Drawn
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let area = titled(root, title)?;
    let x_span = x.end - x.start;
    let mut chart = ChartBuilder::on(&area)
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(90)
        .build_cartesian_2d(x, y.range)?;
    // Whole evaluation numbers once ticks are whole; powers of ten as 1e6.
    let whole = |v: &f64| format!("{v:.0}");
    let mut mesh = chart.configure_mesh();
    mesh.x_desc("evaluation")
        .y_desc(y.desc)
        .label_style((FONT_FAMILY, 16))
        .axis_desc_style((FONT_FAMILY, 18))
        .light_line_style(BLACK.mix(0.05));
    if x_span >= 10.0 {
        mesh.x_label_formatter(&whole);
    }
    mesh.y_label_formatter(y.labels);
    mesh.draw()?;
    let dot = colour(0);
    chart
        .draw_series(
            dots.iter()
                .map(|&p| Circle::new(p, 2, dot.mix(0.6).filled())),
        )?
        .label("evaluation")
        .legend(move |(x, y)| Circle::new((x + 12, y), 3, dot.filled()));
    let line = stroke(colour(1));
    chart
        .draw_series(LineSeries::new(best.iter().copied(), line))?
        .label("best so far")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], line));
    draw_legend(&mut chart)
}

/// Writes fronts to `path` on log-log axes (`x` and `y` are the first two
/// objectives): each front's points joined in order of `x`, its start
/// gains as a cross, its marked points (those a pick rule names) as
/// larger rings. Points with a non-positive coordinate cannot be drawn on
/// log axes and are left out.
pub fn plot_fronts(
    path: &Path,
    title: &str,
    axes: (&str, &str),
    fronts: &[Front<'_>],
) -> Result<(), ReportError> {
    let positive = |p: &(f64, f64)| p.0 > 0.0 && p.1 > 0.0 && p.0.is_finite() && p.1.is_finite();
    let every = || {
        fronts.iter().flat_map(|f| {
            f.points
                .iter()
                .chain(f.start.iter())
                .copied()
                .filter(positive)
        })
    };
    let (x0, x1) = log_range(every().map(|p| p.0));
    let (y0, y1) = log_range(every().map(|p| p.1));
    render(path, (1100, 850), |root| {
        let area = titled(root, title)?;
        let mut chart = ChartBuilder::on(&area)
            .margin(20)
            .x_label_area_size(55)
            .y_label_area_size(95)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())?;
        let decades = |v: &f64| format!("{v:e}");
        chart
            .configure_mesh()
            .x_desc(format!("{} (log scale)", axes.0))
            .y_desc(format!("{} (log scale)", axes.1))
            .label_style((FONT_FAMILY, 16))
            .axis_desc_style((FONT_FAMILY, 18))
            .light_line_style(BLACK.mix(0.05))
            .x_label_formatter(&decades)
            .y_label_formatter(&decades)
            .draw()?;
        for (i, f) in fronts.iter().enumerate() {
            let c = colour(i);
            let mut pts: Vec<(f64, f64)> = f.points.iter().copied().filter(positive).collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart.draw_series(LineSeries::new(pts.iter().copied(), c.mix(0.5)))?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))?
                .label(f.label.to_string())
                .legend(move |(x, y)| Circle::new((x + 12, y), 4, c.filled()));
            let marked: Vec<(f64, f64)> = f.marked.iter().copied().filter(positive).collect();
            if !marked.is_empty() {
                chart
                    .draw_series(
                        marked
                            .iter()
                            .map(|&p| Circle::new(p, 9, ShapeStyle::from(&c).stroke_width(2))),
                    )?
                    .label(format!("{}: {}", f.label, f.marked_label))
                    .legend(move |(x, y)| {
                        Circle::new((x + 12, y), 7, ShapeStyle::from(&c).stroke_width(2))
                    });
            }
            if let Some(s) = f.start.filter(positive) {
                let dark = darker(c);
                chart
                    .draw_series(std::iter::once(Cross::new(
                        s,
                        9,
                        ShapeStyle::from(&dark).stroke_width(3),
                    )))?
                    .label(format!("{}: start gains", f.label))
                    .legend(move |(x, y)| {
                        Cross::new((x + 12, y), 7, ShapeStyle::from(&dark).stroke_width(3))
                    });
            }
        }
        draw_legend(&mut chart)
    })
}

/// Writes the hypervolume after each evaluation to `path`.
pub fn plot_hypervolume(path: &Path, title: &str, values: &[f64]) -> Result<(), ReportError> {
    let pts: Vec<(f64, f64)> = values
        .iter()
        .enumerate()
        .filter_map(|(i, &v)| finite2(i as f64, v))
        .collect();
    let (x0, x1) = axis_range((0..values.len().max(1)).map(|i| i as f64));
    let (y0, y1) = axis_range(pts.iter().map(|p| p.1).chain([0.0]));
    render(path, SINGLE, |root| {
        let area = titled(root, title)?;
        let mut chart = ChartBuilder::on(&area)
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(90)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        let whole = |v: &f64| format!("{v:.0}");
        let labels = tick_labels(y0, y1);
        chart
            .configure_mesh()
            .x_desc("evaluation")
            .y_desc("hypervolume of the front")
            .label_style((FONT_FAMILY, 16))
            .axis_desc_style((FONT_FAMILY, 18))
            .light_line_style(BLACK.mix(0.05))
            .x_label_formatter(&whole)
            .y_label_formatter(&labels)
            .draw()?;
        chart.draw_series(LineSeries::new(pts.iter().copied(), stroke(colour(0))))?;
        Ok(())
    })
}
