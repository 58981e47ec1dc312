//! `quadtune tune`, `quadtune evaluate` and `quadtune export`.

use clap::Args;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::time::SystemTime;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::simulate::read_gains;
use super::stdout::{emit, emit_line};
use super::{CliError, CliResult, named, out_error, usage};
use crate::control::Gains;
use crate::export::{self, Format, Provenance};
use crate::optim::{CmaesStrategy, OptimizerKind};
use crate::tune::objective::{builtin, is_identifier};
use crate::tune::pareto::Pick;
use crate::tune::rundir::{self, Summary};
use crate::tune::warm::OptimizerState;
use crate::tune::{Objective, TuneOptions, TuneProgress, tune};

#[derive(Args)]
pub struct TuneArgs {
    /// An objective file, or the name of a shipped one (paper, realistic, asmc, robust, pareto, pareto-asmc).
    objective: String,
    /// The optimiser (default: the objective's).
    #[arg(long, value_parser = named::<OptimizerKind>())]
    optimizer: Option<OptimizerKind>,
    /// Cost evaluations (default: the objective's).
    #[arg(long, allow_negative_numbers = true)]
    budget: Option<usize>,
    /// Seed of the optimiser (default: the objective's).
    #[arg(long, allow_negative_numbers = true)]
    seed: Option<u64>,
    /// Worker threads for parallel evaluation (default: all cores).
    #[arg(long, allow_negative_numbers = true)]
    threads: Option<usize>,
    /// Run directory, new or empty (default: runs/<time>-<objective>-<optimizer>-s<seed>/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object on stdout instead of a summary.
    #[arg(long)]
    json: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Write no PNG figures (convergence.png, plots/); every other file as usual.
    #[arg(long)]
    no_plots: bool,
    /// Start from an earlier run's directory: its best gains first, then
    /// (from a CMA-ES run, into a CMA-ES run) its final step size and
    /// covariance. The search space must be the same.
    #[arg(long, value_name = "RUN_DIR")]
    warm_start: Option<PathBuf>,
    /// CMA-ES's strategy: model (dd, and once the run's exact costs support
    /// a full quadratic model, one sample a generation is the step toward
    /// its minimum; the default), dd (recall with diagonal decoding: the
    /// covariance is D·C·D, with per-coordinate scales D learnt faster than
    /// C), recall (orthogonal, and the mean goes back to the
    /// run's best point once the distribution has left it behind),
    /// orthogonal (active CMA, pycma's box transform, each generation's
    /// samples in orthogonal directions), active (the same with independent
    /// samples) or tutorial (Hansen's tutorial, samples projected onto the
    /// box). dd, recall, orthogonal, active and tutorial repeat earlier
    /// quadtune runs. Only for the CMA-ES optimisers (cmaes,
    /// ipop-cmaes, bipop-cmaes, cmaes-no-restart, lq-cmaes).
    #[arg(long, value_parser = named::<CmaesStrategy>())]
    cmaes_strategy: Option<CmaesStrategy>,
}

#[derive(Args)]
pub struct EvaluateArgs {
    /// An objective file, or the name of a shipped one.
    objective: String,
    /// The gains file to evaluate.
    #[arg(
        long,
        conflicts_with_all = ["stdin", "space"],
        required_unless_present_any = ["stdin", "space"]
    )]
    gains: Option<PathBuf>,
    /// Read one gains object, or one point of the search space's unit box
    /// (a JSON array), per line; answer one result object per line.
    #[arg(long, conflicts_with = "space")]
    stdin: bool,
    /// Print the objective's search space as JSON: each dimension of its
    /// unit box (label, bounds, scale) and the start's point in it.
    #[arg(long)]
    space: bool,
}

/// What `evaluate --space` prints: the box an external optimiser searches,
/// the same one quadtune's optimisers search.
#[derive(serde::Serialize)]
struct SpaceView {
    objective: String,
    dimensions: Vec<DimensionView>,
    /// The start gains as a point of the unit box.
    start: Vec<f64>,
}

#[derive(serde::Serialize)]
struct DimensionView {
    label: String,
    low: f64,
    high: f64,
    scale: crate::tune::space::Scale,
}

