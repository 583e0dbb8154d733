//! The HTTP service: an axum router over the library, with its store,
//! limits, metrics, keys and OpenAPI document.
//!
//! This module (with `jobs`) is the only part of the crate that knows HTTP,
//! JSON DTOs, SQL and tokio. It computes nothing itself: handlers decode and
//! validate input, hand CPU work to the bounded [`cpu::CpuPool`] (blocking
//! threads, never the async runtime), and store and serve the results.
//! Every error, extractor rejections, 404 and 405 included, leaves as
//! `application/problem+json` ([`problem`]).

pub mod auth;
pub mod config;
pub mod cpu;
pub mod examples;
pub mod extract;
pub mod jobs;
pub mod metrics;
pub mod openapi;
pub mod ops;
pub mod plans;
pub mod problem;
pub mod respond;
pub mod store;

pub use config::{ConfigError, Retention, ServiceConfig, ServiceLimits};
pub use problem::{ApiError, Problem};
pub use store::Store;

use axum::Router;
use axum::extract::{DefaultBodyLimit, FromRef};
use axum::http::{HeaderName, HeaderValue, Method, Request, header};
use axum::middleware::from_fn_with_state;
use axum::routing::get;
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tokio::net::TcpListener;
use tower::ServiceBuilder;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::timeout::RequestBodyTimeoutLayer;
use tower_http::trace::{DefaultOnResponse, TraceLayer};

/// Everything a handler can reach. Cheap to clone; new subsystems (jobs)
/// add a field here.
#[derive(Clone, FromRef)]
pub struct AppState {
    pub config: Arc<ServiceConfig>,
    pub store: Store,
    pub cpu: cpu::CpuPool,
    pub metrics: metrics::Metrics,
    pub keys: auth::ApiKeys,
    /// Raised when shutdown starts: `/readyz` turns 503 so balancers drain us.
    pub draining: Draining,
    /// Durable jobs (`/v1/jobs`), on the same database as the store.
    pub jobs: crate::jobs::JobSystem,
}

/// Shutdown has begun.
#[derive(Clone, Default)]
pub struct Draining(pub Arc<AtomicBool>);

