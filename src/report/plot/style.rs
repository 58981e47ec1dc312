//! Colours, strokes and tick labels shared by every figure.

use plotters::prelude::*;

/// Series colours (Tableau 10): distinguishable, and none of them black,
/// which is kept for references.
pub(super) const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

pub(super) fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

pub(super) fn stroke(colour: RGBColor) -> ShapeStyle {
    colour.stroke_width(2)
}

/// Tick labels for a linear axis over `lo..hi`: as many decimals as ticks
/// about a tenth of the span apart need, and no "-0.0" for a tick that
/// floating-point noise put just below zero. Very large or very small
/// magnitudes (a diverging run) switch to scientific notation.
pub(super) fn tick_labels(lo: f64, hi: f64) -> impl Fn(&f64) -> String {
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

/// A darker shade of a series colour, for what that run was commanded.
pub(super) fn darker(c: RGBColor) -> RGBColor {
    RGBColor(c.0 / 2, c.1 / 2, c.2 / 2)
}
