//! The gains as the exporters walk them.
//!
//! The schema (`control::gains::PATHS`) decides which gains exist and what
//! is said about each (symbol, description, paper table); every writer
//! walks it, so a gain added there appears in every format.

use crate::control::gains::{GainPath, Gains, PATHS};

/// One gain of the schema with its values in a given gain set.
pub(crate) struct Entry<'a> {
    pub path: GainPath,
    pub values: &'a [f64],
    /// Axis names, one per value; a scalar has none.
    pub axes: &'static [&'static str],
}

impl Entry<'_> {
    pub fn is_scalar(&self) -> bool {
        self.axes.is_empty()
    }

    /// `SECTION_NAME` in upper case, the stem of C and Rust identifiers.
    pub fn upper(&self) -> String {
        format!("{}_{}", self.path.section, self.path.name).to_uppercase()
    }
}

/// Every gain in schema order.
pub(crate) fn entries(gains: &Gains) -> Vec<Entry<'_>> {
    PATHS
        .iter()
        .map(|p| Entry {
            path: *p,
            values: gains.get(p.section, p.name).expect("schema path resolves"),
            axes: p.axes,
        })
        .collect()
}

/// Sections in schema order, each with its entries.
pub(crate) fn sections<'a>(entries: &'a [Entry<'a>]) -> Vec<(&'static str, Vec<&'a Entry<'a>>)> {
    let mut out: Vec<(&'static str, Vec<&Entry>)> = Vec::new();
    for e in entries {
        match out.iter_mut().find(|(s, _)| *s == e.path.section) {
            Some((_, list)) => list.push(e),
            None => out.push((e.path.section, vec![e])),
        }
    }
    out
}

/// The distinct axis sets used by vectors, in schema order, each with the
/// prefix of its index constants (`AXIS` or `FOU`).
pub(crate) fn axis_sets(entries: &[Entry]) -> Vec<(&'static str, &'static [&'static str])> {
    let mut out: Vec<(&'static str, &'static [&'static str])> = Vec::new();
    for e in entries.iter().filter(|e| !e.is_scalar()) {
        if !out.iter().any(|(_, a)| *a == e.axes) {
            let prefix = if e.axes == ["N", "Z", "P"] {
                "FOU"
            } else {
                "AXIS"
            };
            out.push((prefix, e.axes));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::gains::PaperTable;

    #[test]
    fn every_description_is_ascii() {
        for p in PATHS {
            assert!(
                p.description.is_ascii(),
                "C comments want ASCII: {}",
                p.description
            );
        }
    }

    #[test]
    fn paper_tables_hold_the_gains_the_paper_lists() {
        let in_table = |t| {
            PATHS
                .iter()
                .filter(|p| p.table == t)
                .map(|p| p.name)
                .collect::<Vec<_>>()
        };
        assert_eq!(in_table(PaperTable::FuzzyPid), ["kp", "ki", "kd", "ku"]);
        assert_eq!(
            in_table(PaperTable::Iasmc),
            ["eps", "phi_up", "phi_down", "alpha"]
        );
    }

    #[test]
    fn entries_cover_the_schema_with_axes() {
        let g = Gains::paper();
        let es = entries(&g);
        assert_eq!(es.len(), PATHS.len());
        assert!(
            es.iter()
                .all(|e| e.is_scalar() || e.axes.len() == e.values.len())
        );
        let names: Vec<_> = sections(&es).iter().map(|(s, _)| *s).collect();
        assert_eq!(names, ["fpid", "attitude", "filter"]);
        let sets: Vec<_> = axis_sets(&es).iter().map(|(p, a)| (*p, a[0])).collect();
        assert_eq!(sets, [("AXIS", "x"), ("FOU", "N"), ("AXIS", "phi")]);
    }
}
