//! The job system against real databases (a SQLite file; PostgreSQL on
//! 127.0.0.1:5432, one database per test), with the counting runner:
//! lifecycle, progress, cancel, idempotency, bounds, deadline, TTL, delete,
//! and take-over of a killed node's job from its last checkpoint.

use crate::jobs_support::*;
use crate::support::scratch;
use anistitch::jobs::{JobError, JobStatus, JobsConfig, ListFilter};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(30);

#[test]
fn job_runs_to_success_with_progress_result_and_artefact() {
    let dir = scratch();
    let node = Node::start(&sqlite_url(dir.path()), fast_config(), true);
    let job = node.submit(5, 20);
    assert_eq!(job.status, JobStatus::Enqueued);
    assert_eq!(job.progress.as_ref().unwrap().max_generations, 5);
    assert_eq!(job.id.len(), 32, "uuid v7, hex");
    let done = node.wait_terminal(&job.id, T);
    assert_eq!(done.status, JobStatus::Succeeded, "{done:#?}");
    assert_eq!(done.attempt, 1);
    assert_eq!(done.completions, 1);
    let p = done.progress.clone().unwrap();
    assert_eq!((p.generation, p.max_generations, p.evaluations), (5, 5, 50));
    assert_eq!(p.fraction, 1.0);
    assert_eq!(p.best_loss, Some(0.2));
    assert!(done.started_ms.unwrap() >= done.created_ms);
    assert!(done.finished_ms.unwrap() >= done.started_ms.unwrap());
    let ttl = JobsConfig::default().ttl.as_millis() as i64;
    assert_eq!(done.expires_ms, Some(done.finished_ms.unwrap() + ttl));
    assert_eq!(state_of(&done).history, vec![1, 2, 3, 4, 5]);
    assert_eq!(done.artefacts, vec!["history.json".to_string()]);
    let (ct, bytes) = node
        .block_on(node.sys.artefact(&job.id, "history.json"))
        .unwrap();
    assert_eq!(ct, "application/json");
    let stored: CountState = serde_json::from_slice(&bytes).unwrap();
    assert_eq!(stored.history, vec![1, 2, 3, 4, 5]);
    assert!(matches!(
        node.block_on(node.sys.artefact(&job.id, "nope.png")),
        Err(JobError::ArtefactNotFound { .. })
    ));
}

#[test]
fn list_filters_by_status_and_kind_with_a_cursor() {
    let dir = scratch();
    // No workers: everything stays enqueued unless canceled.
    let node = Node::start(&sqlite_url(dir.path()), fast_config(), false);
    let ids: Vec<String> = (0..5).map(|i| node.submit(3 + i, 10).id).collect();
    node.block_on(node.sys.cancel(&ids[1])).unwrap();
    let all = |f: ListFilter| node.block_on(node.sys.list(&f)).unwrap();
    let page1 = all(ListFilter {
        limit: 2,
        ..Default::default()
    });
    assert_eq!(
        page1.iter().map(|j| &j.id).collect::<Vec<_>>(),
        vec![&ids[4], &ids[3]],
        "newest first"
    );
    let page2 = all(ListFilter {
        limit: 10,
        before: Some(page1[1].id.clone()),
        ..Default::default()
    });
    assert_eq!(
        page2.iter().map(|j| &j.id).collect::<Vec<_>>(),
        vec![&ids[2], &ids[1], &ids[0]]
    );
    let canceled = all(ListFilter {
        limit: 10,
        status: Some(JobStatus::Canceled),
        ..Default::default()
    });
    assert_eq!(canceled.len(), 1);
    assert_eq!(canceled[0].id, ids[1]);
    let plans = all(ListFilter {
        limit: 10,
        kind: Some(anistitch::jobs::JobKind::Plan),
        ..Default::default()
    });
    assert!(plans.is_empty());
}

