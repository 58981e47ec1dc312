//! Drawing lines: dashes cut at exact lengths and wide strokes cut into
//! pieces, around plotters' polygon outliner.

use plotters::prelude::*;

use super::Drawn;
use super::reduce::Segments;
use super::style::stroke;

/// One legend entry and what it draws.
pub(super) struct Line<P> {
    pub(super) label: String,
    pub(super) colour: RGBColor,
    pub(super) dashed: bool,
    pub(super) segments: Segments<P>,
}

impl<P> Line<P> {
    pub(super) fn points(&self) -> impl Iterator<Item = &P> {
        self.segments.iter().flatten()
    }
}

/// Points that can be interpolated, for cutting dashes at exact lengths.
/// Both chart kinds used here map data to pixels affinely, so interpolating
/// in data space is interpolating on the screen.
pub(super) trait Lerp: Copy {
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
pub(super) type Pixel = (i32, i32);

/// Dash and gap lengths of dashed lines, pixels.
pub(super) const DASH: f64 = 9.0;
pub(super) const GAP: f64 = 6.0;

/// `points` with their pixels, without those that land on the same pixel as
/// the point before: they add nothing to the picture (a reduced trace still
/// has several points per pixel column) and have no direction, which the
/// dash and turn computations below need.
pub(super) fn distinct_pixels<P: Copy, CT: CoordTranslate<From = P>>(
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
pub(super) fn dashes<P: Lerp, CT: CoordTranslate<From = P>>(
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
pub(super) const PIECE_VERTICES: usize = 24;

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
pub(super) fn stroke_pieces<P: Copy>(path: &[(P, Pixel)]) -> Vec<Vec<P>> {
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
pub(super) fn draw_line<'a, DB, CT, P>(
    chart: &mut ChartContext<'a, DB, CT>,
    line: &Line<P>,
) -> Drawn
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
