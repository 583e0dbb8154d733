//! `anistitch serve`: run the HTTP service. Flags and environment become a
//! [`ServiceConfig`]; logging, signals and the tokio runtime are set up
//! here, the service itself is `anistitch::api`.
//!
//! Not the service: no handler or limit logic lives here.

use super::{CliError, CliResult};
use anistitch::api::{self, Retention, ServiceConfig, ServiceLimits};
use clap::{Args, ValueEnum};
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum LogFormat {
    Text,
    Json,
}

#[derive(Args, Debug)]
pub struct ServeArgs {
    /// Address to listen on (port 0 picks a free port).
    #[arg(long, env = "ANISTITCH_BIND", default_value = "127.0.0.1:8080")]
    bind: SocketAddr,
    /// Data directory (the SQLite store).
    #[arg(long, env = "ANISTITCH_DATA", default_value = "anistitch-data")]
    data: PathBuf,
    /// Origin allowed by CORS (repeat, or `*`); none by default.
    #[arg(
        long = "cors-origin",
        env = "ANISTITCH_CORS_ORIGINS",
        value_delimiter = ','
    )]
    cors_origin: Vec<String>,
    /// API keys, comma-separated; when set, /v1 needs `Authorization: Bearer KEY`.
    #[arg(
        long = "api-keys",
        env = "ANISTITCH_API_KEYS",
        value_delimiter = ',',
        hide_env_values = true
    )]
    api_keys: Vec<String>,
    /// File of API keys, one per line (`#` comments allowed).
    #[arg(long, env = "ANISTITCH_API_KEYS_FILE")]
    api_keys_file: Option<PathBuf>,
    /// Largest request body, MiB.
    #[arg(long, default_value_t = 32)]
    max_body_mib: usize,
    /// Largest PNG side, px (width and height).
    #[arg(long, default_value_t = 2048)]
    max_image_px: u32,
    /// Largest decoder allocation per PNG, MiB.
    #[arg(long, default_value_t = 256)]
    max_image_alloc_mib: u64,
    /// Most sample points per plan.
    #[arg(long, default_value_t = 100_000)]
    max_points: usize,
    /// Seconds a plan may run before it is cancelled (and wait for a CPU
    /// slot before it is refused with 503).
    #[arg(long, default_value_t = 30.0)]
    plan_timeout_s: f64,
    /// Seconds a client may take to send a request's headers, and again
    /// its body; also how long an idle keep-alive connection stays open.
    #[arg(long, default_value_t = 30.0)]
    read_timeout_s: f64,
    /// Plans running at once (default: the number of cores).
    #[arg(long)]
    cpu_slots: Option<usize>,
    /// Plans allowed to wait for a slot; beyond that, 503 + Retry-After.
    #[arg(long, default_value_t = 32)]
    cpu_queue: usize,
    /// Hours a plan and its files are kept.
    #[arg(long, default_value_t = 168.0)]
    ttl_hours: f64,
    /// Cap on stored plan bytes, MiB (oldest plans go first).
    #[arg(long, default_value_t = 1024)]
    store_max_mib: u64,
    /// Seconds in-flight requests get to finish after SIGTERM.
    #[arg(long, default_value_t = 60.0)]
    shutdown_grace_s: f64,
    /// Log format on stderr.
    #[arg(long, value_enum, default_value = "text")]
    log_format: LogFormat,
    #[command(flatten)]
    jobs: super::jobs::JobServeArgs,
}

fn seconds(arg: &str, v: f64, max: f64) -> Result<Duration, CliError> {
    if v.is_finite() && v > 0.0 && v <= max {
        Ok(Duration::from_secs_f64(v))
    } else {
        Err(CliError::new(arg, format!("{v} is outside (0, {max}]")))
    }
}

