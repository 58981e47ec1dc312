//! The run directory a tuning run leaves behind: everything needed to
//! reproduce it, to read it, and to use its gains.
//!
//! ```text
//! objective.json   the objective as resolved (defaults filled in)
//! history.csv      one row per evaluation: index, cost, its parts, the parameters
//! best.json        the tuned gains file (what `simulate --gains` reads), with provenance
//! summary.json     best and baseline cost, evaluations, optimiser, seed, why it stopped
//! result.json      the summary, the tuned table and each scenario's metrics before and after
//! report.md        the tuned table beside the paper's, metrics before and after
//! convergence.png  cost of every evaluation and best so far
//! plots/<scenario>/*.png  the paper's figures, start vs tuned
//! ```
//!
//! A trade-off run adds `pareto.json` (every point of the front: gains,
//! objectives, each flight's metrics; the reference point and where it came
//! from; the knee), `pareto.csv`, `pareto.png` (the front, log-log) and
//! `hypervolume.png`; its `history.csv` has the objectives and the
//! hypervolume after each evaluation, and `best.json` holds the knee.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::engine::TuneOutcome;
use super::objective::{Evaluation, Objective};
use super::pareto::Pareto;
use super::validation::Validation;
use crate::control::Gains;
use crate::export::{self, Format, Provenance};
use crate::metrics::PerAxis;
use crate::report::{self, Series};
use crate::sim::{Trace, simulate};

/// The file names a run directory may hold under `plots/`, and
/// `convergence`: the fixed set the service serves.
pub const PLOT_NAMES: [&str; 7] = [
    "trajectory_top",
    "trajectory_3d",
    "position_errors",
    "attitude",
    "inputs",
    "switching_gains",
    "mass",
];

/// `summary.json`, also what `quadtune tune --json` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub objective: String,
    pub controller: String,
    pub optimizer: String,
    pub seed: u64,
    pub budget: usize,
    pub evaluations: usize,
    pub best_cost: f64,
    pub baseline_cost: f64,
    /// `1 − best/baseline`.
    pub improvement: f64,
    pub stop: String,
    pub gains: Gains,
    pub run_dir: PathBuf,
    pub quadtune_version: String,
    /// Start and tuned gains on flights the optimiser never saw.
    pub validation: Validation,
    /// A trade-off run's front in brief; `best.json` is its knee.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub front: Option<FrontSummary>,
}

/// A trade-off run's front, in `summary.json` and `--json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrontSummary {
    pub metrics: Vec<String>,
    pub points: usize,
    pub hypervolume: f64,
    pub reference: Vec<f64>,
    pub reference_source: Vec<String>,
    /// The knee's objectives (empty for an empty front).
    pub knee: Vec<f64>,
    /// The start's objectives.
    pub start: Vec<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        /// In the message, so not also the `source()`: printing the error
        /// with its chain (`{:#}`) would repeat it.
        error: std::io::Error,
    },
    #[error(transparent)]
    Report(#[from] report::ReportError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError + '_ {
    move |error| RunDirError::Io {
        path: path.to_path_buf(),
        error,
    }
}

fn write(path: &Path, contents: &str) -> Result<(), RunDirError> {
    std::fs::write(path, contents).map_err(io(path))
}

/// Why a directory cannot hold a new run; the caller names the directory.
#[derive(Debug, thiserror::Error)]
pub enum UnusableRunDir {
    #[error("is a file, not a directory; give a new or empty directory")]
    NotADirectory,
    #[error(
        "is a directory that is not empty; a run never mixes its files with another's, \
         so give a new or empty directory"
    )]
    NotEmpty,
    #[error("cannot create it: {0}")]
    Create(std::io::Error),
    #[error("cannot write in it: {0}")]
    Unwritable(std::io::Error),
}

