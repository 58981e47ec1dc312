//! `quadtune simulate` and `quadtune compare`.

use clap::Args;
use std::path::{Path, PathBuf};

use super::{CliResult, named, out_error, usage};
use crate::control::{ControllerKind, Gains};
use crate::sim::scenario::ScenarioSpec;
use crate::sim::{NoTrace, RunResult, Scenario, ScenarioName, SimConfig, Trace, simulate};

#[derive(Args)]
pub struct SimulateArgs {
    /// A scenario name (nominal, mass, gusty, realistic) or a scenario file
    /// (FILE.json; FILE.json#N for entry N of an array such as a run's
    /// scenarios.json).
    #[arg(long, default_value = "nominal")]
    scenario: String,
    /// The attitude controller.
    #[arg(long, default_value = "iasmc", value_parser = named::<ControllerKind>())]
    controller: ControllerKind,
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(Args)]
pub struct CompareArgs {
    /// The scenario.
    #[arg(long, default_value = "gusty", value_parser = named::<ScenarioName>())]
    scenario: ScenarioName,
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(Args)]
struct CommonArgs {
    /// A (partial) gains file; missing fields keep the paper's values.
    #[arg(long)]
    gains: Option<PathBuf>,
    /// Simulated time in seconds (default: the scenario's, 40 s).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Seed of the measurement noise (default: the scenario file's, else 0).
    #[arg(long, allow_negative_numbers = true)]
    seed: Option<u64>,
    /// Also write metrics.json, trace.csv and PNG plots here.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub(crate) fn read_gains(path: &Path) -> CliResult<Gains> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| usage(format!("--gains {}: {e}", path.display())))?;
    Gains::from_json(&text).map_err(|e| usage(format!("--gains {}: {e}", path.display())))
}

/// A file in the `--out` directory.
fn write_file(path: &Path, contents: &str) -> CliResult {
    std::fs::write(path, contents).map_err(|e| out_error(path, e))
}

/// A scenario object from `FILE.json` or `FILE.json#N`, and its seed.
fn scenario_file(arg: &str) -> CliResult<(Scenario, u64)> {
    let (path, index) = match arg.rsplit_once('#') {
        Some((p, n)) if n.bytes().all(|b| b.is_ascii_digit()) && !n.is_empty() => {
            let n: usize = n
                .parse()
                .map_err(|_| usage(format!("--scenario {arg}: entry index too large")))?;
            (p, Some(n))
        }
        _ => (arg, None),
    };
    let text =
        std::fs::read_to_string(path).map_err(|e| usage(format!("--scenario {path}: {e}")))?;
    let value = crate::json::from_str(&text).map_err(|e| match e {
        crate::json::Error::Syntax(e) => usage(format!("--scenario {path}: not valid JSON: {e}")),
        dup => usage(format!("--scenario {path}: {dup}")),
    })?;
    let (value, at) = match (value, index) {
        (serde_json::Value::Array(mut a), Some(n)) => {
            if a.is_empty() {
                return Err(usage(format!(
                    "--scenario {arg}: the file holds no scenario"
                )));
            }
            if n >= a.len() {
                return Err(usage(format!(
                    "--scenario {arg}: the file has {} entries, valid: #0 to #{}",
                    a.len(),
                    a.len() - 1
                )));
            }
            (a.swap_remove(n), format!("[{n}]"))
        }
        (serde_json::Value::Array(_), None) => {
            return Err(usage(format!(
                "--scenario {path}: is an array; pick one entry with {path}#N"
            )));
        }
        (v, Some(_)) => {
            return Err(usage(format!(
                "--scenario {arg}: #N picks an entry of an array, but the file holds {}",
                if v.is_object() {
                    "one object"
                } else {
                    "no array"
                }
            )));
        }
        (v, None) => (v, String::new()),
    };
    if crate::tune::draws::has_distribution(&value) {
        return Err(usage(format!(
            "--scenario {path}{at}: holds a distribution; simulate flies one concrete flight (an objective draws them, and writes them to scenarios.json)"
        )));
    }
    let spec: ScenarioSpec = serde_path_to_error::deserialize(&value).map_err(|e| {
        usage(format!(
            "--scenario {path}{at}: {}: {}",
            e.path(),
            e.inner()
        ))
    })?;
    let scenario = spec
        .build()
        .map_err(|e| usage(format!("--scenario {path}{at}: {e}")))?;
    Ok((scenario, spec.seed.unwrap_or(0)))
}

/// The longest flight `simulate` and `compare` trace (`--out`): 20 min,
/// about 0.5 GB of trace in memory for one controller.
const MAX_TRACED_DURATION: f64 = 1200.0;

