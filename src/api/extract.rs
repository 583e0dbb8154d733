//! Extractors whose rejections are problem+json with the offending field,
//! instead of axum's plain-text defaults.
//!
//! Not validation of values: these only decode; handlers check ranges.

use super::problem::ApiError;
use axum::extract::rejection::{JsonRejection, PathRejection, QueryRejection};
use axum::extract::{FromRequest, FromRequestParts};

/// `axum::Json` with problem+json rejections.
#[derive(FromRequest)]
#[from_request(via(axum::Json), rejection(ApiError))]
pub struct ApiJson<T>(pub T);

/// `axum::extract::Path` with problem+json rejections.
#[derive(FromRequestParts)]
#[from_request(via(axum::extract::Path), rejection(ApiError))]
pub struct ApiPath<T>(pub T);

/// `axum::extract::Query` with problem+json rejections.
#[derive(FromRequestParts)]
#[from_request(via(axum::extract::Query), rejection(ApiError))]
pub struct ApiQuery<T>(pub T);

impl From<JsonRejection> for ApiError {
    fn from(r: JsonRejection) -> Self {
        match r {
            JsonRejection::MissingJsonContentType(_) => ApiError::UnsupportedMediaType {
                got: "(not application/json)".into(),
                expected: "application/json",
            },
            JsonRejection::JsonDataError(e) => {
                ApiError::invalid("invalid_json_value", "body", None, e.body_text())
            }
            JsonRejection::JsonSyntaxError(e) => {
                ApiError::bad_request("malformed_json", Some("body"), e.body_text())
            }
            JsonRejection::BytesRejection(e) => {
                if e.status() == axum::http::StatusCode::PAYLOAD_TOO_LARGE {
                    ApiError::PayloadTooLarge {
                        limit: None,
                        detail: e.body_text(),
                    }
                } else {
                    ApiError::bad_request("unreadable_body", Some("body"), e.body_text())
                }
            }
            other => ApiError::bad_request("bad_json", Some("body"), other.body_text()),
        }
    }
}

impl From<PathRejection> for ApiError {
    fn from(r: PathRejection) -> Self {
        // Every path parameter names a resource (an id, a file name): one
        // that does not even decode (`/v1/plans/%FF`) names none, which is
        // the 404 each operation documents, not a 400 none of them does.
        let text = r.body_text();
        let why = text.strip_prefix("Invalid URL: ").unwrap_or(&text);
        ApiError::not_found(format!("a resource at a path that does not decode ({why})"))
    }
}

impl From<QueryRejection> for ApiError {
    fn from(r: QueryRejection) -> Self {
        // axum says "Failed to deserialize query string: size: invalid
        // digit found in string": the parameter is named there, so the
        // problem names it too (`query` when it is not).
        // An unknown one is named in backquotes.
        let text = r.body_text();
        let rest = text.split_once("query string: ").map(|(_, r)| r);
        let named = rest.and_then(|r| {
            r.strip_prefix("unknown field `")
                .and_then(|u| u.split_once('`'))
                .or_else(|| r.split_once(": "))
                .map(|(name, _)| name)
        });
        let field = named
            .filter(|n| !n.is_empty() && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
            .unwrap_or("query")
            .to_string();
        ApiError::bad_request("bad_query_parameter", Some(&field), text)
    }
}
