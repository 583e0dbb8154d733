//! `anistitch jobs …`: a client of a running server's `/v1/jobs` API —
//! submit, list, get, watch (server-sent events with a progress bar),
//! cancel, and fetch the artefacts into a directory.
//!
//! Not the job system: this file only speaks HTTP to `--server`; nothing
//! here runs a job.

use super::{CliError, CliResult, read_input};
use clap::{Args, Subcommand};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args, Debug)]
pub struct ServerArgs {
    /// Base URL of the anistitch server.
    #[arg(
        long,
        env = "ANISTITCH_SERVER",
        default_value = "http://127.0.0.1:8080",
        global = true
    )]
    server: String,
    /// Bearer token, when the server runs with API keys.
    #[arg(long, env = "ANISTITCH_API_KEY", hide_env_values = true, global = true)]
    api_key: Option<String>,
}

#[derive(Subcommand, Debug)]
pub enum JobsCommand {
    /// Submit a job; prints the job as JSON (or follows it with --watch).
    Submit {
        /// The request as JSON text, e.g. '{"kind":"optimize","scenario":"table"}'.
        #[arg(long, conflicts_with = "request")]
        json: Option<String>,
        /// The request as a JSON file.
        #[arg(long)]
        request: Option<PathBuf>,
        /// Density map PNG to upload (sends multipart).
        #[arg(long)]
        density: Option<PathBuf>,
        /// Direction map PNG to upload (sends multipart).
        #[arg(long)]
        direction: Option<PathBuf>,
        /// Idempotency-Key: retrying with the same key returns the same job.
        #[arg(long)]
        idempotency_key: Option<String>,
        /// Follow the job until it finishes.
        #[arg(long)]
        watch: bool,
        #[command(flatten)]
        server: ServerArgs,
    },
    /// List jobs, newest first.
    List {
        #[arg(long)]
        status: Option<String>,
        #[arg(long)]
        kind: Option<String>,
        #[arg(long)]
        limit: Option<u32>,
        /// Cursor from the previous page's `next`.
        #[arg(long)]
        after: Option<String>,
        #[command(flatten)]
        server: ServerArgs,
    },
    /// Show one job as JSON.
    Get {
        id: String,
        #[command(flatten)]
        server: ServerArgs,
    },
    /// Follow a job's events with a progress bar until it finishes; exit 0
    /// only when it succeeded.
    Watch {
        id: String,
        #[command(flatten)]
        server: ServerArgs,
    },
    /// Ask a job to stop (its best result so far is kept).
    Cancel {
        id: String,
        #[command(flatten)]
        server: ServerArgs,
    },
    /// Download a job's result JSON and every artefact into a directory.
    Fetch {
        id: String,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        server: ServerArgs,
    },
}

struct Client {
    http: reqwest::Client,
    base: String,
    key: Option<String>,
}

impl Client {
    fn new(a: &ServerArgs) -> Result<Client, CliError> {
        let base = a.server.trim_end_matches('/').to_string();
        if !(base.starts_with("http://") || base.starts_with("https://")) {
            return Err(CliError::new(
                "--server",
                format!("`{base}` is not an http:// or https:// URL"),
            ));
        }
        let http = reqwest::Client::builder()
            .connect_timeout(Duration::from_secs(10))
            .build()
            .map_err(|e| CliError::new("--server", e))?;
        Ok(Client {
            http,
            base,
            key: a.api_key.clone(),
        })
    }

    fn req(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let r = self.http.request(method, format!("{}{path}", self.base));
        match &self.key {
            Some(k) => r.bearer_auth(k),
            None => r,
        }
    }

