//! The built-in example maps over HTTP, so a first request needs no files:
//! `GET /v1/examples` lists them, `GET /v1/examples/{name}.png` renders one.
//!
//! Not a map editor: the patterns are `maps::examples`; only their pixel
//! size is a parameter.

use super::AppState;
use super::cpu::CpuError;
use super::extract::{ApiPath, ApiQuery};
use super::problem::ApiError;
use super::respond::{Caching, not_modified, representation};
use crate::maps::examples as ex;
use axum::Json;
use axum::extract::State;
use axum::http::HeaderMap;
use axum::response::Response;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

/// One built-in example map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ExampleMap {
    /// Name to use in URLs and in JSON plan requests.
    pub name: String,
    /// `density` or `direction`.
    pub kind: String,
    pub description: String,
    /// URL of the PNG (`?size=PX` to choose its side).
    pub href: String,
}

/// The catalogue.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ExampleList {
    pub examples: Vec<ExampleMap>,
}

/// Default side of a rendered example, px.
pub const DEFAULT_SIZE: u32 = 256;

/// Query of `GET /v1/examples/{name}.png`, for the spec: the handler reads
/// it by hand (`size_from_pairs`), refusing a misspelt `size` rather than
/// serving the default size.
#[derive(Debug, IntoParams)]
#[into_params(parameter_in = Query)]
#[allow(dead_code)]
pub struct SizeQuery {
    /// Side of the square PNG in pixels (default 256, or the server's PNG
    /// side limit when smaller; at most that limit, `--max-image-px`,
    /// 2048 by default).
    #[param(minimum = 1, maximum = 2048)]
    pub size: Option<u32>,
}

