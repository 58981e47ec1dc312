use std::collections::BTreeSet;
use std::time::Instant;

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::report::{ReportError, Series};
use crate::sim::sink::StepRecord;

use super::legend::*;
use super::reduce::*;
use super::run::*;
use super::stroke::*;
use super::style::*;
use super::tuning::*;
use super::*;

const DT: f64 = 1e-3;
const OMEGA: f64 = 2.0 * std::f64::consts::PI / 20.0;

/// A plausible closed-loop trace: the figure-eight reference of docs/model.md §3, a
/// position that lags it by `lag` seconds with a small wobble, attitude
/// following its commands, chattering inputs and an adaptive switching gain.
/// `payload` makes the mass scenario's ramp (+30 % from 10 s to 25 s).
fn figure_eight(steps: usize, lag: f64, wobble: f64, payload: bool) -> Vec<StepRecord> {
    let reference = |t: f64| {
        [
            2.0 * (OMEGA * t).sin(),
            (2.0 * OMEGA * t).sin(),
            1.0 + 0.5 * (OMEGA * t).sin(),
        ]
    };
    (0..steps)
        .map(|k| {
            let t = k as f64 * DT;
            let r = reference(t);
            let lagged = reference(t - lag);
            let mut state = [0.0; 12];
            for j in 0..3 {
                state[j] = lagged[j] + wobble * (1.3 * t + j as f64).sin();
            }
            let cmd = [
                0.05 * (OMEGA * t).cos(),
                -0.08 * (2.0 * OMEGA * t).sin(),
                0.3 * (OMEGA * t).sin(),
            ];
            for i in 0..3 {
                state[3 + i] = cmd[i] + 0.3 * wobble * (7.0 * t + i as f64).sin();
            }
            let delta: f64 = if payload {
                match t {
                    t if t < 10.0 => 0.0,
                    t if t < 11.0 => 0.3 * (t - 10.0),
                    t if t < 25.0 => 0.3,
                    t if t < 35.0 => 0.3 * (35.0 - t) / 10.0,
                    _ => 0.0,
                }
            } else {
                0.0
            };
            let mass = 1.0 * (1.0 + delta);
            // Worse tracking chatters harder.
            let chatter = (wobble / 0.03) * if (t * 97.0).sin() > 0.0 { 1.0 } else { -1.0 };
            StepRecord {
                t,
                state,
                rotors: [400.0; 4],
                reference: r,
                attitude_cmd: cmd,
                attitude_raw: [cmd[0], cmd[1]],
                virtual_accel: [0.0; 3],
                inputs: [
                    mass * 9.81 + 0.2 * (OMEGA * t).sin(),
                    1e-3 * chatter + 5e-4 * (OMEGA * t).cos(),
                    -8e-4 * chatter,
                    2e-4 * (OMEGA * t).sin(),
                ],
                s: [0.0; 3],
                k1: [
                    0.5 * (1.0 - (-t / 5.0).exp()),
                    0.8 * (1.0 - (-t / 8.0).exp()),
                    0.1 * t / 40.0,
                ],
                zeta: [0.0; 3],
                mass,
            }
        })
        .collect()
}

/// The three controllers of a `compare` run, 40 s at 1 kHz each.
fn three_runs(payload: bool) -> [Vec<StepRecord>; 3] {
    [
        figure_eight(40_000, 0.30, 0.03, payload),
        figure_eight(40_000, 0.15, 0.015, payload),
        figure_eight(40_000, 0.05, 0.005, payload),
    ]
}

fn series<'a>(runs: &'a [Vec<StepRecord>; 3]) -> [Series<'a>; 3] {
    [
        Series {
            label: "smc",
            records: &runs[0],
        },
        Series {
            label: "asmc",
            records: &runs[1],
        },
        Series {
            label: "iasmc",
            records: &runs[2],
        },
    ]
}

/// What a test needs of a PNG file: its size and how much compressed image
/// data it holds.
#[derive(Debug)]
struct PngInfo {
    width: u32,
    height: u32,
    idat_bytes: usize,
}

