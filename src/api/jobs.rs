//! `/v1/jobs`: submit, list, get, watch (SSE), cancel, delete and collect
//! durable jobs over HTTP.
//!
//! Thin: handlers turn requests into [`crate::jobs::JobSystem`] calls and
//! records into the JSON job resource with links. Everything a job *is*
//! (states, leases, bounds, idempotency) lives in `crate::jobs`. Events are
//! read from the shared database, never from in-process channels, so any
//! replica can serve any job's stream.

use super::AppState;
use super::extract::{ApiPath, ApiQuery};
use super::problem::{ApiError, Problem, problem, problem_response};
use super::respond::{Caching, etag_of, representation};
use crate::jobs::{
    JobError, JobInput, JobKind, JobProblem, JobRecord, JobStatus, ListFilter, Progress,
    SubmitRequest,
};
use axum::Json;
use axum::extract::{FromRequest, Multipart, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use chrono::{TimeZone, Utc};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::convert::Infallible;
use std::time::Duration;
use utoipa::{IntoParams, ToSchema};

/// Seconds a client is told to wait before polling an unfinished job again.
const RETRY_ENQUEUED_S: u64 = 2;
const RETRY_PROCESSING_S: u64 = 1;
/// Largest page of `GET /v1/jobs`.
const MAX_PAGE: u32 = 100;
/// How often an event stream looks at the job row.
const EVENT_POLL: Duration = Duration::from_millis(250);
/// At most one progress event per this interval.
const EVENT_MIN_GAP: Duration = Duration::from_secs(1);
/// Names of uploaded map parts of a multipart submission.
const FILE_PARTS: [&str; 2] = ["density", "direction"];

/// Job progress counters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobProgress {
    /// Completed generations (steps for kinds without generations).
    pub generation: u64,
    pub max_generations: u64,
    /// Objective evaluations so far.
    pub evaluations: u64,
    /// Best objective value so far.
    pub best_loss: Option<f64>,
    /// CMA-ES step size.
    pub sigma: Option<f64>,
    /// Compute time so far, summed over attempts.
    pub elapsed_ms: u64,
    /// generation / max_generations, in [0, 1].
    pub fraction: f64,
}

impl From<Progress> for JobProgress {
    fn from(p: Progress) -> Self {
        JobProgress {
            generation: p.generation,
            max_generations: p.max_generations,
            evaluations: p.evaluations,
            best_loss: p.best_loss,
            sigma: p.sigma,
            elapsed_ms: p.elapsed_ms,
            fraction: p.fraction,
        }
    }
}

/// Where to go from a job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobLinks {
    #[serde(rename = "self")]
    pub self_: String,
    pub events: String,
    pub cancel: String,
    /// Present once the job has a result (succeeded, or stopped with its best so far).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result: Option<String>,
}

/// The job resource.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Job {
    /// Opaque, unguessable id (UUIDv7 hex).
    pub id: String,
    #[schema(value_type = String, example = "optimize")]
    pub kind: String,
    /// enqueued → processing → succeeded | failed | canceled
    #[schema(example = "processing")]
    pub status: String,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// When the finished job and its artefacts are forgotten.
    pub expires_at: Option<String>,
    pub deadline_seconds: u64,
    /// 1 on the first run; +1 each time a worker takes an interrupted job over.
    pub attempt: u32,
    pub cancel_requested: bool,
    pub progress: Option<JobProgress>,
    /// The failure as a problem object, when failed.
    pub error: Option<Problem>,
    pub links: JobLinks,
}

fn rfc3339(ms: i64) -> String {
    Utc.timestamp_millis_opt(ms)
        .single()
        .map(|t| t.to_rfc3339_opts(chrono::SecondsFormat::Millis, true))
        .unwrap_or_default()
}

fn problem_of(p: &JobProblem) -> Problem {
    Problem {
        type_: p.type_uri.clone(),
        title: p.title.clone(),
        status: p.status,
        detail: p.detail.clone(),
        code: p.code.clone(),
        field: None,
        limit: None,
    }
}

