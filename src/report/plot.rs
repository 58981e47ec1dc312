//! PNG figures of closed-loop runs and of tuning convergence.
//!
//! Every figure is first drawn into an in-memory RGB buffer and only written
//! to disk once drawing has succeeded: plotters' file backend saves whatever
//! it holds when dropped, so drawing straight into it would leave a half-drawn
//! PNG behind after an error.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use super::{Front, ReportError, Series};
use crate::sim::sink::StepRecord;

/// Most points drawn for one line of a figure. A 40 s run at 1 kHz has
/// 40 000 steps, ten times more than a 1200-pixel-wide panel can show;
/// drawing them all only costs time. Time series are reduced by keeping the
/// minimum and the maximum of each bucket, so spikes and chattering envelopes
/// survive the reduction.
pub const MAX_POINTS_PER_LINE: usize = 4000;

/// The embedded font: plotters is built without system-font support, so
/// without this no text could be drawn at all.
const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
/// The family plotters asks for when a style names no other.
const FONT_FAMILY: &str = "sans-serif";

/// Series colours (Tableau 10): distinguishable, and none of them black,
/// which is kept for references.
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

/// Most decades a logarithmic cost axis spans (costs of good runs are about
/// 1e-3, of diverged runs about 1e6).
const LOG_DECADES: i32 = 60;

const STACKED_3: (u32, u32) = (1200, 1000);
const STACKED_4: (u32, u32) = (1200, 1250);
const SINGLE: (u32, u32) = (1200, 550);
const TOP_VIEW: (u32, u32) = (1100, 850);
const VIEW_3D: (u32, u32) = (1100, 900);

/// Registers [`FONT`] with plotters once per process.
fn ensure_font() -> Result<(), String> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok =
        *REGISTERED.get_or_init(|| register_font(FONT_FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err("the embedded font assets/DejaVuSans.ttf could not be loaded".to_owned())
    }
}

/// A drawing failure, as text: plotters' errors are generic over the
/// backend, and all a caller can do with one is show it.
#[derive(Debug)]
struct DrawError(String);

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for DrawError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        DrawError(e.to_string())
    }
}

type Drawn = Result<(), DrawError>;

/// Draws one figure with `draw` and saves it to `path` (format from the
/// extension, PNG for every file this module names).
///
/// A panic inside plotters (its layout arithmetic on extreme inputs is not
/// guaranteed panic-free) is turned into an error naming the file, so one bad
/// figure does not abort a report whose other files are fine.
fn render<F>(path: &Path, size: (u32, u32), draw: F) -> Result<(), ReportError>
where
    F: FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Drawn,
{
    let fail = |message: String| ReportError::Plot {
        path: path.to_path_buf(),
        message,
    };
    ensure_font().map_err(fail)?;
    let mut buffer = vec![255u8; 3 * size.0 as usize * size.1 as usize];
    let drawn = catch_unwind(AssertUnwindSafe(|| -> Drawn {
        let root = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
        Ok(())
    }));
    match drawn {
        Ok(Ok(())) => {}
        Ok(Err(DrawError(message))) => return Err(fail(message)),
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_owned());
            return Err(fail(format!("plotting library panicked: {what}")));
        }
    }
    let mut file = BitMapBackend::new(path, size);
    file.blit_bitmap((0, 0), size, &buffer)
        .and_then(|()| file.present())
        .map_err(|e| fail(e.to_string()))
}

/// The figure area below `title` (the whole area when there is none).
fn titled<'a>(
    root: &DrawingArea<BitMapBackend<'a>, Shift>,
    title: &str,
) -> Result<DrawingArea<BitMapBackend<'a>, Shift>, DrawError> {
    if title.is_empty() {
        Ok(root.clone())
    } else {
        Ok(root.titled(title, (FONT_FAMILY, 28))?)
    }
}

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn stroke(colour: RGBColor) -> ShapeStyle {
    colour.stroke_width(2)
}

// ---------------------------------------------------------------------------
// Reducing and cleaning data

