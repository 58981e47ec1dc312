//! The run directory a tuning run leaves behind: everything needed to
//! reproduce it, to read it, and to use its gains.
//!
//! ```text
//! objective.json   the objective as resolved (defaults filled in)
//! history.csv      one row per evaluation: index, cost, its parts, the parameters,
//!                  the CMA-ES run (restart) it is of and why that run began,
//!                  and whether it was a model's proposal (1) or a sample (0)
//! best.json        the tuned gains file (what `simulate --gains` reads), with provenance
//! summary.json     best and baseline cost, evaluations, optimiser, seed, why it stopped
//! result.json      the summary, the tuned table and each scenario's metrics before and after
//! report.md        the tuned table beside the paper's, metrics before and after
//! optimizer-state.json  the best point and CMA-ES's final state, for `--warm-start`
//!                  (single-objective runs; `tune::warm`)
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
use crate::sim::{RunResult, Trace, simulate};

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
    /// A CMA-ES run's strategy (`--cmaes-strategy`, or the default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmaes_strategy: Option<crate::optim::CmaesStrategy>,
    pub seed: u64,
    pub budget: usize,
    pub evaluations: usize,
    pub best_cost: f64,
    pub baseline_cost: f64,
    /// `1 − best/baseline`.
    pub improvement: f64,
    pub stop: String,
    pub gains: Gains,
    /// Empty, and then not written, where the service serves a summary: the
    /// server's own file system is none of the client's business.
    #[serde(default, skip_serializing_if = "no_path")]
    pub run_dir: PathBuf,
    pub quadtune_version: String,
    /// Start and tuned gains on flights the optimiser never saw.
    pub validation: Validation,
    /// A trade-off run's front in brief; `best.json` is its knee.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub front: Option<FrontSummary>,
}

fn no_path(p: &Path) -> bool {
    p.as_os_str().is_empty()
}

/// `result.json`: the summary, the tuned and the start gains with their
/// table, and each scenario's metrics before and after; what
/// `GET /v1/jobs/{id}/result` serves. It is written through a
/// [`serde_json::Value`], whose maps are sorted, so its keys are in
/// alphabetical order at every level (as they have always been).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultFile {
    pub summary: Summary,
    pub gains: Gains,
    pub baseline_gains: Gains,
    /// The tuned table beside the start's, Markdown.
    pub table: String,
    pub best_cost: f64,
    pub baseline_cost: f64,
    pub validation: Validation,
    pub scenarios: Vec<ScenarioChange>,
}

/// One flight of a run's objective, flown with the start and the tuned gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioChange {
    /// The flight's label (its scenario, with `#seed` when listed twice).
    pub name: String,
    pub weight: f64,
    pub before: RunResult,
    pub after: RunResult,
}

impl ResultFile {
    pub fn new(objective: &Objective, outcome: &TuneOutcome, summary: Summary) -> Self {
        Self {
            summary,
            gains: outcome.best_gains,
            baseline_gains: objective.start,
            table: export::comparison_table(&outcome.best_gains, &objective.start),
            best_cost: outcome.best_cost,
            baseline_cost: outcome.baseline_cost,
            validation: outcome.validation.clone(),
            scenarios: outcome
                .baseline
                .scenarios
                .iter()
                .zip(&outcome.best.scenarios)
                .map(|(b, a)| ScenarioChange {
                    name: b.label.clone(),
                    weight: b.weight,
                    before: b.result.clone(),
                    after: a.result.clone(),
                })
                .collect(),
        }
    }

    /// The file's text: keys sorted, pretty, with a final newline.
    pub fn to_json(&self) -> String {
        let value = serde_json::to_value(self).expect("a result serialises");
        let json = serde_json::to_string_pretty(&value).expect("json");
        format!("{json}\n")
    }
}

