//! Reducing and cleaning data: finite points, clamped to what plotters can
//! place, at most [`MAX_POINTS_PER_LINE`] of them per line, and axis ranges.

use super::MAX_POINTS_PER_LINE;
use crate::report::Series;
use crate::sim::sink::StepRecord;

/// Finite points of one line, in order, split where a point was not finite
/// (a line must not be drawn across a gap) and reduced to at most
/// [`MAX_POINTS_PER_LINE`] points.
pub(super) type Segments<P> = Vec<Vec<P>>;

/// `(t, f(record))` for a time series. Records are grouped in buckets of
/// consecutive steps, and each bucket contributes its minimum and its maximum
/// (in time order), so the drawn envelope is exactly that of the full data.
/// A bucket with a non-finite value ends the current segment after that
/// bucket's points: with buckets of one step (short traces) gaps are exact,
/// otherwise exact to within one bucket.
pub(super) fn time_segments(
    records: &[StepRecord],
    f: impl Fn(&StepRecord) -> f64,
) -> Segments<(f64, f64)> {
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
pub(super) fn path_segments<P: Copy>(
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
pub(super) fn finite3(a: f64, b: f64, c: f64) -> Option<(f64, f64, f64)> {
    (a.is_finite() && b.is_finite() && c.is_finite()).then(|| (clamp(a), clamp(b), clamp(c)))
}

/// The point if both its coordinates are finite, clamped to ±[`LIMIT`].
pub(super) fn finite2(a: f64, b: f64) -> Option<(f64, f64)> {
    (a.is_finite() && b.is_finite()).then(|| (clamp(a), clamp(b)))
}

/// Largest magnitude drawn. Points are clamped to it, and axis ranges built
/// from them, so that a span `hi − lo` stays finite and every point maps
/// inside the pixel range: plotters adds a point's pixel offset in `i32`,
/// which overflows for a point far outside its axis (a diverged run's 1e308).
pub(super) const LIMIT: f64 = 1e300;

pub(super) fn clamp(v: f64) -> f64 {
    v.clamp(-LIMIT, LIMIT)
}

/// An axis range covering every finite value, with a 5 % margin.
///
/// Values are clamped to ±[`LIMIT`] first so the span itself stays finite,
/// and a flat range (a constant signal, or no data at all) is widened to a
/// small nonzero span: plotters needs `lo < hi` to place ticks.
pub(super) fn axis_range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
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
pub(super) fn longest<'a>(runs: &[Series<'a>]) -> Option<&'a [StepRecord]> {
    runs.iter()
        .map(|s| s.records)
        .max_by_key(|r| r.len())
        .filter(|r| !r.is_empty())
}

/// Most decades a logarithmic cost axis spans (costs of good runs are about
/// 1e-3, of diverged runs about 1e6).
pub(super) const LOG_DECADES: i32 = 60;

/// The range of the finite values, or `None` when there are none.
pub(super) fn data_range(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// A log axis range around positive values: half a decade of margin, a
/// decade when flat, within `[1/LIMIT, LIMIT]`.
pub(super) fn log_range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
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