#[test]
fn cancel_stops_a_running_job_within_two_seconds_and_keeps_its_best() {
    let dir = scratch();
    let node = Node::start(&sqlite_url(dir.path()), fast_config(), true);
    let job = node.submit(10_000, 20);
    node.wait(&job.id, T, |j| {
        j.progress.as_ref().is_some_and(|p| p.generation >= 3)
    });
    let t0 = Instant::now();
    let after = node.block_on(node.sys.cancel(&job.id)).unwrap();
    assert!(after.cancel_requested);
    let done = node.wait_terminal(&job.id, Duration::from_secs(2));
    assert!(t0.elapsed() <= Duration::from_secs(2));
    assert_eq!(done.status, JobStatus::Canceled);
    assert_eq!(done.completions, 1);
    let s = state_of(&done);
    assert!(s.history.len() >= 3 && s.history.len() < 10_000, "{s:?}");
    assert_eq!(done.artefacts, vec!["history.json".to_string()]);
    assert_eq!(run_of(&done), (elapsed_of(&done), true), "{done:#?}");
    // Idempotent: cancelling again changes nothing.
    let again = node.block_on(node.sys.cancel(&job.id)).unwrap();
    assert_eq!(again.status, JobStatus::Canceled);
    assert_eq!(again.completions, 1);
    assert_eq!(again.revision, done.revision);
}

#[test]
fn cancel_of_an_enqueued_job_is_immediate_and_delete_forgets_finished_jobs() {
    let dir = scratch();
    let node = Node::start(&sqlite_url(dir.path()), fast_config(), false);
    let job = node.submit(5, 10);
    let c = node.block_on(node.sys.cancel(&job.id)).unwrap();
    assert_eq!(c.status, JobStatus::Canceled);
    assert!(c.finished_ms.is_some());
    node.block_on(node.sys.delete(&job.id)).unwrap();
    assert!(matches!(node.get(&job.id), Err(JobError::NotFound(_))));
    assert!(matches!(
        node.block_on(node.sys.delete(&job.id)),
        Err(JobError::NotFound(_))
    ));
    assert!(matches!(
        node.block_on(node.sys.cancel("0000")),
        Err(JobError::NotFound(_))
    ));
}

#[test]
fn delete_refuses_a_running_job() {
    let dir = scratch();
    let node = Node::start(&sqlite_url(dir.path()), fast_config(), true);
    let job = node.submit(10_000, 20);
    node.wait(&job.id, T, |j| j.status == JobStatus::Processing);
    match node.block_on(node.sys.delete(&job.id)) {
        Err(JobError::StillRunning { status, .. }) => assert_eq!(status, "processing"),
        other => panic!("expected StillRunning, got {other:?}"),
    }
    node.block_on(node.sys.cancel(&job.id)).unwrap();
    node.wait_terminal(&job.id, T);
    node.block_on(node.sys.delete(&job.id)).unwrap();
    assert!(matches!(
        node.block_on(node.sys.artefact(&job.id, "history.json")),
        Err(JobError::ArtefactNotFound { .. })
    ));
}

#[test]
fn idempotency_key_replays_the_same_job_and_refuses_another_body() {
    let dir = scratch();
    let node = Node::start(&sqlite_url(dir.path()), fast_config(), false);
    let mut req = count_request(7, 10);
    req.idempotency_key = Some("key-1".into());
    let a = node.block_on(node.sys.submit(req.clone())).unwrap();
    assert!(a.created);
    // Same body with the keys in another order is the same request.
    let mut same = req.clone();
    same.input.params = serde_json::json!({"ms_per_generation": 10, "generations": 7});
    let b = node.block_on(node.sys.submit(same)).unwrap();
    assert!(!b.created);
    assert_eq!(a.job.id, b.job.id);
    let mut other = req.clone();
    other.input.params["generations"] = serde_json::json!(8);
    match node.block_on(node.sys.submit(other)) {
        Err(JobError::IdempotencyMismatch { key, job_id }) => {
            assert_eq!((key.as_str(), job_id), ("key-1", a.job.id.clone()))
        }
        other => panic!("expected IdempotencyMismatch, got {other:?}"),
    }
    let all = node
        .block_on(node.sys.list(&ListFilter {
            limit: 10,
            ..Default::default()
        }))
        .unwrap();
    assert_eq!(all.len(), 1);
}

