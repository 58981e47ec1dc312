//! PNG figures of closed-loop runs and of tuning convergence.
//!
//! Every figure is first drawn into an in-memory RGB buffer and only written
//! to disk once drawing has succeeded: plotters' file backend saves whatever
//! it holds when dropped, so drawing straight into it would leave a half-drawn
//! PNG behind after an error.

//! Split by concept: `reduce` (data to drawable, finite points), `style`
//! (colours, strokes, tick labels), `stroke` (lines that plotters can draw
//! wide and dashed without artefacts), `legend`, then the figures: `run`
//! (the figures of closed-loop runs) and `tuning` (convergence, fronts,
//! hypervolume). This file holds the frame every figure is drawn in.

mod legend;
mod reduce;
mod run;
mod stroke;
mod style;
mod tuning;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use super::ReportError;

pub use run::plot_run;
pub use tuning::{plot_convergence, plot_fronts, plot_hypervolume};

/// Most points drawn for one line of a figure. A 40 s run at 1 kHz has
/// 40 000 steps, ten times more than a 1200-pixel-wide panel can show;
/// drawing them all only costs time. Time series are reduced by keeping the
/// minimum and the maximum of each bucket, so spikes and chattering envelopes
/// survive the reduction.
pub const MAX_POINTS_PER_LINE: usize = 4000;

/// The embedded font: plotters is built without system-font support, so
/// without this no text could be drawn at all.
const FONT: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");
/// The family plotters asks for when a style names no other.
const FONT_FAMILY: &str = "sans-serif";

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

#[cfg(test)]
mod tests;