impl From<&JobRecord> for Job {
    fn from(j: &JobRecord) -> Self {
        let base = format!("/v1/jobs/{}", j.id);
        Job {
            id: j.id.clone(),
            kind: j.kind.as_str().into(),
            status: j.status.as_str().into(),
            created_at: rfc3339(j.created_ms),
            started_at: j.started_ms.map(rfc3339),
            finished_at: j.finished_ms.map(rfc3339),
            expires_at: j.expires_ms.map(rfc3339),
            deadline_seconds: j.deadline_seconds,
            attempt: j.attempt,
            cancel_requested: j.cancel_requested,
            progress: j.progress.clone().map(Into::into),
            error: j.error.as_ref().map(problem_of),
            links: JobLinks {
                events: format!("{base}/events"),
                cancel: format!("{base}/cancel"),
                result: j.result.is_some().then(|| format!("{base}/result")),
                self_: base,
            },
        }
    }
}

/// A page of jobs, newest first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobList {
    pub jobs: Vec<Job>,
    /// Pass as `after` for the next page; absent on the last page.
    pub next: Option<String>,
}

/// One artefact of a job's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ResultArtefact {
    pub name: String,
    pub href: String,
}

/// A job's result: the kind's summary (figures, weights…) and its files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobResult {
    pub id: String,
    pub kind: String,
    pub status: String,
    /// Kind-specific summary: for `optimize`, the before/after figures and
    /// the best maps' weights.
    #[schema(value_type = Object)]
    pub summary: serde_json::Value,
    pub artefacts: Vec<ResultArtefact>,
    pub links: JobLinks,
}

/// Body of `POST /v1/jobs` (JSON, or the `params` part of a multipart
/// upload). Besides these fields, the kind's own parameters, e.g. for
/// `optimize`: `scenario` (name) or `objective` (object), `method`,
/// `generations`, `population`, `k`, `seed`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[schema(example = json!({"kind": "optimize", "scenario": "table", "generations": 40, "seed": 2}))]
pub struct JobRequest {
    /// `optimize`, `calibrate` or `plan`.
    #[schema(example = "optimize")]
    pub kind: String,
    /// Run-time budget; the server's default and cap apply.
    #[schema(minimum = 1)]
    pub deadline_seconds: Option<u64>,
    #[serde(flatten)]
    #[schema(value_type = Object)]
    pub params: serde_json::Map<String, serde_json::Value>,
}

/// Multipart form of `POST /v1/jobs`. Other parts are refused.
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
#[serde(deny_unknown_fields)]
pub struct JobUpload {
    /// The JSON request ([`JobRequest`]).
    #[schema(value_type = JobRequest)]
    pub params: String,
    /// Density map PNG.
    #[schema(value_type = Option<String>, format = Binary, content_media_type = "image/png")]
    pub density: Option<Vec<u8>>,
    /// Direction map PNG.
    #[schema(value_type = Option<String>, format = Binary, content_media_type = "image/png")]
    pub direction: Option<Vec<u8>>,
}

/// Query of `GET /v1/jobs`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    /// Only jobs in this state.
    pub status: Option<String>,
    /// Only jobs of this kind.
    pub kind: Option<String>,
    /// Page size (default 20, at most 100).
    #[param(value_type = Option<u32>, minimum = 1, maximum = 100)]
    pub limit: Option<String>,
    /// Cursor from the previous page's `next`.
    pub after: Option<String>,
}

impl ListQuery {
    /// Read the query's pairs by hand so that an unknown, repeated or
    /// ill-typed parameter is named in the problem (serde's query
    /// rejection names only `query`).
    fn from_pairs(pairs: Vec<(String, String)>) -> Result<ListQuery, JobsApiError> {
        let mut q = ListQuery {
            status: None,
            kind: None,
            limit: None,
            after: None,
        };
        for (name, value) in pairs {
            let slot = match name.as_str() {
                "status" => &mut q.status,
                "kind" => &mut q.kind,
                "limit" => &mut q.limit,
                "after" => &mut q.after,
                _ => {
                    return Err(ApiError::bad_request(
                        "bad_query_parameter",
                        Some(&name),
                        format!(
                            "unknown query parameter `{name}`; expected status, kind, limit, after"
                        ),
                    )
                    .into());
                }
            };
            if slot.replace(value).is_some() {
                return Err(ApiError::bad_request(
                    "bad_query_parameter",
                    Some(&name),
                    format!("query parameter `{name}` given more than once"),
                )
                .into());
            }
        }
        Ok(q)
    }
}