#[test]
fn bounds_queue_limit_deadline_cap_and_validation_before_enqueue() {
    let dir = scratch();
    let config = JobsConfig {
        max_queued: 2,
        ..fast_config()
    };
    let node = Node::start(&sqlite_url(dir.path()), config.clone(), false);
    node.submit(3, 10);
    node.submit(3, 10);
    match node.submit_req(count_request(3, 10)) {
        Err(JobError::QueueFull { queued, limit }) => assert_eq!((queued, limit), (2, 2)),
        other => panic!("expected QueueFull, got {other:?}"),
    }
    let mut req = count_request(3, 10);
    req.deadline_seconds = Some(config.max_deadline.as_secs() + 1);
    let e = node.submit_req(req).unwrap_err();
    assert!(e.to_string().contains("deadline_seconds"), "{e}");
    let e = node.submit_req(count_request(0, 10)).unwrap_err();
    assert!(e.to_string().contains("generations"), "{e}");
    let mut req = count_request(3, 10);
    req.input.params["extra"] = serde_json::json!(1);
    assert!(matches!(
        node.submit_req(req),
        Err(JobError::Invalid { .. })
    ));
    let mut req = count_request(3, 10);
    req.kind = anistitch::jobs::JobKind::Calibrate;
    assert!(matches!(
        node.submit_req(req),
        Err(JobError::KindUnavailable("calibrate"))
    ));
}

#[test]
fn a_job_past_its_deadline_fails_with_the_reason_and_keeps_its_best() {
    let dir = scratch();
    let node = Node::start(&sqlite_url(dir.path()), fast_config(), true);
    let mut req = count_request(10_000, 20);
    req.deadline_seconds = Some(1);
    let job = node.submit_req(req).unwrap();
    let done = node.wait_terminal(&job.id, T);
    assert_eq!(done.status, JobStatus::Failed);
    let err = done.error.clone().unwrap();
    assert_eq!(err.code, "deadline_exceeded");
    assert!(
        err.detail.contains("deadline_seconds = 1"),
        "{}",
        err.detail
    );
    assert!(!state_of(&done).history.is_empty());
    // Stopped by its deadline, not canceled by a client.
    assert_eq!(run_of(&done), (elapsed_of(&done), false), "{done:#?}");
}