fn config(a: &ServeArgs) -> Result<ServiceConfig, CliError> {
    let defaults = ServiceLimits::default();
    let mib = 1024 * 1024;
    if a.max_body_mib == 0 || a.max_body_mib > 4096 {
        return Err(CliError::new(
            "--max-body-mib",
            format!("{} is outside 1..=4096", a.max_body_mib),
        ));
    }
    // Zero would refuse every PNG or every plan while /readyz says ready.
    if a.max_image_alloc_mib == 0 || a.max_image_alloc_mib > 1 << 20 {
        return Err(CliError::new(
            "--max-image-alloc-mib",
            format!("{} is outside 1..=1048576", a.max_image_alloc_mib),
        ));
    }
    if a.store_max_mib == 0 || a.store_max_mib > 1 << 30 {
        return Err(CliError::new(
            "--store-max-mib",
            format!("{} is outside 1..=1073741824", a.store_max_mib),
        ));
    }
    if a.max_image_px == 0 || a.max_image_px > 65_535 {
        return Err(CliError::new(
            "--max-image-px",
            format!("{} is outside 1..=65535", a.max_image_px),
        ));
    }
    // Keys named by where they came from, and a source that was given but
    // holds no key refused: silently serving /v1 open to an operator who
    // asked for keys is the worst reading of a typo.
    const KEYS_ARG: &str = "--api-keys (or ANISTITCH_API_KEYS)";
    let mut keys = Vec::new();
    if !a.api_keys.is_empty() {
        for k in a.api_keys.iter().map(|k| k.trim()) {
            if k.is_empty() {
                continue;
            }
            if let Some(problem) = api::auth::key_problem(k) {
                return Err(CliError::new(KEYS_ARG, problem));
            }
            keys.push(k.to_string());
        }
        if keys.is_empty() {
            return Err(CliError::new(
                KEYS_ARG,
                "no key given (only empty items); give at least one key, or leave it unset to serve /v1 without keys",
            ));
        }
    }
    if let Some(path) = &a.api_keys_file {
        let text = std::fs::read_to_string(path).map_err(|e| {
            CliError::new(
                "--api-keys-file",
                format!("cannot read {}: {e}", path.display()),
            )
        })?;
        let from_file = api::auth::parse_key_file(&text)
            .map_err(|e| CliError::new("--api-keys-file", format!("{}: {e}", path.display())))?;
        if from_file.is_empty() {
            return Err(CliError::new(
                "--api-keys-file",
                format!(
                    "{} holds no key (only blank or # lines); put one key per line, or leave the option out to serve /v1 without keys",
                    path.display()
                ),
            ));
        }
        keys.extend(from_file);
    }
    let cfg = ServiceConfig {
        bind: a.bind,
        data_dir: a.data.clone(),
        limits: ServiceLimits {
            max_body_bytes: a.max_body_mib * mib,
            decode: anistitch::DecodeLimits {
                max_bytes: a.max_body_mib * mib,
                max_width: a.max_image_px,
                max_height: a.max_image_px,
                max_alloc: a.max_image_alloc_mib.saturating_mul(mib as u64),
            },
            max_points: a.max_points,
            plan_timeout: seconds("--plan-timeout-s", a.plan_timeout_s, 86_400.0)?,
            cpu_slots: a.cpu_slots.unwrap_or(defaults.cpu_slots),
            cpu_queue: a.cpu_queue,
            retry_after_s: defaults.retry_after_s,
            read_timeout: seconds("--read-timeout-s", a.read_timeout_s, 3600.0)?,
        },
        retention: Retention {
            ttl: seconds("--ttl-hours", a.ttl_hours * 3600.0, 3600.0 * 24.0 * 3650.0).map_err(
                |_| {
                    CliError::new(
                        "--ttl-hours",
                        format!("{} is outside (0, 87600]", a.ttl_hours),
                    )
                },
            )?,
            max_bytes: a.store_max_mib.saturating_mul(mib as u64),
            ..Retention::default()
        },
        cors_origins: a.cors_origin.clone(),
        api_keys: keys,
        shutdown_grace: seconds("--shutdown-grace-s", a.shutdown_grace_s, 3600.0)?,
        database: a.jobs.database.clone(),
        jobs: a.jobs.config()?,
    };
    cfg.validate().map_err(|e| {
        let arg = match e.field {
            "max_points" => "--max-points",
            "cpu_slots" => "--cpu-slots",
            "cpu_queue" => "--cpu-queue",
            "api_keys" => KEYS_ARG,
            "cors_origin" => "--cors-origin",
            _ => "serve",
        };
        CliError::new(arg, e)
    })?;
    Ok(cfg)
}

fn init_logging(format: LogFormat) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    use std::io::IsTerminal;
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}

/// Resolves on Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}

pub fn run(a: ServeArgs) -> CliResult {
    let cfg = config(&a)?;
    init_logging(a.log_format);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::new("serve", format!("cannot start the runtime: {e}")))?;
    rt.block_on(async move {
        let state = api::AppState::new(cfg.clone()).await.map_err(|e| {
            // Plans and jobs live in --database when one is given, and in
            // the SQLite file under --data otherwise.
            let arg = match &e {
                api::ServeError::Store(_) | api::ServeError::Jobs(_)
                    if a.jobs.database.is_some() =>
                {
                    "--database"
                }
                api::ServeError::Config(_) => "serve",
                _ => "--data",
            };
            CliError::new(arg, e)
        })?;
        let listener = tokio::net::TcpListener::bind(cfg.bind)
            .await
            .map_err(|e| CliError::new("--bind", format!("cannot listen on {}: {e}", cfg.bind)))?;
        let addr = listener
            .local_addr()
            .map_err(|e| CliError::new("--bind", e))?;
        // One machine-readable line on stdout, for scripts that bind port 0.
        println!("listening on http://{addr}");
        let _ = std::io::stdout().flush();
        tracing::info!(
            %addr,
            data = %cfg.data_dir.display(),
            api_keys = cfg.api_keys.len(),
            "listening; {}",
            if cfg.api_keys.is_empty() {
                "/v1 needs no API key"
            } else {
                "/v1 needs an API key"
            }
        );
        api::serve(listener, state, shutdown_signal())
            .await
            .map_err(|e| CliError::new("serve", e))
    })
}