/// One server-sent event (`text/event-stream`): `event` is `progress`, or
/// the terminal status (`succeeded`, `failed`, `canceled`) after which the
/// stream ends; `id` is the job's revision (send it back as
/// `Last-Event-ID` to resume); `data` is the job resource as JSON.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct JobEvent {
    #[schema(example = "progress")]
    pub event: String,
    pub id: String,
    /// The job resource ([`Job`]) as JSON text.
    pub data: String,
}

/// Errors of the job endpoints, as problem+json.
#[derive(Debug)]
pub enum JobsApiError {
    Api(ApiError),
    Job(JobError),
}

impl From<ApiError> for JobsApiError {
    fn from(e: ApiError) -> Self {
        JobsApiError::Api(e)
    }
}

impl From<JobError> for JobsApiError {
    fn from(e: JobError) -> Self {
        JobsApiError::Job(e)
    }
}

impl IntoResponse for JobsApiError {
    fn into_response(self) -> Response {
        let e = match self {
            JobsApiError::Api(e) => return e.into_response(),
            JobsApiError::Job(e) => e,
        };
        let detail = e.to_string();
        let simple = |status, code, field: Option<&str>, limit: Option<String>| {
            problem(status, code, detail.clone(), field.map(Into::into), limit)
        };
        let p = match &e {
            JobError::NotFound(_) | JobError::ArtefactNotFound { .. } => {
                simple(StatusCode::NOT_FOUND, "not_found", None, None)
            }
            JobError::NoResult { .. } => simple(StatusCode::CONFLICT, "no_result", None, None),
            JobError::StillRunning { .. } => {
                simple(StatusCode::CONFLICT, "job_running", None, None)
            }
            JobError::UnknownKind(_) | JobError::KindUnavailable(_) => simple(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_kind",
                Some("kind"),
                Some(KINDS_LIMIT.into()),
            ),
            JobError::Invalid { field, limit, .. } => simple(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_job_parameter",
                Some(field),
                limit.clone(),
            ),
            JobError::IdempotencyMismatch { .. } => simple(
                StatusCode::UNPROCESSABLE_ENTITY,
                "idempotency_key_reused",
                Some("Idempotency-Key"),
                None,
            ),
            JobError::QueueFull { limit, .. } => {
                let mut res = problem_response(&simple(
                    StatusCode::TOO_MANY_REQUESTS,
                    "queue_full",
                    None,
                    Some(format!("max_queued = {limit}")),
                ));
                res.headers_mut()
                    .insert(header::RETRY_AFTER, HeaderValue::from(5u64));
                return res;
            }
            JobError::Db(_)
            | JobError::Queue(_)
            | JobError::BadDatabaseUrl(_)
            | JobError::Config { .. } => {
                return ApiError::Internal(detail).into_response();
            }
        };
        problem_response(&p)
    }
}

fn retry_after(status: JobStatus) -> Option<u64> {
    match status {
        JobStatus::Enqueued => Some(RETRY_ENQUEUED_S),
        JobStatus::Processing => Some(RETRY_PROCESSING_S),
        _ => None,
    }
}

fn job_response(status: StatusCode, job: &JobRecord, location: bool) -> Response {
    let mut res = (status, Json(Job::from(job))).into_response();
    let h = res.headers_mut();
    if let Some(s) = retry_after(job.status) {
        h.insert(header::RETRY_AFTER, HeaderValue::from(s));
    }
    if location && let Ok(v) = HeaderValue::from_str(&format!("/v1/jobs/{}", job.id)) {
        h.insert(header::LOCATION, v);
    }
    res
}

/// The `limit` of a problem about `kind`.
const KINDS_LIMIT: &str = "one of optimize, calibrate, plan";

