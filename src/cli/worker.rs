//! `quadtune worker`: runs the jobs of a shared store, serves no HTTP.

use clap::Args;
use std::path::PathBuf;
use std::sync::Arc;

use super::serve::{LogFormat, init_logging, node_options, parse_duration, parse_heartbeat};
use super::{CliError, CliResult, named, usage};
use crate::api::tuning::TuningEngine;
use crate::api::{Engine, WorkerConfig, limits, shutdown_signal, work_with_store};

#[derive(Args)]
pub struct WorkerArgs {
    /// The job store the API nodes use: sqlite:PATH (a database file on
    /// this host) or postgres://USER:PASSWORD@HOST[:PORT]/DATABASE.
    /// Default: sqlite:DATA/quadtune.db.
    #[arg(
        long,
        value_name = "STORE",
        env = "QUADTUNE_STORE",
        hide_env_values = true
    )]
    store: Option<String>,
    /// Data directory for the run directories of the jobs it runs; the API
    /// nodes serve results from theirs, so on one host they share it.
    #[arg(long, default_value = "runs")]
    data: PathBuf,
    /// Jobs run at once (each uses every core through rayon).
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    jobs: usize,
    /// Runs of a job before one interrupted by a crash (or SIGKILL) on each
    /// of them fails instead of running again.
    #[arg(long, value_name = "N", default_value_t = limits::DEFAULT_MAX_ATTEMPTS, allow_negative_numbers = true)]
    max_attempts: u32,
    /// How long a claim holds a job without a heartbeat; a job whose lease
    /// expires (this process died or was cut off) is claimed again.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration, default_value = "30s")]
    lease: std::time::Duration,
    /// Time between two heartbeats of a running job (at most half the lease);
    /// a cancel submitted on any API node arrives with the next one.
    #[arg(long, value_name = "DURATION", value_parser = parse_heartbeat, default_value = "5s")]
    heartbeat: std::time::Duration,
    /// Log lines on stderr as text or as one JSON object a line; the levels
    /// come from RUST_LOG (default: info).
    #[arg(long, default_value = "text", value_parser = named::<LogFormat>())]
    log_format: LogFormat,
}

pub fn run_worker(args: WorkerArgs) -> CliResult {
    if args.jobs == 0 {
        return Err(usage(
            "--jobs: must be at least 1 (a worker that runs no jobs does nothing)",
        ));
    }
    let store = node_options(
        args.max_attempts,
        args.lease,
        args.heartbeat,
        args.store.as_deref(),
    )?;
    init_logging(args.log_format)?;
    let config = WorkerConfig {
        data_dir: args.data,
        store,
        jobs: args.jobs,
        max_attempts: args.max_attempts,
        lease: args.lease,
        heartbeat: args.heartbeat,
    };
    // Jobs arrive resolved (objective copied in, limits checked by the API
    // node that took them): the engine only runs them.
    let engine: Arc<dyn Engine> = Arc::new(TuningEngine {
        objectives_dir: None,
        max_flights: u64::MAX,
    });
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let store =
            super::serve::open_data_and_store(&config.data_dir, config.store.as_ref()).await?;
        work_with_store(config, engine, store, shutdown_signal())
            .await
            .map_err(|e| CliError::Failed(e.into()))
    })
}