/// Finite points of one line, in order, split where a point was not finite
/// (a line must not be drawn across a gap) and reduced to at most
/// [`MAX_POINTS_PER_LINE`] points.
type Segments<P> = Vec<Vec<P>>;

/// `(t, f(record))` for a time series. Records are grouped in buckets of
/// consecutive steps, and each bucket contributes its minimum and its maximum
/// (in time order), so the drawn envelope is exactly that of the full data.
/// A bucket with a non-finite value ends the current segment after that
/// bucket's points: with buckets of one step (short traces) gaps are exact,
/// otherwise exact to within one bucket.
fn time_segments(records: &[StepRecord], f: impl Fn(&StepRecord) -> f64) -> Segments<(f64, f64)> {
    let buckets = (MAX_POINTS_PER_LINE / 2).max(1);
    let size = records.len().div_ceil(buckets).max(1);
    let mut segments = Vec::new();
    let mut current = Vec::new();
    for chunk in records.chunks(size) {
        let mut lo: Option<(usize, (f64, f64))> = None;
        let mut hi: Option<(usize, (f64, f64))> = None;
        let mut gap = false;
        for (i, r) in chunk.iter().enumerate() {
            let Some(p) = finite2(r.t, f(r)) else {
                gap = true;
                continue;
            };
            if lo.is_none_or(|(_, q)| p.1 < q.1) {
                lo = Some((i, p));
            }
            if hi.is_none_or(|(_, q)| p.1 > q.1) {
                hi = Some((i, p));
            }
        }
        if let (Some((i, p)), Some((j, q))) = (lo, hi) {
            match i.cmp(&j) {
                std::cmp::Ordering::Equal => current.push(p),
                std::cmp::Ordering::Less => current.extend([p, q]),
                std::cmp::Ordering::Greater => current.extend([q, p]),
            }
        }
        if gap && !current.is_empty() {
            segments.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        segments.push(current);
    }
    segments
}

/// A path through space (`f` gives `None` for a non-finite point), reduced by
/// keeping every n-th step; the last finite step is always kept, so the path
/// ends where the run ended. Gaps are handled as in [`time_segments`].
fn path_segments<P: Copy>(
    records: &[StepRecord],
    f: impl Fn(&StepRecord) -> Option<P>,
) -> Segments<P> {
    let size = records
        .len()
        .div_ceil(MAX_POINTS_PER_LINE.max(2) - 1)
        .max(1);
    let mut segments = Vec::new();
    let mut current = Vec::new();
    let mut last_kept = None;
    let mut gap_at_end = false;
    for (c, chunk) in records.chunks(size).enumerate() {
        let mut gap = false;
        let mut kept = false;
        for (i, r) in chunk.iter().enumerate() {
            match f(r) {
                Some(p) if !kept => {
                    current.push(p);
                    kept = true;
                    last_kept = Some(c * size + i);
                }
                Some(_) => {}
                None => gap = true,
            }
        }
        if gap && !current.is_empty() {
            segments.push(std::mem::take(&mut current));
        }
        gap_at_end = gap;
    }
    // The end of the run, unless it is already there or is not finite.
    let end = records.len().wrapping_sub(1);
    if let Some(p) = records.last().and_then(&f)
        && last_kept != Some(end)
    {
        if gap_at_end {
            segments.push(std::mem::take(&mut current));
        }
        current.push(p);
    }
    if !current.is_empty() {
        segments.push(current);
    }
    segments.retain(|s| !s.is_empty());
    segments
}

/// The point if all its coordinates are finite, clamped to ±[`LIMIT`].
fn finite3(a: f64, b: f64, c: f64) -> Option<(f64, f64, f64)> {
    (a.is_finite() && b.is_finite() && c.is_finite()).then(|| (clamp(a), clamp(b), clamp(c)))
}

/// The point if both its coordinates are finite, clamped to ±[`LIMIT`].
fn finite2(a: f64, b: f64) -> Option<(f64, f64)> {
    (a.is_finite() && b.is_finite()).then(|| (clamp(a), clamp(b)))
}

/// Largest magnitude drawn. Points are clamped to it, and axis ranges built
/// from them, so that a span `hi − lo` stays finite and every point maps
/// inside the pixel range: plotters adds a point's pixel offset in `i32`,
/// which overflows for a point far outside its axis (a diverged run's 1e308).
const LIMIT: f64 = 1e300;

fn clamp(v: f64) -> f64 {
    v.clamp(-LIMIT, LIMIT)
}

/// An axis range covering every finite value, with a 5 % margin.
///
/// Values are clamped to ±[`LIMIT`] first so the span itself stays finite,
/// and a flat range (a constant signal, or no data at all) is widened to a
/// small nonzero span: plotters needs `lo < hi` to place ticks.
fn axis_range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        if v.is_finite() {
            let v = clamp(v);
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if lo > hi {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let scale = lo.abs().max(hi.abs());
    if span <= 1e-9 * scale || span < 1e-12 {
        let mid = 0.5 * (lo + hi);
        let half = (0.05 * mid.abs()).max(1e-3);
        return (mid - half, mid + half);
    }
    (lo - 0.05 * span, hi + 0.05 * span)
}

/// The record set whose reference is drawn: the longest run, since a run
/// that diverged stops early while the reference is common to all.
fn longest<'a>(runs: &[Series<'a>]) -> Option<&'a [StepRecord]> {
    runs.iter()
        .map(|s| s.records)
        .max_by_key(|r| r.len())
        .filter(|r| !r.is_empty())
}