#[derive(Args)]
pub struct ExportArgs {
    /// A run directory or a gains file.
    source: PathBuf,
    /// The format (a file extension such as `h` or `rs` works too, in any case).
    #[arg(long, value_parser = named::<Format>())]
    format: Format,
    /// Write here instead of stdout.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write a firmware format (c, rust, matlab) even though the run's
    /// validation failed.
    #[arg(long)]
    allow_unvalidated: bool,
    /// From a trade-off run: the point to export, `knee`, `index:N` or
    /// `min:METRIC` (default: best.json, the knee).
    #[arg(long)]
    pick: Option<String>,
    /// With `--pick min:METRIC`: only points with METRIC<=VALUE (repeatable).
    #[arg(long = "where", requires = "pick")]
    conditions: Vec<String>,
}

#[derive(Args)]
#[command(group(clap::ArgGroup::new("rule").required(true).args(["knee", "min", "index"])))]
pub struct PickArgs {
    /// The run directory of a trade-off run (it has pareto.json).
    run: PathBuf,
    /// The knee: the point nearest the ideal corner on log axes scaled to the front.
    #[arg(long)]
    knee: bool,
    /// The point with the least value of this metric (ise_pos, tv_att, ...).
    #[arg(long)]
    min: Option<String>,
    /// With --min: only points with METRIC<=VALUE (repeatable).
    #[arg(long = "where", requires = "min")]
    conditions: Vec<String>,
    /// The point at this position of pareto.json (and pareto.csv).
    #[arg(long, allow_negative_numbers = true)]
    index: Option<usize>,
    /// Write the gains file here instead of stdout.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Loads an objective from a path, or by name from the shipped set.
pub fn load_objective(spec: &str) -> CliResult<Objective> {
    let path = Path::new(spec);
    // A directory of the same name (a run's output, say) does not hide a
    // shipped objective; a file does, so that one can be tried in its place.
    let text = if path.exists() && !path.is_dir() {
        std::fs::read_to_string(path).map_err(|e| usage(format!("objective {spec}: {e}")))?
    } else if let Some(text) = builtin(spec).filter(|_| is_identifier(spec)) {
        text.to_string()
    } else if path.is_dir() {
        return Err(usage(format!(
            "objective {spec}: is a directory; give an objective file (FILE.json) or a shipped objective's name (paper, realistic, asmc, robust, pareto, pareto-asmc)"
        )));
    } else {
        return Err(usage(format!(
            "objective '{spec}': no such file, and not a shipped objective (paper, realistic, asmc, robust, pareto, pareto-asmc)"
        )));
    };
    Objective::from_json(&text).map_err(|e| usage(format!("objective {spec}: {e}")))
}

static CANCEL: AtomicBool = AtomicBool::new(false);

/// The signal that set [`CANCEL`] (its number), 0 before one arrives.
static CANCELLED_BY: AtomicI32 = AtomicI32::new(0);

/// Ctrl-C (SIGINT) or a service manager's stop (SIGTERM: systemd, `docker
/// stop`, `timeout`): the run finishes its current generation and writes
/// what is done. A second one ends the process at once, as it would have
/// without the handlers (validation and the report are not cut short by
/// the first). SIGHUP keeps its disposition, so that `nohup`'s ignore
/// holds. The handlers are registered before this returns; a thread of its
/// own waits for them, off the run's threads.
fn cancel_on_signals() -> std::io::Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .build()?;
    #[cfg(unix)]
    let (mut interrupt, mut terminate) = {
        use tokio::signal::unix::{SignalKind, signal};
        let _inside = rt.enter();
        (
            signal(SignalKind::interrupt())?,
            signal(SignalKind::terminate())?,
        )
    };
    std::thread::spawn(move || {
        rt.block_on(async {
            for first in [true, false] {
                #[cfg(unix)]
                let signal = tokio::select! {
                    _ = interrupt.recv() => SIGINT,
                    _ = terminate.recv() => SIGTERM,
                };
                #[cfg(not(unix))]
                let signal = {
                    let _ = tokio::signal::ctrl_c().await;
                    SIGINT
                };
                if first {
                    CANCELLED_BY.store(signal, Ordering::SeqCst);
                    CANCEL.store(true, Ordering::SeqCst);
                } else {
                    use std::io::Write as _;
                    let _ = writeln!(
                        std::io::stderr(),
                        "\nstopped by a second {}: the run directory is incomplete",
                        signal_name(signal)
                    );
                    std::process::exit(128 + signal);
                }
            }
        });
    });
    Ok(())
}

