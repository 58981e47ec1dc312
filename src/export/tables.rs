//! Tables for people (Markdown, laid out like the paper's Tables 4 and 6)
//! and for spreadsheets (CSV).

use std::fmt::Write;

use super::meta::{Entry, entries};
use super::{Provenance, banner, escape, number};
use crate::control::gains::Gains;
use crate::control::gains::PaperTable;

/// The paper-style comparison of `tuned` against `start`, the gains the
/// tuning started from (by default [`Gains::paper`]), in Markdown.
///
/// Table 4 (fuzzy PID kP, kI, kD, ku per axis x, y, z), Table 6 (IASMC ε,
/// φ_up, φ_down, α per axis φ, θ, ψ) and the remaining gains, one row per
/// gain and axis: start value, tuned value, and the relative change
/// `(tuned − start) / |start|`. The start column says "Start (paper)" when
/// the start is the paper's gains and "Start" otherwise: an objective may
/// start anywhere, and calling its start the baseline (or the paper's)
/// would misname it. Values are rounded to 6 significant digits for
/// reading; the other formats keep every digit.
pub fn comparison_table(tuned: &Gains, start: &Gains) -> String {
    let label = if *start == Gains::paper() {
        "Start (paper)"
    } else {
        "Start"
    };
    gain_tables(tuned, Some((start, label)))
}

/// The Markdown export: provenance as a list, then the gain tables — with
/// "Baseline" and change columns when `baseline` is given, values only
/// otherwise (which is what [`super::export`] writes).
pub fn markdown_report(gains: &Gains, provenance: &Provenance, baseline: Option<&Gains>) -> String {
    let mut out = format!("# quadtune gains\n\n{}\n\n## Provenance\n\n", banner());
    for (key, v) in provenance.lines() {
        writeln!(out, "- {key}: {}", escape::markdown(&v)).unwrap();
    }
    if let (Some(c), Some(b)) = (provenance.cost, provenance.baseline_cost)
        && c.is_finite()
        && b.is_finite()
    {
        writeln!(out, "- cost change from baseline: {}", change(c, b)).unwrap();
    }
    out.push_str("\n## Gains\n\n");
    out.push_str(&gain_tables(gains, baseline.map(|b| (b, "Baseline"))));
    out
}

/// The gain tables; with `base` (the gains compared against and the label
/// of their column), a column of those and one of the change.
fn gain_tables(tuned: &Gains, base: Option<(&Gains, &str)>) -> String {
    let tuned_entries = entries(tuned);
    let base_entries = base.map(|(b, _)| entries(b));
    let mut out = String::new();
    let tables = [
        (
            PaperTable::FuzzyPid,
            "Table 4: IT2 fuzzy PID position loop (per axis x, y, z)",
        ),
        (
            PaperTable::Iasmc,
            "Table 6: IASMC attitude loop (per axis φ, θ, ψ)",
        ),
        (PaperTable::Other, "Other gains"),
    ];
    for (table, title) in tables {
        let rows: Vec<usize> = (0..tuned_entries.len())
            .filter(|&i| tuned_entries[i].path.table == table)
            .collect();
        if rows.is_empty() {
            continue;
        }
        writeln!(out, "### {title}\n").unwrap();
        match base {
            Some((_, label)) => writeln!(
                out,
                "| Gain | Axis | {label} | Tuned | Change |\n|:--|:--|--:|--:|--:|"
            )
            .unwrap(),
            None => out.push_str("| Gain | Axis | Value |\n|:--|:--|--:|\n"),
        }
        for i in rows {
            let e = &tuned_entries[i];
            for (k, v) in e.values.iter().enumerate() {
                let gain = gain_label(e);
                let axis = axis_label(e, k);
                match &base_entries {
                    Some(base) => {
                        let b = base[i].values[k];
                        writeln!(
                            out,
                            "| {gain} | {axis} | {} | {} | {} |",
                            number::human(b),
                            number::human(*v),
                            change(*v, b)
                        )
                        .unwrap();
                    }
                    None => writeln!(out, "| {gain} | {axis} | {} |", number::human(*v)).unwrap(),
                }
            }
        }
        out.push('\n');
    }
    out.push_str("Values are rounded to 6 significant digits; the JSON, TOML, YAML, C, Rust, MATLAB and CSV exports keep every digit.");
    if let Some((_, label)) = base {
        write!(out, " Change is relative to the {label} column.").unwrap();
    }
    out.push('\n');
    out
}

fn gain_label(e: &Entry) -> String {
    format!("{} (`{}`)", e.path.symbol, e.path.dotted())
}

fn axis_label(e: &Entry, k: usize) -> &'static str {
    match e.axes.get(k) {
        None => "—",
        Some(&"phi") => "φ",
        Some(&"theta") => "θ",
        Some(&"psi") => "ψ",
        Some(a) => a,
    }
}

/// Relative change of `tuned` from `base`, as a signed percentage.
pub(crate) fn change(tuned: f64, base: f64) -> String {
    if tuned == base {
        return "0 %".to_string();
    }
    if base == 0.0 {
        return "n/a (from 0)".to_string();
    }
    let pct = (tuned - base) / base.abs() * 100.0;
    if pct.abs() < 0.01 {
        // Two decimals would print a real change as +0.00 %.
        format!("{pct:+.2e} %")
    } else {
        format!("{pct:+.2} %")
    }
}

/// The CSV export: see [`super::Format::Csv`].
///
/// CSV has no metadata slot, so the provenance goes in leading
/// `# key: value` lines; then the header `section,name,axis,value` and one
/// row per gain and axis (a scalar has an empty axis), values exact. Readers
/// skip the comments with e.g. pandas `read_csv(path, comment="#")`, R
/// `read.csv(path, comment.char = "#")`, MATLAB `readtable(path,
/// "CommentStyle", "#")`. Repeating the provenance in columns on every row
/// was the alternative; it would make the file four times wider for data
/// that does not vary by row.
pub(crate) fn csv(gains: &Gains, provenance: &Provenance) -> String {
    let mut out = format!("# {}\n", banner());
    for (key, v) in provenance.lines() {
        writeln!(out, "# {key}: {}", escape::comment(&v)).unwrap();
    }
    out.push_str("section,name,axis,value\n");
    for e in entries(gains) {
        for (k, v) in e.values.iter().enumerate() {
            let axis = e.axes.get(k).copied().unwrap_or("");
            writeln!(
                out,
                "{},{},{axis},{}",
                e.path.section,
                e.path.name,
                number::exact(*v)
            )
            .unwrap();
        }
    }
    out
}