// ---------------------------------------------------------------------------
// Drawing lines

/// One legend entry and what it draws.
struct Line<P> {
    label: String,
    colour: RGBColor,
    dashed: bool,
    segments: Segments<P>,
}

impl<P> Line<P> {
    fn points(&self) -> impl Iterator<Item = &P> {
        self.segments.iter().flatten()
    }
}

/// Points that can be interpolated, for cutting dashes at exact lengths.
/// Both chart kinds used here map data to pixels affinely, so interpolating
/// in data space is interpolating on the screen.
trait Lerp: Copy {
    fn lerp(self, to: Self, t: f64) -> Self;
}

impl Lerp for (f64, f64) {
    fn lerp(self, to: Self, t: f64) -> Self {
        (self.0 + t * (to.0 - self.0), self.1 + t * (to.1 - self.1))
    }
}

impl Lerp for (f64, f64, f64) {
    fn lerp(self, to: Self, t: f64) -> Self {
        (
            self.0 + t * (to.0 - self.0),
            self.1 + t * (to.1 - self.1),
            self.2 + t * (to.2 - self.2),
        )
    }
}

/// A backend (pixel) coordinate, as plotters' `CoordTranslate` gives it.
type Pixel = (i32, i32);

/// Dash and gap lengths of dashed lines, pixels.
const DASH: f64 = 9.0;
const GAP: f64 = 6.0;

/// `points` with their pixels, without those that land on the same pixel as
/// the point before: they add nothing to the picture (a reduced trace still
/// has several points per pixel column) and have no direction, which the
/// dash and turn computations below need.
fn distinct_pixels<P: Copy, CT: CoordTranslate<From = P>>(
    spec: &CT,
    points: &[P],
) -> Vec<(P, Pixel)> {
    let mut out: Vec<(P, Pixel)> = Vec::with_capacity(points.len());
    for &p in points {
        let px = spec.translate(&p);
        if out.last().is_none_or(|&(_, last)| last != px) {
            out.push((p, px));
        }
    }
    out
}

