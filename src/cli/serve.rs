//! `quadtune serve`: the HTTP tuning service.

use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use super::{CliError, CliResult, named, usage};
use crate::api::retention::Retention;
use crate::api::tuning::TuningEngine;
use crate::api::{
    Engine, ServeConfig, check_bind, limits, load_token, open_store, serve_with_store,
    shutdown_signal, token_file_warning,
};
use crate::names::{Named, named_enum};
use crate::store::StoreSpec;

#[derive(Args)]
pub struct ServeArgs {
    /// Address to listen on; a non-loopback address needs a token.
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: SocketAddr,
    /// Data directory: every job's run directory, and the job database
    /// unless --store names another.
    #[arg(long, default_value = "runs")]
    data: PathBuf,
    /// The job store: sqlite:PATH (a database file) or
    /// postgres://USER:PASSWORD@HOST[:PORT]/DATABASE, shared by every node.
    /// Default: sqlite:DATA/quadtune.db.
    #[arg(
        long,
        value_name = "STORE",
        env = "QUADTUNE_STORE",
        hide_env_values = true
    )]
    store: Option<String>,
    /// Jobs run at once (each uses every core through rayon); 0 for an
    /// API-only node, whose jobs `quadtune worker` processes run.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    jobs: usize,
    /// How long a claim holds a job without a heartbeat; a job whose lease
    /// expires (its process died or was cut off) is claimed again.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration, default_value = "30s")]
    lease: std::time::Duration,
    /// Time between two heartbeats of a running job (at most half the lease).
    #[arg(long, value_name = "DURATION", value_parser = parse_heartbeat, default_value = "5s")]
    heartbeat: std::time::Duration,
    /// Queued jobs (not counting running ones) beyond which submissions are
    /// refused with 429.
    #[arg(long, value_name = "N", default_value_t = limits::DEFAULT_QUEUE_LIMIT, allow_negative_numbers = true)]
    max_queue: u64,
    /// Runs of a job before one interrupted by a crash (or SIGKILL) on each
    /// of them fails instead of running again.
    #[arg(long, value_name = "N", default_value_t = limits::DEFAULT_MAX_ATTEMPTS, allow_negative_numbers = true)]
    max_attempts: u32,
    /// File holding the bearer token (else $QUADTUNE_TOKEN; else no auth).
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Most flights a job may fly (budget × flights per evaluation); a
    /// larger job is refused with 422 naming the budget and the scenarios.
    #[arg(long, value_name = "N", default_value_t = crate::api::tuning::DEFAULT_MAX_FLIGHTS, allow_negative_numbers = true)]
    max_flights: u64,
    /// Delete finished jobs this long after they finished (30d, 12h, 90min);
    /// queued and running jobs are never deleted. Default: keep them.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration)]
    retain: Option<std::time::Duration>,
    /// Delete finished jobs, the one that finished first first, while the
    /// run directories hold more than this (500MB, 20GiB, bytes).
    #[arg(long, value_name = "SIZE", value_parser = parse_size)]
    max_disk: Option<u64>,
    /// Time between two retention sweeps (there is one at start too).
    #[arg(long, value_name = "DURATION", value_parser = parse_duration, default_value = "60s")]
    sweep_every: std::time::Duration,
    /// Directory of extra objective files served by name (default:
    /// ./objectives, where there is one).
    #[arg(long)]
    objectives: Option<PathBuf>,
    /// Log lines on stderr as text or as one JSON object a line; the levels
    /// come from RUST_LOG (default: info).
    #[arg(long, default_value = "text", value_parser = named::<LogFormat>())]
    log_format: LogFormat,
}

named_enum! {
    /// How `serve` writes its log.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum LogFormat {
        Text = "text",
        Json = "json",
    }
}

impl std::str::FromStr for LogFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::from_name(s)
            .ok_or_else(|| format!("unknown log format '{s}', valid: {}", Self::name_list()))
    }
}

/// The options `serve` and `worker` share, checked alike; the store they
/// name, if any.
pub(super) fn node_options(
    max_attempts: u32,
    lease: std::time::Duration,
    heartbeat: std::time::Duration,
    store: Option<&str>,
) -> CliResult<Option<StoreSpec>> {
    if max_attempts == 0 {
        return Err(usage("--max-attempts: must be at least 1"));
    }
    crate::api::check_lease(lease, heartbeat).map_err(|e| usage(e.to_string()))?;
    // Parsed here rather than by clap, whose message would repeat the
    // value, password and all.
    store
        .map(str::parse::<StoreSpec>)
        .transpose()
        .map_err(|e| usage(format!("--store: {e}")))
}