/// Walks the chunks of a PNG file, checking the signature, the chunk
/// framing and that it ends with IEND.
fn png_info(path: &Path) -> PngInfo {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    assert!(bytes.len() > 8, "{} is empty", path.display());
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} has no PNG signature",
        path.display()
    );
    let mut at = 8;
    let (mut width, mut height, mut idat_bytes, mut ended) = (0, 0, 0, false);
    while at + 12 <= bytes.len() {
        let len = u32::from_be_bytes(bytes[at..at + 4].try_into().expect("4 bytes")) as usize;
        let kind = &bytes[at + 4..at + 8];
        let data = &bytes[at + 8..at + 8 + len];
        match kind {
            b"IHDR" => {
                width = u32::from_be_bytes(data[0..4].try_into().expect("4 bytes"));
                height = u32::from_be_bytes(data[4..8].try_into().expect("4 bytes"));
            }
            b"IDAT" => idat_bytes += len,
            b"IEND" => ended = true,
            _ => {}
        }
        at += 12 + len;
    }
    assert!(ended, "{} has no IEND chunk", path.display());
    assert_eq!(at, bytes.len(), "{} has trailing bytes", path.display());
    PngInfo {
        width,
        height,
        idat_bytes,
    }
}

/// Compressed size of an all-white image of `size`: what an empty figure
/// would weigh.
fn blank_idat(dir: &Path, size: (u32, u32)) -> usize {
    let path = dir.join(format!("blank_{}x{}.png", size.0, size.1));
    render(&path, size, |_| Ok(())).expect("blank image");
    png_info(&path).idat_bytes
}

fn names(paths: &[PathBuf]) -> BTreeSet<String> {
    paths
        .iter()
        .map(|p| {
            p.file_name()
                .expect("file name")
                .to_string_lossy()
                .into_owned()
        })
        .collect()
}

const RUN_FIGURES: [&str; 6] = [
    "trajectory_top.png",
    "trajectory_3d.png",
    "position_errors.png",
    "attitude.png",
    "inputs.png",
    "switching_gains.png",
];

#[test]
fn plot_run_writes_the_six_figures_without_mass_when_mass_is_constant() {
    let dir = tempfile::tempdir().expect("tempdir");
    let runs = three_runs(false);
    let written = plot_run(dir.path(), "nominal", &series(&runs)).expect("plot_run");
    let expected: BTreeSet<String> = RUN_FIGURES.iter().map(|s| s.to_string()).collect();
    assert_eq!(names(&written), expected);
    for path in &written {
        assert_eq!(path.parent(), Some(dir.path()));
        let info = png_info(path);
        assert!(info.width >= 800 && info.height >= 500, "{info:?}");
        let blank = blank_idat(dir.path(), (info.width, info.height));
        // Axes, text and three lines compress far worse than white space.
        assert!(
            info.idat_bytes > 3 * blank,
            "{} looks blank: {} IDAT bytes, blank {blank}",
            path.display(),
            info.idat_bytes
        );
    }
    assert!(!dir.path().join("mass.png").exists());
}

#[test]
fn plot_run_adds_mass_when_mass_varies_and_creates_the_directory() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("nested/report");
    let runs = three_runs(true);
    let written = plot_run(&out, "mass", &series(&runs)).expect("plot_run");
    let mut expected: BTreeSet<String> = RUN_FIGURES.iter().map(|s| s.to_string()).collect();
    expected.insert("mass.png".to_owned());
    assert_eq!(names(&written), expected);
    let info = png_info(&out.join("mass.png"));
    assert!(info.idat_bytes > 3 * blank_idat(dir.path(), (info.width, info.height)));
}

