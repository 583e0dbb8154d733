//! Optional API keys: when keys are configured, every `/v1` request needs
//! `Authorization: Bearer <key>`; health, metrics and docs stay open.
//!
//! Not user management: a flat set of shared secrets, compared in constant
//! time so response timing does not reveal a key's prefix.

use super::problem::ApiError;
use axum::extract::{Request, State};
use axum::http::header;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::sync::Arc;

/// The accepted keys; empty means authentication is off.
#[derive(Clone, Default)]
pub struct ApiKeys(Arc<Vec<Vec<u8>>>);

impl ApiKeys {
    pub fn new(keys: &[String]) -> Self {
        ApiKeys(Arc::new(
            keys.iter().map(|k| k.as_bytes().to_vec()).collect(),
        ))
    }

    pub fn enabled(&self) -> bool {
        !self.0.is_empty()
    }

    /// True when `token` is one of the keys.
    pub fn accepts(&self, token: &[u8]) -> bool {
        // Check every key so the time spent does not depend on which matched.
        self.0
            .iter()
            .fold(false, |hit, k| hit | constant_time_eq(k, token))
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Parse key files: one key per line; blank lines and `#` comments skipped.
pub fn parse_key_file(text: &str) -> Vec<String> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(str::to_string)
        .collect()
}

/// Middleware for the `/v1` routes.
pub async fn require_key(State(keys): State<ApiKeys>, req: Request, next: Next) -> Response {
    if !keys.enabled() || req.method() == axum::http::Method::OPTIONS {
        return next.run(req).await;
    }
    let token = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| {
            let (scheme, rest) = v.split_once(' ')?;
            scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim())
        });
    match token {
        Some(t) if keys.accepts(t.as_bytes()) => next.run(req).await,
        _ => ApiError::Unauthorized.into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_match_exactly() {
        let k = ApiKeys::new(&["0123456789abcdef".into(), "fedcba9876543210".into()]);
        assert!(k.enabled());
        assert!(k.accepts(b"0123456789abcdef"));
        assert!(k.accepts(b"fedcba9876543210"));
        assert!(!k.accepts(b"0123456789abcde"));
        assert!(!k.accepts(b"0123456789abcdeF"));
        assert!(!k.accepts(b""));
        assert!(!ApiKeys::default().enabled());
    }

    #[test]
    fn key_file_skips_comments_and_blanks() {
        let keys = parse_key_file("# ops team\n  key-one-0123456789 \n\nkey-two-0123456789\n");
        assert_eq!(keys, vec!["key-one-0123456789", "key-two-0123456789"]);
    }
}