/// Makes `dir` ready to receive a run, before the run spends its budget: a
/// path that cannot hold the results must fail in a second, not after
/// hours of evaluations. Creates `dir` (and its parents) if missing; an
/// existing `dir` must be an empty directory, and a probe file proves it
/// writable.
pub fn prepare_run_dir(dir: &Path) -> Result<(), UnusableRunDir> {
    if dir.exists() && !dir.is_dir() {
        return Err(UnusableRunDir::NotADirectory);
    }
    std::fs::create_dir_all(dir).map_err(UnusableRunDir::Create)?;
    let mut entries = std::fs::read_dir(dir).map_err(UnusableRunDir::Unwritable)?;
    if entries.next().is_some() {
        return Err(UnusableRunDir::NotEmpty);
    }
    let probe = dir.join(".quadtune-write-probe");
    std::fs::File::create_new(&probe).map_err(UnusableRunDir::Unwritable)?;
    std::fs::remove_file(&probe).map_err(UnusableRunDir::Unwritable)
}

/// Provenance of the tuned gains, carried by every export.
pub fn provenance(objective: &Objective, outcome: &TuneOutcome) -> Provenance {
    Provenance {
        objective: objective.name().to_string(),
        controller: objective.file.controller.to_string(),
        optimizer: Some(outcome.options.optimizer.to_string()),
        seed: Some(outcome.options.seed),
        cost: Some(outcome.best_cost),
        baseline_cost: Some(outcome.baseline_cost),
        evaluations: Some(outcome.evaluations),
        quadtune_version: env!("CARGO_PKG_VERSION").to_string(),
        created: None,
        validation: Some(outcome.validation.line()),
        pick: outcome
            .pareto
            .as_ref()
            .filter(|p| !p.points.is_empty())
            .map(|p| p.point_line(p.knee, &super::pareto::Pick::Knee)),
    }
}

pub fn summary(objective: &Objective, outcome: &TuneOutcome, dir: &Path) -> Summary {
    Summary {
        objective: objective.name().to_string(),
        controller: objective.file.controller.to_string(),
        optimizer: outcome.options.optimizer.to_string(),
        seed: outcome.options.seed,
        budget: outcome.options.budget,
        evaluations: outcome.evaluations,
        best_cost: outcome.best_cost,
        baseline_cost: outcome.baseline_cost,
        improvement: 1.0 - outcome.best_cost / outcome.baseline_cost,
        stop: outcome.stop.to_string(),
        gains: outcome.best_gains,
        run_dir: dir.to_path_buf(),
        quadtune_version: env!("CARGO_PKG_VERSION").to_string(),
        validation: outcome.validation.clone(),
        front: outcome.pareto.as_ref().map(|p| FrontSummary {
            metrics: p.metric_names().iter().map(|m| m.to_string()).collect(),
            points: p.points.len(),
            hypervolume: p.hypervolume,
            reference: p.reference.clone(),
            reference_source: p.reference_source.clone(),
            knee: p
                .points
                .get(p.knee)
                .map(|k| k.objectives.clone())
                .unwrap_or_default(),
            start: p.start.clone(),
        }),
    }
}

/// Whether a run directory gets its PNG figures (`convergence.png` and
/// `plots/`). Drawing them costs about as much as a few dozen evaluations,
/// which batches of short runs and tests that read no figure do not want.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Plots {
    #[default]
    Write,
    Skip,
}

/// Writes the whole run directory (creating it), with its figures.
pub fn write_run_dir(
    dir: &Path,
    objective: &Objective,
    outcome: &TuneOutcome,
) -> Result<Summary, RunDirError> {
    write_run_dir_with(dir, objective, outcome, Plots::Write)
}

