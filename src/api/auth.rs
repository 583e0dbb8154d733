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

/// The shortest key accepted.
pub const MIN_KEY_LEN: usize = 16;

/// Why a key is refused, or None: at least [`MIN_KEY_LEN`] visible ASCII
/// characters (no spaces), so that a key cannot be guessed or mangled by a
/// header.
pub fn key_problem(k: &str) -> Option<String> {
    if let Some(c) = k.chars().find(|c| !c.is_ascii_graphic()) {
        return Some(format!(
            "a key holds {c:?}; keys are >= {MIN_KEY_LEN} visible ASCII characters, without spaces"
        ));
    }
    (k.len() < MIN_KEY_LEN).then(|| {
        format!(
            "a key of {} characters is too short; keys are >= {MIN_KEY_LEN} visible ASCII characters",
            k.len()
        )
    })
}

/// Parse a key file: one key per line; blank lines, lines starting with
/// `#` and a ` # comment` after a key are skipped. Every key is checked
/// ([`key_problem`]); an error names the line.
pub fn parse_key_file(text: &str) -> Result<Vec<String>, String> {
    let mut keys = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        // A comment after the key begins with whitespace and `#` (a `#`
        // inside a key is a key character).
        let key = l
            .find(|c: char| c.is_whitespace())
            .filter(|&i| l[i..].trim_start().starts_with('#'))
            .map_or(l, |i| &l[..i]);
        if let Some(problem) = key_problem(key) {
            return Err(format!("line {}: {problem}", n + 1));
        }
        keys.push(key.to_string());
    }
    Ok(keys)
}

/// Is `path` under `/v1`, which keys guard?
fn guarded(path: &str) -> bool {
    path == "/v1" || path.starts_with("/v1/")
}

/// Middleware for the whole router: requests under `/v1` need a key. It
/// looks at the path, not at the matched route, so that a request without
/// a key learns nothing of what `/v1` holds: an unknown path or method
/// there is 401 too, not 404 or 405.
pub async fn require_key(State(keys): State<ApiKeys>, req: Request, next: Next) -> Response {
    if !keys.enabled() || req.method() == axum::http::Method::OPTIONS || !guarded(req.uri().path())
    {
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
        let keys = parse_key_file(
            "# ops team\n  key-one-0123456789 \n\nkey-two-0123456789\t# prod\nkey#three-0123456789\n",
        );
        assert_eq!(
            keys.unwrap(),
            vec![
                "key-one-0123456789",
                "key-two-0123456789",
                "key#three-0123456789"
            ]
        );
    }

    #[test]
    fn key_file_errors_name_the_line_and_the_rule() {
        let e = parse_key_file("# keys\n0123456789abcdef\nshort\n").unwrap_err();
        assert!(
            e.starts_with("line 3: a key of 5 characters is too short"),
            "{e}"
        );
        assert!(e.contains(">= 16 visible ASCII"), "{e}");
        // Two words on a line are not a key and a comment.
        let e = parse_key_file("0123456789abcdef prod\n").unwrap_err();
        assert!(e.starts_with("line 1: a key holds ' '"), "{e}");
    }
}