/// The `optimizer` section of a run directory's `objective.json`: what the
/// run actually used.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
struct OptimizerUsed {
    name: crate::optim::OptimizerKind,
    budget: usize,
    seed: u64,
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
    /// A file of a run directory that does not parse.
    #[error("{path}: {message}")]
    Unreadable { path: PathBuf, message: String },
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
        cmaes_strategy: outcome.options.resolved_cmaes_strategy(),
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
    resolved["optimizer"] = serde_json::to_value(OptimizerUsed {
        name: outcome.options.optimizer,
        budget: outcome.options.budget,
        seed: outcome.options.seed,
    })
    .expect("json");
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
    let result = ResultFile::new(objective, outcome, summary.clone());
    write(&dir.join("result.json"), &result.to_json())?;
    if outcome.pareto.is_none() {
        let state = super::warm::OptimizerState::new(
            &objective.space,
            outcome.options.optimizer,
            outcome.best_x.clone(),
            // The search's state: its best, even when validation offered an
            // earlier incumbent in best.json.
            outcome.optimiser_best_cost(),
            outcome.cmaes.clone(),
        );
        let json = serde_json::to_string(&state).expect("json");
        write(
            &dir.join(super::warm::OPTIMIZER_STATE),
            &format!("{json}\n"),
        )?;
    }
    if let Some(p) = &outcome.pareto {
        let json = serde_json::to_string_pretty(p).expect("json");
        write(&dir.join("pareto.json"), &format!("{json}\n"))?;
        write(&dir.join("pareto.csv"), &pareto_csv(objective, p))?;
    }
    if plots == Plots::Write {
        let costs: Vec<f64> = outcome.history.iter().map(|r| r.cost).collect();
        let hv: Vec<f64> = outcome
            .history
            .iter()
            .map(|r| r.hypervolume.unwrap_or(f64::NAN))
            .collect();
        let figures = Figures {
            objective,
            optimizer: &outcome.options.optimizer.to_string(),
            best: &outcome.best_gains,
            costs: &costs,
            front: outcome.pareto.as_ref().map(|p| (p, &hv[..])),
        };
        write_figures(dir, &figures)?;
    }
    Ok(summary)
}

/// What a run's figures are drawn from; the eager path takes it from the
/// outcome, [`render_figures`] from the files of the run directory, so the
/// two draw the same pixels.
struct Figures<'a> {
    objective: &'a Objective,
    optimizer: &'a str,
    best: &'a Gains,
    /// Every evaluation's cost, in order.
    costs: &'a [f64],
    /// A trade-off run's front and the hypervolume after each evaluation.
    front: Option<(&'a Pareto, &'a [f64])>,
}

/// `convergence.png`, a trade-off run's `pareto.png` and `hypervolume.png`,
/// and `plots/`, into `dir`.
fn write_figures(dir: &Path, f: &Figures) -> Result<(), RunDirError> {
    let name = f.objective.name();
    if let Some((p, hv)) = f.front {
        write_front_plot(&dir.join("pareto.png"), p, name)?;
        report::plot_hypervolume(
            &dir.join("hypervolume.png"),
            &format!(
                "{name} / {}: hypervolume against {:?}",
                f.optimizer, p.reference
            ),
            hv,
        )?;
    }
    report::plot_convergence(
        &dir.join("convergence.png"),
        &format!("{name} / {}", f.optimizer),
        f.costs,
    )?;
    write_before_after_plots(&dir.join("plots"), f.objective, &f.objective.start, f.best)
}

/// Whether the figures of the run in `dir` are on disk: `plots/` is the
/// last thing [`render_figures`] puts in place (and `write_run_dir` writes
/// it last too).
pub fn figures_rendered(dir: &Path) -> bool {
    std::fs::symlink_metadata(dir.join("plots")).is_ok_and(|m| m.is_dir())
}