/// Split a JSON request into kind, deadline and the kind's parameters.
fn parse_request(
    v: serde_json::Value,
) -> Result<(JobKind, Option<u64>, serde_json::Value), JobError> {
    let serde_json::Value::Object(mut m) = v else {
        return Err(JobError::out_of_limit(
            "body",
            "a JSON object",
            "must be a JSON object",
        ));
    };
    let kind = match m.remove("kind") {
        Some(serde_json::Value::String(s)) => JobKind::parse(&s).ok_or(JobError::UnknownKind(s))?,
        Some(other) => return Err(JobError::UnknownKind(other.to_string())),
        None => return Err(JobError::out_of_limit("kind", KINDS_LIMIT, "is required")),
    };
    let deadline = match m.remove("deadline_seconds") {
        None | Some(serde_json::Value::Null) => None,
        // 0 goes on to the job system, which names the range with its cap.
        Some(v) => Some(v.as_u64().ok_or_else(|| {
            JobError::out_of_limit(
                "deadline_seconds",
                "an integer >= 1",
                format!("{v} is not an integer >= 1"),
            )
        })?),
    };
    Ok((kind, deadline, serde_json::Value::Object(m)))
}

/// A request body as JSON, refusing a key given twice in one object.
/// `serde_json::Value` would silently keep the last (`"points":300,
/// "points":5` plans 5 points, and `"kind"` twice is judged on the last),
/// while `POST /v1/plans`, typed, refuses it: jobs refuse it too, naming
/// the field.
fn parse_body(bytes: &[u8], part: &str) -> Result<serde_json::Value, JobsApiError> {
    let malformed = |e: serde_json::Error| {
        ApiError::bad_request("malformed_json", Some(part), format!("{part}: {e}"))
    };
    let v: serde_json::Value = match serde_json::from_slice(bytes) {
        Ok(v) => v,
        // A number past f64 (1e400) is a wrong value, not broken JSON, and
        // is refused naming its field as POST /v1/plans refuses it.
        Err(e) if e.to_string().starts_with("number out of range") => {
            let mut de = serde_json::Deserializer::from_slice(bytes);
            let path = match serde_path_to_error::deserialize::<_, serde_json::Value>(&mut de) {
                Err(e) => crate::fields::FieldError::of(e).path,
                Ok(_) => String::new(),
            };
            // The JSON body's paths start at the root; a part's at its name.
            let prefix = if part == "body" { "" } else { part };
            let field = crate::fields::join(prefix, &path);
            let message = format!("{field}: {e}; numbers must be finite IEEE-754 doubles");
            return Err(
                JobError::out_of_limit(field, crate::fields::FINITE_DOUBLE, message).into(),
            );
        }
        Err(e) => return Err(malformed(e).into()),
    };
    if let Some(path) = crate::fields::first_duplicate_key(bytes).map_err(malformed)? {
        let message = crate::fields::duplicate_key_message(&path);
        return Err(JobError::out_of_limit(path, "each field at most once", message).into());
    }
    Ok(v)
}

fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, JobsApiError> {
    let mut all = headers.get_all("idempotency-key").iter();
    let Some(v) = all.next() else {
        return Ok(None);
    };
    // One key per request: with two, which one a retry matches is a guess.
    if all.next().is_some() {
        return Err(ApiError::bad_request(
            "bad_idempotency_key",
            Some("Idempotency-Key"),
            "Idempotency-Key given more than once; send one key per request",
        )
        .into());
    }
    let s = v.to_str().map_err(|_| {
        ApiError::bad_request(
            "bad_idempotency_key",
            Some("Idempotency-Key"),
            "Idempotency-Key must be visible ASCII",
        )
    })?;
    // An RFC 8941 sf-string is quoted; a bare token is accepted too.
    let s = s.trim();
    let s = s
        .strip_prefix('"')
        .and_then(|r| r.strip_suffix('"'))
        .unwrap_or(s);
    if s.is_empty() || s.len() > 255 {
        return Err(ApiError::invalid(
            "bad_idempotency_key",
            "Idempotency-Key",
            Some("1..=255 characters".into()),
            format!(
                "Idempotency-Key must be 1 to 255 characters, got {}",
                s.len()
            ),
        )
        .into());
    }
    Ok(Some(s.to_string()))
}