/// [`write_run_dir`], with or without the figures; every other file is the
/// same either way.
pub fn write_run_dir_with(
    dir: &Path,
    objective: &Objective,
    outcome: &TuneOutcome,
    plots: Plots,
) -> Result<Summary, RunDirError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    // The objective as run: with the optimiser, budget and seed actually
    // used, so that `tune DIR/objective.json` reproduces the run.
    let mut resolved = objective.resolved_json();
    resolved["optimizer"] = serde_json::json!({
        "name": outcome.options.optimizer,
        "budget": outcome.options.budget,
        "seed": outcome.options.seed,
    });
    let resolved = serde_json::to_string_pretty(&resolved).expect("json");
    write(&dir.join("objective.json"), &format!("{resolved}\n"))?;
    write_history(&dir.join("history.csv"), objective, outcome)?;
    // Every flight as a scenario object: `simulate --scenario
    // DIR/scenarios.json#N` flies entry N on its own.
    for (name, runs) in [
        ("scenarios.json", &objective.runs),
        ("validation.json", &objective.validation),
    ] {
        let json = serde_json::to_string_pretty(&Objective::flight_specs(runs)).expect("json");
        write(&dir.join(name), &format!("{json}\n"))?;
    }
    let prov = provenance(objective, outcome);
    write(
        &dir.join("best.json"),
        &export::export(&outcome.best_gains, &prov, Format::Json),
    )?;
    let summary = summary(objective, outcome, dir);
    let json = serde_json::to_string_pretty(&summary).expect("json");
    write(&dir.join("summary.json"), &format!("{json}\n"))?;
    write(&dir.join("report.md"), &report_markdown(objective, outcome))?;
    let result = serde_json::json!({
        "summary": &summary,
        "gains": outcome.best_gains,
        "baseline_gains": objective.start,
        "table": export::comparison_table(&outcome.best_gains, &objective.start),
        "best_cost": outcome.best_cost,
        "baseline_cost": outcome.baseline_cost,
        "validation": &outcome.validation,
        "scenarios": outcome.baseline.scenarios.iter().zip(&outcome.best.scenarios).map(|(b, a)| {
            serde_json::json!({"name": b.label, "weight": b.weight, "before": b.result, "after": a.result})
        }).collect::<Vec<_>>(),
    });
    let json = serde_json::to_string_pretty(&result).expect("json");
    write(&dir.join("result.json"), &format!("{json}\n"))?;
    if let Some(p) = &outcome.pareto {
        let json = serde_json::to_string_pretty(p).expect("json");
        write(&dir.join("pareto.json"), &format!("{json}\n"))?;
        write(&dir.join("pareto.csv"), &pareto_csv(objective, p))?;
    }
    if plots == Plots::Skip {
        return Ok(summary);
    }
    if let Some(p) = &outcome.pareto {
        write_front_plot(&dir.join("pareto.png"), p, objective.name())?;
        let hv: Vec<f64> = outcome
            .history
            .iter()
            .map(|r| r.hypervolume.unwrap_or(f64::NAN))
            .collect();
        report::plot_hypervolume(
            &dir.join("hypervolume.png"),
            &format!(
                "{} / {}: hypervolume against {:?}",
                objective.name(),
                outcome.options.optimizer,
                p.reference
            ),
            &hv,
        )?;
    }
    let costs: Vec<f64> = outcome.history.iter().map(|r| r.cost).collect();
    report::plot_convergence(
        &dir.join("convergence.png"),
        &format!("{} / {}", objective.name(), outcome.options.optimizer),
        &costs,
    )?;
    write_before_after_plots(
        &dir.join("plots"),
        objective,
        &objective.start,
        &outcome.best_gains,
    )?;
    Ok(summary)
}

/// The points a pick rule names without parameters: the knee and each
/// objective's least value.
pub fn pickable(p: &Pareto) -> Vec<usize> {
    use super::pareto::Pick;
    let mut marked = vec![p.knee];
    for m in &p.metrics {
        let rule = Pick::Min {
            metric: *m,
            conditions: Vec::new(),
        };
        if let Ok(i) = p.pick(&rule)
            && !marked.contains(&i)
        {
            marked.push(i);
        }
    }
    marked
}

/// `pareto.png`: one front, its start and its pickable points.
pub fn write_front_plot(path: &Path, p: &Pareto, title: &str) -> Result<(), RunDirError> {
    let xy = |v: &[f64]| (v[0], v.get(1).copied().unwrap_or(1.0));
    let points: Vec<(f64, f64)> = p.points.iter().map(|q| xy(&q.objectives)).collect();
    let marked: Vec<(f64, f64)> = if p.points.is_empty() {
        Vec::new()
    } else {
        pickable(p).iter().map(|&i| points[i]).collect()
    };
    let names = p.metric_names();
    let label = format!("{} ({} points)", p.controller, p.points.len());
    report::plot_fronts(
        path,
        &format!("{title}: Pareto front"),
        (names[0], names.get(1).copied().unwrap_or("")),
        &[report::Front {
            label: &label,
            points: &points,
            start: Some(xy(&p.start)),
            marked: &marked,
            marked_label: "pickable: knee and each objective's least",
        }],
    )?;
    Ok(())
}