/// The figures of a finished run written without them (`Plots::Skip`),
/// drawn from its files (`objective.json`, `summary.json`, the history,
/// `pareto.json`): byte for byte what [`write_run_dir`] would have drawn.
/// Each is drawn into a private directory and renamed into place, `plots/`
/// last, so a reader sees a whole file or none; calls in this process take
/// turns, so concurrent first requests draw once, and another process that
/// races one only draws the same bytes again. Nothing is done if the
/// figures are there.
pub fn render_figures(dir: &Path) -> Result<(), RunDirError> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    if figures_rendered(dir) {
        return Ok(());
    }
    let _turn = TURN
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if figures_rendered(dir) {
        return Ok(());
    }
    let unreadable = |path: &Path, message: String| RunDirError::Unreadable {
        path: path.to_path_buf(),
        message,
    };
    let read = |name: &str| {
        let path = dir.join(name);
        std::fs::read_to_string(&path).map_err(io(&path))
    };
    let objective = Objective::from_json(&read("objective.json")?)
        .map_err(|e| unreadable(&dir.join("objective.json"), e.to_string()))?;
    let summary: Summary = serde_json::from_str(&read("summary.json")?)
        .map_err(|e| unreadable(&dir.join("summary.json"), e.to_string()))?;
    let history =
        read_history(|name| std::fs::read(dir.join(name))).map_err(io(&dir.join(HISTORY)))?;
    let costs = history_column(&history, "cost")
        .ok_or_else(|| unreadable(&dir.join(HISTORY), "no cost column".into()))?;
    let front = if dir.join("pareto.json").exists() {
        let p = read_front(dir).map_err(|e| unreadable(&dir.join("pareto.json"), e.to_string()))?;
        let hv = history_column(&history, "hypervolume")
            .ok_or_else(|| unreadable(&dir.join(HISTORY), "no hypervolume column".into()))?;
        Some((p, hv))
    } else {
        None
    };
    let figures = Figures {
        objective: &objective,
        optimizer: &summary.optimizer,
        best: &summary.gains,
        costs: &costs,
        front: front.as_ref().map(|(p, hv)| (p, &hv[..])),
    };
    // Leftovers of drawings that were interrupted (a crash, SIGKILL) go
    // first; create_dir (not _all) fails if the run directory itself was
    // deleted meanwhile.
    for e in std::fs::read_dir(dir).map_err(io(dir))?.flatten() {
        if e.file_name().to_string_lossy().starts_with(".figures-") {
            std::fs::remove_dir_all(e.path()).map_err(io(&e.path()))?;
        }
    }
    let tmp = dir.join(format!(".figures-{}", std::process::id()));
    std::fs::create_dir(&tmp).map_err(io(&tmp))?;
    let drawn = write_figures(&tmp, &figures).and_then(|()| {
        for name in ["pareto.png", "hypervolume.png", "convergence.png", "plots"] {
            let from = tmp.join(name);
            if !from.exists() {
                continue;
            }
            match std::fs::rename(&from, dir.join(name)) {
                // Another process put its `plots/` first: the same figures.
                Err(_) if name == "plots" && figures_rendered(dir) => {}
                r => r.map_err(io(&dir.join(name)))?,
            }
        }
        Ok(())
    });
    let cleaned = std::fs::remove_dir_all(&tmp).map_err(io(&tmp));
    drawn.and(cleaned)
}

/// The file a run's history is in, and its gzipped form (see
/// [`compress_history`]).
pub const HISTORY: &str = "history.csv";
pub const HISTORY_GZ: &str = "history.csv.gz";

/// A run's `history.csv`, plain or gzipped, through `read` (given a file
/// name in the run directory), so that the service reads it with its own
/// reader, which follows no link.
pub fn read_history(read: impl Fn(&str) -> std::io::Result<Vec<u8>>) -> std::io::Result<String> {
    use std::io::Read as _;
    let bytes = match read(HISTORY) {
        Ok(plain) => plain,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let gz = read(HISTORY_GZ)?;
            let mut plain = Vec::new();
            flate2::read::GzDecoder::new(&gz[..]).read_to_end(&mut plain)?;
            plain
        }
        Err(e) => return Err(e),
    };
    String::from_utf8(bytes).map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
}

/// Replaces the run's `history.csv` by `history.csv.gz` when it holds more
/// than `over` bytes (the service's run directories; the command line's stay
/// plain, for people and spreadsheets). The gzipped file is whole before the
/// plain one goes. Returns whether it compressed.
pub fn compress_history(dir: &Path, over: u64) -> Result<bool, RunDirError> {
    let plain = dir.join(HISTORY);
    let len = std::fs::metadata(&plain).map_err(io(&plain))?.len();
    if len <= over {
        return Ok(false);
    }
    let bytes = std::fs::read(&plain).map_err(io(&plain))?;
    let tmp = dir.join(format!(".{HISTORY_GZ}.tmp"));
    let mut gz = flate2::write::GzEncoder::new(
        std::fs::File::create(&tmp).map_err(io(&tmp))?,
        flate2::Compression::default(),
    );
    gz.write_all(&bytes).map_err(io(&tmp))?;
    gz.finish().and_then(|f| f.sync_all()).map_err(io(&tmp))?;
    let dest = dir.join(HISTORY_GZ);
    std::fs::rename(&tmp, &dest).map_err(io(&dest))?;
    std::fs::remove_file(&plain).map_err(io(&plain))?;
    Ok(true)
}

