//! Errors as RFC 9457 `application/problem+json`: the one error type every
//! handler returns, and the safety net that turns any other error response
//! (extractor rejections, tower-http layers, 404, 405, panics) into one.
//!
//! Not a logger and not a place for policy: it maps an error to a status,
//! a stable `code`, and the offending field and limit when there are some.
//! Internal failures (store, join errors) are logged here and answered with
//! a generic 500 whose detail exposes nothing.

use axum::body::Body;
use axum::extract::Request;
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The media type of every error body.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// An RFC 9457 problem document, with anistitch's extension members.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Problem {
    /// A URI naming the kind of problem (`/problems/{code}`).
    #[serde(rename = "type")]
    pub type_: String,
    /// Short, human-readable summary of the kind of problem.
    pub title: String,
    /// The HTTP status code.
    pub status: u16,
    /// What went wrong with this request, in words.
    pub detail: String,
    /// Stable machine-readable code (snake_case).
    pub code: String,
    /// The offending field, part or parameter, when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// The limit the input broke, when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit: Option<String>,
}

/// Every error a handler can return.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// The request is malformed (syntax, framing, missing part).
    #[error("{detail}")]
    BadRequest {
        code: &'static str,
        field: Option<String>,
        detail: String,
    },
    /// The request is well-formed but a value is invalid.
    #[error("{detail}")]
    Invalid {
        code: &'static str,
        field: String,
        limit: Option<String>,
        detail: String,
    },
    #[error("{detail}")]
    PayloadTooLarge {
        limit: Option<usize>,
        detail: String,
    },
    #[error("unsupported media type `{got}`; send {expected}")]
    UnsupportedMediaType { got: String, expected: &'static str },
    /// A compressed body (RFC 9110 §15.5.16): bodies are read as sent.
    #[error("Content-Encoding `{got}` is not supported; send the body uncompressed (identity)")]
    UnsupportedContentEncoding { got: String },
    #[error("{what} not found")]
    NotFound { what: String },
    #[error("method {method} is not allowed here")]
    MethodNotAllowed { method: String },
    #[error("missing or invalid bearer token")]
    Unauthorized,
    /// `If-Match` names no current representation (RFC 9110 §13.1.1).
    #[error(
        "If-Match does not match the current representation, whose ETag is {etag}; fetch it again for its ETag, or send the request without If-Match"
    )]
    PreconditionFailed { etag: String },
    /// CPU work is saturated: come back later.
    #[error("the server is busy: all {slots} planning slots and {queue} queue places are taken")]
    Overloaded {
        slots: usize,
        queue: usize,
        retry_after_s: u64,
    },
    /// The server is shutting down or a dependency is down.
    #[error("{detail}")]
    Unavailable { detail: String, retry_after_s: u64 },
    /// Something on our side failed; the detail is logged, not exposed.
    #[error("internal error: {0}")]
    Internal(String),
}

impl ApiError {
    /// Refuse a request body whose headers leave its reading in doubt:
    /// two `Content-Type`s (the first one won, so the order decided between
    /// 201 and 415), or a content coding other than `identity` (the body
    /// was read as it came: gzip bytes as JSON, a body merely labelled `br`
    /// accepted).
    pub fn check_body_headers(headers: &axum::http::HeaderMap) -> Result<(), ApiError> {
        if headers.get_all(header::CONTENT_TYPE).iter().count() > 1 {
            return Err(ApiError::bad_request(
                "ambiguous_content_type",
                Some("content-type"),
                "Content-Type given more than once; send one",
            ));
        }
        for v in headers.get_all(header::CONTENT_ENCODING) {
            let text = String::from_utf8_lossy(v.as_bytes());
            for coding in text.split(',').map(str::trim).filter(|c| !c.is_empty()) {
                if !coding.eq_ignore_ascii_case("identity") {
                    return Err(ApiError::UnsupportedContentEncoding {
                        got: coding.chars().take(64).collect(),
                    });
                }
            }
        }
        Ok(())
    }

    pub fn bad_request(code: &'static str, field: Option<&str>, detail: impl Into<String>) -> Self {
        ApiError::BadRequest {
            code,
            field: field.map(str::to_string),
            detail: detail.into(),
        }
    }