    /// Send, and turn a non-2xx answer into its problem detail.
    async fn send(&self, r: reqwest::RequestBuilder) -> Result<reqwest::Response, CliError> {
        let res = r
            .send()
            .await
            .map_err(|e| CliError::new("--server", format!("{}: {e}", self.base)))?;
        if res.status().is_success() {
            return Ok(res);
        }
        let status = res.status();
        let text = res.text().await.unwrap_or_default();
        let detail = serde_json::from_str::<serde_json::Value>(&text)
            .ok()
            .and_then(|v| v["detail"].as_str().map(str::to_string))
            .unwrap_or(text);
        Err(CliError::new("server", format!("{status}: {detail}")))
    }

    async fn json(&self, r: reqwest::RequestBuilder) -> Result<serde_json::Value, CliError> {
        self.send(r)
            .await?
            .json()
            .await
            .map_err(|e| CliError::new("server", format!("invalid JSON answer: {e}")))
    }
}

fn print_json(v: &serde_json::Value) {
    println!(
        "{}",
        serde_json::to_string_pretty(v).expect("JSON serialises")
    );
}

pub fn run(cmd: JobsCommand) -> CliResult {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::new("jobs", format!("cannot start the runtime: {e}")))?;
    rt.block_on(run_async(cmd))
}

async fn run_async(cmd: JobsCommand) -> CliResult {
    match cmd {
        JobsCommand::Submit {
            json,
            request,
            density,
            direction,
            idempotency_key,
            watch: follow,
            server,
        } => {
            let c = Client::new(&server)?;
            let (arg, text) = match (json, request) {
                (Some(j), _) => ("--json", j),
                (None, Some(p)) => {
                    let bytes = read_input("--request", &p)?;
                    let text = String::from_utf8(bytes)
                        .map_err(|_| CliError::new("--request", "is not UTF-8 text"))?;
                    ("--request", text)
                }
                (None, None) => {
                    return Err(CliError::new(
                        "--json",
                        "give the request with --json TEXT or --request FILE",
                    ));
                }
            };
            let body: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| CliError::new(arg, format!("not JSON: {e}")))?;
            let mut r = c.req(reqwest::Method::POST, "/v1/jobs");
            if let Some(k) = &idempotency_key {
                r = r.header("Idempotency-Key", format!("\"{k}\""));
            }
            r = if density.is_some() || direction.is_some() {
                let mut form = reqwest::multipart::Form::new().part(
                    "params",
                    reqwest::multipart::Part::text(body.to_string())
                        .mime_str("application/json")
                        .expect("static mime"),
                );
                for (arg, name, path) in [
                    ("--density", "density", &density),
                    ("--direction", "direction", &direction),
                ] {
                    if let Some(p) = path {
                        let bytes = read_input(arg, p)?;
                        form = form.part(
                            name,
                            reqwest::multipart::Part::bytes(bytes)
                                .file_name(format!("{name}.png"))
                                .mime_str("image/png")
                                .expect("static mime"),
                        );
                    }
                }
                r.multipart(form)
            } else {
                r.json(&body)
            };
            let job = c.json(r).await?;
            if follow {
                let id = job["id"].as_str().unwrap_or_default().to_string();
                eprintln!("submitted job {id}");
                watch(&c, &id).await
            } else {
                print_json(&job);
                Ok(())
            }
        }
        JobsCommand::List {
            status,
            kind,
            limit,
            after,
            server,
        } => {
            let c = Client::new(&server)?;
            let mut q: Vec<(&str, String)> = Vec::new();
            if let Some(s) = status {
                q.push(("status", s));
            }
            if let Some(k) = kind {
                q.push(("kind", k));
            }
            if let Some(l) = limit {
                q.push(("limit", l.to_string()));
            }
            if let Some(a) = after {
                q.push(("after", a));
            }
            let url = reqwest::Url::parse_with_params(&format!("{}/v1/jobs", c.base), &q)
                .map_err(|e| CliError::new("--server", e))?;
            let mut r = c.http.get(url);
            if let Some(k) = &c.key {
                r = r.bearer_auth(k);
            }
            let v = c.json(r).await?;
            print_json(&v);
            Ok(())
        }
        JobsCommand::Get { id, server } => {
            let c = Client::new(&server)?;
            let v = c
                .json(c.req(reqwest::Method::GET, &format!("/v1/jobs/{}", path_id(&id)?)))
                .await?;
            print_json(&v);
            Ok(())
        }
        JobsCommand::Watch { id, server } => {
            let c = Client::new(&server)?;
            watch(&c, path_id(&id)?).await
        }
        JobsCommand::Cancel { id, server } => {
            let c = Client::new(&server)?;
            let v = c
                .json(c.req(
                    reqwest::Method::POST,
                    &format!("/v1/jobs/{}/cancel", path_id(&id)?),
                ))
                .await?;
            print_json(&v);
            Ok(())
        }
        JobsCommand::Fetch { id, out, server } => {
            let c = Client::new(&server)?;
            fetch(&c, path_id(&id)?, &out).await
        }
    }
}

