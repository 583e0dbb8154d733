//! Service configuration: every limit and knob of the HTTP service, with the
//! defaults README states. Built by `anistitch serve` from flags and
//! environment, or directly by tests.
//!
//! Not a parser of flags or files (that is `cli::serve`): plain values.

use crate::maps::DecodeLimits;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

/// Where plans live and for how long.
#[derive(Debug, Clone, PartialEq)]
pub struct Retention {
    /// A plan and its artefacts are deleted this long after creation.
    pub ttl: Duration,
    /// When the stored plans exceed this many bytes, the oldest go first.
    pub max_bytes: u64,
    /// How often expired plans are swept.
    pub sweep_every: Duration,
}

impl Default for Retention {
    fn default() -> Self {
        Retention {
            ttl: Duration::from_secs(7 * 24 * 3600),
            max_bytes: 1024 * 1024 * 1024,
            sweep_every: Duration::from_secs(60),
        }
    }
}

/// Bounds on what one request may cost.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceLimits {
    /// Largest request body in bytes (multipart or JSON, all parts together).
    pub max_body_bytes: usize,
    /// PNG decoding bounds (bytes, width, height, decoder allocation).
    pub decode: DecodeLimits,
    /// Most sample points one plan may ask for.
    pub max_points: usize,
    /// CPU time one plan may take before it is cancelled (422).
    pub plan_timeout: Duration,
    /// CPU jobs (plans, renders) running at once.
    pub cpu_slots: usize,
    /// CPU jobs allowed to wait for a slot; beyond that, 503 + Retry-After.
    pub cpu_queue: usize,
    /// Seconds a client is told to wait when the CPU queue is full.
    pub retry_after_s: u64,
    /// How long a client may take to send a request's headers, and again
    /// its body; then the connection is closed (headers) or the request
    /// answered 400 (body). hyper times the headers of the next request
    /// on a kept-alive connection from the end of the last answer, so this
    /// is also how long an idle connection stays open.
    pub read_timeout: Duration,
}

impl Default for ServiceLimits {
    fn default() -> Self {
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(2);
        ServiceLimits {
            max_body_bytes: 32 * 1024 * 1024,
            decode: DecodeLimits {
                max_bytes: 32 * 1024 * 1024,
                max_width: 2048,
                max_height: 2048,
                max_alloc: 256 * 1024 * 1024,
            },
            max_points: 100_000,
            plan_timeout: Duration::from_secs(30),
            cpu_slots: cores,
            cpu_queue: 32,
            retry_after_s: 1,
            read_timeout: Duration::from_secs(30),
        }
    }
}

/// Everything the service needs to run.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceConfig {
    /// Address to listen on.
    pub bind: SocketAddr,
    /// Directory of the embedded SQLite store.
    pub data_dir: PathBuf,
    pub limits: ServiceLimits,
    pub retention: Retention,
    /// Origins allowed by CORS (`*` allows any); empty: no CORS headers.
    pub cors_origins: Vec<String>,
    /// Bearer tokens accepted on `/v1`; empty: no authentication.
    pub api_keys: Vec<String>,
    /// How long in-flight requests get to finish after SIGTERM.
    pub shutdown_grace: Duration,
    /// `postgres://…` to put jobs and their queue in PostgreSQL (replicas
    /// share it); `None`: the SQLite file in `data_dir`.
    pub database: Option<String>,
    /// Bounds and timings of durable jobs.
    pub jobs: crate::jobs::JobsConfig,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        ServiceConfig {
            bind: SocketAddr::from(([127, 0, 0, 1], 8080)),
            data_dir: PathBuf::from("anistitch-data"),
            limits: ServiceLimits::default(),
            retention: Retention::default(),
            cors_origins: Vec::new(),
            api_keys: Vec::new(),
            shutdown_grace: Duration::from_secs(60),
            database: None,
            jobs: crate::jobs::JobsConfig::default(),
        }
    }
}

/// Whether `o` is a serialised origin as a browser sends it in `Origin`
/// (RFC 6454: scheme "://" host [":" port], nothing after): CORS compares
/// it byte for byte, so `https://a.example/` would never match anything.
fn is_origin(o: &str) -> bool {
    let Some((scheme, rest)) = o.split_once("://") else {
        return false;
    };
    let scheme_ok = !scheme.is_empty()
        && scheme.starts_with(|c: char| c.is_ascii_alphabetic())
        && scheme
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c));
    let (host, port) = match rest.rsplit_once(':') {
        // An IPv6 literal holds colons of its own.
        Some((h, p)) if !p.contains(']') => (h, Some(p)),
        _ => (rest, None),
    };
    let host_ok = !host.is_empty()
        && host
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-.[]:".contains(c));
    let port_ok = port.is_none_or(|p| !p.is_empty() && p.len() <= 5 && p.parse::<u16>().is_ok());
    scheme_ok && host_ok && port_ok
}

/// A configuration value out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {value} is outside {range}")]
pub struct ConfigError {
    pub field: &'static str,
    pub value: String,
    pub range: &'static str,
}

impl ServiceConfig {
    /// Check every knob before anything starts.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let l = &self.limits;
        let err = |field, value: String, range| {
            Err(ConfigError {
                field,
                value,
                range,
            })
        };
        if l.max_body_bytes < 1024 {
            return err("max_body_bytes", l.max_body_bytes.to_string(), ">= 1024");
        }
        if l.decode.max_width == 0 || l.decode.max_height == 0 {
            return err("max_image_px", l.decode.max_width.to_string(), ">= 1");
        }
        if l.max_points == 0 {
            return err("max_points", "0".into(), ">= 1");
        }
        if l.read_timeout.is_zero() {
            return err("read_timeout", "0".into(), "> 0 s");
        }
        if l.plan_timeout.is_zero() {
            return err("plan_timeout", "0".into(), "> 0 s");
        }
        if l.cpu_slots == 0 || l.cpu_slots > 1024 {
            return err("cpu_slots", l.cpu_slots.to_string(), "1..=1024");
        }
        if l.cpu_queue > 100_000 {
            return err("cpu_queue", l.cpu_queue.to_string(), "0..=100000");
        }
        if self.retention.ttl.is_zero() {
            return err("ttl", "0".into(), "> 0 s");
        }
        if self.retention.sweep_every.is_zero() {
            return err("sweep_every", "0".into(), "> 0 s");
        }
        for k in &self.api_keys {
            if crate::api::auth::key_problem(k).is_some() {
                return err(
                    "api_keys",
                    format!("a key of {} characters", k.len()),
                    "keys of >= 16 visible ASCII characters without spaces",
                );
            }
        }
        for o in &self.cors_origins {
            if o != "*" && !is_origin(o) {
                return err(
                    "cors_origin",
                    o.clone(),
                    "origins such as https://example.com or http://localhost:3000 (scheme://host[:port], no path, no trailing slash) or *",
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod origin_tests {
    use super::is_origin;

    #[test]
    fn origins_are_what_browsers_send() {
        for ok in [
            "https://studio.example",
            "http://localhost:3000",
            "http://127.0.0.1:8080",
            "http://[::1]:8080",
            "app+x://host",
        ] {
            assert!(is_origin(ok), "{ok}");
        }
        for bad in [
            "https://studio.example/",
            "https://studio.example/path",
            "not a url",
            "studio.example",
            "https://",
            "https://a.example:",
            "https://a.example:99999",
            "https://a b",
            "://host",
        ] {
            assert!(!is_origin(bad), "{bad}");
        }
    }
}
