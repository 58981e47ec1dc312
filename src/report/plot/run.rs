//! Figures of one or several closed-loop runs: trajectories (top view and
//! 3-D) and the stacked time-series panels.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::legend::{Key, draw_legend, keyed, run_keys};
use super::reduce::{
    axis_range, data_range, finite2, finite3, longest, path_segments, time_segments,
};
use super::stroke::{Line, draw_line};
use super::style::{colour, darker, tick_labels};
use super::{Drawn, FONT_FAMILY, SINGLE, STACKED_3, STACKED_4, TOP_VIEW, VIEW_3D, render, titled};
use crate::report::{ReportError, Series};
use crate::sim::sink::StepRecord;

/// One panel of a stacked time-series figure.
pub(super) struct Panel {
    pub(super) y_desc: String,
    pub(super) lines: Vec<Line<(f64, f64)>>,
}

/// Panels stacked vertically under a figure-wide legend, sharing the time
/// range of all runs (from the first to the last finite sample, no margin).
pub(super) fn draw_panels(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    keys: &[Key],
    panels: &[Panel],
) -> Drawn {
    let area = keyed(titled(root, title)?, keys)?;
    let times = || {
        panels
            .iter()
            .flat_map(|p| &p.lines)
            .flat_map(|l| l.points().map(|p| p.0))
    };
    let t_range = match data_range(times()) {
        Some((lo, hi)) if hi - lo > 1e-9 * hi.abs().max(1.0) => lo..hi,
        _ => {
            let (lo, hi) = axis_range(times());
            lo..hi
        }
    };
    for (panel, cell) in panels
        .iter()
        .zip(area.split_evenly((panels.len().max(1), 1)))
    {
        let (y0, y1) = axis_range(panel.lines.iter().flat_map(|l| l.points().map(|p| p.1)));
        let y_labels = tick_labels(y0, y1);
        let mut chart = ChartBuilder::on(&cell)
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(90)
            .build_cartesian_2d(t_range.clone(), y0..y1)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(panel.y_desc.as_str())
            .y_label_formatter(&y_labels)
            .label_style((FONT_FAMILY, 16))
            .axis_desc_style((FONT_FAMILY, 18))
            .light_line_style(BLACK.mix(0.05))
            .draw()?;
        for line in &panel.lines {
            draw_line(&mut chart, line)?;
        }
    }
    Ok(())
}

/// One solid line per run of `f` against time.
pub(super) fn per_run(
    runs: &[Series],
    f: impl Fn(&StepRecord) -> f64 + Copy,
) -> Vec<Line<(f64, f64)>> {
    runs.iter()
        .enumerate()
        .map(|(i, s)| Line {
            label: s.label.to_owned(),
            colour: colour(i),
            dashed: false,
            segments: time_segments(s.records, f),
        })
        .collect()
}

pub(super) fn draw_top_view(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    runs: &[Series],
) -> Drawn {
    let area = titled(root, title)?;
    let mut lines: Vec<Line<(f64, f64)>> = runs
        .iter()
        .enumerate()
        .map(|(i, s)| Line {
            label: s.label.to_owned(),
            colour: colour(i),
            dashed: false,
            segments: path_segments(s.records, |r| finite2(r.state[0], r.state[1])),
        })
        .collect();
    // The reference last, dashed over the runs, as in the paper's figures.
    if let Some(records) = longest(runs) {
        lines.push(Line {
            label: "reference".to_owned(),
            colour: BLACK,
            dashed: true,
            segments: path_segments(records, |r| finite2(r.reference[0], r.reference[1])),
        });
    }
    let (x0, x1) = axis_range(lines.iter().flat_map(|l| l.points().map(|p| p.0)));
    let (y0, y1) = axis_range(lines.iter().flat_map(|l| l.points().map(|p| p.1)));
    // Headroom above the path for the legend.
    let y1 = y1 + 0.25 * (y1 - y0);
    let (x_labels, y_labels) = (tick_labels(x0, x1), tick_labels(y0, y1));
    let mut chart = ChartBuilder::on(&area)
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .x_label_formatter(&x_labels)
        .y_label_formatter(&y_labels)
        .label_style((FONT_FAMILY, 16))
        .axis_desc_style((FONT_FAMILY, 18))
        .light_line_style(BLACK.mix(0.05))
        .draw()?;
    for line in &lines {
        draw_line(&mut chart, line)?;
    }
    draw_legend(&mut chart)?;
    Ok(())
}