/// Cuts a path (in distinct pixels) into dashes of [`DASH`] pixels
/// separated by gaps of [`GAP`] pixels, continuing the pattern across
/// vertices. Plotters' own dashed series hands its dashes to the same
/// polygon outliner without removing repeated pixels, hence this.
fn dashes<P: Lerp, CT: CoordTranslate<From = P>>(
    spec: &CT,
    path: &[(P, Pixel)],
) -> Vec<Vec<(P, Pixel)>> {
    let mut pieces: Vec<Vec<P>> = Vec::new();
    let Some(&(first, _)) = path.first() else {
        return Vec::new();
    };
    let mut current = vec![first];
    let (mut on, mut left) = (true, DASH);
    for w in path.windows(2) {
        let ((a, pa), (b, pb)) = (w[0], w[1]);
        let len = f64::from(pb.0 - pa.0).hypot(f64::from(pb.1 - pa.1));
        let mut t = 0.0;
        while len * (1.0 - t) > left {
            t += left / len;
            let q = a.lerp(b, t);
            if on {
                current.push(q);
                pieces.push(std::mem::take(&mut current));
            } else {
                current.push(q);
            }
            on = !on;
            left = if on { DASH } else { GAP };
        }
        left -= len * (1.0 - t);
        if on {
            current.push(b);
        }
    }
    if on {
        pieces.push(current);
    }
    pieces
        .into_iter()
        .map(|piece| distinct_pixels(spec, &piece))
        .filter(|piece| piece.len() > 1)
        .collect()
}

/// Most vertices in one stroked piece; see [`stroke_pieces`].
const PIECE_VERTICES: usize = 24;

/// Splits a path (in distinct pixels) into pieces that plotters can stroke
/// wider than one pixel without artefacts: consecutive pieces share their
/// end vertex, so the line stays continuous.
///
/// Plotters outlines a wide line as a single polygon and fills it with the
/// even–odd rule, which causes two kinds of damage:
///
/// - The polygon's corners are the intersections of the offset edges. On
///   the inner side of a turn that point lies `w / (2 sin(θ/2))` from the
///   vertex, θ the angle between the edges: unbounded as the path doubles
///   back on itself, which a chattering input does at every sample. Spikes
///   then shoot out of the panel (plotters issues #347, #549). The path is
///   cut at every turn sharper than a right angle, beyond which the corner
///   stays within 0.71 w of the line.
/// - Where the outline overlaps itself (a second lap over the first, the
///   crossing of the figure-eight) the even–odd fill leaves holes. Short
///   pieces of a smooth path cannot overlap themselves.
fn stroke_pieces<P: Copy>(path: &[(P, Pixel)]) -> Vec<Vec<P>> {
    let mut pieces = Vec::new();
    let mut current: Vec<P> = path.iter().take(1).map(|&(p, _)| p).collect();
    for (i, &(p, px)) in path.iter().enumerate().skip(1) {
        current.push(p);
        if let Some(&(_, next)) = path.get(i + 1) {
            let prev = path[i - 1].1;
            let incoming = (i64::from(px.0 - prev.0), i64::from(px.1 - prev.1));
            let outgoing = (i64::from(next.0 - px.0), i64::from(next.1 - px.1));
            // The direction turns by more than 90° when the dot product is negative.
            let sharp = incoming.0 * outgoing.0 + incoming.1 * outgoing.1 < 0;
            if sharp || current.len() >= PIECE_VERTICES {
                pieces.push(std::mem::replace(&mut current, vec![p]));
            }
        }
    }
    if current.len() > 1 {
        pieces.push(current);
    }
    pieces
}

/// Draws a line on any chart (2-D or 3-D), labelled for the chart's own
/// legend. A segment that covers a single pixel (one record, or an isolated
/// finite value between gaps) is drawn as a dot: a path through one point
/// is invisible.
fn draw_line<'a, DB, CT, P>(chart: &mut ChartContext<'a, DB, CT>, line: &Line<P>) -> Drawn
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate<From = P>,
    P: Lerp + 'static,
{
    let style = stroke(line.colour);
    let mut pieces: Vec<Vec<P>> = Vec::new();
    let mut dots: Vec<P> = Vec::new();
    for segment in &line.segments {
        let path = distinct_pixels(chart.as_coord_spec(), segment);
        match path.len() {
            0 => {}
            1 => dots.push(path[0].0),
            _ if line.dashed => {
                for dash in dashes(chart.as_coord_spec(), &path) {
                    pieces.extend(stroke_pieces(&dash));
                }
            }
            _ => pieces.extend(stroke_pieces(&path)),
        }
    }
    let dot_style = line.colour.filled();
    let anno = chart.draw_series(dots.iter().map(|&p| Circle::new(p, 3, dot_style)))?;
    let legend = anno.label(line.label.clone());
    if line.dashed {
        legend.legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (9, 0)], style)
                + PathElement::new(vec![(15, 0), (24, 0)], style)
        });
    } else {
        legend.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    }
    chart.draw_series(
        pieces
            .into_iter()
            .map(|piece| PathElement::new(piece, style)),
    )?;
    Ok(())
}