/// The example maps.
#[utoipa::path(
    get,
    path = "/v1/examples",
    tag = "examples",
    responses(
        (status = 200, description = "the built-in example maps", body = ExampleList),
        (status = 401, description = "API keys are on and no valid bearer token was sent", body = super::Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn list() -> Json<ExampleList> {
    Json(ExampleList {
        examples: ex::EXAMPLES
            .iter()
            .map(|e| ExampleMap {
                name: e.name.into(),
                kind: match e.kind {
                    ex::ExampleKind::Density => "density".into(),
                    ex::ExampleKind::Direction => "direction".into(),
                },
                description: e.description.into(),
                href: format!("/v1/examples/{}.png", e.name),
            })
            .collect(),
    })
}

/// Largest example side this server renders: the example generator's and
/// the PNG decoder's limits, so every example can be sent back as a map.
pub fn max_size(state: &AppState) -> u32 {
    let d = &state.config.limits.decode;
    ex::MAX_SIZE_PX.min(d.max_width).min(d.max_height)
}

/// The side an example is rendered at when the request names none:
/// [`DEFAULT_SIZE`], or the server's PNG side limit when that is smaller
/// (a server limited to 100 px must not refuse its own default).
pub fn default_size(state: &AppState) -> u32 {
    DEFAULT_SIZE.min(max_size(state))
}

/// `size` read from the query's pairs by hand, so that an unknown,
/// repeated or ill-typed parameter is named with its limit (serde's query
/// rejection says "invalid digit found in string" for `size=-1`, and names
/// only `query` for a repeated `size`). The range itself is checked by
/// [`render`].
fn size_from_pairs(pairs: Vec<(String, String)>, max: u32) -> Result<Option<u32>, ApiError> {
    let mut size = None;
    for (name, value) in pairs {
        if name != "size" {
            return Err(ApiError::bad_request(
                "bad_query_parameter",
                Some(&name),
                format!("unknown query parameter `{name}`; expected size"),
            ));
        }
        if size.is_some() {
            return Err(ApiError::bad_request(
                "bad_query_parameter",
                Some("size"),
                "query parameter `size` given more than once",
            ));
        }
        let shown: String = value.chars().take(64).collect();
        size = Some(value.parse::<u32>().map_err(|_| {
            ApiError::invalid(
                "size_out_of_range",
                "size",
                Some(format!("1..={max} px")),
                format!("size: `{shown}` is not an integer in 1..={max}"),
            )
        })?);
    }
    Ok(size)
}

/// Render example `name` at `size` px on the CPU pool.
pub async fn render(
    state: &AppState,
    name: &str,
    size: u32,
    field: &str,
) -> Result<Vec<u8>, ApiError> {
    if ex::find(name).is_none() {
        return Err(ApiError::not_found(format!("example map `{name}`")));
    }
    let max = max_size(state);
    if size == 0 || size > max {
        return Err(ApiError::invalid(
            "size_out_of_range",
            field,
            Some(format!("1..={max} px")),
            format!("{field}: {size} px is outside 1..={max}"),
        ));
    }
    let owned = name.to_string();
    let deadline = state.config.limits.plan_timeout;
    state
        .cpu
        .run(deadline, move |_| ex::png(&owned, size))
        .await
        .map_err(|e| cpu_error(state, e))?
        .map_err(|e| ApiError::invalid("bad_example", field, None, e.to_string()))
}

/// A CPU pool failure as an HTTP error.
pub fn cpu_error(state: &AppState, e: CpuError) -> ApiError {
    let retry_after_s = state.config.limits.retry_after_s;
    match e {
        CpuError::Saturated { slots, queue } => ApiError::Overloaded {
            slots,
            queue,
            retry_after_s,
        },
        CpuError::Deadline { deadline } => ApiError::invalid(
            "deadline_exceeded",
            "params",
            Some(format!("{} s of run time", deadline.as_secs_f64())),
            format!(
                "the work ran longer than the server's limit of {} s and was cancelled; ask for less (fewer points, smaller maps)",
                deadline.as_secs_f64()
            ),
        ),
        CpuError::QueueTimeout { waited } => ApiError::Unavailable {
            detail: format!(
                "every CPU slot stayed busy for {} s (the server's plan deadline), so the work did not start; retry later",
                waited.as_secs_f64()
            ),
            retry_after_s,
        },
        CpuError::ShuttingDown => ApiError::Unavailable {
            detail: "the server is shutting down".into(),
            retry_after_s,
        },
        CpuError::Panicked(msg) => ApiError::Internal(msg),
    }
}

/// One example map as a PNG.
#[utoipa::path(
    get,
    path = "/v1/examples/{name}.png",
    tag = "examples",
    params(("name" = String, Path, description = "example name, see `GET /v1/examples`"), SizeQuery),
    responses(
        (status = 200, description = "the map", content_type = "image/png", body = [u8],
         headers(("ETag" = String), ("Cache-Control" = String))),
        (status = 304, description = "not modified (If-None-Match)"),
        (status = 412, description = "If-Match names no current representation", body = super::Problem, content_type = "application/problem+json"),
        (status = 400, description = "malformed query", body = super::Problem, content_type = "application/problem+json"),
        (status = 401, description = "missing or invalid bearer token", body = super::Problem, content_type = "application/problem+json"),
        (status = 404, description = "no such example", body = super::Problem, content_type = "application/problem+json"),
        (status = 422, description = "size out of range", body = super::Problem, content_type = "application/problem+json"),
        (status = 503, description = "CPU queue full", body = super::Problem, content_type = "application/problem+json",
         headers(("Retry-After" = u64))),
    ),
    security((), ("bearer" = []))
)]
pub async fn png(
    State(state): State<AppState>,
    ApiPath(file): ApiPath<String>,
    ApiQuery(pairs): ApiQuery<Vec<(String, String)>>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let name = file
        .strip_suffix(".png")
        .ok_or_else(|| ApiError::not_found(format!("`{file}` (example URLs end in .png)")))?;
    let size = size_from_pairs(pairs, max_size(&state))?.unwrap_or_else(|| default_size(&state));
    // The generators are fixed per build, so the tag is known before
    // rendering and a revalidation costs no CPU.
    let etag = format!("\"ex-{name}-{size}-{}\"", env!("CARGO_PKG_VERSION"));
    let bytes = if not_modified(&headers, &etag) && ex::find(name).is_some() {
        Vec::new()
    } else {
        render(&state, name, size, "size").await?
    };
    Ok(representation(
        &headers,
        "image/png",
        Some(&format!("{name}-{size}.png")),
        &etag,
        Caching::Public {
            max_age_s: 86_400,
            behind_keys: !state.config.api_keys.is_empty(),
        },
        bytes,
    ))
}