/// The service's log: tracing to stderr, levels from `RUST_LOG` (a bad
/// filter is bad input), `info` when it is unset or empty.
pub(super) fn init_logging(format: LogFormat) -> CliResult {
    use std::io::IsTerminal as _;
    use tracing_subscriber::EnvFilter;
    let filter = match std::env::var("RUST_LOG") {
        Ok(v) if !v.trim().is_empty() => {
            EnvFilter::try_new(&v).map_err(|e| usage(format!("RUST_LOG: {e}")))?
        }
        Err(std::env::VarError::NotUnicode(_)) => {
            return Err(usage(
                "RUST_LOG: is not valid UTF-8; a filter such as info or quadtune=debug",
            ));
        }
        _ => EnvFilter::new("info"),
    };
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal());
    let installed = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
    installed.map_err(|e| CliError::Failed(anyhow::anyhow!("cannot set up logging: {e}")))
}

pub fn run_serve(args: ServeArgs) -> CliResult {
    // 0 would refuse every submission: a server that can never take a job is
    // a mistake, not a configuration.
    if args.max_queue == 0 {
        return Err(usage("--max-queue: must be at least 1"));
    }
    // Likewise a flight limit of 0 refuses every job.
    if args.max_flights == 0 {
        return Err(usage("--max-flights: must be at least 1"));
    }
    let objectives_dir = match &args.objectives {
        Some(dir) if dir.is_dir() => Some(dir.clone()),
        Some(dir) => {
            return Err(usage(format!(
                "--objectives {}: is not a directory of objective files",
                dir.display()
            )));
        }
        None => Some(PathBuf::from("objectives")).filter(|d| d.is_dir()),
    };
    let store = node_options(
        args.max_attempts,
        args.lease,
        args.heartbeat,
        args.store.as_deref(),
    )?;
    init_logging(args.log_format)?;
    let token = load_token(args.token_file.as_deref()).map_err(|e| match args.token_file {
        Some(_) => usage(format!("--token-file: {e}")),
        // The message names QUADTUNE_TOKEN.
        None => usage(e.to_string()),
    })?;
    check_bind(args.addr, token.as_deref()).map_err(|e| usage(format!("--addr: {e}")))?;
    if let Some(warning) = args.token_file.as_deref().and_then(token_file_warning) {
        tracing::warn!("{warning}");
    }
    let config = ServeConfig {
        addr: args.addr,
        data_dir: args.data.clone(),
        store,
        jobs: args.jobs,
        lease: args.lease,
        heartbeat: args.heartbeat,
        token,
        queue_limit: args.max_queue,
        max_attempts: args.max_attempts,
        retention: Retention {
            retain: args.retain,
            max_disk: args.max_disk,
        },
        sweep_every: args.sweep_every,
        ..ServeConfig::default()
    };
    let engine: Arc<dyn Engine> = Arc::new(TuningEngine {
        objectives_dir,
        max_flights: args.max_flights,
    });
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        // The data directory and the store, before the port is announced:
        // a launcher that reads the first line must not be told of a
        // service that is about to fail.
        let job_store = open_data_and_store(&config.data_dir, config.store.as_ref()).await?;
        let listener = tokio::net::TcpListener::bind(config.addr)
            .await
            .map_err(|e| usage(format!("--addr {}: {e}", config.addr)))?;
        let local = listener.local_addr()?;
        // First line on stdout: scripts and tests read the port from it.
        // Unlike the other commands, a closed stdout does not end `serve`:
        // its work is the HTTP service, and a launcher that read the port
        // (or never wanted it) may close the pipe while the service runs.
        match super::stdout::emit_line(&format!("quadtune serve: listening on http://{local}")) {
            Ok(()) | Err(super::CliError::StdoutClosed) => {}
            Err(e) => return Err(e),
        }
        serve_with_store(config, engine, job_store, listener, shutdown_signal())
            .await
            .map_err(|e| super::CliError::Failed(e.into()))
    })
}

