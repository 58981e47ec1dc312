//! Legends: a chart's own (upper right) and the figure-wide key strip above
//! stacked panels.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::style::{colour, darker, stroke};
use super::{DrawError, Drawn, FONT_FAMILY};
use crate::report::Series;

pub(super) fn draw_legend<'a, DB, CT>(chart: &mut ChartContext<'a, DB, CT>) -> Drawn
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
pub(super) struct Key {
    pub(super) label: String,
    pub(super) colour: RGBColor,
    pub(super) dashed: bool,
}

/// Key entries of a stacked figure: one per run, and how commands are drawn
/// when there are any. A figure-wide legend, above the panels, keeps the
/// panels' data uncovered.
pub(super) fn run_keys(runs: &[Series], command: Option<&str>) -> Vec<Key> {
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

pub(super) const KEY_ROW: u32 = 30;
pub(super) const KEY_SAMPLE: i32 = 30;

/// Lays the keys out in centred rows across `width` pixels; returns each
/// key's position and the height used.
pub(super) fn key_layout(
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
pub(super) fn keyed<'a>(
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