#[test]
fn mass_varies_only_when_it_changes_within_a_run() {
    let constant = figure_eight(100, 0.1, 0.0, false);
    let mut heavier = constant.clone();
    for r in &mut heavier {
        r.mass = 1.3;
    }
    // Two runs of different but constant masses: nothing varies in time.
    let runs = [
        Series {
            label: "a",
            records: &constant,
        },
        Series {
            label: "b",
            records: &heavier,
        },
    ];
    assert!(!mass_varies(&runs));
    heavier[50].mass = 1.31;
    let runs = [
        Series {
            label: "a",
            records: &constant,
        },
        Series {
            label: "b",
            records: &heavier,
        },
    ];
    assert!(mass_varies(&runs));
    let mut nan = constant.clone();
    nan[3].mass = f64::NAN;
    assert!(!mass_varies(&[Series {
        label: "nan",
        records: &nan
    }]));
}

/// Counts pixels of exactly `c` in an RGB buffer.
fn count(buffer: &[u8], c: RGBColor) -> usize {
    buffer
        .chunks_exact(3)
        .filter(|p| p[0] == c.0 && p[1] == c.1 && p[2] == c.2)
        .count()
}

fn draw_to_buffer(
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Drawn,
) -> Vec<u8> {
    ensure_font().expect("font");
    let mut buffer = vec![255u8; 3 * size.0 as usize * size.1 as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
        root.fill(&WHITE).expect("fill");
        draw(&root).expect("draw");
        root.present().expect("present");
    }
    buffer
}

#[test]
fn every_series_and_the_reference_are_drawn_in_their_colours() {
    let runs = three_runs(false);
    let top = draw_to_buffer(TOP_VIEW, |root| draw_top_view(root, "top", &series(&runs)));
    for i in 0..3 {
        assert!(
            count(&top, colour(i)) > 1000,
            "series {i} missing from the top view"
        );
    }
    assert!(count(&top, BLACK) > 1000, "reference and text missing");
    // A colour no series uses is absent: the counts above are not luck.
    assert_eq!(count(&top, colour(4)), 0);

    let panels = draw_to_buffer(STACKED_3, |root| {
        let runs = series(&runs);
        draw_panels(
            root,
            "attitude",
            &run_keys(&runs, Some("commands")),
            &attitude_panels(&runs),
        )
    });
    for i in 0..3 {
        assert!(
            count(&panels, colour(i)) > 1000,
            "series {i} missing from attitude"
        );
    }
    let view = draw_to_buffer(VIEW_3D, |root| draw_3d(root, "3d", &series(&runs)));
    for i in 0..3 {
        assert!(
            count(&view, colour(i)) > 500,
            "series {i} missing from the 3-D view"
        );
    }
}

#[test]
fn chattering_lines_stay_inside_their_panels() {
    // A wide line that doubles back on itself at every sample makes
    // plotters' outliner shoot spikes out of the panel. Series colours may
    // only be inside the plotting areas: not in the y-label column on the
    // left (90 px plus the 12 px margin), nor in the x-label band at the
    // bottom of each of the four panels (45 px above a 12 px margin).
    let runs = three_runs(false);
    let inputs = |root: &DrawingArea<BitMapBackend<'_>, Shift>| {
        let runs = series(&runs);
        let panels: Vec<Panel> = (0..4)
            .map(|k| Panel {
                y_desc: format!("u{k}"),
                lines: per_run(&runs, move |r| r.inputs[k]),
            })
            .collect();
        draw_panels(root, "", &[], &panels)
    };
    let buffer = draw_to_buffer(STACKED_4, inputs);
    let width = STACKED_4.0 as usize;
    let cell = STACKED_4.1 as usize / 4;
    let outside = |i: usize| {
        let (x, y) = (i % width, i / width);
        x < 100 || (cell - 50..cell - 14).contains(&(y % cell))
    };
    let stray = |c: RGBColor| {
        buffer
            .chunks_exact(3)
            .enumerate()
            .filter(|&(i, p)| outside(i) && p[0] == c.0 && p[1] == c.1 && p[2] == c.2)
            .count()
    };
    // The runs' inputs coincide, so the last one drawn covers the others.
    assert!(count(&buffer, colour(2)) > 1000, "inputs not drawn");
    for i in 0..3 {
        assert_eq!(stray(colour(i)), 0, "series {i} drawn outside its panel");
    }
}