/// The values of column `name` of a history, as `write_history` wrote them
/// (`{:?}`, so exactly; an empty cell is NaN).
fn history_column(csv: &str, name: &str) -> Option<Vec<f64>> {
    let mut lines = csv.lines();
    let col = lines.next()?.split(',').position(|h| h == name)?;
    lines
        .map(|line| {
            let cell = line.split(',').nth(col)?;
            if cell.is_empty() {
                Some(f64::NAN)
            } else {
                cell.parse().ok()
            }
        })
        .collect()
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
    } else {
        header.push_str(",restart,restart_reason,proposal");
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
        if !objective.is_multi() {
            let reason = row.restart.reason.map_or("", |r| r.name());
            let proposal = u8::from(row.proposal);
            write!(line, ",{},{reason},{proposal}", row.restart.index).expect("string");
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
    if let Some((flown, lowered)) = proposals(&outcome.history) {
        writeln!(
            s,
            "Of the evaluations, {flown} were the model's proposals (`proposal` in \
             `history.csv`); {lowered} of them lowered the best cost so far.\n"
        )
        .ok();
    }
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
    if let Some(r) = v.rejected.first().filter(|_| v.passed) {
        writeln!(
            s,
            "The optimiser's best (evaluation {}, cost {:.6e}) failed. The run's earlier \
             incumbents (the evaluations that each lowered the best cost so far) were then \
             validated, latest first: the tuned gains are the first that passed, and the rows \
             marked rejected are those that failed.\n",
            r.evaluation, r.cost,
        )
        .ok();
    } else if !v.rejected.is_empty() {
        writeln!(
            s,
            "The run's {} latest earlier incumbents (the evaluations that each lowered the best \
             cost so far) were validated too, and failed (the rows marked rejected).\n",
            v.rejected.len(),
        )
        .ok();
    }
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

/// How many evaluations were a model's proposals, and how many of those
/// lowered the best cost so far (as an incumbent does: a complete
/// evaluation, not a raced lower bound); `None` if there were none.
fn proposals(history: &[super::HistoryRow]) -> Option<(usize, usize)> {
    let mut best = f64::INFINITY;
    let (mut flown, mut lowered) = (0, 0);
    for row in history {
        let complete = !row.parts.iter().any(|p| p.is_nan());
        let lowers = complete && row.cost < best;
        if row.proposal {
            flown += 1;
            lowered += usize::from(lowers);
        }
        if lowers {
            best = row.cost;
        }
    }
    (flown > 0).then_some((flown, lowered))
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

    /// Every file under `dir`, by its path relative to `dir`.
    fn files(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
        let mut out = std::collections::BTreeMap::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                    out.insert(rel, std::fs::read(&p).unwrap());
                }
            }
        }
        out
    }

    /// A short run of `objective` written twice: with its figures, and
    /// without them, its history gzipped, the figures drawn afterwards.
    fn eager_and_lazy(objective: serde_json::Value, optimizer: &str, seed: u64) {
        let objective = Objective::from_value(&objective).unwrap();
        let options = super::super::TuneOptions {
            optimizer: optimizer.parse().unwrap(),
            budget: 12,
            seed,
            warm: None,
            cmaes_strategy: None,
        };
        let cancel = std::sync::atomic::AtomicBool::new(false);
        let outcome = super::super::tune(&objective, &options, &mut |_| {}, &cancel).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let (eager, lazy) = (tmp.path().join("eager"), tmp.path().join("lazy"));
        write_run_dir_with(&eager, &objective, &outcome, Plots::Write).unwrap();
        write_run_dir_with(&lazy, &objective, &outcome, Plots::Skip).unwrap();
        assert!(!figures_rendered(&lazy));
        assert!(compress_history(&lazy, 0).unwrap());
        assert!(!lazy.join(HISTORY).exists());
        render_figures(&lazy).unwrap();
        assert!(figures_rendered(&lazy));

        let mut eager = files(&eager);
        let mut lazy = files(&lazy);
        let plain = eager.remove(HISTORY).unwrap();
        let gz = lazy.remove(HISTORY_GZ).unwrap();
        assert!(
            gz.len() < plain.len() / 2,
            "{} of {}",
            gz.len(),
            plain.len()
        );
        let read = read_history(|name| match name {
            HISTORY => Err(std::io::ErrorKind::NotFound.into()),
            _ => Ok(gz.clone()),
        });
        assert_eq!(read.unwrap().as_bytes(), &plain[..]);
        let pngs = eager.keys().filter(|k| k.ends_with(".png")).count();
        assert!(pngs >= 8, "{:?}", eager.keys());
        assert_eq!(
            eager.keys().collect::<Vec<_>>(),
            lazy.keys().collect::<Vec<_>>()
        );
        for (name, bytes) in &eager {
            if name != "summary.json" && name != "result.json" {
                assert!(lazy[name] == *bytes, "{name} differs");
            }
        }
    }

    #[test]
    fn figures_drawn_later_are_the_figures_drawn_with_the_run() {
        // Two scenario entries, one drawn twice (a plot set per entry).
        eager_and_lazy(
            serde_json::json!({
                "name": "lazy",
                "scenarios": [
                    {"name": "nominal", "duration": 1.5},
                    {"name": "gusty", "duration": 1.5, "draws": 2,
                     "inertia_scale": [{"uniform": [0.9, 1.1]}, 1, 1]}
                ],
                "space": [{"path": "fpid.kp", "axes": ["z"], "low": 0.5, "high": 50, "scale": "log"},
                          {"path": "attitude.eps", "low": 0.001, "high": 0.5}]
            }),
            "de",
            5,
        );
    }

    #[test]
    fn a_trade_off_runs_figures_drawn_later_are_the_same_too() {
        eager_and_lazy(
            serde_json::json!({
                "name": "lazy_front",
                "scenarios": [{"name": "nominal", "duration": 1.5}],
                "objectives": [{"metric": "ise_pos"}, {"metric": "tv_att"}],
                "space": [{"path": "fpid.kp", "low": 0.5, "high": 50, "scale": "log"},
                          {"path": "fpid.kd", "axes": ["z"], "low": 0.3, "high": 40}]
            }),
            "nsga2",
            2,
        );
    }

    #[test]
    fn drawing_waits_its_turn_and_draws_once() {
        let objective = Objective::from_value(&serde_json::json!({
            "name": "turns",
            "scenarios": [{"name": "nominal", "duration": 1}],
            "space": [{"path": "fpid.kp", "axes": ["z"], "low": 0.5, "high": 50}]
        }))
        .unwrap();
        let options = super::super::TuneOptions {
            optimizer: "random".parse().unwrap(),
            budget: 4,
            seed: 1,
            warm: None,
            cmaes_strategy: None,
        };
        let cancel = std::sync::atomic::AtomicBool::new(false);
        let outcome = super::super::tune(&objective, &options, &mut |_| {}, &cancel).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        write_run_dir_with(&dir, &objective, &outcome, Plots::Skip).unwrap();
        // A drawing interrupted by a crash (of an earlier process) left its
        // private directory.
        let stale = dir.join(".figures-1");
        std::fs::create_dir_all(stale.join("plots/half")).unwrap();
        // While some threads draw, others keep reading: a file is either
        // absent or whole, never half written.
        let whole = std::sync::Mutex::new(Vec::new());
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| render_figures(&dir).unwrap());
            }
            s.spawn(|| {
                while !figures_rendered(&dir) {
                    if let Ok(b) = std::fs::read(dir.join("convergence.png")) {
                        whole.lock().unwrap().push(b);
                    }
                }
            });
        });
        let final_png = std::fs::read(dir.join("convergence.png")).unwrap();
        for b in whole.into_inner().unwrap() {
            assert!(
                b == final_png,
                "a reader saw {} of {} bytes",
                b.len(),
                final_png.len()
            );
        }
        assert!(!stale.exists(), "the leftover is gone");
        let names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(!names.iter().any(|n| n.starts_with('.')), "{names:?}");
        // Once there, nothing is drawn again: the files keep their times.
        let before = std::fs::metadata(dir.join("convergence.png"))
            .unwrap()
            .modified()
            .unwrap();
        render_figures(&dir).unwrap();
        let after = std::fs::metadata(dir.join("convergence.png"))
            .unwrap()
            .modified()
            .unwrap();
        assert_eq!(before, after);
        // A run directory deleted before its figures is not created again.
        let gone = tmp.path().join("gone");
        assert!(render_figures(&gone).is_err());
        assert!(!gone.exists());
    }

    #[test]
    fn a_short_history_stays_plain() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join(HISTORY), "index,cost\n0,1.0\n").unwrap();
        assert!(!compress_history(tmp.path(), 64).unwrap());
        assert!(tmp.path().join(HISTORY).exists() && !tmp.path().join(HISTORY_GZ).exists());
        let read = read_history(|n| std::fs::read(tmp.path().join(n))).unwrap();
        assert_eq!(read, "index,cost\n0,1.0\n");
        assert_eq!(history_column(&read, "cost"), Some(vec![1.0]));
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
    let front: Pareto =
        serde_json::from_str(&read_text(&path)?).map_err(|e| PickRunError::Unreadable {
            path: path.clone(),
            message: e.to_string(),
        })?;
    front
        .check()
        .map_err(|message| PickRunError::Unreadable { path, message })?;
    Ok(front)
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
    // Read as `export` reads a gains file: a provenance that does not read
    // is an error, not an absence.
    let mut provenance = export::parse(&read_text(&best_path)?, Format::Json)
        .map_err(|e| PickRunError::Unreadable {
            path: best_path.clone(),
            message: e.to_string(),
        })?
        .provenance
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