pub fn run_tune(args: TuneArgs) -> CliResult {
    let objective = load_objective(&args.objective)?;
    let mut options = TuneOptions::defaults_of(&objective);
    if let Some(kind) = args.optimizer {
        options.set_optimizer(kind);
        options
            .check(&objective)
            .map_err(|m| usage(format!("--optimizer {kind}: {m}")))?;
    }
    if let Some(strategy) = args.cmaes_strategy {
        options.cmaes_strategy = Some(strategy);
        options
            .check(&objective)
            .map_err(|m| usage(format!("--cmaes-strategy {strategy}: {m}")))?;
    }
    if let Some(b) = args.budget {
        if b == 0 {
            return Err(usage("--budget: must be at least 1 evaluation"));
        }
        if b > crate::tune::objective::MAX_BUDGET {
            return Err(usage(format!(
                "--budget: must be at most {} evaluations",
                crate::tune::objective::MAX_BUDGET
            )));
        }
        options.budget = b;
    }
    if let Some(s) = args.seed {
        options.seed = s;
    }
    if let Some(run) = &args.warm_start {
        let warm = OptimizerState::read_warm_start(run, &objective.space)
            .map_err(|e| usage(format!("--warm-start {}: {e}", run.display())))?;
        options.warm = Some(warm);
        options
            .check(&objective)
            .map_err(|m| usage(format!("--warm-start {}: {m}", run.display())))?;
    }
    if let Some(t) = args.threads {
        if !(1..=MAX_THREADS).contains(&t) {
            return Err(usage(format!(
                "--threads: must be from 1 to {MAX_THREADS}, got {t}"
            )));
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .map_err(|e| usage(format!("--threads: {e}")))?;
    }
    let dir = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "{}-{}-{}-s{}",
            timestamp(),
            objective.name(),
            options.optimizer,
            options.seed
        ))
    });
    // Before any evaluation: a run directory that cannot be used fails now.
    // Its path is written into summary.json, which JSON can only hold as
    // text.
    if dir.to_str().is_none() {
        return Err(usage(format!(
            "--out {}: must be valid UTF-8 (the run directory is named in summary.json)",
            dir.display()
        )));
    }
    let existed = dir.exists();
    rundir::prepare_run_dir(&dir).map_err(|e| match &args.out {
        Some(_) => usage(format!("--out {}: {e}", dir.display())),
        None => usage(format!("run directory {}: {e}", dir.display())),
    })?;
    cancel_on_signals().map_err(|e| anyhow::anyhow!("installing the signal handlers: {e}"))?;

    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::with_draw_target(Some(options.budget as u64), ProgressDrawTarget::stderr())
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} evals  {per_sec}  eta {eta}  best {msg}",
        )
        .expect("valid template"),
    );
    let outcome = tune(
        &objective,
        &options,
        &mut |p| {
            bar.set_position(p.evaluations as u64);
            bar.set_message(bar_message(p));
        },
        &CANCEL,
    )
    .map_err(|e| {
        // A run that never started leaves no run directory it created
        // (remove_dir removes only an empty one).
        if !existed {
            let _ = std::fs::remove_dir(&dir);
        }
        usage(e.to_string())
    })?;
    bar.finish_and_clear();
    let plots = if args.no_plots {
        rundir::Plots::Skip
    } else {
        rundir::Plots::Write
    };
    let summary = rundir::write_run_dir_with(&dir, &objective, &outcome, plots)
        .map_err(anyhow::Error::from)?;
    let printed = if args.json {
        serde_json::to_string_pretty(&summary)
            .map_err(|e| CliError::Failed(e.into()))
            .and_then(|json| emit_line(&json))
    } else {
        emit(&summary_text(&summary))
    };
    // What was done is written; the exit status still says the run was
    // stopped (also when the signal came after the search, during
    // validation or the report, which it does not cut short, and when
    // stdout's reader has gone), as a shell's for a signal does, so that
    // `tune && export` does not go on with a run the user stopped.
    match (printed, CANCELLED_BY.load(Ordering::SeqCst)) {
        (Ok(()) | Err(CliError::StdoutClosed), signal) if signal != 0 => {
            Err(CliError::Stopped { signal })
        }
        (printed, _) => printed,
    }
}

const SIGINT: i32 = 2;
const SIGTERM: i32 = 15;

/// `SIGINT`, `SIGTERM`, for messages.
pub(super) fn signal_name(signal: i32) -> String {
    match signal {
        SIGINT => "SIGINT".to_string(),
        SIGTERM => "SIGTERM".to_string(),
        n => format!("signal {n}"),
    }
}