impl Draining {
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// Why the service could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("configuration: {0}")]
    Config(#[from] ConfigError),
    #[error("store: {0}")]
    Store(#[from] store::StoreError),
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: String,
        source: std::io::Error,
    },
    #[error("server: {0}")]
    Io(#[from] std::io::Error),
    #[error("jobs: {0}")]
    Jobs(#[from] crate::jobs::JobError),
}

impl AppState {
    /// Validate the configuration and open the store.
    pub async fn new(config: ServiceConfig) -> Result<Self, ServeError> {
        let runners = crate::jobs::kinds::available(config.limits.decode);
        Self::with_job_runners(config, runners).await
    }

    /// [`AppState::new`] with the given job kinds (tests plug in their own).
    pub async fn with_job_runners(
        config: ServiceConfig,
        runners: Vec<Arc<dyn crate::jobs::JobRunner>>,
    ) -> Result<Self, ServeError> {
        config.validate()?;
        let store = Store::open(
            config.database.as_deref(),
            &config.data_dir,
            config.retention.clone(),
        )
        .await?;
        let jobs = crate::jobs::open(
            config.database.as_deref(),
            &config.data_dir,
            config.jobs.clone(),
            runners,
        )
        .await?;
        Ok(AppState {
            jobs,
            cpu: cpu::CpuPool::new(config.limits.cpu_slots, config.limits.cpu_queue),
            keys: auth::ApiKeys::new(&config.api_keys),
            config: Arc::new(config),
            store,
            metrics: metrics::Metrics::default(),
            draining: Draining::default(),
        })
    }
}

/// Header carrying the request id, in and out.
pub const REQUEST_ID: HeaderName = HeaderName::from_static("x-request-id");

/// The routes under `/v1`, behind the API keys.
fn v1_routes() -> Router<AppState> {
    Router::new()
        .route("/v1/examples", get(examples::list))
        .route("/v1/examples/{file}", get(examples::png))
        .merge(plans::routes())
        .merge(jobs::routes())
}

/// The complete application.
pub fn router(state: AppState) -> Router {
    let limits = &state.config.limits;
    let open = Router::new()
        .route("/healthz", get(ops::healthz))
        .route("/readyz", get(ops::readyz))
        .route("/metrics", get(ops::metrics))
        .merge(utoipa_swagger_ui::SwaggerUi::new("/docs").url("/openapi.json", openapi::spec()));
    let cors = cors_layer(&state.config.cors_origins);
    let layers = ServiceBuilder::new()
        // Before (outside) both request-id layers: they see only a usable id.
        .layer(axum::middleware::from_fn(drop_unusable_request_id))
        .layer(SetRequestIdLayer::new(REQUEST_ID, MakeRequestUuid))
        .layer(
            TraceLayer::new_for_http()
                .make_span_with(|req: &Request<_>| {
                    let id = req
                        .headers()
                        .get(REQUEST_ID)
                        .and_then(|v| v.to_str().ok())
                        .unwrap_or("-");
                    tracing::info_span!(
                        "request",
                        method = %req.method(),
                        path = %req.uri().path(),
                        request_id = %id
                    )
                })
                .on_response(DefaultOnResponse::new().level(tracing::Level::INFO)),
        )
        .layer(PropagateRequestIdLayer::new(REQUEST_ID))
        .layer(from_fn_with_state(state.metrics.clone(), metrics::track))
        .layer(axum::middleware::from_fn(problem::problem_net))
        .layer(from_fn_with_state(
            limits.max_body_bytes,
            problem::body_limit_problem,
        ))
        .layer(CatchPanicLayer::custom(problem::panic_response))
        .option_layer(cors)
        .layer(RequestBodyTimeoutLayer::new(limits.read_timeout))
        .layer(RequestBodyLimitLayer::new(limits.max_body_bytes))
        .layer(DefaultBodyLimit::max(limits.max_body_bytes));
    Router::new()
        .merge(v1_routes())
        .merge(open)
        .fallback(problem::not_found)
        .method_not_allowed_fallback(problem::method_not_allowed)
        // Inside CORS (which answers preflights itself) and the problem
        // layers; over the fallbacks too, which `route_layer` is not.
        .layer(from_fn_with_state(state.keys.clone(), auth::require_key))
        .layer(layers)
        .with_state(state)
}

/// Longest client request id kept (a UUID is 36 characters).
const MAX_REQUEST_ID_LEN: usize = 128;

/// A client's `x-request-id` is echoed and logged only when it is 1 to
/// [`MAX_REQUEST_ID_LEN`] visible ASCII characters; any other (a kilobyte,
/// control or non-ASCII bytes, given twice) is replaced by a fresh one, so
/// that logs and responses carry only ids a log search can match.
async fn drop_unusable_request_id(
    mut req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    let headers = req.headers();
    let mut all = headers.get_all(&REQUEST_ID).iter();
    let usable = match (all.next(), all.next()) {
        (Some(v), None) => {
            let b = v.as_bytes();
            (1..=MAX_REQUEST_ID_LEN).contains(&b.len()) && b.iter().all(u8::is_ascii_graphic)
        }
        (None, _) => true,
        _ => false,
    };
    if !usable {
        req.headers_mut().remove(&REQUEST_ID);
    }
    next.run(req).await
}

fn cors_layer(origins: &[String]) -> Option<CorsLayer> {
    if origins.is_empty() {
        return None;
    }
    let allow = if origins.iter().any(|o| o == "*") {
        AllowOrigin::any()
    } else {
        AllowOrigin::list(
            origins
                .iter()
                .filter_map(|o| HeaderValue::from_str(o).ok())
                .collect::<Vec<_>>(),
        )
    };
    Some(
        CorsLayer::new()
            .allow_origin(allow)
            .allow_methods([Method::GET, Method::POST, Method::DELETE, Method::OPTIONS])
            // Every request header the API reads: a browser cannot send
            // one the preflight does not allow (jobs' retries need
            // Idempotency-Key, their event streams Last-Event-ID).
            .allow_headers([
                header::CONTENT_TYPE,
                header::AUTHORIZATION,
                header::IF_MATCH,
                header::IF_NONE_MATCH,
                REQUEST_ID,
                HeaderName::from_static("idempotency-key"),
                HeaderName::from_static("last-event-id"),
            ])
            .expose_headers([
                header::LOCATION,
                header::ETAG,
                header::RETRY_AFTER,
                header::CONTENT_DISPOSITION,
                REQUEST_ID,
            ])
            .max_age(Duration::from_secs(600)),
    )
}

/// Serve `state` on `listener` until `shutdown` resolves, then stop
/// accepting, let in-flight requests (plans included) finish within the
/// configured grace, and close the store.
pub async fn serve<F>(listener: TcpListener, state: AppState, shutdown: F) -> Result<(), ServeError>
where
    F: Future<Output = ()> + Send + 'static,
{
    let sweeper = tokio::spawn(sweep_loop(state.store.clone()));
    let job_workers = state.jobs.start();
    let jobs = state.jobs.clone();
    let app = router(state.clone());
    let draining = state.draining.clone();
    let cpu = state.cpu.clone();
    let started = Arc::new(tokio::sync::Notify::new());
    let started_tx = started.clone();
    let signal = async move {
        shutdown.await;
        tracing::info!("shutdown requested: draining in-flight requests");
        draining.0.store(true, Ordering::SeqCst);
        cpu.close();
        // Running jobs stop at their next check and are released to the
        // next worker, resuming from their last checkpoint.
        jobs.shutdown();
        started_tx.notify_one();
    };
    let server = serve_connections(listener, app, signal, state.config.limits.read_timeout);
    let grace = state.config.shutdown_grace;
    let result = tokio::select! {
        r = server => r.map_err(ServeError::Io),
        _ = async { started.notified().await; tokio::time::sleep(grace).await } => {
            tracing::warn!(?grace, "grace period over: stopping with requests still in flight");
            // Their answers can no longer be sent: stop their work too,
            // or the process outlives the grace by as long as it runs.
            state.cpu.abort_running();
            Ok(())
        }
    };
    sweeper.abort();
    let _ = tokio::time::timeout(Duration::from_secs(10), job_workers).await;
    state.store.close().await;
    tracing::info!("stopped");
    result
}

/// Accept connections on `listener` and serve `app` on each (HTTP/1.1 and
/// HTTP/2) until `signal` resolves; then stop accepting and wait for the
/// open connections to finish their requests.
///
/// Not `axum::serve`: it gives hyper no timer, so hyper's header read
/// timeout never fires, and a client that sent half a request header kept
/// its connection (and a shutdown's whole grace period) for ever. Here a
/// client has `read_timeout` to send its headers, as it has to send its
/// body (`RequestBodyTimeoutLayer`).
async fn serve_connections(
    listener: TcpListener,
    app: Router,
    signal: impl Future<Output = ()>,
    read_timeout: Duration,
) -> std::io::Result<()> {
    use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
    use hyper_util::server::conn::auto::Builder;
    use hyper_util::server::graceful::GracefulShutdown;
    use hyper_util::service::TowerToHyperService;

    let graceful = GracefulShutdown::new();
    let mut signal = std::pin::pin!(signal);
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                // The peer gave up between SYN and accept: nothing to do.
                Err(e) if matches!(
                    e.kind(),
                    std::io::ErrorKind::ConnectionRefused
                        | std::io::ErrorKind::ConnectionAborted
                        | std::io::ErrorKind::ConnectionReset
                ) => continue,
                // Out of file descriptors and the like: wait instead of
                // spinning on the same error.
                Err(e) => {
                    tracing::warn!(error = %e, "accept failed; retrying in 1 s");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    continue;
                }
            },
            () = &mut signal => break,
        };
        let _ = stream.set_nodelay(true);
        let service = TowerToHyperService::new(app.clone());
        let mut builder = Builder::new(TokioExecutor::new());
        builder
            .http1()
            .timer(TokioTimer::new())
            .header_read_timeout(read_timeout);
        let conn = builder
            .serve_connection_with_upgrades(TokioIo::new(stream), service)
            .into_owned();
        let conn = graceful.watch(conn);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::debug!(error = %e, "connection ended with an error");
            }
        });
    }
    drop(listener);
    graceful.shutdown().await;
    Ok(())
}

/// Bind `config.bind`, then [`serve`].
pub async fn run<F>(config: ServiceConfig, shutdown: F) -> Result<(), ServeError>
where
    F: Future<Output = ()> + Send + 'static,
{
    let addr = config.bind;
    let state = AppState::new(config).await?;
    let listener = TcpListener::bind(addr)
        .await
        .map_err(|source| ServeError::Bind {
            addr: addr.to_string(),
            source,
        })?;
    tracing::info!(addr = %listener.local_addr()?, data = %state.config.data_dir.display(), "listening");
    serve(listener, state, shutdown).await
}

async fn sweep_loop(store: Store) {
    let every = store.retention().sweep_every;
    loop {
        match store.sweep(chrono::Utc::now()).await {
            Ok(s) if s.expired + s.evicted > 0 => {
                tracing::info!(expired = s.expired, evicted = s.evicted, "store swept")
            }
            Ok(_) => {}
            Err(e) => tracing::warn!(error = %e, "store sweep failed"),
        }
        tokio::time::sleep(every).await;
    }
}
