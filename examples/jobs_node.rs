//! A service node for the job crash and scale-out tests: the real
//! `anistitch::api` server (store, router, job system on SQLite or
//! PostgreSQL) whose only job kind is a deterministic counter that
//! checkpoints every generation and records where each attempt started.
//!
//! Not a product binary: `anistitch serve` is. This exists so the tests can
//! `kill -9` a real server process mid-job without depending on how long a
//! particular optimization takes.
//!
//! Usage: `jobs_node --data DIR [--database postgres://…]`; prints
//! `listening on http://ADDR` on stdout.

use anistitch::api::{AppState, ServiceConfig};
use anistitch::jobs::{
    Artefact, Checkpoint, JobError, JobInput, JobKind, JobRunner, JobsConfig, Progress, RunContext,
    RunFailure, RunOutput,
};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CountParams {
    generations: u64,
    ms_per_generation: u64,
}

#[derive(Default, Serialize, Deserialize)]
struct CountState {
    history: Vec<u64>,
    starts: Vec<u64>,
}

struct CountRunner;

impl JobRunner for CountRunner {
    fn kind(&self) -> JobKind {
        JobKind::Optimize
    }
    fn validate(&self, input: JobInput) -> Result<JobInput, JobError> {
        let p: CountParams = serde_json::from_value(input.params)
            .map_err(|e| JobError::invalid("params", e.to_string()))?;
        if p.generations == 0 || p.generations > 10_000 || p.ms_per_generation > 10_000 {
            return Err(JobError::invalid("generations", "outside 1..=10000"));
        }
        Ok(JobInput {
            params: serde_json::to_value(p).expect("serialises"),
            files: input.files,
        })
    }
    fn planned_generations(&self, input: &JobInput) -> u64 {
        input.params["generations"].as_u64().unwrap_or(0)
    }
    fn run(&self, input: &JobInput, ctx: RunContext<'_>) -> Result<RunOutput, RunFailure> {
        let p: CountParams = serde_json::from_value(input.params.clone())
            .map_err(|e| RunFailure::Failed(e.to_string()))?;
        let mut state: CountState = match &ctx.resume {
            Some(cp) => {
                serde_json::from_slice(&cp.state).map_err(|e| RunFailure::Failed(e.to_string()))?
            }
            None => CountState::default(),
        };
        let start = state.history.last().copied().unwrap_or(0);
        state.starts.push(start);
        let t0 = Instant::now();
        for g in start..p.generations {
            if ctx.cancel.load(Ordering::Relaxed) {
                break;
            }
            std::thread::sleep(Duration::from_millis(p.ms_per_generation));
            state.history.push(g + 1);
            (ctx.progress)(Progress::new(
                g + 1,
                p.generations,
                g + 1,
                Some(1.0 / (g + 1) as f64),
                None,
                t0.elapsed().as_millis() as u64,
            ));
            (ctx.checkpoint)(Checkpoint {
                generation: g + 1,
                state: serde_json::to_vec(&state).expect("serialises"),
            });
        }
        if state.history.is_empty() {
            return Err(RunFailure::Stopped);
        }
        Ok(RunOutput {
            result: serde_json::to_value(&state).expect("serialises"),
            artefacts: vec![Artefact {
                name: "history.json".into(),
                content_type: "application/json".into(),
                bytes: serde_json::to_vec(&state).expect("serialises"),
            }],
        })
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut cfg = ServiceConfig {
        bind: "127.0.0.1:0".parse().expect("address"),
        jobs: JobsConfig {
            heartbeat: Duration::from_secs(1),
            lease: Duration::from_secs(2),
            poll_interval: Duration::from_millis(100),
            progress_interval: Duration::from_millis(250),
            ..JobsConfig::default()
        },
        shutdown_grace: Duration::from_secs(2),
        ..ServiceConfig::default()
    };
    while let Some(a) = args.next() {
        let v = args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--data" => cfg.data_dir = v.into(),
            "--database" => cfg.database = Some(v),
            _ => panic!("unknown argument {a}"),
        }
    }
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    rt.block_on(async move {
        let state = AppState::with_job_runners(cfg.clone(), vec![Arc::new(CountRunner)])
            .await
            .expect("state");
        let listener = tokio::net::TcpListener::bind(cfg.bind).await.expect("bind");
        println!(
            "listening on http://{}",
            listener.local_addr().expect("addr")
        );
        let _ = std::io::stdout().flush();
        anistitch::api::serve(listener, state, async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
        .expect("serve");
    });
}