/// Most worker threads `--threads` takes: more than any machine's cores, and
/// few enough that starting them is quick.
const MAX_THREADS: usize = 1024;

/// The progress bar's tail: the best cost, and what else a run has to
/// show while it runs (a front's hypervolume, a CMA-ES restart, the model's
/// proposals).
fn bar_message(p: &TuneProgress) -> String {
    let mut m = format!("{:.5e}", p.best_cost);
    if let Some(hv) = p.hypervolume {
        m += &format!("  hypervolume {hv:.5e}");
    }
    if p.restart.index > 0 {
        let why = p
            .restart
            .reason
            .map_or(String::new(), |r| format!(" after {}", r.name()));
        m += &format!("  restart {}{why}", p.restart.index);
    }
    if p.proposals > 0 {
        m += &format!("  {} proposals", p.proposals);
    }
    m
}

fn summary_text(s: &Summary) -> String {
    let v = &s.validation;
    let warning = if v.passed {
        String::new()
    } else {
        "warning: the tuned gains did not pass validation: do not fly them \
         (export to firmware needs --allow-unvalidated)\n"
            .to_string()
    };
    let front = match &s.front {
        None => String::new(),
        Some(f) => format!(
            "front:         {} points, hypervolume {:.6e} against {:?} ({}); best.json is the knee {}\n\
             pick another:  quadtune pick {} --min {} --where \"{}<=VALUE\"\n",
            f.points,
            f.hypervolume,
            f.reference,
            f.reference_source.join(", "),
            f.metrics
                .iter()
                .zip(&f.knee)
                .map(|(m, v)| format!("{m}={v:.4e}"))
                .collect::<Vec<_>>()
                .join(" "),
            s.run_dir.display(),
            f.metrics[0],
            f.metrics.get(1).unwrap_or(&f.metrics[0]),
        ),
    };
    format!(
        "{}{front}validation {}\n{warning}",
        summary_head(s),
        v.line()
    )
}

fn summary_head(s: &Summary) -> String {
    format!(
        "{} / {} (seed {}): {} evaluations, {}\n\
         cost {:.6e} -> {:.6e} ({:+.1} %)\n\
         run directory: {}\n\
         tuned gains:   {}\n\
         report:        {}\n",
        s.objective,
        s.optimizer,
        s.seed,
        s.evaluations,
        s.stop,
        s.baseline_cost,
        s.best_cost,
        -100.0 * s.improvement,
        s.run_dir.display(),
        s.run_dir.join("best.json").display(),
        s.run_dir.join("report.md").display(),
    )
}

/// UTC time as `YYYYMMDDTHHMMSSZ`, for run directory names.
fn timestamp() -> String {
    humantime::format_rfc3339_seconds(SystemTime::now())
        .to_string()
        .replace(['-', ':'], "")
}

pub fn run_evaluate(args: EvaluateArgs) -> CliResult {
    let objective = load_objective(&args.objective)?;
    if let Some(path) = &args.gains {
        let gains = read_gains(path)?;
        let eval = objective.evaluate(&gains, None);
        return emit_line(&serde_json::to_string_pretty(&eval).map_err(anyhow::Error::from)?);
    }
    if args.space {
        let view = SpaceView {
            objective: objective.file.name.clone(),
            dimensions: objective
                .space
                .dims
                .iter()
                .map(|d| DimensionView {
                    label: d.label(),
                    low: d.low,
                    high: d.high,
                    scale: d.scale,
                })
                .collect(),
            start: objective.space.unit_of(&objective.start),
        };
        return emit_line(&serde_json::to_string_pretty(&view).map_err(anyhow::Error::from)?);
    }
    let mut stdin = std::io::stdin().lock();
    let mut bytes = Vec::new();
    for n in 1.. {
        bytes.clear();
        if stdin.read_until(b'\n', &mut bytes)? == 0 {
            break;
        }
        // A line that is not text is a bad line like any other: answered,
        // and the next ones still are.
        let answer = match std::str::from_utf8(&bytes) {
            Ok(line) if line.trim().is_empty() => continue,
            Ok(line) => answer_line(&objective, n, line.trim_end_matches(['\n', '\r'])),
            Err(e) => serde_json::to_value(BadLine {
                line: n,
                error: LineError {
                    field: "gains".into(),
                    message: format!("the line is not valid UTF-8: {e}"),
                },
            })
            .expect("an error serialises"),
        };
        // One line per answer, flushed: a caller waits for it before the next.
        emit_line(&answer.to_string())?;
    }
    Ok(())
}