    pub fn invalid(
        code: &'static str,
        field: impl Into<String>,
        limit: Option<String>,
        detail: impl Into<String>,
    ) -> Self {
        ApiError::Invalid {
            code,
            field: field.into(),
            limit,
            detail: detail.into(),
        }
    }

    pub fn not_found(what: impl Into<String>) -> Self {
        ApiError::NotFound { what: what.into() }
    }

    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::BadRequest { .. } => StatusCode::BAD_REQUEST,
            ApiError::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::PayloadTooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::UnsupportedMediaType { .. } | ApiError::UnsupportedContentEncoding { .. } => {
                StatusCode::UNSUPPORTED_MEDIA_TYPE
            }
            ApiError::NotFound { .. } => StatusCode::NOT_FOUND,
            ApiError::MethodNotAllowed { .. } => StatusCode::METHOD_NOT_ALLOWED,
            ApiError::Unauthorized => StatusCode::UNAUTHORIZED,
            ApiError::PreconditionFailed { .. } => StatusCode::PRECONDITION_FAILED,
            ApiError::Overloaded { .. } | ApiError::Unavailable { .. } => {
                StatusCode::SERVICE_UNAVAILABLE
            }
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    fn code(&self) -> &'static str {
        match self {
            ApiError::BadRequest { code, .. } | ApiError::Invalid { code, .. } => code,
            ApiError::PayloadTooLarge { .. } => "payload_too_large",
            ApiError::UnsupportedMediaType { .. } => "unsupported_media_type",
            ApiError::UnsupportedContentEncoding { .. } => "unsupported_content_encoding",
            ApiError::NotFound { .. } => "not_found",
            ApiError::MethodNotAllowed { .. } => "method_not_allowed",
            ApiError::Unauthorized => "unauthorized",
            ApiError::PreconditionFailed { .. } => "precondition_failed",
            ApiError::Overloaded { .. } => "overloaded",
            ApiError::Unavailable { .. } => "unavailable",
            ApiError::Internal(_) => "internal",
        }
    }

    /// The problem document for this error.
    pub fn problem(&self) -> Problem {
        let status = self.status();
        let (field, limit) = match self {
            ApiError::BadRequest { field, .. } => (field.clone(), None),
            ApiError::Invalid { field, limit, .. } => (Some(field.clone()), limit.clone()),
            ApiError::PayloadTooLarge { limit, .. } => {
                (Some("body".into()), limit.map(|l| format!("{l} bytes")))
            }
            ApiError::UnsupportedMediaType { .. } => (Some("content-type".into()), None),
            ApiError::UnsupportedContentEncoding { .. } => {
                (Some("content-encoding".into()), Some("identity".into()))
            }
            ApiError::Unauthorized => (Some("authorization".into()), None),
            ApiError::PreconditionFailed { .. } => (Some("if-match".into()), None),
            ApiError::Overloaded { slots, queue, .. } => {
                (None, Some(format!("{slots} slots + {queue} queued")))
            }
            _ => (None, None),
        };
        let detail = match self {
            ApiError::Internal(_) => "an internal error occurred; it has been logged".to_string(),
            e => e.to_string(),
        };
        problem(status, self.code(), detail, field, limit)
    }
}

/// Build a problem document.
pub fn problem(
    status: StatusCode,
    code: &str,
    detail: String,
    field: Option<String>,
    limit: Option<String>,
) -> Problem {
    Problem {
        type_: format!("/problems/{}", code.replace('_', "-")),
        title: status.canonical_reason().unwrap_or("Error").to_string(),
        status: status.as_u16(),
        detail: bounded(detail, MAX_DETAIL_CHARS),
        code: code.to_string(),
        field: field.map(|f| bounded(f, MAX_FIELD_CHARS)),
        limit,
    }
}

/// Longest `detail` a problem carries, in characters. Details quote the
/// input (an unknown key, a field path), and an error body must not grow
/// with it: a 500 KB key once made a 1.5 MB problem.
pub const MAX_DETAIL_CHARS: usize = 2000;

/// Longest `field` a problem carries, in characters.
pub const MAX_FIELD_CHARS: usize = 200;