#[test]
fn a_path_over_itself_is_drawn_without_holes() {
    // A circle flown twice, exactly over itself: the second lap must not
    // cancel the first (plotters fills a wide line's outline even–odd).
    let circle = |laps: f64| -> Vec<StepRecord> {
        let n = (1000.0 * laps) as usize;
        (0..n)
            .map(|k| {
                let a = 2.0 * std::f64::consts::PI * k as f64 / 1000.0;
                let mut r = StepRecord {
                    t: k as f64 * DT,
                    reference: [f64::NAN; 3],
                    ..Default::default()
                };
                r.state[0] = a.cos();
                r.state[1] = a.sin();
                r
            })
            .collect()
    };
    let (once, twice) = (circle(1.0), circle(2.0));
    let draw = |records: &[StepRecord]| {
        let buffer = draw_to_buffer(TOP_VIEW, |root| {
            draw_top_view(
                root,
                "",
                &[Series {
                    label: "a",
                    records,
                }],
            )
        });
        count(&buffer, colour(0))
    };
    let (once, twice) = (draw(&once), draw(&twice));
    assert!(once > 2000, "{once}");
    // The legend sample is the same in both; lines may differ by rounding.
    assert!(
        twice as f64 >= 0.98 * once as f64,
        "one lap {once} px, two laps {twice} px"
    );
}

#[test]
fn dashes_alternate_at_their_pixel_lengths() {
    ensure_font().expect("font");
    let mut buffer = vec![255u8; 3 * 400 * 300];
    let root = BitMapBackend::with_buffer(&mut buffer, (400, 300)).into_drawing_area();
    // A chart whose plotting area is the whole image: one unit per pixel.
    let chart = ChartBuilder::on(&root)
        .build_cartesian_2d(0.0..400.0, 0.0..300.0)
        .expect("chart");
    let spec = chart.as_coord_spec();
    // Pixels per unit along x and y (the area is not exactly 400 × 300).
    let (o, ex, ey) = (
        spec.translate(&(0.0, 10.0)),
        spec.translate(&(50.0, 10.0)),
        spec.translate(&(50.0, 60.0)),
    );
    let (sx, sy) = (f64::from(ex.0 - o.0) / 50.0, f64::from(ex.1 - ey.1) / 50.0);
    let pixels = |a: (f64, f64), b: (f64, f64)| ((b.0 - a.0) * sx).hypot((b.1 - a.1) * sy);
    let path = distinct_pixels(spec, &[(0.0, 10.0), (50.0, 10.0), (50.0, 60.0)]);
    let pieces: Vec<Vec<(f64, f64)>> = dashes(spec, &path)
        .into_iter()
        .map(|d| d.into_iter().map(|(p, _)| p).collect())
        .collect();
    let lengths: Vec<f64> = pieces
        .iter()
        .map(|p| p.windows(2).map(|w| pixels(w[0], w[1])).sum())
        .collect();
    let total = pixels((0.0, 10.0), (50.0, 10.0)) + pixels((50.0, 10.0), (50.0, 60.0));
    let expected = (total / (DASH + GAP)).ceil() as usize;
    assert!(
        pieces.len() == expected || pieces.len() + 1 == expected,
        "{lengths:?}"
    );
    // Every dash but the last is DASH pixels long, including the one that
    // turns the corner (the pattern runs on across vertices).
    let corner = pieces
        .iter()
        .position(|p| p.len() == 3)
        .expect("a dash turns the corner");
    for l in &lengths[..pieces.len() - 1] {
        assert!((l - DASH).abs() < 1e-9, "{lengths:?}");
    }
    assert_eq!(pieces[corner][1], (50.0, 10.0));
    // Each dash starts GAP pixels after the previous one ended (on a straight stretch).
    let gap = pixels(pieces[0][1], pieces[1][0]);
    assert!((gap - GAP).abs() < 1e-9, "{gap}");
    // Points on one pixel are dropped.
    let path = distinct_pixels(
        spec,
        &[
            (20.3, 20.3),
            (20.3 + 1e-6, 20.3),
            (20.3, 20.3 + 2e-6),
            (25.0, 20.0),
        ],
    );
    assert_eq!(path.len(), 2);
}