/// The answer of `evaluate --stdin` to its line number `n` (from 1): the
/// evaluation, or `{"line", "error": {"field", "message"}}` for a bad line.
/// A line is a gains object, or a JSON array: a point of the objective's
/// unit box, evaluated as quadtune's optimisers evaluate it
/// ([`Objective::gains_at`]).
/// Separate from the reading loop so that the protocol can be fuzzed.
pub fn answer_line(objective: &Objective, n: usize, line: &str) -> serde_json::Value {
    let gains = if line.trim_start().starts_with('[') {
        unit_point(objective, line).map(|u| objective.gains_at(&u))
    } else {
        Gains::from_json(line).map_err(|e| LineError {
            field: e.field,
            message: e.message,
        })
    };
    match gains {
        Ok(gains) => serde_json::to_value(objective.evaluate(&gains, None))
            .expect("an evaluation serialises"),
        Err(error) => {
            serde_json::to_value(BadLine { line: n, error }).expect("an error serialises")
        }
    }
}

/// A line read as a point of the unit box: `n` numbers in `[0, 1]`.
fn unit_point(objective: &Objective, line: &str) -> Result<Vec<f64>, LineError> {
    let n = objective.space.len();
    let bad = |field: String, message: String| LineError { field, message };
    let shape = |e: &dyn std::fmt::Display| {
        bad(
            "point".into(),
            format!("must be an array of {n} numbers in [0, 1]: {e}"),
        )
    };
    let value = crate::json::from_str(line).map_err(|e| match e {
        // A coordinate no double holds: named, as one out of [0, 1] is.
        crate::json::Error::Value { path, problem } => {
            bad(format!("point{path}"), problem.message().into())
        }
        crate::json::Error::Syntax(e) => shape(&e),
    })?;
    let u: Vec<f64> = serde_json::from_value(value).map_err(|e| shape(&e))?;
    if u.len() != n {
        return Err(bad(
            "point".into(),
            format!(
                "has {} coordinates; the search space has {n} (evaluate --space lists them)",
                u.len()
            ),
        ));
    }
    match u.iter().position(|v| !(0.0..=1.0).contains(v)) {
        Some(i) => Err(bad(
            format!("point[{i}]"),
            format!("must be in [0, 1], got {}", u[i]),
        )),
        None => Ok(u),
    }
}

/// `evaluate --stdin`'s answer to a line it cannot read.
#[derive(serde::Serialize)]
struct BadLine {
    line: usize,
    error: LineError,
}

/// What is wrong with a line: the field (`fpid.kp`, or `gains` for the
/// whole line) and why.
#[derive(serde::Serialize)]
struct LineError {
    field: String,
    message: String,
}

/// Picks a point of a run's front, or says in one line why not.
fn picked(run: &Path, rule: &Pick) -> CliResult<(Gains, Provenance)> {
    let (gains, provenance, _) = rundir::pick_from_run(run, rule).map_err(|e| match e {
        rundir::PickRunError::Pick(p) => usage(p.to_string()),
        other => usage(other.to_string()),
    })?;
    Ok((gains, provenance))
}

pub fn run_pick(args: PickArgs) -> CliResult {
    let parse = |e: crate::tune::pareto::PickError| usage(e.to_string());
    // `requires = "min"` is not enforced beside the `rule` group (clap
    // accepted `--knee --where …`), so it is checked here.
    if !args.conditions.is_empty() && args.min.is_none() {
        return Err(usage(
            "--where: conditions apply only to --min METRIC (not to --knee or --index)",
        ));
    }
    let rule = if args.knee {
        Pick::Knee
    } else if let Some(i) = args.index {
        Pick::Index(i)
    } else {
        let metric = args.min.as_deref().unwrap_or_default();
        let metric = metric
            .parse()
            .map_err(|e: String| usage(format!("--min {metric}: {e}")))?;
        let conditions = args
            .conditions
            .iter()
            .map(|c| crate::tune::pareto::parse_condition(c))
            .collect::<Result<Vec<_>, _>>()
            .map_err(parse)?;
        Pick::Min { metric, conditions }
    };
    let (gains, provenance) = picked(&args.run, &rule)?;
    eprintln!(
        "picked {}\nvalidation {}",
        provenance.pick.as_deref().unwrap_or_default(),
        provenance.validation.as_deref().unwrap_or_default()
    );
    if provenance.failed_validation() {
        eprintln!("warning: the picked gains did not pass validation: do not fly them");
    }
    let text = export::export(&gains, &provenance, Format::Json);
    match &args.out {
        Some(path) => std::fs::write(path, text).map_err(|e| out_error(path, e)),
        None => emit(&text),
    }
}

