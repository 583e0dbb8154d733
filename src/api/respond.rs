//! Responses for byte representations: media type, `Content-Disposition`
//! filename, strong `ETag`, caching headers, `If-Match` → 412 and
//! `If-None-Match` → 304.
//!
//! Not content negotiation: each representation has its own URL.

use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use super::problem::ApiError;

/// A strong ETag for `bytes`: FNV-1a 64 of the content. Not a security
/// hash; it only has to change when the bytes do.
pub fn etag_of(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("\"{h:016x}-{:x}\"", bytes.len())
}

/// How a representation may be cached.
#[derive(Debug, Clone, Copy)]
pub enum Caching {
    /// Immutable for as long as it lives (plans, their renders).
    Immutable { max_age_s: u64 },
    /// Fixed for this build (example maps): public, so shared caches may
    /// keep it, unless the server requires API keys (`behind_keys`), when a
    /// shared cache must not hand it to clients without one (RFC 9111
    /// §3.5: `public` lets it store a response to a request with
    /// Authorization).
    Public { max_age_s: u64, behind_keys: bool },
}

/// Does `If-None-Match` in `req` match `etag`?
pub fn not_modified(req: &HeaderMap, etag: &str) -> bool {
    req.get_all(header::IF_NONE_MATCH).iter().any(|v| {
        v.to_str().is_ok_and(|s| {
            s.split(',')
                .map(|t| t.trim().trim_start_matches("W/"))
                .any(|t| t == "*" || t == etag)
        })
    })
}

/// Does `If-Match` in `req` fail for `etag`? Absent, it holds. Present,
/// it holds when one of its tags is `*` or equals `etag` by the strong
/// comparison (RFC 9110 §13.1.1: a weak tag never matches).
pub fn precondition_failed(req: &HeaderMap, etag: &str) -> bool {
    let mut values = req.get_all(header::IF_MATCH).iter().peekable();
    if values.peek().is_none() {
        return false;
    }
    !values.any(|v| {
        v.to_str()
            .is_ok_and(|s| s.split(',').map(str::trim).any(|t| t == "*" || t == etag))
    })
}

/// A byte representation; 412 when `If-Match` fails, 304 when the client
/// holds it already (evaluated in that order, RFC 9110 §13.2.2).
pub fn representation(
    req: &HeaderMap,
    media_type: &str,
    filename: Option<&str>,
    etag: &str,
    caching: Caching,
    body: Vec<u8>,
) -> Response {
    let cache = match caching {
        Caching::Immutable { max_age_s } => format!("private, max-age={max_age_s}, immutable"),
        Caching::Public {
            max_age_s,
            behind_keys: false,
        } => format!("public, max-age={max_age_s}"),
        Caching::Public {
            max_age_s,
            behind_keys: true,
        } => format!("private, max-age={max_age_s}"),
    };
    let mut headers = HeaderMap::new();
    if let Ok(v) = HeaderValue::from_str(etag) {
        headers.insert(header::ETAG, v);
    }
    if let Ok(v) = HeaderValue::from_str(&cache) {
        headers.insert(header::CACHE_CONTROL, v);
    }
    if precondition_failed(req, etag) {
        let mut res = ApiError::PreconditionFailed {
            etag: etag.to_string(),
        }
        .into_response();
        // The ETag tells the client what it should have sent; no caching
        // headers: a 412 is not to be stored.
        if let Ok(v) = HeaderValue::from_str(etag) {
            res.headers_mut().insert(header::ETAG, v);
        }
        return res;
    }
    if not_modified(req, etag) {
        return (StatusCode::NOT_MODIFIED, headers).into_response();
    }
    if let Ok(v) = HeaderValue::from_str(media_type) {
        headers.insert(header::CONTENT_TYPE, v);
    }
    if let Some(name) = filename {
        // Filenames are ours (ids and fixed names): no quoting issues.
        if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{name}\"")) {
            headers.insert(header::CONTENT_DISPOSITION, v);
        }
    }
    (StatusCode::OK, headers, body).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_matches_reference_vectors() {
        // FNV-1a 64 reference values (Fowler–Noll–Vo test suite).
        assert_eq!(etag_of(b""), "\"cbf29ce484222325-0\"");
        assert_eq!(etag_of(b"a"), "\"af63dc4c8601ec8c-1\"");
        assert_eq!(etag_of(b"foobar"), "\"85944171f73967e8-6\"");
    }

    #[test]
    fn if_match_fails_only_without_a_strong_match() {
        let with = |v: &'static str| {
            let mut h = HeaderMap::new();
            h.insert(header::IF_MATCH, HeaderValue::from_static(v));
            h
        };
        let tag = "\"abc\"";
        assert!(!precondition_failed(&HeaderMap::new(), tag));
        assert!(!precondition_failed(&with("\"x\", \"abc\""), tag));
        assert!(!precondition_failed(&with("*"), tag));
        // RFC 9110 §13.1.1: If-Match uses the strong comparison.
        assert!(precondition_failed(&with("W/\"abc\""), tag));
        assert!(precondition_failed(&with("\"abd\""), tag));
        // Evaluated before If-None-Match (§13.2.2): 412, not 304.
        let mut h = with("\"abd\"");
        h.insert(header::IF_NONE_MATCH, HeaderValue::from_static("\"abc\""));
        let r = representation(
            &h,
            "image/png",
            None,
            tag,
            Caching::Immutable { max_age_s: 1 },
            vec![1],
        );
        assert_eq!(r.status(), StatusCode::PRECONDITION_FAILED);
        assert_eq!(
            r.headers()[header::CONTENT_TYPE],
            "application/problem+json"
        );
        assert_eq!(r.headers()[header::ETAG], tag);
    }

    #[test]
    fn if_none_match_gives_304() {
        let mut h = HeaderMap::new();
        h.insert(
            header::IF_NONE_MATCH,
            HeaderValue::from_static("\"x\", W/\"abc\""),
        );
        let r = representation(
            &h,
            "image/png",
            None,
            "\"abc\"",
            Caching::Public {
                max_age_s: 1,
                behind_keys: false,
            },
            vec![1],
        );
        assert_eq!(r.status(), StatusCode::NOT_MODIFIED);
        assert_eq!(r.headers()[header::ETAG], "\"abc\"");
        let r = representation(
            &h,
            "image/png",
            Some("a.png"),
            "\"abd\"",
            Caching::Public {
                max_age_s: 1,
                behind_keys: false,
            },
            vec![1],
        );
        assert_eq!(r.status(), StatusCode::OK);
        assert_eq!(
            r.headers()[header::CONTENT_DISPOSITION],
            "attachment; filename=\"a.png\""
        );
    }
}