#[test]
fn text_is_rendered_with_the_embedded_font() {
    // The same empty chart with and without a title: the title must change
    // pixels, which it cannot without a usable font.
    let with = draw_to_buffer(SINGLE, |root| {
        titled(root, "A title in DejaVu Sans: φ θ ψ N·m")?;
        Ok(())
    });
    let dark = with
        .chunks_exact(3)
        .filter(|p| p[0] < 128 && p[1] < 128 && p[2] < 128)
        .count();
    assert!(dark > 200, "only {dark} dark pixels: title not drawn");
}

/// Series that a diverged or truncated run can produce.
fn degenerate_cases() -> Vec<(&'static str, Vec<StepRecord>)> {
    let good = figure_eight(5000, 0.1, 0.01, false);
    let mut with_nan = good.clone();
    for r in &mut with_nan[1000..1200] {
        r.state[0] = f64::NAN;
        r.inputs[0] = f64::INFINITY;
        r.k1[1] = f64::NEG_INFINITY;
    }
    with_nan[4999].state = [f64::NAN; 12];
    let mut all_nan = good[..50].to_vec();
    for r in &mut all_nan {
        let nan = f64::NAN;
        r.state = [nan; 12];
        r.reference = [nan; 3];
        r.attitude_cmd = [nan; 3];
        r.inputs = [nan; 4];
        r.k1 = [nan; 3];
        r.mass = nan;
        r.t = nan;
    }
    let constant: Vec<StepRecord> = (0..200)
        .map(|k| StepRecord {
            t: k as f64 * DT,
            mass: 1.0,
            reference: [0.0, 0.0, 1.0],
            state: [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..Default::default()
        })
        .collect();
    let mut huge = good[..300].to_vec();
    for (k, r) in huge.iter_mut().enumerate() {
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        r.state[0] = sign * f64::MAX;
        r.inputs = [1e300 * sign, -1e308, 1e-300, 5e-324];
        r.mass = if k == 7 { f64::MAX } else { 1.0 };
    }
    let mut alternating = good[..4001].to_vec();
    for r in alternating.iter_mut().step_by(2) {
        r.state = [f64::NAN; 12];
        r.inputs[1] = f64::NAN;
    }
    vec![
        ("empty", Vec::new()),
        ("single", good[..1].to_vec()),
        ("two", good[..2].to_vec()),
        ("nan gaps", with_nan),
        ("all nan", all_nan),
        ("constant", constant),
        ("huge", huge),
        ("alternating nan", alternating),
    ]
}

#[test]
fn degenerate_runs_are_drawn_without_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cases = degenerate_cases();
    // No run at all.
    let written = plot_run(&dir.path().join("none"), "", &[]).expect("no series");
    assert_eq!(written.len(), 6);
    for (name, records) in &cases {
        let out = dir.path().join(name.replace(' ', "_"));
        let runs = [Series {
            label: name,
            records,
        }];
        let written = plot_run(&out, name, &runs).unwrap_or_else(|e| panic!("case {name:?}: {e}"));
        assert!(written.len() >= 6, "case {name:?}");
        for path in &written {
            png_info(path);
        }
    }
    // All of them together, against a healthy run.
    let good = figure_eight(2000, 0.1, 0.01, false);
    let mut runs = vec![Series {
        label: "good",
        records: &good,
    }];
    runs.extend(cases.iter().map(|(name, records)| Series {
        label: name,
        records,
    }));
    let written = plot_run(&dir.path().join("all"), "all", &runs).expect("all cases");
    assert_eq!(written.len(), 7, "the huge mass makes mass.png");
}