#[derive(Args)]
pub struct FrontsArgs {
    /// Run directories of trade-off runs with the same objectives.
    #[arg(required = true, num_args = 1..)]
    runs: Vec<PathBuf>,
    /// The overlay figure (PNG).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the comparison as JSON instead of a Markdown table.
    #[arg(long)]
    json: bool,
}

pub fn run_fronts(args: FrontsArgs) -> CliResult {
    if let Some(out) = &args.out
        && !out
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        return Err(usage(format!(
            "--out {}: the overlay is a PNG figure; name a .png file",
            out.display()
        )));
    }
    let mut fronts = Vec::new();
    for run in &args.runs {
        let front = rundir::read_front(run).map_err(|e| usage(e.to_string()))?;
        let name = run
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| run.display().to_string());
        fronts.push((name, front));
    }
    let comparison = crate::tune::pareto::compare(&fronts).map_err(|e| usage(e.to_string()))?;
    if let Some(out) = &args.out {
        rundir::write_fronts_plot(out, &fronts, &comparison)
            .map_err(|e| usage(format!("--out {}: {e}", out.display())))?;
    }
    if args.json {
        emit_line(&serde_json::to_string_pretty(&comparison).map_err(anyhow::Error::from)?)
    } else {
        emit(&comparison.markdown())
    }
}

pub fn run_export(args: ExportArgs) -> CliResult {
    let format = args.format;
    let (gains, provenance) = match &args.pick {
        None => read_source(&args.source)?,
        Some(rule) => {
            let rule = Pick::parse(rule, &args.conditions).map_err(|e| usage(e.to_string()))?;
            picked(&args.source, &rule)?
        }
    };
    if provenance.failed_validation() {
        eprintln!(
            "warning: {}: these gains did not pass their run's validation ({})",
            args.source.display(),
            provenance.validation.as_deref().unwrap_or_default()
        );
    }
    if let Some(why) = provenance.unvalidated()
        && format.is_firmware()
    {
        if !args.allow_unvalidated {
            return Err(usage(format!(
                "--format {format}: refusing to write firmware gains: {why}; \
                 pass --allow-unvalidated to write them anyway"
            )));
        }
        if !provenance.failed_validation() {
            eprintln!("warning: {}: {why}", args.source.display());
        }
    }
    let text = export::export(&gains, &provenance, format);
    match &args.out {
        Some(path) => std::fs::write(path, text).map_err(|e| out_error(path, e)),
        None => emit(&text),
    }
}

/// The gains and provenance of a run directory or a gains file.
pub fn read_source(source: &Path) -> CliResult<(Gains, Provenance)> {
    let file = if source.is_dir() {
        source.join("best.json")
    } else {
        source.to_path_buf()
    };
    let text =
        std::fs::read_to_string(&file).map_err(|e| usage(format!("{}: {e}", file.display())))?;
    // A provenance that does not read is an error, not an absence: its
    // verdict decides whether the gains may go to firmware.
    let parsed = export::parse(&text, Format::Json)
        .map_err(|e| usage(format!("{}: {e}", file.display())))?;
    let provenance = parsed
        .provenance
        .unwrap_or_else(|| Provenance::untuned(file.display()));
    Ok((parsed.gains, provenance))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::{CmaesStop, Restart};

    #[test]
    fn the_bar_shows_a_restart_and_the_proposals_once_there_are_any() {
        let mut p = TuneProgress {
            evaluations: 10,
            budget: 100,
            best_cost: 6.1e-5,
            hypervolume: None,
            cost: 7e-5,
            restart: Restart::default(),
            proposals: 0,
        };
        assert_eq!(bar_message(&p), "6.10000e-5");
        p.restart = Restart {
            index: 2,
            reason: Some(CmaesStop::TolFun),
        };
        p.proposals = 12;
        assert_eq!(
            bar_message(&p),
            "6.10000e-5  restart 2 after tol-fun  12 proposals"
        );
    }
}