/// Ids are opaque but URL-safe; refuse anything that would change the path.
fn path_id(id: &str) -> Result<&str, CliError> {
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-') {
        return Err(CliError::new(
            "ID",
            format!("`{id}` is not a job id (letters, digits and '-')"),
        ));
    }
    Ok(id)
}

/// One parsed server-sent event.
#[derive(Debug, Default, PartialEq)]
struct SseEvent {
    event: String,
    id: Option<String>,
    data: String,
}

/// Split complete events off the front of `buf` (the rest stays).
fn take_events(buf: &mut String) -> Vec<SseEvent> {
    let mut out = Vec::new();
    loop {
        let normalized = buf.replace("\r\n", "\n");
        *buf = normalized;
        let Some(end) = buf.find("\n\n") else { break };
        let block: String = buf.drain(..end + 2).collect();
        let mut ev = SseEvent::default();
        let mut data = Vec::new();
        for line in block.lines() {
            if line.starts_with(':') {
                continue;
            }
            let (field, value) = line.split_once(':').unwrap_or((line, ""));
            let value = value.strip_prefix(' ').unwrap_or(value);
            match field {
                "event" => ev.event = value.to_string(),
                "id" => ev.id = Some(value.to_string()),
                "data" => data.push(value.to_string()),
                _ => {}
            }
        }
        if data.is_empty() && ev.event.is_empty() {
            continue;
        }
        ev.data = data.join("\n");
        if ev.event.is_empty() {
            ev.event = "message".into();
        }
        out.push(ev);
    }
    out
}

