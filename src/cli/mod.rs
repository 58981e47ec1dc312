//! The command line. Parsing and error reporting live here; the work is done
//! by library modules. Bad input exits with code 2 and one line on stderr,
//! other failures (I/O) with code 1. A reader that closes our stdout early
//! ends the command quietly with code 0 (see `stdout`). A `tune` stopped by
//! SIGINT or SIGTERM writes its run and exits 130 or 143.

mod output;
mod serve;
mod simulate;
mod stdout;
mod tune;
mod worker;

pub use tune::answer_line;

use clap::builder::{PossibleValue, TypedValueParser};
use clap::error::ErrorKind;
use clap::{Parser, Subcommand};
use std::io::Write as _;
use std::marker::PhantomData;
use std::process::ExitCode;
use std::str::FromStr;

use crate::names::Named;

/// An error at the program's edge, with the exit code it deserves.
#[derive(Debug)]
pub enum CliError {
    /// The user's input is wrong: exit 2.
    Usage(String),
    /// Something failed while doing the work: exit 1.
    Failed(anyhow::Error),
    /// Whoever reads our stdout has closed it: stop, quietly, exit 0.
    StdoutClosed,
    /// A signal stopped the work, which wrote what it had done: exit
    /// 128 + the signal's number, as a shell reports a command it stopped.
    Stopped { signal: i32 },
}

impl From<anyhow::Error> for CliError {
    fn from(e: anyhow::Error) -> Self {
        CliError::Failed(e)
    }
}

impl From<std::io::Error> for CliError {
    fn from(e: std::io::Error) -> Self {
        CliError::Failed(e.into())
    }
}

pub type CliResult<T = ()> = Result<T, CliError>;

/// A clap value parser for a [`Named`] enum: the help lists the enum's own
/// names, and a bad value gets the enum's `FromStr` message as one line
/// (`--option: message`), as every other bad input does.
#[derive(Clone)]
pub(crate) struct NamedParser<T>(PhantomData<T>);

pub(crate) fn named<T>() -> NamedParser<T> {
    NamedParser(PhantomData)
}

impl<T> TypedValueParser for NamedParser<T>
where
    T: Named + FromStr + Clone + Send + Sync + 'static,
    T::Err: std::fmt::Display,
{
    type Value = T;

    fn parse_ref(
        &self,
        _cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<T, clap::Error> {
        let option = arg
            .and_then(|a| a.get_long())
            .map(|l| format!("--{l}: "))
            .unwrap_or_default();
        value
            .to_string_lossy()
            .parse::<T>()
            .map_err(|e| clap::Error::raw(ErrorKind::ValueValidation, format!("{option}{e}\n")))
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        Some(Box::new(T::NAMES.iter().map(|n| PossibleValue::new(*n))))
    }
}

pub(crate) fn usage(msg: impl Into<String>) -> CliError {
    CliError::Usage(msg.into())
}

/// A file or directory named by `--out` cannot be written: the user gave a
/// path that does not work, so this is bad input (exit 2), and the message
/// names the option and the path, which the bare `io::Error` does not.
pub(crate) fn out_error(path: &std::path::Path, e: std::io::Error) -> CliError {
    usage(format!("--out {}: {e}", path.display()))
}

#[derive(Parser)]
#[command(
    name = "quadtune",
    version,
    about = "Gain auto-tuning for the IASMC / IT2 fuzzy PID quadcopter"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate one scenario with one controller; print its metrics as JSON.
    Simulate(simulate::SimulateArgs),
    /// Run smc, asmc and iasmc on one scenario; print a Markdown table.
    Compare(simulate::CompareArgs),
    /// Tune the gains of an objective; write a run directory.
    Tune(tune::TuneArgs),
    /// Cost of one gains file on an objective, or of one per stdin line.
    Evaluate(tune::EvaluateArgs),
    /// Tuned gains for other builds: C, Rust, MATLAB, JSON, TOML, YAML, ...
    Export(tune::ExportArgs),
    /// A gains file from a point of a trade-off run's front.
    Pick(tune::PickArgs),
    /// Overlay the fronts of trade-off runs; how much of each the others dominate.
    Fronts(tune::FrontsArgs),
    /// The HTTP service: queue tuning jobs, watch them, fetch results.
    Serve(serve::ServeArgs),
    /// Run the jobs of a shared store (beside `serve --jobs 0` nodes); no HTTP.
    Worker(worker::WorkerArgs),
}