async fn read_multipart(
    mut mp: Multipart,
    limit: usize,
) -> Result<(serde_json::Value, BTreeMap<String, Vec<u8>>), JobsApiError> {
    let bad = |detail: String, field: Option<&str>| {
        JobsApiError::Api(ApiError::bad_request("bad_multipart", field, detail))
    };
    // A chunked body (no declared length) meets the body limit only while
    // its parts are read: that is a 413 like a declared length over it,
    // not a malformed body.
    let read_error = |e: axum::extract::multipart::MultipartError, field: Option<&str>| {
        super::plans::multipart_body_failure(&e, limit)
            .map_or_else(|| bad(e.body_text(), field), JobsApiError::Api)
    };
    let mut params = None;
    let mut files = BTreeMap::new();
    while let Some(field) = mp.next_field().await.map_err(|e| read_error(e, None))? {
        let name = field.name().unwrap_or("").to_string();
        let shown = if name.is_empty() {
            "(unnamed part)"
        } else {
            &name
        };
        let bytes = field
            .bytes()
            .await
            .map_err(|e| read_error(e, Some(shown)))?;
        if name == "params" {
            if params.replace(parse_body(&bytes, "params")?).is_some() {
                return Err(bad("part `params` sent twice".into(), Some("params")));
            }
        } else if FILE_PARTS.contains(&name.as_str()) {
            if files.insert(name.clone(), bytes.to_vec()).is_some() {
                return Err(bad(format!("part `{name}` sent twice"), Some(&name)));
            }
        } else if name.is_empty() {
            // Named as `POST /v1/plans` names it: an empty field told
            // the client nothing.
            return Err(bad(
                "a part without a name; expected params, density, direction".into(),
                Some(shown),
            ));
        } else {
            return Err(bad(
                format!("unknown part `{name}`; expected params, density, direction"),
                Some(&name),
            ));
        }
    }
    let params =
        params.ok_or_else(|| bad("the `params` part is required".into(), Some("params")))?;
    Ok((params, files))
}

/// Submit a job. Everything is validated before it is enqueued.
#[utoipa::path(
    post,
    path = "/v1/jobs",
    tag = "jobs",
    request_body(content(
        (JobRequest = "application/json"),
        (JobUpload = "multipart/form-data"),
    )),
    params(("Idempotency-Key" = Option<String>, Header, min_length = 1, max_length = 255,
        description = "Same key and same body return the same job; same key with another body is 422")),
    responses(
        (status = 202, description = "enqueued (or the job of an earlier request with the same Idempotency-Key)", body = Job,
         headers(("Location" = String, description = "the job's URL"), ("Retry-After" = u64, description = "seconds until polling is useful"))),
        (status = 400, description = "malformed request", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "API keys are on and no valid bearer token was sent", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "body too large", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "neither JSON nor multipart, or a Content-Encoding other than identity", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "invalid kind or parameter, or Idempotency-Key reused with another body", body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "too many queued jobs", body = Problem, content_type = "application/problem+json",
         headers(("Retry-After" = u64, description = "seconds"))),
    ),
    security((), ("bearer" = []))
)]
pub async fn submit(State(s): State<AppState>, req: Request) -> Result<Response, JobsApiError> {
    let key = idempotency_key(req.headers())?;
    ApiError::check_body_headers(req.headers())?;
    let ct = req
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    // The media type itself, as `POST /v1/plans` reads it: a prefix match
    // took `application/jsonfoo` for JSON.
    let essence = ct.split(';').next().unwrap_or("").trim();
    let (body, files) = if essence == "multipart/form-data" {
        let mp = Multipart::from_request(req, &s)
            .await
            // Multipart is refused here only for its Content-Type (no
            // boundary); its parts are read below.
            .map_err(|e| {
                ApiError::bad_request("bad_multipart", Some("content-type"), e.body_text())
            })?;
        read_multipart(mp, s.config.limits.max_body_bytes).await?
    } else if essence == "application/json" || essence.ends_with("+json") {
        let limit = s.config.limits.max_body_bytes;
        let bytes = axum::body::Bytes::from_request(req, &s)
            .await
            .map_err(|e| super::plans::body_read_error(e.status(), e.body_text(), limit))?;
        (parse_body(&bytes, "body")?, BTreeMap::new())
    } else {
        return Err(ApiError::UnsupportedMediaType {
            got: if ct.is_empty() { "(none)".into() } else { ct },
            expected: "application/json or multipart/form-data",
        }
        .into());
    };
    let (kind, deadline_seconds, params) = parse_request(body)?;
    let submitted = s
        .jobs
        .submit(SubmitRequest {
            kind,
            input: JobInput { params, files },
            deadline_seconds,
            idempotency_key: key,
        })
        .await?;
    let mut res = job_response(StatusCode::ACCEPTED, &submitted.job, true);
    if !submitted.created {
        res.headers_mut()
            .insert("idempotent-replayed", HeaderValue::from_static("true"));
    }
    Ok(res)
}