/// Follow `/events`, reconnecting with Last-Event-ID, until the terminal
/// event. Ok only when the job succeeded.
async fn watch(c: &Client, id: &str) -> CliResult {
    use futures::StreamExt;
    let bar = super::progress_bar(0, "generation");
    let mut last_id: Option<String> = None;
    let mut failures = 0;
    loop {
        let mut r = c.req(reqwest::Method::GET, &format!("/v1/jobs/{id}/events"));
        if let Some(l) = &last_id {
            r = r.header("Last-Event-ID", l);
        }
        let res = match c.send(r).await {
            Ok(res) => res,
            Err(e) if failures < 5 && e.arg == "--server" => {
                failures += 1;
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
            Err(e) => return Err(e),
        };
        let mut stream = res.bytes_stream();
        let mut buf = String::new();
        while let Some(chunk) = stream.next().await {
            let Ok(chunk) = chunk else { break };
            buf.push_str(&String::from_utf8_lossy(&chunk));
            for ev in take_events(&mut buf) {
                if ev.id.is_some() {
                    last_id = ev.id.clone();
                }
                let job: serde_json::Value = serde_json::from_str(&ev.data).unwrap_or_default();
                let p = &job["progress"];
                if let (Some(g), Some(m)) =
                    (p["generation"].as_u64(), p["max_generations"].as_u64())
                {
                    bar.set_length(m);
                    bar.set_position(g);
                    let best = p["best_loss"]
                        .as_f64()
                        .map_or(String::new(), |b| format!("best {b:.4e}"));
                    bar.set_message(best);
                }
                match ev.event.as_str() {
                    "progress" if bar.is_hidden() => {
                        eprintln!(
                            "{} generation {}/{} best_loss {}",
                            job["status"].as_str().unwrap_or("?"),
                            p["generation"],
                            p["max_generations"],
                            p["best_loss"]
                        );
                    }
                    "succeeded" => {
                        bar.finish_and_clear();
                        print_json(&job);
                        return Ok(());
                    }
                    "failed" | "canceled" => {
                        bar.finish_and_clear();
                        print_json(&job);
                        let why = job["error"]["detail"].as_str().unwrap_or("");
                        return Err(CliError::new(
                            "job",
                            format!(
                                "{id} {}{}",
                                ev.event,
                                if why.is_empty() {
                                    String::new()
                                } else {
                                    format!(": {why}")
                                }
                            ),
                        ));
                    }
                    _ => {}
                }
            }
        }
        // The stream broke before the terminal event: resume.
        failures += 1;
        if failures > 20 {
            return Err(CliError::new("--server", "the event stream keeps breaking"));
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

/// Names a server may give artefacts: plain file names only.
fn safe_name(name: &str) -> bool {
    !name.is_empty()
        && name != "."
        && name != ".."
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
}

async fn fetch(c: &Client, id: &str, out: &std::path::Path) -> CliResult {
    let result = c
        .json(c.req(reqwest::Method::GET, &format!("/v1/jobs/{id}/result")))
        .await?;
    std::fs::create_dir_all(out)
        .map_err(|e| CliError::new("--out", format!("cannot create {}: {e}", out.display())))?;
    super::write_output(
        "--out",
        &out.join("result.json"),
        serde_json::to_string_pretty(&result)
            .expect("JSON serialises")
            .as_bytes(),
    )?;
    let mut n = 0;
    for a in result["artefacts"].as_array().into_iter().flatten() {
        let (Some(name), Some(href)) = (a["name"].as_str(), a["href"].as_str()) else {
            continue;
        };
        if !safe_name(name) || !href.starts_with('/') {
            return Err(CliError::new(
                "server",
                format!("refusing artefact name `{name}`"),
            ));
        }
        let bytes = c
            .send(c.req(reqwest::Method::GET, href))
            .await?
            .bytes()
            .await
            .map_err(|e| CliError::new("server", e))?;
        super::write_output("--out", &out.join(name), &bytes)?;
        eprintln!("{name} ({} bytes)", bytes.len());
        n += 1;
    }
    eprintln!("{n} artefacts written to {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sse_parser_follows_the_event_stream_format() {
        // Framing per the WHATWG HTML "server-sent events" section:
        // comments, multi-line data, CRLF, and a partial event kept.
        let mut buf = String::from(
            ": keep-alive\n\nevent: progress\nid: 7\ndata: {\"a\":\ndata: 1}\n\r\nevent: succeeded\nid: 8\ndata: x\n\nevent: prog",
        );
        let evs = take_events(&mut buf);
        assert_eq!(
            evs,
            vec![
                SseEvent {
                    event: "progress".into(),
                    id: Some("7".into()),
                    data: "{\"a\":\n1}".into()
                },
                SseEvent {
                    event: "succeeded".into(),
                    id: Some("8".into()),
                    data: "x".into()
                },
            ]
        );
        assert_eq!(buf, "event: prog");
    }

    #[test]
    fn artefact_names_cannot_escape_the_directory() {
        assert!(safe_name("stitches.dst"));
        assert!(safe_name("render-after.png"));
        for bad in ["", ".", "..", "../x", "a/b", "a\\b", "x y"] {
            assert!(!safe_name(bad), "{bad}");
        }
    }
}

/// `anistitch serve` flags of the job system.
#[derive(Args, Debug)]
pub struct JobServeArgs {
    /// `postgres://…` to keep jobs and their queue in PostgreSQL, shared by
    /// replicas; default: the SQLite file in --data.
    #[arg(long, env = "ANISTITCH_DATABASE_URL", hide_env_values = true)]
    pub database: Option<String>,
    /// Most jobs waiting to run; beyond it, POST /v1/jobs answers 429.
    #[arg(long, default_value_t = 64)]
    max_queued_jobs: u64,
    /// Jobs running at once in this process.
    #[arg(long, default_value_t = 2)]
    max_running_jobs: usize,
    /// Threads of the jobs' CPU pool (default: cores − 1, at least 1).
    #[arg(long)]
    job_threads: Option<usize>,
    /// Runs of one job, counting take-overs after crashes.
    #[arg(long, default_value_t = 3)]
    job_max_attempts: u32,
    /// Default run-time budget of a job, seconds.
    #[arg(long, default_value_t = 1800)]
    job_deadline_s: u64,
    /// Largest run-time budget a request may ask for, seconds.
    #[arg(long, default_value_t = 21_600)]
    job_max_deadline_s: u64,
    /// Hours a finished job and its artefacts are kept.
    #[arg(long, default_value_t = 168.0)]
    job_ttl_hours: f64,
}

impl JobServeArgs {
    pub fn config(&self) -> Result<anistitch::jobs::JobsConfig, CliError> {
        let d = anistitch::jobs::JobsConfig::default();
        let positive = |arg: &str, v: u64| {
            if v == 0 {
                Err(CliError::new(arg, "must be at least 1"))
            } else {
                Ok(v)
            }
        };
        if let Some(url) = &self.database
            && !(url.starts_with("postgres://") || url.starts_with("postgresql://"))
        {
            return Err(CliError::new(
                "--database",
                "must be a postgres:// URL (the default database is the SQLite file in --data)",
            ));
        }
        if !(self.job_ttl_hours.is_finite()
            && self.job_ttl_hours > 0.0
            && self.job_ttl_hours <= 87_600.0)
        {
            return Err(CliError::new(
                "--job-ttl-hours",
                format!("{} is outside (0, 87600]", self.job_ttl_hours),
            ));
        }
        let deadline = positive("--job-deadline-s", self.job_deadline_s)?;
        let max_deadline = positive("--job-max-deadline-s", self.job_max_deadline_s)?;
        if deadline > max_deadline {
            return Err(CliError::new(
                "--job-deadline-s",
                format!("{deadline} is more than --job-max-deadline-s {max_deadline}"),
            ));
        }
        let threads = self.job_threads.unwrap_or(d.cpu_threads);
        if threads == 0 || threads > 1024 {
            return Err(CliError::new(
                "--job-threads",
                format!("{threads} is outside 1..=1024"),
            ));
        }
        if self.max_running_jobs == 0 || self.max_running_jobs > 1024 {
            return Err(CliError::new(
                "--max-running-jobs",
                format!("{} is outside 1..=1024", self.max_running_jobs),
            ));
        }
        // Zero would answer every submission 429 for ever.
        if self.max_queued_jobs == 0 || self.max_queued_jobs > 1_000_000 {
            return Err(CliError::new(
                "--max-queued-jobs",
                format!("{} is outside 1..=1000000", self.max_queued_jobs),
            ));
        }
        if self.job_max_attempts == 0 || self.job_max_attempts > 100 {
            return Err(CliError::new(
                "--job-max-attempts",
                format!("{} is outside 1..=100", self.job_max_attempts),
            ));
        }
        Ok(anistitch::jobs::JobsConfig {
            max_queued: self.max_queued_jobs,
            max_concurrent: self.max_running_jobs,
            cpu_threads: threads,
            max_attempts: self.job_max_attempts,
            default_deadline: Duration::from_secs(deadline),
            max_deadline: Duration::from_secs(max_deadline),
            ttl: Duration::from_secs_f64(self.job_ttl_hours * 3600.0),
            ..d
        })
    }
}