/// The overlay of several runs' fronts (`quadtune fronts --out`).
pub fn write_fronts_plot(
    path: &Path,
    fronts: &[(String, Pareto)],
    comparison: &super::pareto::Comparison,
) -> Result<(), RunDirError> {
    let xy = |v: &[f64]| (v[0], v.get(1).copied().unwrap_or(1.0));
    type Drawn = (String, Vec<(f64, f64)>, Vec<(f64, f64)>, (f64, f64));
    let data: Vec<Drawn> = fronts
        .iter()
        .zip(&comparison.fronts)
        .map(|((_, p), c)| {
            let points: Vec<(f64, f64)> = p.points.iter().map(|q| xy(&q.objectives)).collect();
            let marked = if p.points.is_empty() {
                Vec::new()
            } else {
                vec![points[p.knee]]
            };
            (
                format!("{} ({}, HV {:.3e})", c.label, p.controller, c.hypervolume),
                points,
                marked,
                xy(&p.start),
            )
        })
        .collect();
    let series: Vec<report::Front> = data
        .iter()
        .map(|(label, points, marked, start)| report::Front {
            label,
            points,
            start: Some(*start),
            marked,
            marked_label: "knee",
        })
        .collect();
    let names: Vec<&str> = comparison.metrics.iter().map(|m| m.name()).collect();
    report::plot_fronts(
        path,
        "Pareto fronts (knee ringed, start gains crossed)",
        (names[0], names.get(1).copied().unwrap_or("")),
        &series,
    )?;
    Ok(())
}

/// `pareto.csv`: one row per front point: position, evaluation, the
/// objectives, the searched gains.
fn pareto_csv(objective: &Objective, p: &Pareto) -> String {
    let mut out = String::from("point,evaluation");
    for m in p.metric_names() {
        write!(out, ",{m}").expect("string");
    }
    for d in &objective.space.dims {
        write!(out, ",{}", d.label()).expect("string");
    }
    out.push('\n');
    for (i, q) in p.points.iter().enumerate() {
        write!(out, "{i},{}", q.evaluation).expect("string");
        for v in &q.objectives {
            write!(out, ",{v:?}").expect("string");
        }
        for d in &objective.space.dims {
            let v = q
                .gains
                .get(d.path.section, d.path.name)
                .expect("schema path")[d.axis];
            write!(out, ",{v:?}").expect("string");
        }
        out.push('\n');
    }
    out
}

fn write_history(
    path: &Path,
    objective: &Objective,
    outcome: &TuneOutcome,
) -> Result<(), RunDirError> {
    let file = std::fs::File::create(path).map_err(io(path))?;
    let mut w = std::io::BufWriter::new(file);
    let mut header = String::from("index,cost");
    for label in objective.labels() {
        write!(header, ",cost_{label}").expect("string");
    }
    for d in &objective.space.dims {
        write!(header, ",{}", d.label()).expect("string");
    }
    for m in objective.objective_labels() {
        write!(header, ",{m}").expect("string");
    }
    if objective.is_multi() {
        header.push_str(",hypervolume");
    }
    writeln!(w, "{header}").map_err(io(path))?;
    for row in &outcome.history {
        let mut line = format!("{},{:?}", row.index, row.cost);
        let hv = row.hypervolume.iter();
        for v in row
            .parts
            .iter()
            .chain(&row.values)
            .chain(&row.objectives)
            .chain(hv)
        {
            if v.is_nan() {
                line.push(',');
            } else {
                write!(line, ",{v:?}").expect("string");
            }
        }
        writeln!(w, "{line}").map_err(io(path))?;
    }
    w.flush().map_err(io(path))
}