/// List jobs, newest first, with cursor pagination.
#[utoipa::path(
    get,
    path = "/v1/jobs",
    tag = "jobs",
    params(ListQuery),
    responses(
        (status = 200, description = "a page of jobs", body = JobList),
        (status = 400, description = "bad query", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "API keys are on and no valid bearer token was sent", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "unknown status or kind, or a limit out of range", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn list(
    State(s): State<AppState>,
    ApiQuery(pairs): ApiQuery<Vec<(String, String)>>,
) -> Result<Json<JobList>, JobsApiError> {
    let q = ListQuery::from_pairs(pairs)?;
    let status = match q.status.as_deref() {
        None => None,
        Some(v) => Some(JobStatus::parse(v).ok_or_else(|| {
            JobError::out_of_limit(
                "status",
                "one of enqueued, processing, succeeded, failed, canceled",
                format!("`{v}` is not one of enqueued, processing, succeeded, failed, canceled"),
            )
        })?),
    };
    let kind = match q.kind.as_deref() {
        None => None,
        Some(v) => Some(JobKind::parse(v).ok_or_else(|| JobError::UnknownKind(v.into()))?),
    };
    let limit = match q.limit.as_deref() {
        None => 20,
        Some(v) => v.parse::<u32>().map_err(|_| {
            JobError::out_of_limit(
                "limit",
                format!("1..={MAX_PAGE}"),
                format!("`{v}` is not an integer in 1..={MAX_PAGE}"),
            )
        })?,
    };
    if limit == 0 || limit > MAX_PAGE {
        return Err(JobError::out_of_limit(
            "limit",
            format!("1..={MAX_PAGE}"),
            format!("{limit} is outside 1..={MAX_PAGE}"),
        )
        .into());
    }
    // The cursor is a job id (`next` of the previous page); ids compare in
    // their stored simple form, so a hyphenated one is normalised and
    // anything else refused rather than answered with an arbitrary page.
    let before = match q.after.as_deref() {
        None => None,
        Some(a) => Some(
            uuid::Uuid::try_parse(a)
                .map_err(|_| {
                    JobError::out_of_limit(
                        "after",
                        "a job id (the `next` of the previous page)",
                        format!("`{a}` is not a job id; pass the `next` of the previous page"),
                    )
                })?
                .simple()
                .to_string(),
        ),
    };
    let jobs = s
        .jobs
        .list(&ListFilter {
            status,
            kind,
            before,
            limit: limit + 1,
        })
        .await?;
    let more = jobs.len() > limit as usize;
    let jobs: Vec<Job> = jobs.iter().take(limit as usize).map(Job::from).collect();
    let next = more.then(|| jobs.last().map(|j| j.id.clone())).flatten();
    Ok(Json(JobList { jobs, next }))
}

/// A job: always 200 while it exists; `Retry-After` while unfinished.
#[utoipa::path(
    get,
    path = "/v1/jobs/{id}",
    tag = "jobs",
    params(("id" = String, Path, description = "job id")),
    responses(
        (status = 200, description = "the job", body = Job,
         headers(("Retry-After" = u64, description = "while enqueued or processing"))),
        (status = 401, description = "API keys are on and no valid bearer token was sent", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "no such job (or forgotten after its TTL)", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn get_job(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Response, JobsApiError> {
    let job = s.jobs.get(&id).await?;
    Ok(job_response(StatusCode::OK, &job, false))
}

/// Ask a job to stop; idempotent. A running optimization stops within
/// about a second and keeps its best result so far.
#[utoipa::path(
    post,
    path = "/v1/jobs/{id}/cancel",
    tag = "jobs",
    params(("id" = String, Path, description = "job id")),
    responses(
        (status = 200, description = "the job after the request (canceled, or still processing with cancel_requested, or already finished)", body = Job),
        (status = 401, description = "API keys are on and no valid bearer token was sent", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "no such job", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn cancel(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Response, JobsApiError> {
    let job = s.jobs.cancel(&id).await?;
    Ok(job_response(StatusCode::OK, &job, false))
}

/// Forget a finished job and its artefacts.
#[utoipa::path(
    delete,
    path = "/v1/jobs/{id}",
    tag = "jobs",
    params(("id" = String, Path, description = "job id")),
    responses(
        (status = 204, description = "forgotten"),
        (status = 401, description = "API keys are on and no valid bearer token was sent", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "no such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "still enqueued or processing: cancel it first", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn delete(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<StatusCode, JobsApiError> {
    s.jobs.delete(&id).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// The result of a job: its summary and the URLs of its artefacts.
#[utoipa::path(
    get,
    path = "/v1/jobs/{id}/result",
    tag = "jobs",
    params(("id" = String, Path, description = "job id")),
    responses(
        (status = 200, description = "the result", body = JobResult),
        (status = 401, description = "API keys are on and no valid bearer token was sent", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "no such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the job has no result (yet)", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn result(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<JobResult>, JobsApiError> {
    let job = s.jobs.get(&id).await?;
    let Some(summary) = job.result.clone() else {
        return Err(JobError::NoResult {
            id,
            status: job.status.as_str(),
        }
        .into());
    };
    let view = Job::from(&job);
    Ok(Json(JobResult {
        artefacts: job
            .artefacts
            .iter()
            .map(|n| ResultArtefact {
                name: n.clone(),
                href: format!("/v1/jobs/{}/result/{n}", job.id),
            })
            .collect(),
        id: job.id,
        kind: view.kind.clone(),
        status: view.status.clone(),
        summary,
        links: view.links,
    }))
}

/// One artefact of a job's result, e.g. `stitches.dst` or `convergence.png`.
#[utoipa::path(
    get,
    path = "/v1/jobs/{id}/result/{name}",
    tag = "jobs",
    params(("id" = String, Path, description = "job id"),
           ("name" = String, Path, description = "artefact name, e.g. density.png, direction.png, convergence.png, history.json, render-before.png, render-after.png, plan.json, stitches.dst")),
    responses(
        (status = 200, description = "the artefact's bytes", content(
            ("image/png"), ("application/json"), ("application/x-dst"), ("application/octet-stream"))),
        (status = 304, description = "not modified (If-None-Match)"),
        (status = 412, description = "If-Match names no current representation", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "API keys are on and no valid bearer token was sent", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "no such job or artefact", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "the plan stands, but its machine file breaks a machine limit and was not written (`summary.dst_refused` says which)", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn artefact(
    State(s): State<AppState>,
    ApiPath((id, name)): ApiPath<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, JobsApiError> {
    let (ct, bytes) = match s.jobs.artefact(&id, &name).await {
        Ok(found) => found,
        // A plan job's refused machine file answers as the synchronous
        // plan's does: the plan stands, the file breaks a limit.
        Err(JobError::ArtefactNotFound {
            id: job_id,
            name: what,
        }) => {
            let refused = match (name.as_str(), s.jobs.get(&id).await) {
                ("stitches.dst", Ok(job)) => job
                    .result
                    .as_ref()
                    .and_then(|r| r.get("dst_refused"))
                    .and_then(|v| v.as_str())
                    .map(str::to_string),
                _ => None,
            };
            return Err(match refused {
                Some(detail) => ApiError::invalid(
                    "export_refused",
                    "params.limits",
                    None,
                    format!(
                        "stitches.dst: the plan stands, but this machine file breaks a machine limit and was not written: {detail}"
                    ),
                )
                .into(),
                None => JobError::ArtefactNotFound {
                    id: job_id,
                    name: what,
                }
                .into(),
            });
        }
        Err(e) => return Err(e.into()),
    };
    let etag = etag_of(&bytes);
    Ok(representation(
        &headers,
        &ct,
        Some(&name),
        &etag,
        Caching::Immutable { max_age_s: 3600 },
        bytes,
    ))
}

/// The job's events: progress at most once a second, then the terminal
/// event, then the stream ends. `Last-Event-ID` resumes after that event.
#[utoipa::path(
    get,
    path = "/v1/jobs/{id}/events",
    tag = "jobs",
    params(("id" = String, Path, description = "job id"),
           ("Last-Event-ID" = Option<String>, Header, description = "resume after this event id")),
    responses(
        (status = 200, description = "a stream of events, each as described", body = JobEvent, content_type = "text/event-stream"),
        (status = 401, description = "API keys are on and no valid bearer token was sent", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "no such job", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn events(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<String>,
    headers: HeaderMap,
) -> Result<Response, JobsApiError> {
    let first = s.jobs.get(&id).await?;
    let resume: i64 = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0);
    let sys = s.jobs.clone();
    // A stream ends when the server shuts down: a watcher reconnects with
    // Last-Event-ID (to another replica, or after the restart), and an
    // open stream must not hold the process for its whole shutdown grace
    // while the job it watches has already been handed over.
    let shutdown = s.jobs.shutdown_token();
    let stream = async_stream::stream! {
        let mut sent = resume;
        let mut last_progress: Option<tokio::time::Instant> = None;
        let mut job = Some(first);
        loop {
            let current = match job.take() {
                Some(j) => j,
                None => match sys.get(&id).await {
                    Ok(j) => j,
                    // Deleted meanwhile, or the store failed: end the stream.
                    Err(_) => break,
                },
            };
            if current.status.is_terminal() {
                if current.revision > sent {
                    yield Ok::<Event, Infallible>(event(current.status.as_str(), &current));
                }
                break;
            }
            let due = last_progress.is_none_or(|t| t.elapsed() >= EVENT_MIN_GAP);
            if current.revision > sent && due {
                sent = current.revision;
                last_progress = Some(tokio::time::Instant::now());
                yield Ok(event("progress", &current));
            }
            tokio::select! {
                _ = tokio::time::sleep(EVENT_POLL) => {}
                _ = shutdown.cancelled() => break,
            }
        }
    };
    let mut res = Sse::new(stream)
        .keep_alive(
            KeepAlive::new()
                .interval(Duration::from_secs(10))
                .text("keep-alive"),
        )
        .into_response();
    res.headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    Ok(res)
}

fn event(name: &str, job: &JobRecord) -> Event {
    let data = serde_json::to_string(&Job::from(job)).expect("a job serialises");
    Event::default()
        .event(name)
        .id(job.revision.to_string())
        .data(data)
}

/// The `/v1/jobs` routes (the caller adds auth and state).
pub fn routes() -> axum::Router<AppState> {
    use axum::routing::{get, post};
    axum::Router::new()
        .route("/v1/jobs", post(submit).get(list))
        .route("/v1/jobs/{id}", get(get_job).delete(delete))
        .route("/v1/jobs/{id}/cancel", post(cancel))
        .route("/v1/jobs/{id}/events", get(events))
        .route("/v1/jobs/{id}/result", get(result))
        .route("/v1/jobs/{id}/result/{name}", get(artefact))
}

/// The OpenAPI part for the job endpoints, merged into the service's spec.
#[derive(utoipa::OpenApi)]
#[openapi(
    paths(submit, list, get_job, cancel, delete, result, artefact, events),
    components(schemas(Job, JobList, JobProgress, JobLinks, JobResult, ResultArtefact, JobRequest, JobUpload, JobEvent)),
    tags((name = "jobs", description = "durable asynchronous jobs: optimize, calibrate, large plans"))
)]
pub struct JobsDoc;