/// The data directory (made private) and the job store of a node, opened
/// before it announces itself or claims a job. An unusable directory or a
/// store that answered and is unusable is the argument's fault (exit 2); a
/// server that does not answer, the environment's (exit 1).
pub(super) async fn open_data_and_store(
    data: &std::path::Path,
    store: Option<&StoreSpec>,
) -> CliResult<std::sync::Arc<dyn crate::store::JobStore>> {
    if data.exists() && !data.is_dir() {
        return Err(usage(format!(
            "--data {}: is not a directory",
            data.display()
        )));
    }
    for dir in [data.to_path_buf(), data.join("jobs")] {
        crate::store::private_dir(&dir)
            .map_err(|e| usage(format!("--data {}: {e}", data.display())))?;
    }
    open_store(store.cloned(), data).await.map_err(|e| {
        use crate::store::StoreError;
        let (why, reached) = match &e {
            crate::api::NodeError::Store { source, .. } => (
                source.to_string(),
                !matches!(source, StoreError::Connect { .. } | StoreError::Postgres(_)),
            ),
            other => (other.to_string(), true),
        };
        let message = match store {
            Some(spec) => format!("--store {spec}: cannot be opened: {why}"),
            None => format!(
                "--data {}: its job store cannot be opened: {why}",
                data.display()
            ),
        };
        if reached {
            usage(message)
        } else {
            CliError::Failed(anyhow::anyhow!(message))
        }
    })
}

/// `--heartbeat`: a duration of at least 100 ms.
pub(super) fn parse_heartbeat(s: &str) -> Result<std::time::Duration, String> {
    const FORM: &str = "a duration such as 5s or 500ms, at least 100ms";
    match humantime::parse_duration(s.trim()) {
        Ok(d) if d >= std::time::Duration::from_millis(100) => Ok(d),
        _ => Err(FORM.to_owned()),
    }
}

/// `--retain`, `--sweep-every`, `--lease`: a duration of at least a second.
pub(super) fn parse_duration(s: &str) -> Result<std::time::Duration, String> {
    const FORM: &str = "a duration such as 30d, 12h, 90min or 45s, at least 1s";
    match humantime::parse_duration(s.trim()) {
        Ok(d) if d >= std::time::Duration::from_secs(1) => Ok(d),
        _ => Err(FORM.to_owned()),
    }
}

/// `--max-disk`: bytes, or a number with a unit (kB, MB, GB, TB powers of
/// 1000; KiB, MiB, GiB, TiB powers of 1024), at least 1 byte.
fn parse_size(s: &str) -> Result<u64, String> {
    const FORM: &str = "a size such as 500MB, 20GiB or 1000000 (bytes), at least 1 byte";
    let s = s.trim();
    let split = s
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(s.len());
    let (number, unit) = s.split_at(split);
    let unit: u64 = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1,
        "k" | "kb" => 1000,
        "m" | "mb" => 1000_u64.pow(2),
        "g" | "gb" => 1000_u64.pow(3),
        "t" | "tb" => 1000_u64.pow(4),
        "kib" => 1 << 10,
        "mib" => 1 << 20,
        "gib" => 1 << 30,
        "tib" => 1 << 40,
        _ => return Err(FORM.to_owned()),
    };
    let n: f64 = number.parse().map_err(|_| FORM.to_owned())?;
    let bytes = n * unit as f64;
    if !(1.0..=u64::MAX as f64).contains(&bytes) {
        return Err(FORM.to_owned());
    }
    Ok(bytes as u64)
}

#[cfg(test)]
mod retention_flag_tests {
    use super::*;

    #[test]
    fn sizes_and_durations() {
        assert_eq!(parse_size("1000000"), Ok(1_000_000));
        assert_eq!(parse_size("500MB"), Ok(500_000_000));
        assert_eq!(parse_size("1.5 GiB"), Ok(1_610_612_736));
        assert_eq!(parse_size("2kib"), Ok(2048));
        for bad in ["", "0", "-1", "10 parsecs", "MB", "1e3", "0.1"] {
            assert!(parse_size(bad).is_err(), "{bad}");
        }
        assert_eq!(
            parse_duration("12h"),
            Ok(std::time::Duration::from_secs(43_200))
        );
        assert_eq!(
            parse_duration("30d"),
            Ok(std::time::Duration::from_secs(2_592_000))
        );
        for bad in ["", "0s", "500ms", "soon", "12"] {
            assert!(parse_duration(bad).is_err(), "{bad}");
        }
        assert_eq!(
            parse_heartbeat("250ms"),
            Ok(std::time::Duration::from_millis(250))
        );
        for bad in ["", "0s", "99ms", "often"] {
            assert!(parse_heartbeat(bad).is_err(), "{bad}");
        }
    }
}