fn config(scenario: &str, controller: ControllerKind, common: &CommonArgs) -> CliResult<SimConfig> {
    let given = scenario;
    let (scenario, seed) = if scenario.ends_with(".json") || scenario.contains(".json#") {
        scenario_file(scenario)?
    } else {
        let name: ScenarioName = scenario
            .parse()
            .map_err(|e| usage(format!("--scenario: {e} (or a scenario file, FILE.json)")))?;
        (Scenario::new(name), 0)
    };
    let mut cfg = SimConfig::new(scenario.name, controller);
    cfg.duration = scenario.duration;
    cfg.scenario = scenario;
    cfg.seed = seed;
    if let Some(path) = &common.gains {
        cfg.gains = read_gains(path)?;
    }
    if let Some(d) = common.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(usage(format!(
                "--duration: is {d}, must be a number of seconds > 0"
            )));
        }
        // Shorter than one step, the flight would have none.
        if d < cfg.dt {
            return Err(usage(format!(
                "--duration: is {d} s, must be at least one step (dt = {} s)",
                cfg.dt
            )));
        }
        cfg.duration = d;
    }
    if let Some(seed) = common.seed {
        cfg.seed = seed;
    }
    cfg.validate().map_err(usage)?;
    // With --out every step is kept for trace.csv and the figures (about
    // 0.4 kB a step, a step a millisecond): a day's flight would need tens
    // of GB and abort on allocation, so the traced flight has its own cap.
    if common.out.is_some() && cfg.duration > MAX_TRACED_DURATION {
        return Err(usage(format!(
            "{}: is {} s; with --out every step is traced, so at most {MAX_TRACED_DURATION} s \
             (up to {} s without --out)",
            if common.duration.is_some() {
                "--duration".to_string()
            } else {
                format!("--scenario {given}: duration")
            },
            cfg.duration,
            crate::sim::run::MAX_DURATION
        )));
    }
    Ok(cfg)
}

fn run_one(cfg: &SimConfig, traced: bool) -> (RunResult, Option<Trace>) {
    if traced {
        let mut trace = Trace::new();
        let result = simulate(cfg, &mut trace);
        (result, Some(trace))
    } else {
        (simulate(cfg, NoTrace), None)
    }
}

pub fn run_simulate(args: SimulateArgs) -> CliResult {
    let controller = args.controller;
    let cfg = config(&args.scenario, controller, &args.common)?;
    let (result, trace) = run_one(&cfg, args.common.out.is_some());
    let json = serde_json::to_string_pretty(&result).map_err(anyhow::Error::from)?;
    if let (Some(dir), Some(trace)) = (&args.common.out, trace) {
        std::fs::create_dir_all(dir).map_err(|e| out_error(dir, e))?;
        write_file(&dir.join("metrics.json"), &format!("{json}\n"))?;
        super::output::write_run(dir, controller.name(), &cfg, &trace)?;
    }
    super::stdout::emit_line(&json)
}

pub fn run_compare(args: CompareArgs) -> CliResult {
    let mut results = Vec::new();
    let mut traces = Vec::new();
    for controller in ControllerKind::ALL {
        let cfg = config(args.scenario.name(), controller, &args.common)?;
        let (result, trace) = run_one(&cfg, args.common.out.is_some());
        results.push(result);
        traces.extend(trace);
    }
    let table = comparison_markdown(&results);
    if let Some(dir) = &args.common.out {
        std::fs::create_dir_all(dir).map_err(|e| out_error(dir, e))?;
        let json = serde_json::to_string_pretty(&results).map_err(anyhow::Error::from)?;
        write_file(&dir.join("metrics.json"), &format!("{json}\n"))?;
        write_file(&dir.join("comparison.md"), &table)?;
        super::output::write_comparison(dir, args.scenario.name(), &results, &traces)?;
    }
    super::stdout::emit(&table)
}

/// The paper's comparison: one column per controller.
pub fn comparison_markdown(results: &[RunResult]) -> String {
    let mut out = String::new();
    let scenario = results.first().map(|r| r.scenario.name()).unwrap_or("");
    out.push_str(&format!("Scenario `{scenario}`\n\n| metric |"));
    for r in results {
        out.push_str(&format!(" {} |", r.controller));
    }
    out.push_str("\n|---|");
    out.push_str(&"---:|".repeat(results.len()));
    out.push('\n');
    let mut row = |name: &str, f: &dyn Fn(&RunResult) -> String| {
        out.push_str(&format!("| {name} |"));
        for r in results {
            out.push_str(&format!(" {} |", f(r)));
        }
        out.push('\n');
    };
    let g = |v: f64| format!("{v:.4e}");
    row("cost J", &|r| g(r.metrics.cost));
    row("diverged", &|r| {
        if r.metrics.diverged {
            format!("yes, at {:.3} s", r.metrics.t_f)
        } else {
            "no".into()
        }
    });
    row("ISE pos [m²·s]", &|r| g(r.metrics.ise_pos));
    row("ISE att [rad²·s]", &|r| g(r.metrics.ise_att));
    row("TV att [rad/s²]", &|r| g(r.metrics.tv_att));
    row("TV thrust [m/s²]", &|r| g(r.metrics.tv_thr));
    for (i, axis) in crate::metrics::PerAxis::NAMES.iter().enumerate() {
        row(&format!("RMS {axis}"), &|r| g(r.metrics.rms.to_array()[i]));
    }
    for (i, axis) in crate::metrics::PerAxis::NAMES.iter().enumerate() {
        row(&format!("max abs e {axis}"), &|r| {
            g(r.metrics.max.to_array()[i])
        });
    }
    row("k1 final (φ, θ, ψ)", &|r| {
        let k = r.metrics.k1_final;
        format!("{:.3}, {:.3}, {:.3}", k[0], k[1], k[2])
    });
    out
}
