//! The front of a trade-off run: its points, the knee, the pick rules, and
//! `pareto.json` as the run directory holds it.
//!
//! **The knee rule.** Each objective is mapped onto `[0, 1]` over the
//! front, logarithmically (fronts of tracking against chattering span
//! decades, and are read on log-log axes) when every value is positive,
//! linearly otherwise; the knee is the point nearest (Euclidean) to the
//! ideal corner `(0, …, 0)`, the earliest evaluation on a tie. It is the
//! balanced point: no objective can improve much without another worsening
//! as much, in relative terms.

use serde::{Deserialize, Serialize};

use super::objective::{Metric, ScenarioOutcome};
use crate::control::Gains;

/// One point of a front.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoPoint {
    /// Its evaluation's index in `history.csv`.
    pub evaluation: usize,
    pub gains: Gains,
    /// Each objective's value, in the objective's order.
    pub objectives: Vec<f64>,
    /// Each flight's metrics.
    pub scenarios: Vec<ScenarioOutcome>,
}

/// `pareto.json`: a run's front.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pareto {
    /// The objective's name, controller and the objectives' metrics.
    pub objective: String,
    pub controller: String,
    pub metrics: Vec<Metric>,
    /// The hypervolume's reference point, and where each coordinate came
    /// from (`objective` or `start`).
    pub reference: Vec<f64>,
    pub reference_source: Vec<String>,
    /// The start gains' objectives.
    pub start: Vec<f64>,
    /// The front's hypervolume against `reference`.
    pub hypervolume: f64,
    /// Position of the knee in `points`.
    pub knee: usize,
    /// Non-dominated points, by increasing first objective.
    pub points: Vec<ParetoPoint>,
}

/// Position of the knee among `points` (objective vectors), by the rule of
/// the module's documentation. `None` for an empty front.
pub fn knee(points: &[&[f64]]) -> Option<usize> {
    let first = points.first()?;
    let m = first.len();
    let scaled: Vec<Vec<f64>> = (0..m)
        .map(|k| {
            let log = points.iter().all(|p| p[k] > 0.0);
            let v: Vec<f64> = points
                .iter()
                .map(|p| if log { p[k].log10() } else { p[k] })
                .collect();
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            v.iter()
                .map(|x| if hi > lo { (x - lo) / (hi - lo) } else { 0.0 })
                .collect()
        })
        .collect();
    let distance = |i: usize| (0..m).map(|k| scaled[k][i].powi(2)).sum::<f64>();
    (0..points.len()).min_by(|&a, &b| distance(a).total_cmp(&distance(b)).then(a.cmp(&b)))
}

/// A rule that picks one point of a front.
#[derive(Debug, Clone, PartialEq)]
pub enum Pick {
    /// The knee (see the module's documentation).
    Knee,
    /// The point at this position of `pareto.json`'s `points`.
    Index(usize),
    /// The least value of a metric among the points that satisfy every
    /// `METRIC<=VALUE` condition.
    Min {
        metric: Metric,
        conditions: Vec<(Metric, f64)>,
    },
}

/// A pick rule that cannot be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct PickError {
    /// What the user wrote that is wrong: `--where "tv_att<=10"`, `--index`.
    pub field: String,
    pub message: String,
}

fn perr(field: impl Into<String>, message: impl Into<String>) -> PickError {
    PickError {
        field: field.into(),
        message: message.into(),
    }
}

/// Parses a `--where` condition, `METRIC<=VALUE`.
pub fn parse_condition(text: &str) -> Result<(Metric, f64), PickError> {
    let field = format!("--where \"{text}\"");
    let (m, v) = text
        .split_once("<=")
        .ok_or_else(|| perr(&field, "must read METRIC<=VALUE, e.g. tv_att<=500"))?;
    let metric: Metric = m.trim().parse().map_err(|e: String| perr(&field, e))?;
    let value: f64 = v
        .trim()
        .parse()
        .ok()
        .filter(|v: &f64| v.is_finite())
        .ok_or_else(|| perr(&field, format!("'{}' is not a finite number", v.trim())))?;
    Ok((metric, value))
}

impl Pick {
    /// Parses the compact form used by `export --pick` and the HTTP
    /// `pick=` parameter: `knee`, `index:N`, `min:METRIC`, with conditions
    /// given separately.
    pub fn parse(text: &str, conditions: &[String]) -> Result<Self, PickError> {
        let field = format!("pick \"{text}\"");
        let conds = conditions
            .iter()
            .map(|c| parse_condition(c))
            .collect::<Result<Vec<_>, _>>()?;
        let rule = if text == "knee" {
            Pick::Knee
        } else if let Some(n) = text.strip_prefix("index:") {
            Pick::Index(
                n.parse()
                    .map_err(|_| perr(&field, format!("'{n}' is not a position (0, 1, 2, …)")))?,
            )
        } else if let Some(m) = text.strip_prefix("min:") {
            Pick::Min {
                metric: m.parse().map_err(|e: String| perr(&field, e))?,
                conditions: conds.clone(),
            }
        } else {
            return Err(perr(&field, "must be knee, index:N or min:METRIC"));
        };
        if !conds.is_empty() && !matches!(rule, Pick::Min { .. }) {
            return Err(perr("where", "conditions apply only to min:METRIC"));
        }
        Ok(rule)
    }

