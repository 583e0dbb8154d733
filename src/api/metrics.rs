//! Prometheus metrics in the text exposition format (0.0.4), kept in
//! process: requests by route, method and status, a latency histogram per
//! route, plan outcomes, and the CPU pool's depth.
//!
//! Not a metrics framework: a few counters behind one mutex, rendered by
//! hand; cheap next to a plan.

use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::Response;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Upper bounds of the latency buckets, in seconds.
pub const BUCKETS: [f64; 12] = [
    0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
];

#[derive(Default)]
struct Histogram {
    counts: [u64; BUCKETS.len()],
    count: u64,
    sum: f64,
}

#[derive(Default)]
struct Inner {
    requests: BTreeMap<(String, String, u16), u64>,
    latency: BTreeMap<String, Histogram>,
    plans: BTreeMap<&'static str, u64>,
}

/// The registry. Cheap to clone.
#[derive(Clone, Default)]
pub struct Metrics {
    inner: Arc<Mutex<Inner>>,
}

impl Metrics {
    pub fn record_request(&self, route: &str, method: &str, status: u16, seconds: f64) {
        let mut m = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        *m.requests
            .entry((route.to_string(), method.to_string(), status))
            .or_default() += 1;
        let h = m.latency.entry(route.to_string()).or_default();
        for (k, b) in BUCKETS.iter().enumerate() {
            if seconds <= *b {
                h.counts[k] += 1;
            }
        }
        h.count += 1;
        h.sum += seconds;
    }

    /// Count a plan outcome (`created`, `invalid`, `deadline`, `overloaded`, `failed`).
    pub fn record_plan(&self, outcome: &'static str) {
        let mut m = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        *m.plans.entry(outcome).or_default() += 1;
    }

    /// Render everything, with the gauges passed in by the caller.
    pub fn render(&self, gauges: &[(&str, &str, f64)]) -> String {
        let m = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        let mut out = String::new();
        out.push_str(
            "# HELP anistitch_http_requests_total HTTP requests by route, method and status.\n",
        );
        out.push_str("# TYPE anistitch_http_requests_total counter\n");
        for ((route, method, status), n) in &m.requests {
            let _ = writeln!(
                out,
                "anistitch_http_requests_total{{route=\"{}\",method=\"{}\",status=\"{status}\"}} {n}",
                escape(route),
                escape(method)
            );
        }
        out.push_str(
            "# HELP anistitch_http_request_duration_seconds HTTP request latency by route.\n",
        );
        out.push_str("# TYPE anistitch_http_request_duration_seconds histogram\n");
        for (route, h) in &m.latency {
            let r = escape(route);
            for (k, b) in BUCKETS.iter().enumerate() {
                let _ = writeln!(
                    out,
                    "anistitch_http_request_duration_seconds_bucket{{route=\"{r}\",le=\"{b}\"}} {}",
                    h.counts[k]
                );
            }
            let _ = writeln!(
                out,
                "anistitch_http_request_duration_seconds_bucket{{route=\"{r}\",le=\"+Inf\"}} {}",
                h.count
            );
            let _ = writeln!(
                out,
                "anistitch_http_request_duration_seconds_sum{{route=\"{r}\"}} {}",
                h.sum
            );
            let _ = writeln!(
                out,
                "anistitch_http_request_duration_seconds_count{{route=\"{r}\"}} {}",
                h.count
            );
        }
        out.push_str("# HELP anistitch_plans_total Plan requests by outcome.\n");
        out.push_str("# TYPE anistitch_plans_total counter\n");
        for outcome in ["created", "invalid", "deadline", "overloaded", "failed"] {
            let n = m.plans.get(outcome).copied().unwrap_or(0);
            let _ = writeln!(out, "anistitch_plans_total{{outcome=\"{outcome}\"}} {n}");
        }
        for (name, help, value) in gauges {
            let _ = writeln!(out, "# HELP {name} {help}");
            let _ = writeln!(out, "# TYPE {name} gauge");
            let _ = writeln!(out, "{name} {value}");
        }
        out
    }
}

fn escape(s: &str) -> String {
    s.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// The `method` label: the standard methods by name, any other as
/// `other`. A client may send any token as a method (each got a 405 and a
/// series of its own, so the label set grew without bound).
fn method_label(m: &axum::http::Method) -> String {
    use axum::http::Method;
    const KNOWN: [Method; 9] = [
        Method::GET,
        Method::HEAD,
        Method::POST,
        Method::PUT,
        Method::DELETE,
        Method::PATCH,
        Method::OPTIONS,
        Method::CONNECT,
        Method::TRACE,
    ];
    if KNOWN.contains(m) {
        m.as_str().to_string()
    } else {
        "other".to_string()
    }
}

/// Middleware: time every request and count it under its route template
/// (never the raw path, whose ids would explode the label set).
pub async fn track(State(metrics): State<Metrics>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_string())
        .unwrap_or_else(|| "unmatched".to_string());
    let method = method_label(req.method());
    let start = Instant::now();
    let res = next.run(req).await;
    metrics.record_request(
        &route,
        &method,
        res.status().as_u16(),
        start.elapsed().as_secs_f64(),
    );
    res
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_is_cumulative_and_counts_match() {
        let m = Metrics::default();
        m.record_request("/a", "GET", 200, 0.003);
        m.record_request("/a", "GET", 200, 0.2);
        m.record_request("/a", "POST", 422, 100.0);
        let text = m.render(&[("anistitch_cpu_queue_depth", "Jobs waiting.", 2.0)]);
        assert!(text.contains(
            "anistitch_http_requests_total{route=\"/a\",method=\"GET\",status=\"200\"} 2\n"
        ));
        assert!(text.contains(
            "anistitch_http_requests_total{route=\"/a\",method=\"POST\",status=\"422\"} 1\n"
        ));
        assert!(text.contains(
            "anistitch_http_request_duration_seconds_bucket{route=\"/a\",le=\"0.005\"} 1\n"
        ));
        assert!(text.contains(
            "anistitch_http_request_duration_seconds_bucket{route=\"/a\",le=\"0.25\"} 2\n"
        ));
        assert!(text.contains(
            "anistitch_http_request_duration_seconds_bucket{route=\"/a\",le=\"30\"} 2\n"
        ));
        assert!(text.contains(
            "anistitch_http_request_duration_seconds_bucket{route=\"/a\",le=\"+Inf\"} 3\n"
        ));
        assert!(text.contains("anistitch_http_request_duration_seconds_count{route=\"/a\"} 3\n"));
        assert!(text.contains("anistitch_cpu_queue_depth 2\n"));
    }
}