/// `s` cut to at most `max` characters, saying how much was cut.
fn bounded(s: String, max: usize) -> String {
    let Some((cut, _)) = s.char_indices().nth(max) else {
        return s;
    };
    let rest = s.len() - cut;
    format!("{}… ({rest} more bytes)", &s[..cut])
}

/// Render a problem document as a response.
pub fn problem_response(p: &Problem) -> Response {
    let status = StatusCode::from_u16(p.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    let body = serde_json::to_vec(p).expect("a Problem serialises");
    let mut res = (status, body).into_response();
    res.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
    res
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        if let ApiError::Internal(msg) = &self {
            tracing::error!(error = %msg, "internal error");
        }
        let mut res = problem_response(&self.problem());
        let retry = match &self {
            ApiError::Overloaded { retry_after_s, .. }
            | ApiError::Unavailable { retry_after_s, .. } => Some(*retry_after_s),
            _ => None,
        };
        if let Some(s) = retry {
            res.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        if matches!(self, ApiError::UnsupportedContentEncoding { .. }) {
            // RFC 7694 §3: the codings the server does accept.
            res.headers_mut().insert(
                header::ACCEPT_ENCODING,
                HeaderValue::from_static("identity"),
            );
        }
        if matches!(self, ApiError::Unauthorized) {
            res.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"anistitch\""),
            );
        }
        res
    }
}

/// Router fallback: no route matches.
pub async fn not_found(req: Request) -> ApiError {
    ApiError::not_found(format!("path `{}`", req.uri().path()))
}

/// Router fallback: the path exists, the method does not.
pub async fn method_not_allowed(req: Request) -> ApiError {
    ApiError::MethodNotAllowed {
        method: req.method().to_string(),
    }
}

/// Largest error body the safety net reads back to reuse as `detail`.
const MAX_ERROR_TEXT: usize = 4096;

/// Middleware: any error response that is not problem+json yet (a rejection
/// from an extractor or a tower-http layer) is rewritten into one, keeping
/// its status and its text as the detail. Success responses pass untouched.
pub async fn problem_net(req: Request, next: Next) -> Response {
    let res = next.run(req).await;
    let status = res.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return res;
    }
    let is_problem = res
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with(PROBLEM_JSON));
    if is_problem {
        return res;
    }
    let (parts, body) = res.into_parts();
    let text = axum::body::to_bytes(body, MAX_ERROR_TEXT)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_string())
        .unwrap_or_default();
    let code = match status {
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::REQUEST_TIMEOUT => "request_timeout",
        StatusCode::NOT_FOUND => "not_found",
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed",
        s if s.is_server_error() => "internal",
        _ => "bad_request",
    };
    let detail = if text.is_empty() {
        status.canonical_reason().unwrap_or("error").to_string()
    } else {
        text
    };
    let mut out = problem_response(&problem(status, code, detail, None, None));
    // Keep headers such as Retry-After, Allow or request ids.
    for (name, value) in parts.headers.iter() {
        if name != header::CONTENT_TYPE && name != header::CONTENT_LENGTH {
            out.headers_mut().append(name.clone(), value.clone());
        }
    }
    out
}

/// Middleware: a 413 from the body-limit layer (a declared `Content-Length`
/// over the limit is refused before any handler runs) becomes a problem
/// that states the limit, like the handlers' own 413s.
pub async fn body_limit_problem(
    axum::extract::State(limit): axum::extract::State<usize>,
    req: Request,
    next: Next,
) -> Response {
    let res = next.run(req).await;
    let is_problem = res
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with(PROBLEM_JSON));
    if res.status() != StatusCode::PAYLOAD_TOO_LARGE || is_problem {
        return res;
    }
    ApiError::PayloadTooLarge {
        limit: Some(limit),
        detail: format!("the request body exceeds the limit of {limit} bytes"),
    }
    .into_response()
}

/// `CatchPanicLayer` handler: a panic becomes a logged, generic 500.
pub fn panic_response(err: Box<dyn std::any::Any + Send + 'static>) -> Response<Body> {
    let msg = err
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| err.downcast_ref::<&str>().copied())
        .unwrap_or("(non-string panic)");
    ApiError::Internal(format!("panic: {msg}")).into_response()
}