#[test]
fn time_series_are_reduced_but_keep_their_extremes() {
    let mut records = figure_eight(40_000, 0.1, 0.01, false);
    records[12_345].inputs[1] = 7.0; // a one-step spike
    records[23_456].inputs[1] = -9.0;
    let segments = time_segments(&records, |r| r.inputs[1]);
    assert_eq!(segments.len(), 1);
    let points = &segments[0];
    assert!(points.len() <= MAX_POINTS_PER_LINE, "{}", points.len());
    assert!(points.len() >= MAX_POINTS_PER_LINE / 2);
    assert!(
        points
            .iter()
            .any(|p| p.1 == 7.0 && p.0 == records[12_345].t)
    );
    assert!(points.iter().any(|p| p.1 == -9.0));
    assert!(points.windows(2).all(|w| w[0].0 < w[1].0), "time order");

    // Short traces are kept whole, and a gap splits them exactly.
    let mut short = figure_eight(100, 0.1, 0.01, false);
    short[40].k1[0] = f64::NAN;
    let segments = time_segments(&short, |r| r.k1[0]);
    assert_eq!(
        segments.iter().map(Vec::len).collect::<Vec<_>>(),
        vec![40, 59]
    );
    assert!(time_segments(&[], |r| r.t).is_empty());
}

#[test]
fn paths_are_reduced_and_end_where_the_run_ends() {
    let records = figure_eight(40_001, 0.1, 0.01, false);
    let segments = path_segments(&records, |r| finite2(r.state[0], r.state[1]));
    assert_eq!(segments.len(), 1);
    let path = &segments[0];
    assert!(path.len() <= MAX_POINTS_PER_LINE + 1, "{}", path.len());
    let last = records.last().expect("records");
    assert_eq!(path.last(), Some(&(last.state[0], last.state[1])));
    assert_eq!(
        path.first(),
        Some(&(records[0].state[0], records[0].state[1]))
    );

    let mut short = figure_eight(10, 0.1, 0.01, false);
    short[4].state[1] = f64::INFINITY;
    let segments = path_segments(&short, |r| finite2(r.state[0], r.state[1]));
    assert_eq!(
        segments.iter().map(Vec::len).collect::<Vec<_>>(),
        vec![4, 5]
    );
}

#[test]
fn tick_labels_are_short_and_never_negative_zero() {
    let f = tick_labels(-0.33, 0.33);
    assert_eq!(f(&-1e-17), "0.00");
    assert_eq!(f(&0.3), "0.30");
    let f = tick_labels(-0.0002, 0.0002);
    assert_eq!(f(&0.00015), "0.00015");
    let f = tick_labels(9.3, 10.3);
    assert_eq!(f(&9.5), "9.5");
    let f = tick_labels(-1e300, 1e300);
    assert_eq!(f(&5e299), "5e299");
    let f = tick_labels(1.0 - 1e-7, 1.0 + 1e-7);
    assert_eq!(f(&1.0), "1e0");
    assert_eq!(f(&(1.0 + 4e-8)), "1.00000004e0");
    let f = tick_labels(0.0, 0.0);
    assert_eq!(f(&0.0), "0e0");
}

#[test]
fn axis_ranges_are_never_empty() {
    assert_eq!(axis_range([]), (-1.0, 1.0));
    assert_eq!(axis_range([f64::NAN, f64::INFINITY]), (-1.0, 1.0));
    let (lo, hi) = axis_range([9.81; 10]);
    assert!(lo < 9.81 && hi > 9.81 && hi - lo < 1.0, "{lo} {hi}");
    let (lo, hi) = axis_range([0.0, 0.0]);
    assert!(lo < 0.0 && hi > 0.0);
    let (lo, hi) = axis_range([-f64::MAX, f64::MAX]);
    assert!(lo.is_finite() && hi.is_finite() && lo < hi && (hi - lo).is_finite());
    let (lo, hi) = axis_range([1.0, 3.0, f64::NAN]);
    assert!((lo - 0.9).abs() < 1e-12 && (hi - 3.1).abs() < 1e-12);
}