/// The 3-D path. Plotters' 3-D charts have their second axis vertical, so
/// points are given as `(x, z, y)`: altitude up, the x–y plane as the floor.
pub(super) fn draw_3d(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    runs: &[Series],
) -> Drawn {
    let area = titled(root, title)?;
    let position = |r: &StepRecord| finite3(r.state[0], r.state[2], r.state[1]);
    let reference = |r: &StepRecord| finite3(r.reference[0], r.reference[2], r.reference[1]);
    let mut lines: Vec<Line<(f64, f64, f64)>> = runs
        .iter()
        .enumerate()
        .map(|(i, s)| Line {
            label: s.label.to_owned(),
            colour: colour(i),
            dashed: false,
            segments: path_segments(s.records, position),
        })
        .collect();
    // The reference last, dashed over the runs, as in the paper's figures.
    if let Some(records) = longest(runs) {
        lines.push(Line {
            label: "reference".to_owned(),
            colour: BLACK,
            dashed: true,
            segments: path_segments(records, reference),
        });
    }
    let (x0, x1) = axis_range(lines.iter().flat_map(|l| l.points().map(|p| p.0)));
    let (z0, z1) = axis_range(lines.iter().flat_map(|l| l.points().map(|p| p.1)));
    let (y0, y1) = axis_range(lines.iter().flat_map(|l| l.points().map(|p| p.2)));
    let mut chart =
        ChartBuilder::on(&area)
            .margin(20)
            .build_cartesian_3d(x0..x1, z0..z1, y0..y1)?;
    chart.with_projection(|mut pb| {
        pb.yaw = 0.6;
        pb.pitch = 0.35;
        pb.scale = 0.85;
        pb.into_matrix()
    });
    chart
        .configure_axes()
        .label_style((FONT_FAMILY, 15))
        .light_grid_style(BLACK.mix(0.08))
        .max_light_lines(3)
        .draw()?;
    // Plotters' 3-D axes have no titles: name them next to the edges that
    // carry their tick labels (x along y = y1, y along x = x1, z up the
    // x0, y1 corner), outside the box, beyond the tick labels.
    let desc = TextStyle::from((FONT_FAMILY, 20).into_font()).color(&BLACK);
    let (dx, dy) = (x1 - x0, y1 - y0);
    chart.draw_series([
        Text::new("x (m)", (x0 + 0.5 * dx, z0, y1 + 0.28 * dy), desc.clone()),
        Text::new("y (m)", (x1 + 0.22 * dx, z0, y0 + 0.5 * dy), desc.clone()),
        Text::new("z (m)", (x0, z1 + 0.06 * (z1 - z0), y1), desc),
    ])?;
    for line in &lines {
        draw_line(&mut chart, line)?;
    }
    draw_legend(&mut chart)?;
    Ok(())
}

/// Attitude panels: each run's angle (solid) and the command its inner loop
/// tracked (dashed, a darker shade of the run's colour, drawn over all the
/// angles so that a close track does not hide it). Commands differ between
/// runs: φ_d and θ_d come from each run's own outer loop.
pub(super) fn attitude_panels(runs: &[Series]) -> Vec<Panel> {
    ["φ", "θ", "ψ"]
        .iter()
        .enumerate()
        .map(|(axis, name)| {
            let mut lines = Vec::with_capacity(2 * runs.len());
            for (i, s) in runs.iter().enumerate() {
                lines.push(Line {
                    label: s.label.to_owned(),
                    colour: colour(i),
                    dashed: false,
                    segments: time_segments(s.records, |r| r.state[3 + axis]),
                });
            }
            for (i, s) in runs.iter().enumerate() {
                lines.push(Line {
                    label: format!("{} {name}_d", s.label),
                    colour: darker(colour(i)),
                    dashed: true,
                    segments: time_segments(s.records, |r| r.attitude_cmd[axis]),
                });
            }
            Panel {
                y_desc: format!("{name} (rad)"),
                lines,
            }
        })
        .collect()
}