    /// The rule as text, for provenance.
    pub fn describe(&self) -> String {
        match self {
            Pick::Knee => "knee".into(),
            Pick::Index(i) => format!("index {i}"),
            Pick::Min { metric, conditions } => {
                let mut s = format!("min {metric}");
                for (m, v) in conditions {
                    s.push_str(&format!(" where {m}<={v:e}"));
                }
                s
            }
        }
    }
}

impl Pareto {
    /// Is this front whole? `pareto.json` is read back from a run directory,
    /// so it is data: a knee past the points, a vector of the wrong length
    /// or gains outside their domains would otherwise be indexed or
    /// exported as they are. The error names the field.
    pub fn check(&self) -> Result<(), String> {
        let m = self.metrics.len();
        if m == 0 {
            return Err("metrics: is empty".into());
        }
        for (field, v) in [("reference", &self.reference), ("start", &self.start)] {
            if v.len() != m {
                return Err(format!("{field}: has {} values, the metrics {m}", v.len()));
            }
        }
        if !self.points.is_empty() && self.knee >= self.points.len() {
            return Err(format!(
                "knee: is {}, but there are {} points",
                self.knee,
                self.points.len()
            ));
        }
        for (i, p) in self.points.iter().enumerate() {
            if p.objectives.len() != m {
                return Err(format!(
                    "points[{i}].objectives: has {} values, the metrics {m}",
                    p.objectives.len()
                ));
            }
            p.gains
                .validate()
                .map_err(|e| format!("points[{i}].gains.{e}"))?;
        }
        Ok(())
    }

    /// The value of `metric` at point `i`: its objective when it is one,
    /// else the weighted mean of the flights' values.
    pub fn value(&self, i: usize, metric: Metric) -> f64 {
        let p = &self.points[i];
        if let Some(k) = self.metrics.iter().position(|m| *m == metric) {
            return p.objectives[k];
        }
        let total: f64 = p.scenarios.iter().map(|s| s.weight).sum();
        p.scenarios
            .iter()
            .map(|s| s.weight * metric.of(&s.result.metrics))
            .sum::<f64>()
            / total
    }

    /// The position of the point `rule` picks.
    ///
    /// # Errors
    ///
    /// An index past the front, or conditions that no point satisfies
    /// (naming the condition that rules out the last candidates).
    pub fn pick(&self, rule: &Pick) -> Result<usize, PickError> {
        if self.points.is_empty() {
            return Err(perr(
                "front",
                "is empty: no evaluation of the run was feasible",
            ));
        }
        match rule {
            Pick::Knee => Ok(self.knee),
            Pick::Index(i) if *i < self.points.len() => Ok(*i),
            Pick::Index(i) => Err(perr(
                "index",
                format!(
                    "is {i}, but the front has {} points (0 to {})",
                    self.points.len(),
                    self.points.len() - 1
                ),
            )),
            Pick::Min { metric, conditions } => {
                let mut candidates: Vec<usize> = (0..self.points.len()).collect();
                for (m, v) in conditions {
                    let before = candidates.len();
                    candidates.retain(|&i| self.value(i, *m) <= *v);
                    if candidates.is_empty() {
                        let best = (0..self.points.len())
                            .map(|i| self.value(i, *m))
                            .fold(f64::INFINITY, f64::min);
                        return Err(perr(
                            format!("--where \"{m}<={v}\""),
                            format!(
                                "no point of the front satisfies it (of {before} candidates; \
                                 the least {m} on the front is {best:e})"
                            ),
                        ));
                    }
                }
                Ok(candidates
                    .into_iter()
                    .min_by(|&a, &b| {
                        self.value(a, *metric)
                            .total_cmp(&self.value(b, *metric))
                            .then(a.cmp(&b))
                    })
                    .expect("candidates is not empty"))
            }
        }
    }

    /// One line naming the point and its objectives, for provenance.
    pub fn point_line(&self, i: usize, rule: &Pick) -> String {
        let p = &self.points[i];
        let values: Vec<String> = self
            .metrics
            .iter()
            .zip(&p.objectives)
            .map(|(m, v)| format!("{m}={v:e}"))
            .collect();
        format!(
            "{} of {} front points (point {i}, evaluation {}): {}",
            rule.describe(),
            self.points.len(),
            p.evaluation,
            values.join(", ")
        )
    }

    /// The metrics' names.
    pub fn metric_names(&self) -> Vec<&'static str> {
        self.metrics.iter().map(|m| m.name()).collect()
    }
}

/// How fronts compare: each one's hypervolume against a common reference
/// point, and which share of each front the others dominate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    pub metrics: Vec<Metric>,
    /// The component-wise largest of the runs' reference points.
    pub reference: Vec<f64>,
    pub fronts: Vec<FrontComparison>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrontComparison {
    pub label: String,
    pub controller: String,
    pub points: usize,
    pub hypervolume: f64,
    /// `dominated_by[j]`: the share of this front's points that some point
    /// of front `j` dominates (0 for itself).
    pub dominated_by: Vec<f64>,
}