#[test]
fn convergence_handles_divergence_costs_and_degenerate_inputs() {
    let dir = tempfile::tempdir().expect("tempdir");
    // A tuning run: early divergences at 1e6·(2 − t_f/T), then improving costs.
    let costs: Vec<f64> = (0..300)
        .map(|i| match i % 7 {
            0 => 1e6 * (2.0 - (i as f64 / 300.0)),
            3 => f64::NAN,
            _ => 0.05 + 1.0 / (1.0 + i as f64),
        })
        .collect();
    let cases: Vec<(&str, Vec<f64>)> = vec![
        ("tuning", costs),
        ("empty", vec![]),
        ("single", vec![0.3]),
        ("flat", vec![2.0; 20]),
        ("with zero", vec![1.0, 0.0, 0.5, 1e6]),
        ("negative", vec![-1.0, -2.0, -0.5]),
        ("non finite", vec![f64::NAN, f64::INFINITY]),
        ("extreme", vec![5e-324, 1e-310, f64::MAX, 1.0]),
        ("extreme linear", vec![-f64::MAX, f64::MAX, 0.0]),
        ("denormal", vec![5e-324, 5e-324]),
    ];
    for (name, costs) in &cases {
        let path = dir.path().join(format!("{}.png", name.replace(' ', "_")));
        plot_convergence(&path, name, costs).unwrap_or_else(|e| panic!("case {name:?}: {e}"));
        png_info(&path);
    }
    let info = png_info(&dir.path().join("tuning.png"));
    assert!(info.idat_bytes > 3 * blank_idat(dir.path(), (info.width, info.height)));
}

#[test]
fn failures_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    // A file where the output directory should be.
    let file = dir.path().join("taken");
    std::fs::write(&file, b"not a directory").expect("write");
    let records = figure_eight(10, 0.1, 0.0, false);
    let err = plot_run(
        &file,
        "x",
        &[Series {
            label: "a",
            records: &records,
        }],
    )
    .expect_err("cannot create the directory");
    assert!(matches!(err, ReportError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("taken"), "{err}");

    let missing = dir.path().join("no/such/dir/convergence.png");
    let err = plot_convergence(&missing, "x", &[1.0, 0.5]).expect_err("no directory");
    assert!(err.to_string().contains("convergence.png"), "{err}");
    assert!(!missing.exists());

    // The format comes from the extension: an unknown one is a clean error.
    let odd = dir.path().join("convergence.unknown");
    let err = plot_convergence(&odd, "x", &[1.0]).expect_err("unknown format");
    assert!(matches!(err, ReportError::Plot { .. }), "{err:?}");
    assert!(err.to_string().contains("convergence.unknown"), "{err}");
}

/// Renders the figures of a three-controller comparison and of a tuning run
/// into `$REPORT_PREVIEW_DIR` (default: a `quadtune-report-preview`
/// directory under the system temporary directory) for a person to look at,
/// and prints how long that took.
#[test]
#[ignore = "writes preview figures outside a temporary directory"]
fn preview() {
    let dir = std::env::var_os("REPORT_PREVIEW_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("quadtune-report-preview"));
    let runs = three_runs(true);
    let start = Instant::now();
    let written = plot_run(&dir, "mass scenario", &series(&runs)).expect("plot_run");
    let figures = start.elapsed();
    let costs: Vec<f64> = (0..500)
        .map(|i| {
            if i % 11 == 0 {
                1e6 * (1.0 + (i as f64 / 500.0))
            } else {
                0.02 + 2.0 / (1.0 + 0.1 * i as f64) * (1.0 + 0.5 * (i as f64).sin().abs())
            }
        })
        .collect();
    let start = Instant::now();
    plot_convergence(&dir.join("convergence.png"), "tuning: iasmc", &costs).expect("convergence");
    let convergence = start.elapsed();
    let csv_path = dir.join("trace.csv");
    let start = Instant::now();
    crate::report::write_trace_csv(&csv_path, &runs[2]).expect("csv");
    let csv = start.elapsed();
    println!(
        "{} figures for 3 × 40 000 records in {figures:?}; convergence in {convergence:?}; \
         40 000-row csv in {csv:?}; in {}",
        written.len(),
        dir.display()
    );
}