/// Whether the plant mass changes during any run (the `mass` scenario):
/// only then is `mass.png` worth drawing.
pub(super) fn mass_varies(runs: &[Series]) -> bool {
    runs.iter().any(|s| {
        let mut finite = s.records.iter().map(|r| r.mass).filter(|m| m.is_finite());
        match finite.next() {
            None => false,
            Some(first) => finite.any(|m| (m - first).abs() > 1e-12 * first.abs().max(1.0)),
        }
    })
}

/// Writes the figures of `runs` into `dir` (created if missing), every run
/// overlaid in its own colour with a legend, and returns the paths written:
///
/// - `trajectory_top.png`: x–y path of every run and the reference (dashed);
/// - `trajectory_3d.png`: the same in 3-D, altitude up;
/// - `position_errors.png`: e_x, e_y, e_z = reference − position;
/// - `attitude.png`: φ, θ, ψ against their commands φ_d, θ_d, ψ_d;
/// - `inputs.png`: U1, u2, u3, u4;
/// - `switching_gains.png`: k1 of the φ, θ, ψ sliding-mode controllers;
/// - `mass.png`: plant mass, only when it varies within some run.
///
/// Empty runs, single records and non-finite values are drawn as far as they
/// can be (non-finite points are skipped); they are not errors.
pub fn plot_run(dir: &Path, title: &str, runs: &[Series]) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(|error| ReportError::Io {
        path: dir.to_path_buf(),
        error,
    })?;
    let heading = |what: &str| {
        if title.is_empty() {
            what.to_owned()
        } else {
            format!("{title}: {what}")
        }
    };
    let mut written = Vec::new();
    let mut figure =
        |name: &str, size, draw: &dyn Fn(&DrawingArea<BitMapBackend<'_>, Shift>) -> Drawn| {
            let path = dir.join(name);
            render(&path, size, |root| draw(root))?;
            written.push(path);
            Ok::<(), ReportError>(())
        };

    figure("trajectory_top.png", TOP_VIEW, &|root| {
        draw_top_view(root, &heading("trajectory, top view"), runs)
    })?;
    figure("trajectory_3d.png", VIEW_3D, &|root| {
        draw_3d(root, &heading("trajectory"), runs)
    })?;
    figure("position_errors.png", STACKED_3, &|root| {
        let panels: Vec<Panel> = ["x", "y", "z"]
            .iter()
            .enumerate()
            .map(|(j, name)| Panel {
                y_desc: format!("e_{name} (m)"),
                lines: per_run(runs, move |r| r.reference[j] - r.state[j]),
            })
            .collect();
        draw_panels(
            root,
            &heading("position errors (reference − position)"),
            &run_keys(runs, None),
            &panels,
        )
    })?;
    figure("attitude.png", STACKED_3, &|root| {
        draw_panels(
            root,
            &heading("attitude"),
            &run_keys(runs, Some("commands φ_d, θ_d, ψ_d (darker)")),
            &attitude_panels(runs),
        )
    })?;
    figure("inputs.png", STACKED_4, &|root| {
        let panels: Vec<Panel> = [("U1", "N"), ("u2", "N·m"), ("u3", "N·m"), ("u4", "N·m")]
            .iter()
            .enumerate()
            .map(|(k, (name, unit))| Panel {
                y_desc: format!("{name} ({unit})"),
                lines: per_run(runs, move |r| r.inputs[k]),
            })
            .collect();
        draw_panels(
            root,
            &heading("control inputs"),
            &run_keys(runs, None),
            &panels,
        )
    })?;
    figure("switching_gains.png", STACKED_3, &|root| {
        let panels: Vec<Panel> = ["φ", "θ", "ψ"]
            .iter()
            .enumerate()
            .map(|(i, name)| Panel {
                y_desc: format!("k1_{name} (rad/s²)"),
                lines: per_run(runs, move |r| r.k1[i]),
            })
            .collect();
        draw_panels(
            root,
            &heading("switching gains"),
            &run_keys(runs, None),
            &panels,
        )
    })?;
    if mass_varies(runs) {
        figure("mass.png", SINGLE, &|root| {
            let panel = Panel {
                y_desc: "m (kg)".to_owned(),
                lines: per_run(runs, |r| r.mass),
            };
            draw_panels(
                root,
                &heading("plant mass"),
                &run_keys(runs, None),
                &[panel],
            )
        })?;
    }
    Ok(written)
}