/// A clap error as one line: its first paragraph (the error and, for a
/// missing argument, the indented names that follow it) and its `tip:`s (a
/// similar subcommand or flag), without the usage and the hint to try
/// --help.
fn one_line(text: &str) -> String {
    let mut line = text
        .lines()
        .take_while(|l| !l.trim().is_empty())
        .map(str::trim)
        .collect::<Vec<_>>()
        .join(" ");
    let tips: Vec<&str> = text
        .lines()
        .filter_map(|l| l.trim().strip_prefix("tip:"))
        .map(str::trim)
        .collect();
    if !tips.is_empty() {
        line += &format!(" ({})", tips.join("; "));
    }
    line
}

/// Which argument is not UTF-8, and after what: clap says only that one
/// is. `QUADTUNE_STORE`, the one variable clap reads, is named first;
/// paths may be any bytes, so where several arguments are not UTF-8 each is
/// listed.
fn non_utf8_argument() -> String {
    // The only variable clap reads (the others are read, and named, where
    // they are used); a path argument may be any bytes, so a bad variable
    // is the likelier culprit.
    if std::env::var_os("QUADTUNE_STORE").is_some_and(|v| v.to_str().is_none()) {
        return "QUADTUNE_STORE is not valid UTF-8; a store is sqlite:PATH or postgres://…"
            .to_string();
    }
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let named: Vec<String> = (1..args.len())
        .filter(|&i| args[i].to_str().is_none())
        .map(|i| {
            format!(
                "argument {i} (after {}): {}",
                args[i - 1].to_string_lossy(),
                args[i].to_string_lossy()
            )
        })
        .collect();
    match named.as_slice() {
        [] => "an argument or environment variable is not valid UTF-8".to_string(),
        [one] => format!("{one} is not valid UTF-8"),
        many => format!(
            "one of these arguments must be valid UTF-8 (only paths may be other bytes): {}",
            many.join("; ")
        ),
    }
}

pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // clap prints help/version to stdout and usage errors to stderr.
            let code = if e.use_stderr() { 2 } else { 0 };
            match e.kind() {
                // Asked-for help (or help for a missing subcommand) is
                // wanted whole.
                ErrorKind::DisplayHelp
                | ErrorKind::DisplayVersion
                | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
                    let _ = e.print();
                }
                ErrorKind::InvalidUtf8 => {
                    let _ = writeln!(std::io::stderr(), "error: {}", non_utf8_argument());
                }
                _ => {
                    let _ = writeln!(std::io::stderr(), "{}", one_line(&e.to_string()));
                }
            }
            return ExitCode::from(code);
        }
    };
    // Checked before any flight reads it (`Lanes::current`), so that a bad
    // value is an error, not a silent fallback.
    if let Err(e) = crate::sim::Lanes::from_env() {
        let _ = writeln!(std::io::stderr(), "error: {e}");
        return ExitCode::from(2);
    }
    let result = match cli.command {
        Command::Simulate(args) => simulate::run_simulate(args),
        Command::Compare(args) => simulate::run_compare(args),
        Command::Tune(args) => tune::run_tune(args),
        Command::Evaluate(args) => tune::run_evaluate(args),
        Command::Export(args) => tune::run_export(args),
        Command::Pick(args) => tune::run_pick(args),
        Command::Fronts(args) => tune::run_fronts(args),
        Command::Serve(args) => serve::run_serve(args),
        Command::Worker(args) => worker::run_worker(args),
    };
    // Not eprintln!: it panics when stderr is a closed pipe too.
    let mut stderr = std::io::stderr();
    match result {
        Ok(()) | Err(CliError::StdoutClosed) => ExitCode::SUCCESS,
        Err(CliError::Usage(msg)) => {
            let _ = writeln!(stderr, "error: {msg}");
            ExitCode::from(2)
        }
        Err(CliError::Failed(e)) => {
            let _ = writeln!(stderr, "error: {e:#}");
            ExitCode::from(1)
        }
        Err(CliError::Stopped { signal }) => {
            let name = tune::signal_name(signal);
            let _ = writeln!(stderr, "stopped by {name}: what was done is written");
            ExitCode::from(u8::try_from(128 + signal).unwrap_or(1))
        }
    }
}