/// One set of the paper's figures per scenario, start against tuned.
pub fn write_before_after_plots(
    dir: &Path,
    objective: &Objective,
    before: &Gains,
    after: &Gains,
) -> Result<(), RunDirError> {
    // The first flight of each scenario entry: a figure set per drawn
    // flight would be dozens of directories of near-alike plots.
    let firsts: Vec<&super::objective::FlightRun> = objective
        .runs
        .iter()
        .enumerate()
        .filter(|(i, r)| *i == 0 || objective.runs[i - 1].group != r.group)
        .map(|(_, r)| r)
        .collect();
    let labels: Vec<String> = firsts.iter().map(|r| r.label.clone()).collect();
    // Decimated traces: ten points per simulated second per ms is plenty.
    let traces: Vec<(Trace, Trace)> = rayon_map(&firsts, |r| {
        let run = |g: &Gains| {
            let mut c = r.cfg.clone();
            c.gains = *g;
            let mut t = Trace::decimated(10);
            simulate(&c, &mut t);
            t
        };
        (run(before), run(after))
    });
    for (label, (b, a)) in labels.iter().zip(&traces) {
        let sub = dir.join(label);
        std::fs::create_dir_all(&sub).map_err(io(&sub))?;
        report::plot_run(
            &sub,
            &format!("{} — {label}", objective.name()),
            &[
                Series {
                    label: "start",
                    records: &b.records,
                },
                Series {
                    label: "tuned",
                    records: &a.records,
                },
            ],
        )?;
    }
    Ok(())
}

fn rayon_map<T: Sync, U: Send>(items: &[T], f: impl Fn(&T) -> U + Sync + Send) -> Vec<U> {
    use rayon::prelude::*;
    items.par_iter().map(f).collect()
}

/// `report.md`: the paper-style table and each scenario's metrics before
/// and after.
pub fn report_markdown(objective: &Objective, outcome: &TuneOutcome) -> String {
    let mut s = String::new();
    let o = &outcome.options;
    writeln!(s, "# Tuning report: `{}`\n", objective.name()).ok();
    if !objective.file.description.is_empty() {
        writeln!(s, "{}\n", objective.file.description).ok();
    }
    writeln!(
        s,
        "- controller: `{}`\n- optimiser: `{}`, seed {}, {} of {} evaluations ({})\n- cost: {:.6e} → {:.6e} ({:+.1} %)\n- quadtune {}\n",
        objective.file.controller,
        o.optimizer,
        o.seed,
        outcome.evaluations,
        o.budget,
        outcome.stop,
        outcome.baseline_cost,
        outcome.best_cost,
        -100.0 * (1.0 - outcome.best_cost / outcome.baseline_cost),
        env!("CARGO_PKG_VERSION"),
    )
    .ok();
    let v = &outcome.validation;
    writeln!(
        s,
        "## Validation: {}\n\nStart and tuned gains on {} flights the optimiser never saw ({}). \
         The verdict is `passed` when the tuned gains diverge on none and their mean and p90 \
         cost are not worse than the start's.\n",
        if v.passed { "passed" } else { "FAILED" },
        v.flights,
        if v.set == "stress" {
            "the built-in stress set"
        } else {
            "the objective's validation section"
        },
    )
    .ok();
    s.push_str(&v.markdown());
    if !v.passed {
        writeln!(
            s,
            "\n**Warning: the tuned gains do not hold on the validation set; do not fly them.**"
        )
        .ok();
    }
    writeln!(s).ok();
    writeln!(s, "## Gains\n").ok();
    s.push_str(&export::comparison_table(
        &outcome.best_gains,
        &objective.start,
    ));
    writeln!(s, "\n## Metrics per scenario (start → tuned)\n").ok();
    s.push_str(&metrics_table(&outcome.baseline, &outcome.best));
    s
}