fn draw_legend<'a, DB, CT>(chart: &mut ChartContext<'a, DB, CT>) -> Drawn
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .label_font((FONT_FAMILY, 18))
        .draw()?;
    Ok(())
}

/// An entry of a figure-wide legend.
struct Key {
    label: String,
    colour: RGBColor,
    dashed: bool,
}

/// Key entries of a stacked figure: one per run, and how commands are drawn
/// when there are any. A figure-wide legend, above the panels, keeps the
/// panels' data uncovered.
fn run_keys(runs: &[Series], command: Option<&str>) -> Vec<Key> {
    let mut keys: Vec<Key> = runs
        .iter()
        .enumerate()
        .map(|(i, s)| Key {
            label: s.label.to_owned(),
            colour: colour(i),
            dashed: false,
        })
        .collect();
    if let Some(command) = command {
        keys.push(Key {
            label: command.to_owned(),
            colour: darker(RGBColor(128, 128, 128)),
            dashed: true,
        });
    }
    keys
}

const KEY_ROW: u32 = 30;
const KEY_SAMPLE: i32 = 30;

/// Lays the keys out in centred rows across `width` pixels; returns each
/// key's position and the height used.
fn key_layout(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    keys: &[Key],
    width: u32,
) -> Result<(Vec<(i32, i32)>, u32), DrawError> {
    let style = TextStyle::from((FONT_FAMILY, 18).into_font());
    let mut widths = Vec::with_capacity(keys.len());
    for key in keys {
        let (w, _) = area.estimate_text_size(&key.label, &style)?;
        widths.push(KEY_SAMPLE + 8 + w as i32 + 28);
    }
    // Rows, greedily.
    let mut rows: Vec<Vec<usize>> = vec![Vec::new()];
    let mut used = 0;
    for (i, &w) in widths.iter().enumerate() {
        if used + w > width as i32 && !rows.last().is_none_or(Vec::is_empty) {
            rows.push(Vec::new());
            used = 0;
        }
        if let Some(row) = rows.last_mut() {
            row.push(i);
        }
        used += w;
    }
    let mut at = vec![(0, 0); keys.len()];
    for (r, row) in rows.iter().enumerate() {
        let total: i32 = row.iter().map(|&i| widths[i]).sum();
        let mut x = (width as i32 - total).max(0) / 2;
        for &i in row {
            at[i] = (x, r as i32 * KEY_ROW as i32 + KEY_ROW as i32 / 2);
            x += widths[i];
        }
    }
    let height = if keys.is_empty() {
        0
    } else {
        rows.len() as u32 * KEY_ROW + 6
    };
    Ok((at, height))
}

/// Draws the keys in a strip at the top of `area`; returns the rest.
fn keyed<'a>(
    area: DrawingArea<BitMapBackend<'a>, Shift>,
    keys: &[Key],
) -> Result<DrawingArea<BitMapBackend<'a>, Shift>, DrawError> {
    let (width, _) = area.dim_in_pixel();
    let (at, height) = key_layout(&area, keys, width)?;
    if height == 0 {
        return Ok(area);
    }
    let (strip, rest) = area.split_vertically(height);
    let text = TextStyle::from((FONT_FAMILY, 18).into_font())
        .color(&BLACK)
        .pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Left,
            plotters::style::text_anchor::VPos::Center,
        ));
    for (key, &(x, y)) in keys.iter().zip(&at) {
        let style = stroke(key.colour);
        if key.dashed {
            strip.draw(&PathElement::new(vec![(x, y), (x + 11, y)], style))?;
            strip.draw(&PathElement::new(
                vec![(x + 19, y), (x + KEY_SAMPLE, y)],
                style,
            ))?;
        } else {
            strip.draw(&PathElement::new(vec![(x, y), (x + KEY_SAMPLE, y)], style))?;
        }
        strip.draw(&Text::new(
            key.label.as_str(),
            (x + KEY_SAMPLE + 8, y),
            text.clone(),
        ))?;
    }
    Ok(rest)
}