/// Why fronts cannot be compared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{label}: {message}")]
pub struct CompareError {
    pub label: String,
    pub message: String,
}

/// Compares `fronts` (with their labels): they must share their metrics.
pub fn compare(fronts: &[(String, Pareto)]) -> Result<Comparison, CompareError> {
    use crate::optim::pareto::front::{dominates, hypervolume};
    let Some((_, first)) = fronts.first() else {
        return Err(CompareError {
            label: "fronts".into(),
            message: "no run given".into(),
        });
    };
    for (label, f) in fronts {
        if f.metrics != first.metrics {
            return Err(CompareError {
                label: label.clone(),
                message: format!(
                    "its objectives are {:?}, the first run's are {:?}: fronts of different objectives do not compare",
                    f.metric_names(),
                    first.metric_names()
                ),
            });
        }
    }
    let m = first.metrics.len();
    let reference: Vec<f64> = (0..m)
        .map(|k| {
            fronts
                .iter()
                .map(|(_, f)| f.reference[k])
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let rows = fronts
        .iter()
        .enumerate()
        .map(|(i, (label, f))| {
            let points: Vec<&[f64]> = f.points.iter().map(|p| p.objectives.as_slice()).collect();
            let dominated_by = fronts
                .iter()
                .enumerate()
                .map(|(j, (_, g))| {
                    if i == j || points.is_empty() {
                        return 0.0;
                    }
                    let beaten = points
                        .iter()
                        .filter(|p| g.points.iter().any(|q| dominates(&q.objectives, p)))
                        .count();
                    beaten as f64 / points.len() as f64
                })
                .collect();
            FrontComparison {
                label: label.clone(),
                controller: f.controller.clone(),
                points: points.len(),
                hypervolume: hypervolume(&points, &reference),
                dominated_by,
            }
        })
        .collect();
    Ok(Comparison {
        metrics: first.metrics.clone(),
        reference,
        fronts: rows,
    })
}

impl Comparison {
    /// The comparison as a Markdown table.
    pub fn markdown(&self) -> String {
        let mut out = String::from("| run | controller | points | hypervolume |");
        for f in &self.fronts {
            out.push_str(&format!(" dominated by {} |", f.label));
        }
        out.push_str("\n|---|---|---:|---:|");
        out.push_str(&"---:|".repeat(self.fronts.len()));
        out.push('\n');
        for f in &self.fronts {
            out.push_str(&format!(
                "| {} | {} | {} | {:.4e} |",
                f.label, f.controller, f.points, f.hypervolume
            ));
            for (j, d) in f.dominated_by.iter().enumerate() {
                if self.fronts[j].label == f.label {
                    out.push_str(" — |");
                } else {
                    out.push_str(&format!(" {:.0} % |", 100.0 * d));
                }
            }
            out.push('\n');
        }
        let names: Vec<&str> = self.metrics.iter().map(|m| m.name()).collect();
        out.push_str(&format!(
            "\nhypervolume of ({}) against the common reference point {:?}\n",
            names.join(", "),
            self.reference
        ));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_knee_is_the_balanced_point() {
        // On log axes (1,1000) (10,100) (100,10) (1000,1) are evenly spread;
        // (20, 20) is nearest the ideal corner.
        let p: [&[f64]; 5] = [
            &[1.0, 1000.0],
            &[10.0, 100.0],
            &[20.0, 20.0],
            &[100.0, 10.0],
            &[1000.0, 1.0],
        ];
        assert_eq!(knee(&p), Some(2));
        // Symmetric tie: the earliest.
        let q: [&[f64]; 3] = [&[1.0, 100.0], &[10.0, 10.0], &[100.0, 1.0]];
        assert_eq!(knee(&q), Some(1));
        assert_eq!(knee(&q[..2]), Some(0));
        assert_eq!(knee(&[]), None);
    }

    #[test]
    fn conditions_parse_and_name_themselves() {
        assert_eq!(
            parse_condition("tv_att<=500").unwrap(),
            (Metric::TvAtt, 500.0)
        );
        assert_eq!(
            parse_condition(" ise_pos <= 1e-2").unwrap(),
            (Metric::IsePos, 0.01)
        );
        let e = parse_condition("tv_att<500").unwrap_err();
        assert_eq!(e.field, "--where \"tv_att<500\"");
        let e = parse_condition("bogus<=1").unwrap_err();
        assert!(e.message.contains("ise_pos"), "{e}");
        assert!(parse_condition("tv_att<=nan").is_err());
        assert_eq!(Pick::parse("knee", &[]).unwrap(), Pick::Knee);
        assert_eq!(Pick::parse("index:3", &[]).unwrap(), Pick::Index(3));
        assert!(Pick::parse("index:3", &["tv_att<=1".into()]).is_err());
        assert!(Pick::parse("best", &[]).is_err());
    }
}