fn metrics_table(before: &Evaluation, after: &Evaluation) -> String {
    let mut s = String::from(
        "| scenario | cost J | ISE pos [m²·s] | TV att [rad/s²] | TV thr [m/s²] | max pos err [m] | diverged |\n|---|---|---|---|---|---|---|\n",
    );
    for (b, a) in before.scenarios.iter().zip(&after.scenarios) {
        let (mb, ma) = (&b.result.metrics, &a.result.metrics);
        let maxpos = |m: &PerAxis| m.x.max(m.y).max(m.z);
        writeln!(
            s,
            "| {} | {:.4e} → {:.4e} | {:.4e} → {:.4e} | {:.4e} → {:.4e} | {:.4e} → {:.4e} | {:.4} → {:.4} | {} → {} |",
            b.label,
            mb.cost,
            ma.cost,
            mb.ise_pos,
            ma.ise_pos,
            mb.tv_att,
            ma.tv_att,
            mb.tv_thr,
            ma.tv_thr,
            maxpos(&mb.max),
            maxpos(&ma.max),
            mb.diverged,
            ma.diverged,
        )
        .ok();
    }
    writeln!(
        s,
        "| **objective** | {:.4e} → {:.4e} | | | | | |",
        before.cost, after.cost
    )
    .ok();
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_io_error_is_said_once_also_with_its_chain() {
        let path = Path::new("/some/run/best.json");
        let kind = std::io::ErrorKind::AlreadyExists;
        let e = io(path)(std::io::Error::from(kind));
        let chained = format!("{:#}", anyhow::Error::from(e));
        let once = format!("{}: {}", path.display(), std::io::Error::from(kind));
        assert_eq!(chained, once);
    }

    #[test]
    fn prepare_accepts_a_new_or_empty_directory_only() {
        let tmp = tempfile::tempdir().unwrap();
        let new = tmp.path().join("a/b");
        prepare_run_dir(&new).unwrap();
        assert!(new.is_dir());
        assert_eq!(std::fs::read_dir(&new).unwrap().count(), 0, "probe left");
        prepare_run_dir(&new).unwrap();

        std::fs::write(new.join("history.csv"), "").unwrap();
        let e = prepare_run_dir(&new).unwrap_err();
        assert!(matches!(e, UnusableRunDir::NotEmpty), "{e}");
        let file = new.join("history.csv");
        let e = prepare_run_dir(&file).unwrap_err();
        assert!(matches!(e, UnusableRunDir::NotADirectory), "{e}");
        let e = prepare_run_dir(&file.join("sub")).unwrap_err();
        assert!(matches!(e, UnusableRunDir::Create(_)), "{e}");
    }
}

/// Why a point cannot be picked from a run directory.
#[derive(Debug, thiserror::Error)]
pub enum PickRunError {
    /// The run directory or one of its files cannot be read or parsed.
    #[error("{path}: {message}")]
    Unreadable { path: PathBuf, message: String },
    /// The run has no front.
    #[error(
        "{0}: not a trade-off run (no pareto.json); pick works on runs of objectives with \"objectives\""
    )]
    NotATradeOff(PathBuf),
    /// The rule does not apply to this front.
    #[error(transparent)]
    Pick(#[from] super::pareto::PickError),
}

fn read_text(path: &Path) -> Result<String, PickRunError> {
    std::fs::read_to_string(path).map_err(|e| PickRunError::Unreadable {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// The front of a run directory (its `pareto.json`).
pub fn read_front(dir: &Path) -> Result<Pareto, PickRunError> {
    let path = dir.join("pareto.json");
    if !path.is_file() {
        return Err(PickRunError::NotATradeOff(dir.to_path_buf()));
    }
    serde_json::from_str(&read_text(&path)?).map_err(|e| PickRunError::Unreadable {
        path,
        message: e.to_string(),
    })
}

/// The gains of the point `rule` picks from the front of the run in `dir`,
/// with provenance: the run's, the picked point's own cost and held-out
/// validation (both computed again here from `objective.json`, since the
/// run validated only its knee), and the rule with the point's objectives.
pub fn pick_from_run(
    dir: &Path,
    rule: &super::pareto::Pick,
) -> Result<(Gains, Provenance, usize), PickRunError> {
    let front = read_front(dir)?;
    let i = front.pick(rule)?;
    let gains = front.points[i].gains;
    let objective_path = dir.join("objective.json");
    let objective = Objective::from_json(&read_text(&objective_path)?).map_err(|e| {
        PickRunError::Unreadable {
            path: objective_path,
            message: e.to_string(),
        }
    })?;
    let best_path = dir.join("best.json");
    let mut provenance = serde_json::from_str::<serde_json::Value>(&read_text(&best_path)?)
        .ok()
        .and_then(|v| serde_json::from_value::<Provenance>(v.get("provenance")?.clone()).ok())
        .unwrap_or_else(|| {
            Provenance::new(objective.name(), objective.file.controller.to_string())
        });
    let (eval, validation) = rayon::join(
        || objective.evaluate(&gains, None),
        || super::validation::validate(&objective, &objective.start, &gains),
    );
    provenance.cost = Some(eval.cost);
    provenance.validation = Some(validation.line());
    provenance.pick = Some(front.point_line(i, rule));
    Ok((gains, provenance, i))
}
