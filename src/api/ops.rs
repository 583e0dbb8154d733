//! Operations endpoints: liveness, readiness and Prometheus metrics. They
//! stay open when API keys are on.
//!
//! Not a status page: readiness checks only what decides whether this
//! replica should get traffic (store reachable, CPU queue not full, not
//! draining).

use super::AppState;
use super::problem::ApiError;
use axum::Json;
use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Liveness or readiness.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Health {
    /// `ok` (alive) or `ready`.
    pub status: String,
    /// The running version.
    pub version: String,
}

/// The process is alive.
#[utoipa::path(
    get,
    path = "/healthz",
    tag = "operations",
    responses((status = 200, description = "alive", body = Health))
)]
pub async fn healthz() -> Json<Health> {
    Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
    })
}

/// The replica can take traffic: the store answers, the CPU queue has room
/// and shutdown has not begun.
#[utoipa::path(
    get,
    path = "/readyz",
    tag = "operations",
    responses(
        (status = 200, description = "ready", body = Health),
        (status = 503, description = "not ready (store down, overloaded or draining)", body = super::Problem,
         content_type = "application/problem+json", headers(("Retry-After" = u64, description = "seconds")))
    )
)]
pub async fn readyz(State(s): State<AppState>) -> Result<Json<Health>, ApiError> {
    let retry_after_s = s.config.limits.retry_after_s;
    if s.draining.is_set() {
        return Err(ApiError::Unavailable {
            detail: "shutting down".into(),
            retry_after_s,
        });
    }
    if let Err(e) = s.store.ping().await {
        tracing::warn!(error = %e, "store unreachable");
        return Err(ApiError::Unavailable {
            detail: "the store does not answer".into(),
            retry_after_s,
        });
    }
    if s.cpu.saturated() {
        return Err(ApiError::Overloaded {
            slots: s.cpu.slots(),
            queue: s.cpu.queue_capacity(),
            retry_after_s,
        });
    }
    Ok(Json(Health {
        status: "ready".into(),
        version: env!("CARGO_PKG_VERSION").into(),
    }))
}

/// Prometheus text exposition format 0.0.4.
#[utoipa::path(
    get,
    path = "/metrics",
    tag = "operations",
    responses((status = 200, description = "metrics", body = String, content_type = "text/plain; version=0.0.4"))
)]
pub async fn metrics(State(s): State<AppState>) -> impl IntoResponse {
    let (plans, bytes) = match (s.store.count_plans().await, s.store.total_bytes().await) {
        (Ok(p), Ok(b)) => (p as f64, b as f64),
        _ => (f64::NAN, f64::NAN),
    };
    let text = s.metrics.render(&[
        (
            "anistitch_cpu_queue_depth",
            "CPU jobs admitted and waiting for a slot.",
            s.cpu.queued() as f64,
        ),
        (
            "anistitch_cpu_running",
            "CPU jobs running.",
            s.cpu.running() as f64,
        ),
        (
            "anistitch_cpu_slots",
            "CPU slots configured.",
            s.cpu.slots() as f64,
        ),
        ("anistitch_store_plans", "Plans stored.", plans),
        ("anistitch_store_bytes", "Bytes stored for plans.", bytes),
    ]);
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
}