#[test]
fn finished_jobs_are_forgotten_after_their_ttl() {
    let dir = scratch();
    let config = JobsConfig {
        ttl: Duration::from_millis(300),
        sweep_interval: Duration::from_millis(100),
        ..fast_config()
    };
    let node = Node::start(&sqlite_url(dir.path()), config, true);
    let job = node.submit(2, 10);
    let t0 = Instant::now();
    loop {
        match node.get(&job.id) {
            Err(JobError::NotFound(_)) => break,
            Ok(_) => assert!(t0.elapsed() < T, "never swept"),
            Err(e) => panic!("{e}"),
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Kill a node mid-run: another node takes the job over from its last
/// checkpoint within 10 s and finishes it, generations continuous.
fn takeover_after_kill(url: &str) {
    let mut a = Node::start(url, fast_config(), true);
    let job = a.submit(40, 100);
    a.wait(&job.id, T, |j| {
        j.progress.as_ref().is_some_and(|p| p.generation >= 5)
    });
    a.kill();
    let t_kill = Instant::now();
    let b = Node::start(url, fast_config(), true);
    let taken = b.wait(&job.id, T, |j| j.attempt >= 2);
    assert!(
        t_kill.elapsed() < Duration::from_secs(10),
        "take-over after {:?}",
        t_kill.elapsed()
    );
    assert_eq!(taken.status, JobStatus::Processing);
    let done = b.wait_terminal(&job.id, Duration::from_secs(60));
    assert_eq!(done.status, JobStatus::Succeeded, "{done:#?}");
    assert_eq!(done.completions, 1);
    assert_eq!(done.attempt, 2);
    let s = state_of(&done);
    assert_eq!(s.history, (1..=40).collect::<Vec<u64>>(), "continuous");
    assert_eq!(s.starts.len(), 2, "{s:?}");
    assert_eq!(s.starts[0], 0);
    assert!(
        s.starts[1] >= 4,
        "resumed from a checkpoint, not zero: {s:?}"
    );
}

#[test]
fn a_job_taken_over_late_keeps_the_rest_of_its_run_time_budget() {
    // 40 generations of 100 ms (4 s of work) with a 6 s deadline: the first
    // node dies after about 1 s of work, and nobody takes the job over for
    // 6 s more. The deadline is a budget of run time, so the take-over
    // still has about 5 s for the 3 s left, and the job succeeds (with a
    // wall-clock deadline from the first start it failed at once).
    let dir = scratch();
    let url = sqlite_url(dir.path());
    let mut a = Node::start(&url, fast_config(), true);
    let mut req = count_request(40, 100);
    req.deadline_seconds = Some(6);
    let job = a.submit_req(req).unwrap();
    a.wait(&job.id, T, |j| {
        j.progress.as_ref().is_some_and(|p| p.generation >= 10)
    });
    a.kill();
    std::thread::sleep(Duration::from_secs(6));
    let b = Node::start(&url, fast_config(), true);
    let done = b.wait_terminal(&job.id, Duration::from_secs(60));
    assert_eq!(done.status, JobStatus::Succeeded, "{done:#?}");
    assert_eq!(done.attempt, 2, "{done:#?}");
    let s = state_of(&done);
    assert_eq!(s.history.last().copied(), Some(40), "{s:?}");
    // The stored run time is the work's, not the wall clock's 10+ s.
    let ran = done.progress.as_ref().unwrap().elapsed_ms;
    assert!((3_000..6_000).contains(&ran), "elapsed_ms {ran}");
}

/// The generation of a job's stored progress, read by a node that runs
/// no workers.
fn a_progress(url: &str, cfg: &JobsConfig, id: &str) -> u64 {
    let reader = Node::start(url, cfg.clone(), false);
    let j = reader.get(id).unwrap();
    j.progress.map_or(0, |p| p.generation)
}

#[test]
fn a_job_interrupted_on_every_attempt_fails_keeping_its_best() {
    // max_attempts = 2 and both runs killed mid-way: the next delivery
    // does not run a third time, it collects the last checkpoint's best
    // and fails the job with it kept (as a deadline or cancel keeps it).
    let dir = scratch();
    let url = sqlite_url(dir.path());
    let cfg = JobsConfig {
        max_attempts: 2,
        ..fast_config()
    };
    let mut a = Node::start(&url, cfg.clone(), true);
    let job = a.submit(10_000, 50);
    a.wait(&job.id, T, |j| {
        j.progress.as_ref().is_some_and(|p| p.generation >= 3)
    });
    a.kill();
    // The stored progress lags the checkpoints by up to one progress
    // interval (200 ms, 4 generations): B must have run past both before
    // it is killed, or it would not have a start of its own.
    let a_gen = a_progress(&url, &cfg, &job.id);
    let mut b = Node::start(&url, cfg.clone(), true);
    b.wait(&job.id, T, |j| {
        j.attempt >= 2
            && j.progress
                .as_ref()
                .is_some_and(|p| p.generation >= a_gen + 8)
    });
    b.kill();
    let c = Node::start(&url, cfg, true);
    let done = c.wait_terminal(&job.id, Duration::from_secs(60));
    assert_eq!(done.status, JobStatus::Failed, "{done:#?}");
    let e = done.error.as_ref().unwrap();
    assert_eq!(e.code, "interrupted", "{e:?}");
    assert!(e.detail.contains("kept"), "{e:?}");
    // Its history as the problem tells it: two runs, the limit; the
    // collecting run is not an attempt of its own.
    assert!(e.detail.contains("each of its 2 runs"), "{e:?}");
    assert_eq!(done.attempt, 2, "{done:#?}");
    // Never canceled, and the time of every run (each generation 50 ms),
    // not only the collecting run's few milliseconds.
    let (elapsed, cancelled) = run_of(&done);
    assert!(!cancelled, "{done:#?}");
    assert_eq!(elapsed, elapsed_of(&done), "{done:#?}");
    let s = state_of(&done);
    assert!(
        elapsed >= 50 * s.history.len() as u64,
        "run.elapsed_ms {elapsed} for {} generations of 50 ms",
        s.history.len()
    );
    assert!(
        s.history.len() >= 6 && s.history.len() < 10_000,
        "the best of the last checkpoint, not a third run: {s:?}"
    );
    // Two runs and the collecting one, which started at the end of the
    // history and added nothing.
    assert_eq!(s.starts.len(), 3, "{s:?}");
    assert_eq!(
        s.starts.last().copied(),
        s.history.last().copied(),
        "the collecting run ran on: {s:?}"
    );
}

#[test]
fn sqlite_killed_node_job_resumes_from_checkpoint() {
    let dir = scratch();
    takeover_after_kill(&sqlite_url(dir.path()));
}

#[test]
fn postgres_killed_node_job_resumes_from_checkpoint() {
    let db = PgDatabase::new();
    takeover_after_kill(&db.url);
}

#[test]
fn postgres_two_nodes_twenty_jobs_one_killed_each_succeeds_exactly_once() {
    let db = PgDatabase::new();
    let mut a = Node::start(&db.url, fast_config(), true);
    let b = Node::start(&db.url, fast_config(), true);
    let mut ids = Vec::new();
    for i in 0..20 {
        let node = if i % 2 == 0 { &a } else { &b };
        ids.push(node.submit(8, 100).id);
    }
    // Wait until node A is running something, then kill it.
    let a_id = a.sys.worker_id().to_string();
    let t0 = Instant::now();
    loop {
        let running = ids
            .iter()
            .filter(|id| b.get(id).unwrap().status == JobStatus::Processing)
            .count();
        if running >= 3 {
            break;
        }
        assert!(t0.elapsed() < T, "nothing ran");
        std::thread::sleep(Duration::from_millis(50));
    }
    a.kill();
    let _ = a_id;
    let mut taken_over = 0;
    for id in &ids {
        let done = b.wait_terminal(id, Duration::from_secs(180));
        assert_eq!(done.status, JobStatus::Succeeded, "{done:#?}");
        assert_eq!(done.completions, 1, "{done:#?}");
        assert_eq!(state_of(&done).history, (1..=8).collect::<Vec<u64>>());
        taken_over += usize::from(done.attempt >= 2);
    }
    assert!(taken_over >= 1, "the killed node held no job");
}

/// A clean shutdown (SIGTERM) hands the running job to the next worker
/// from its last checkpoint without spending an attempt, here or in
/// apalis: with max_attempts = 1 the job survives two shutdowns and
/// finishes on the third node, still on attempt 1.
fn handover_on_clean_shutdown(url: &str) {
    let config = JobsConfig {
        max_attempts: 1,
        ..fast_config()
    };
    let job = {
        let mut a = Node::start(url, config.clone(), true);
        let job = a.submit(30, 100);
        a.wait(&job.id, T, |j| {
            j.progress.as_ref().is_some_and(|p| p.generation >= 3)
        });
        a.shutdown();
        job
    };
    {
        let mut b = Node::start(url, config.clone(), true);
        let before = b.get(&job.id).unwrap().progress.unwrap().generation;
        b.wait(&job.id, T, |j| {
            j.progress
                .as_ref()
                .is_some_and(|p| p.generation >= before + 3)
        });
        b.shutdown();
    }
    let c = Node::start(url, config, true);
    let done = c.wait_terminal(&job.id, Duration::from_secs(60));
    assert_eq!(done.status, JobStatus::Succeeded, "{done:#?}");
    assert_eq!(done.attempt, 1, "a shutdown is not an attempt");
    assert_eq!(done.completions, 1);
    let s = state_of(&done);
    assert_eq!(s.history, (1..=30).collect::<Vec<u64>>(), "continuous");
    assert_eq!(s.starts.len(), 3, "{s:?}");
    assert!(s.starts[1] >= 2 && s.starts[2] > s.starts[1], "{s:?}");
}

#[test]
fn sqlite_clean_shutdown_hands_the_job_over_without_spending_an_attempt() {
    let dir = scratch();
    handover_on_clean_shutdown(&sqlite_url(dir.path()));
}

#[test]
fn postgres_clean_shutdown_hands_the_job_over_without_spending_an_attempt() {
    let db = PgDatabase::new();
    handover_on_clean_shutdown(&db.url);
}

/// A processing job whose queue task is gone (apalis gave up on it) is
/// re-enqueued by the sweeper instead of staying `processing` forever.
#[test]
fn a_processing_job_without_a_queue_task_is_rescued() {
    let dir = scratch();
    let url = sqlite_url(dir.path());
    let job = Node::start(&url, fast_config(), false).submit(5, 10);
    let node = Node::start(&url, fast_config(), false);
    node.block_on(async {
        let pool = sqlx::SqlitePool::connect(&url).await.unwrap();
        let long_ago = anistitch::jobs::now_ms() - 3_600_000;
        sqlx::query(
            "UPDATE anistitch_jobs SET status = 'processing', attempt = 1, \
             lease_owner = 'gone', lease_until_ms = $2, started_ms = $2 WHERE id = $1",
        )
        .bind(&job.id)
        .bind(long_ago)
        .execute(&pool)
        .await
        .unwrap();
        sqlx::query("DELETE FROM Jobs")
            .execute(&pool)
            .await
            .unwrap();
        pool.close().await;
    });
    drop(node);
    let config = JobsConfig {
        sweep_interval: Duration::from_millis(200),
        ..fast_config()
    };
    let node = Node::start(&url, config, true);
    let done = node.wait_terminal(&job.id, T);
    assert_eq!(done.status, JobStatus::Succeeded, "{done:#?}");
    assert_eq!(done.attempt, 2, "{done:#?}");
}

/// A node killed mid-job and restarted alone on the same database, with
/// no re-delivery from apalis (as a `kill -9`ed server restarted alone
/// gets none): the job is taken over as soon as its lease has run out,
/// not at the next minute's sweep, and finishes from its checkpoint.
fn restart_alone_takes_the_job_over_when_its_lease_ends(url: &str, queue_table: &str) {
    let mut a = Node::start(url, fast_config(), true);
    let job = a.submit(30, 100);
    a.wait(&job.id, T, |j| {
        j.progress.as_ref().is_some_and(|p| p.generation >= 5)
    });
    a.kill();
    let t_kill = Instant::now();
    let queue = Node::start(url, fast_config(), false);
    let url_owned = url.to_string();
    let table = queue_table.to_string();
    queue.block_on(async move {
        let db = anistitch::jobs::JobDb::connect(&url_owned).await.unwrap();
        let q = format!("DELETE FROM {table}");
        match db {
            anistitch::jobs::JobDb::Sqlite(p) => {
                sqlx::query(sqlx::AssertSqlSafe(q))
                    .execute(&p)
                    .await
                    .unwrap();
            }
            anistitch::jobs::JobDb::Postgres(p) => {
                sqlx::query(sqlx::AssertSqlSafe(q))
                    .execute(&p)
                    .await
                    .unwrap();
            }
        }
    });
    drop(queue);
    // The default sweep interval (60 s): the bound below is well under it.
    assert_eq!(fast_config().sweep_interval, Duration::from_secs(60));
    let b = Node::start(url, fast_config(), true);
    let taken = b.wait(&job.id, Duration::from_secs(20), |j| j.attempt >= 2);
    let took = t_kill.elapsed();
    assert!(took < Duration::from_secs(8), "taken over after {took:?}");
    assert_eq!(taken.status, JobStatus::Processing, "{taken:#?}");
    let done = b.wait_terminal(&job.id, T);
    assert_eq!(done.status, JobStatus::Succeeded, "{done:#?}");
    assert_eq!(done.attempt, 2, "{done:#?}");
    assert_eq!(done.completions, 1);
    let s = state_of(&done);
    assert_eq!(s.history, (1..=30).collect::<Vec<u64>>(), "continuous");
    assert!(s.starts.len() == 2 && s.starts[1] >= 4, "{s:?}");
}

#[test]
fn sqlite_restart_alone_takes_the_job_over_when_its_lease_ends() {
    let dir = scratch();
    restart_alone_takes_the_job_over_when_its_lease_ends(&sqlite_url(dir.path()), "Jobs");
}

#[test]
fn postgres_restart_alone_takes_the_job_over_when_its_lease_ends() {
    let db = PgDatabase::new();
    restart_alone_takes_the_job_over_when_its_lease_ends(&db.url, "apalis.jobs");
}

/// Cancel a running job, then its worker dies before it saw the cancel:
/// the job ends `canceled` (not failed/interrupted), with the best result
/// of its last checkpoint kept.
fn cancel_then_crash(url: &str) {
    let mut a = Node::start(url, fast_config(), true);
    let job = a.submit(10_000, 50);
    a.wait(&job.id, T, |j| {
        j.progress.as_ref().is_some_and(|p| p.generation >= 5)
    });
    a.kill();
    let b = Node::start(url, fast_config(), true);
    let flagged = b.block_on(b.sys.cancel(&job.id)).unwrap();
    assert!(flagged.cancel_requested);
    let done = b.wait_terminal(&job.id, T);
    assert_eq!(done.status, JobStatus::Canceled, "{done:#?}");
    assert_eq!(done.error, None, "{done:#?}");
    assert_eq!(done.completions, 1);
    let s = state_of(&done);
    assert!(s.history.len() >= 5, "best so far kept: {s:?}");
    assert_eq!(done.artefacts, vec!["history.json".to_string()]);
    // Canceled, and the time of both runs: the first computed every
    // generation (50 ms each), the collecting one none.
    let (elapsed, cancelled) = run_of(&done);
    assert!(cancelled, "{done:#?}");
    assert_eq!(elapsed, elapsed_of(&done), "{done:#?}");
    assert!(
        elapsed >= 50 * s.history.len() as u64,
        "run.elapsed_ms {elapsed} for {} generations of 50 ms",
        s.history.len()
    );
}

#[test]
fn sqlite_cancel_then_crash_ends_canceled_with_the_best_so_far() {
    let dir = scratch();
    cancel_then_crash(&sqlite_url(dir.path()));
}

#[test]
fn postgres_cancel_then_crash_ends_canceled_with_the_best_so_far() {
    let db = PgDatabase::new();
    cancel_then_crash(&db.url);
}

/// Many submissions at once never queue more than max_queued: the count
/// and the insert are one serialised step.
fn queue_bound_under_concurrency(url: &str) {
    let config = JobsConfig {
        max_queued: 3,
        ..fast_config()
    };
    let node = Node::start(url, config, false);
    let results = node.block_on(async {
        let mut set = tokio::task::JoinSet::new();
        for _ in 0..40 {
            let sys = node.sys.clone();
            set.spawn(async move { sys.submit(count_request(3, 10)).await });
        }
        set.join_all().await
    });
    let accepted = results.iter().filter(|r| r.is_ok()).count();
    assert_eq!(accepted, 3, "{results:?}");
    for r in &results {
        if let Err(e) = r {
            match e {
                JobError::QueueFull { queued, limit } => assert_eq!((*queued, *limit), (3, 3)),
                other => panic!("expected QueueFull, got {other:?}"),
            }
        }
    }
    let queued = node
        .block_on(node.sys.list(&ListFilter {
            status: Some(JobStatus::Enqueued),
            limit: 100,
            ..Default::default()
        }))
        .unwrap();
    assert_eq!(queued.len(), 3);
}

#[test]
fn sqlite_queue_bound_holds_under_concurrent_submissions() {
    let dir = scratch();
    queue_bound_under_concurrency(&sqlite_url(dir.path()));
}

#[test]
fn postgres_queue_bound_holds_under_concurrent_submissions() {
    let db = PgDatabase::new();
    queue_bound_under_concurrency(&db.url);
}

/// Past its TTL a job is gone at once, not only after the next sweep.
#[test]
fn an_expired_job_is_not_found_before_the_sweep() {
    let dir = scratch();
    let config = JobsConfig {
        ttl: Duration::from_millis(1500),
        sweep_interval: Duration::from_secs(3600),
        ..fast_config()
    };
    let node = Node::start(&sqlite_url(dir.path()), config, true);
    let job = node.submit(2, 10);
    let done = node.wait_terminal(&job.id, T);
    assert_eq!(done.status, JobStatus::Succeeded);
    node.block_on(node.sys.artefact(&job.id, "history.json"))
        .unwrap();
    let wait = done.expires_ms.unwrap() - anistitch::jobs::now_ms() + 100;
    std::thread::sleep(Duration::from_millis(wait.max(0) as u64));
    assert!(matches!(node.get(&job.id), Err(JobError::NotFound(_))));
    assert!(matches!(
        node.block_on(node.sys.artefact(&job.id, "history.json")),
        Err(JobError::ArtefactNotFound { .. })
    ));
    assert!(matches!(
        node.block_on(node.sys.cancel(&job.id)),
        Err(JobError::NotFound(_))
    ));
    let all = node
        .block_on(node.sys.list(&ListFilter {
            limit: 10,
            ..Default::default()
        }))
        .unwrap();
    assert!(all.is_empty(), "{all:#?}");
}

/// A runner that reports no progress while it runs (a plan reports only
/// at its start and end) still spends its run time: a run handed over on
/// shutdown has its time stored, and the next run gets only the rest of
/// the deadline's budget.
#[test]
fn a_silent_runs_time_counts_against_the_deadline_across_runs() {
    let dir = scratch();
    let url = sqlite_url(dir.path());
    let mut req = count_request(1, 1);
    req.kind = anistitch::jobs::JobKind::Plan;
    req.deadline_seconds = Some(3);
    let job = {
        let mut a = Node::start(&url, fast_config(), true);
        let job = a.submit_req(req).unwrap();
        a.wait(&job.id, T, |j| j.status == JobStatus::Processing);
        std::thread::sleep(Duration::from_millis(1500));
        a.shutdown();
        job
    };
    let b = Node::start(&url, fast_config(), false);
    let stored = b.get(&job.id).unwrap();
    let ran = stored.progress.as_ref().map_or(0, |p| p.elapsed_ms);
    // The run's clock starts once its input is read, a little after the
    // status turns `processing` (1 201 of the 1 500 ms on a loaded CI
    // machine): at least 1 s of the 1.5 s, not 0 as when a silent run's
    // time was not stored.
    assert!(ran >= 1000, "the first run's time is kept: {stored:#?}");
    drop(b);
    let c = Node::start(&url, fast_config(), true);
    let done = c.wait_terminal(&job.id, T);
    assert_eq!(done.status, JobStatus::Failed, "{done:#?}");
    assert_eq!(done.error.as_ref().unwrap().code, "deadline_exceeded");
    let total = done.progress.as_ref().map_or(0, |p| p.elapsed_ms);
    // Both runs together, not the second alone, reached the 3 s budget.
    assert!((3000..4200).contains(&total), "{done:#?}");
}

/// A job with no partial result that runs past its deadline does not
/// promise a kept result it does not have.
#[test]
fn a_deadline_without_a_result_says_so() {
    let dir = scratch();
    let node = Node::start(&sqlite_url(dir.path()), fast_config(), true);
    let mut req = count_request(1, 1);
    req.kind = anistitch::jobs::JobKind::Plan;
    req.deadline_seconds = Some(1);
    let job = node.submit_req(req).unwrap();
    let done = node.wait_terminal(&job.id, T);
    assert_eq!(done.status, JobStatus::Failed);
    assert_eq!(done.result, None);
    let err = done.error.unwrap();
    assert_eq!(err.code, "deadline_exceeded");
    assert!(err.detail.contains("no result yet"), "{}", err.detail);
}

#[test]
fn a_job_waiting_for_a_cpu_thread_stays_enqueued_and_keeps_its_deadline() {
    // One CPU thread, two jobs allowed: the second is not claimed while
    // the first holds the thread, so its 2 s deadline does not run down
    // while it waits, and it succeeds once the thread is free.
    let dir = scratch();
    let node = Node::start(
        &sqlite_url(dir.path()),
        JobsConfig {
            cpu_threads: 1,
            max_concurrent: 2,
            ..fast_config()
        },
        true,
    );
    let long = node.submit(10_000, 20);
    node.wait(&long.id, T, |j| j.status == JobStatus::Processing);
    let mut req = count_request(2, 10);
    req.deadline_seconds = Some(2);
    let short = node.submit_req(req).unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        let j = node.get(&short.id).unwrap();
        assert_eq!(j.status, JobStatus::Enqueued, "{j:#?}");
        std::thread::sleep(Duration::from_millis(100));
    }
    node.block_on(node.sys.cancel(&long.id)).unwrap();
    let done = node.wait_terminal(&short.id, T);
    assert_eq!(done.status, JobStatus::Succeeded, "{done:#?}");
}