// ---------------------------------------------------------------------------
// Figures of one or several runs

/// One panel of a stacked time-series figure.
struct Panel {
    y_desc: String,
    lines: Vec<Line<(f64, f64)>>,
}

/// Tick labels for a linear axis over `lo..hi`: as many decimals as ticks
/// about a tenth of the span apart need, and no "-0.0" for a tick that
/// floating-point noise put just below zero. Very large or very small
/// magnitudes (a diverging run) switch to scientific notation.
fn tick_labels(lo: f64, hi: f64) -> impl Fn(&f64) -> String {
    let step = (hi - lo).abs() / 10.0;
    let magnitude = lo.abs().max(hi.abs());
    let scientific = !(1e-4..1e6).contains(&magnitude) || step.is_nan() || step <= magnitude * 1e-6;
    // Digits after the point: of the number itself, or of its mantissa.
    let decimals = if scientific {
        (magnitude / step).log10().ceil()
    } else {
        -step.log10().floor()
    };
    let decimals = if decimals.is_finite() {
        decimals.clamp(0.0, 15.0) as usize
    } else {
        3
    };
    move |v: &f64| {
        let v = if v.abs() <= step * 1e-6 { 0.0 } else { *v };
        if scientific {
            let text = format!("{v:.decimals$e}");
            match text.split_once('e') {
                Some((mantissa, exponent)) if mantissa.contains('.') => {
                    format!(
                        "{}e{exponent}",
                        mantissa.trim_end_matches('0').trim_end_matches('.')
                    )
                }
                _ => text,
            }
        } else {
            format!("{v:.decimals$}")
        }
    }
}

/// The range of the finite values, or `None` when there are none.
fn data_range(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// Panels stacked vertically under a figure-wide legend, sharing the time
/// range of all runs (from the first to the last finite sample, no margin).
fn draw_panels(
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
fn per_run(runs: &[Series], f: impl Fn(&StepRecord) -> f64 + Copy) -> Vec<Line<(f64, f64)>> {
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

fn draw_top_view(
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
fn draw_3d(root: &DrawingArea<BitMapBackend<'_>, Shift>, title: &str, runs: &[Series]) -> Drawn {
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

/// A darker shade of a series colour, for what that run was commanded.
fn darker(c: RGBColor) -> RGBColor {
    RGBColor(c.0 / 2, c.1 / 2, c.2 / 2)
}

/// Attitude panels: each run's angle (solid) and the command its inner loop
/// tracked (dashed, a darker shade of the run's colour, drawn over all the
/// angles so that a close track does not hide it). Commands differ between
/// runs: φ_d and θ_d come from each run's own outer loop.
fn attitude_panels(runs: &[Series]) -> Vec<Panel> {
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
fn mass_varies(runs: &[Series]) -> bool {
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

// ---------------------------------------------------------------------------
// Tuning convergence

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
struct CostAxis<'f, Y> {
    range: Y,
    desc: &'f str,
    labels: &'f dyn Fn(&f64) -> String,
}

fn draw_convergence<Y>(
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

// ---------------------------------------------------------------------------
// Pareto fronts

/// A log axis range around positive values: half a decade of margin, a
/// decade when flat, within `[1/LIMIT, LIMIT]`.
fn log_range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for v in values {
        if v.is_finite() && v > 0.0 {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if hi <= 0.0 || !lo.is_finite() {
        return (0.1, 10.0);
    }
    let lo = lo.max(hi * 10f64.powi(-LOG_DECADES)).max(1.0 / LIMIT);
    let hi = hi.min(LIMIT);
    if hi > lo * 1.0001 {
        (lo / 10f64.sqrt(), hi * 10f64.sqrt())
    } else {
        (lo / 10.0, hi * 10.0)
    }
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

#[cfg(test)]
mod tests;
