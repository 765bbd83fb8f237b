//! Jobs through the API and the worker pool: results, progress events, poison jobs, cancel,
//! `run_one` draining the queue deterministically, wake-ups that beat the poll, and the
//! queue metrics.

use std::sync::Arc;
use std::time::{Duration, Instant};

use orchesis::worker::{PoolConfig, RunOutcome, Worker, run_pool};
use serde_json::json;
use store::Store;
use store::jobs::{JobKind, JobState, NewJob};
use store::testing::{POSTGRES_URL_VAR, ScratchDb};

use crate::helpers::{Backend, TestServer};

#[tokio::test]
async fn jobs_run_report_progress_and_results() {
    let server = TestServer::start_with(
        Backend::Sqlite,
        &["--workers", "2", "--job-lease-secs", "2"],
    )
    .await
    .unwrap();
    let (s, job) = server
        .post_json(
            "/api/v1/jobs",
            &json!({"kind": "noop", "params": {"sleep_ms": 400}}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 201, "{job}");
    let id = job["id"].as_str().unwrap().to_owned();
    // Follow it with Server-Sent Events until it is done.
    let r = server
        .client
        .get(server.url(&format!("/api/v1/jobs/{id}/events")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["content-type"], "text/event-stream");
    let text = tokio::time::timeout(Duration::from_secs(20), r.text())
        .await
        .expect("the stream ends")
        .unwrap();
    assert!(text.contains("event: done"), "{text}");
    let done = server.wait_for_job(&id, "succeeded").await;
    assert_eq!(done["attempts"], 1);
    let (s, result) = server
        .get_json(&format!("/api/v1/jobs/{id}/result"), &server.admin)
        .await;
    assert_eq!((s, result), (200, json!({"slept_ms": 400})));

    // Bad requests are refused clearly.
    let (s, p) = server
        .post_json("/api/v1/jobs", &json!({"kind": "teleport"}), &server.admin)
        .await;
    assert_eq!((s, p["errors"][0]["path"].as_str()), (422, Some("/kind")));
    let (s, _) = server
        .post_json(
            "/api/v1/jobs",
            &json!({"kind": "noop", "max_attempts": 0}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 422);
    // A kind this version cannot run fails at once, without retries.
    let (_, job) = server
        .post_json("/api/v1/jobs", &json!({"kind": "export"}), &server.admin)
        .await;
    let failed = server
        .wait_for_job(job["id"].as_str().unwrap(), "failed")
        .await;
    assert_eq!(failed["attempts"], 1);
    assert!(
        failed["last_error"]
            .as_str()
            .unwrap()
            .contains("not available")
    );
    server.stop().await;
}

#[tokio::test]
async fn poison_job_dies_after_max_attempts_others_unaffected() {
    let server = TestServer::start_with(Backend::Sqlite, &["--workers", "2"])
        .await
        .unwrap();
    let (_, poison) = server
        .post_json(
            "/api/v1/jobs",
            &json!({"kind": "noop", "params": {"panic": true}, "max_attempts": 3}),
            &server.admin,
        )
        .await;
    let mut others = Vec::new();
    for i in 0..10 {
        let (_, j) = server
            .post_json(
                "/api/v1/jobs",
                &json!({"kind": "noop", "params": {"sleep_ms": i * 10}}),
                &server.admin,
            )
            .await;
        others.push(j["id"].as_str().unwrap().to_owned());
    }
    let dead = server
        .wait_for_job(poison["id"].as_str().unwrap(), "dead")
        .await;
    assert_eq!(dead["attempts"], 3, "exactly max attempts");
    assert!(
        dead["last_error"].as_str().unwrap().contains("panicked"),
        "{dead}"
    );
    for id in &others {
        server.wait_for_job(id, "succeeded").await;
    }
    // The server survived the panics.
    let r = server
        .client
        .get(server.url("/healthz"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    server.stop().await;
}

#[tokio::test]
async fn cancel_stops_a_running_job() {
    let server = TestServer::start_with(
        Backend::Sqlite,
        &["--workers", "1", "--job-lease-secs", "1"],
    )
    .await
    .unwrap();
    let (_, job) = server
        .post_json(
            "/api/v1/jobs",
            &json!({"kind": "noop", "params": {"sleep_ms": 30000}}),
            &server.admin,
        )
        .await;
    let id = job["id"].as_str().unwrap().to_owned();
    server.wait_for_job(&id, "running").await;
    let (s, j) = server
        .post_json(
            &format!("/api/v1/jobs/{id}/cancel"),
            &json!({}),
            &server.admin,
        )
        .await;
    assert_eq!((s, j["state"].as_str()), (200, Some("cancelled")));
    // The worker notices at its next heartbeat and is free for the next job.
    let (_, next) = server
        .post_json("/api/v1/jobs", &json!({"kind": "noop"}), &server.admin)
        .await;
    server
        .wait_for_job(next["id"].as_str().unwrap(), "succeeded")
        .await;
    assert_eq!(
        server.wait_for_job(&id, "cancelled").await["state"],
        "cancelled"
    );
    server.stop().await;
}

#[tokio::test]
async fn run_one_drains_the_queue() {
    let dir = tempfile::tempdir().unwrap();
    let store = store::testing::sqlite_store(dir.path()).await.unwrap();
    let worker = Worker::new(
        store.clone(),
        "test".into(),
        Duration::from_secs(5),
        Arc::new(tokio::sync::Semaphore::new(1)),
    );
    assert_eq!(worker.run_one().await.unwrap(), RunOutcome::Empty);
    for _ in 0..3 {
        store
            .enqueue("t", NewJob::new(JobKind::Noop, json!({})))
            .await
            .unwrap();
    }
    store
        .enqueue("t", NewJob::new(JobKind::Noop, json!({"fail": true})))
        .await
        .unwrap();
    let mut outcomes = Vec::new();
    loop {
        match worker.run_one().await.unwrap() {
            RunOutcome::Empty => break,
            RunOutcome::Done(state) => outcomes.push(state),
        }
    }
    let ok = outcomes
        .iter()
        .filter(|s| **s == Some(JobState::Succeeded))
        .count();
    let retry = outcomes
        .iter()
        .filter(|s| **s == Some(JobState::Queued))
        .count();
    assert_eq!((ok, retry), (3, 1), "{outcomes:?}");
}

/// Runs a pool on `pool_store` with a 30 s poll, enqueues three jobs through `enqueue_store`
/// one after another and returns how long each took from enqueue to success. Anything near
/// the poll interval means the wake-up did not arrive.
async fn pickup_times(pool_store: &Store, enqueue_store: &Store) -> Vec<Duration> {
    let config = PoolConfig {
        workers: 2,
        poll: Duration::from_secs(30),
        ..PoolConfig::default()
    };
    let (stop, stop_rx) = tokio::sync::watch::channel(false);
    let pool = tokio::spawn(run_pool(
        pool_store.clone(),
        config,
        pool_store.job_wake(),
        stop_rx,
    ));
    // The workers' first (empty) claims and the listener's LISTEN happen meanwhile.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut times = Vec::new();
    for i in 0..3 {
        let start = Instant::now();
        let job = enqueue_store
            .enqueue("t", NewJob::new(JobKind::Noop, json!({"sleep_ms": i})))
            .await
            .unwrap();
        loop {
            if pool_store.get_job(job.id).await.unwrap().state == JobState::Succeeded {
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "job {i} never ran"
            );
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        times.push(start.elapsed());
        // Idle again before the next one.
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    stop.send(true).unwrap();
    pool.await.unwrap();
    times
}

/// PostgreSQL: a job enqueued by another `Store` (as another process would, with its own
/// connections and its own in-process wake-up) reaches idle workers through LISTEN/NOTIFY.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_jobs_from_another_store_are_picked_up_before_the_poll() {
    let Ok(url) = std::env::var(POSTGRES_URL_VAR) else {
        eprintln!("{POSTGRES_URL_VAR} not set: PostgreSQL wake-up test skipped");
        return;
    };
    let db = ScratchDb::create(&url).await.unwrap();
    let workers = Store::connect(&db.url).await.unwrap();
    workers.migrate().await.unwrap();
    let other = Store::connect(&db.url).await.unwrap();
    let times = pickup_times(&workers, &other).await;
    println!("postgres pickup after enqueue by another store: {times:?} (poll 30 s)");
    for t in &times {
        assert!(
            *t < Duration::from_secs(2),
            "{times:?}: the poll, not a wake-up"
        );
    }
    workers.close().await;
    other.close().await;
    db.drop_database().await.unwrap();
}

/// SQLite: a job enqueued in this process wakes the workers in-process (another process's
/// enqueue is found by the poll: SQLite has no LISTEN).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sqlite_jobs_enqueued_in_process_are_picked_up_before_the_poll() {
    let dir = tempfile::tempdir().unwrap();
    let store = store::testing::sqlite_store(dir.path()).await.unwrap();
    let times = pickup_times(&store, &store).await;
    println!("sqlite pickup after an in-process enqueue: {times:?} (poll 30 s)");
    for t in &times {
        assert!(
            *t < Duration::from_secs(2),
            "{times:?}: the poll, not a wake-up"
        );
    }
}

#[tokio::test]
async fn metrics_show_queue_depth_durations_and_retries() {
    let server = TestServer::start_with(Backend::Sqlite, &["--workers", "1"])
        .await
        .unwrap();
    let (_, ok) = server
        .post_json(
            "/api/v1/jobs",
            &json!({"kind": "noop", "params": {"sleep_ms": 20}}),
            &server.admin,
        )
        .await;
    let (_, failing) = server
        .post_json(
            "/api/v1/jobs",
            &json!({"kind": "noop", "params": {"fail": true}, "max_attempts": 2}),
            &server.admin,
        )
        .await;
    server
        .wait_for_job(ok["id"].as_str().unwrap(), "succeeded")
        .await;
    // The first failure is retried after a backoff of 0.5–1 s; wait for the dead letter.
    server
        .wait_for_job(failing["id"].as_str().unwrap(), "dead")
        .await;
    let text = server
        .client
        .get(server.url("/metrics"))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let line = |prefix: &str| {
        text.lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_else(|| panic!("no `{prefix}` in\n{text}"))
            .rsplit(' ')
            .next()
            .unwrap()
            .to_owned()
    };
    assert_eq!(line(r#"orchesis_jobs{state="succeeded",kind="noop"}"#), "1");
    assert_eq!(line(r#"orchesis_jobs{state="dead",kind="noop"}"#), "1");
    assert_eq!(line(r#"orchesis_jobs{state="queued",kind="noop"}"#), "0");
    assert_eq!(line(r#"orchesis_job_retries_total{kind="noop"}"#), "1");
    assert_eq!(
        line(r#"orchesis_job_duration_seconds_count{kind="noop",outcome="succeeded"}"#),
        "1"
    );
    assert_eq!(
        line(r#"orchesis_job_duration_seconds_count{kind="noop",outcome="dead"}"#),
        "1"
    );
    assert_eq!(line("orchesis_job_claim_seconds_count"), "3");
    server.stop().await;
}

/// PostgreSQL only: a completion that meets a transient database error (here a
/// serialization failure, injected by a trigger on the first two result writes) is retried
/// by the worker, so the job succeeds on its first attempt with one result write instead
/// of waiting for its lease to expire and running again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_completion_survives_transient_database_errors() {
    let Ok(url) = std::env::var(POSTGRES_URL_VAR) else {
        eprintln!("{POSTGRES_URL_VAR} not set: completion retry test skipped");
        return;
    };
    let db = ScratchDb::create(&url).await.unwrap();
    let store = Store::connect(&db.url).await.unwrap();
    store.migrate().await.unwrap();
    // A sequence, unlike a table, is not rolled back with the failing statement.
    db.execute(
        "CREATE SEQUENCE injected_failures; \
         CREATE FUNCTION fail_twice() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN \
           IF nextval('injected_failures') <= 2 THEN \
             RAISE EXCEPTION 'injected' USING ERRCODE = 'serialization_failure'; \
           END IF; RETURN NEW; END $$; \
         CREATE TRIGGER fail_twice BEFORE INSERT ON job_results \
           FOR EACH ROW EXECUTE FUNCTION fail_twice();",
    )
    .await
    .unwrap();
    let job = store
        .enqueue("t", NewJob::new(JobKind::Noop, json!({})))
        .await
        .unwrap();
    let worker = Worker::new(
        store.clone(),
        "retrying".into(),
        Duration::from_secs(10),
        Arc::new(tokio::sync::Semaphore::new(1)),
    );
    let started = Instant::now();
    assert_eq!(
        worker.run_one().await.unwrap(),
        RunOutcome::Done(Some(JobState::Succeeded))
    );
    // Two pauses (50 ms, then 100 ms) before the third try; far less than the lease.
    let took = started.elapsed();
    assert!(took >= Duration::from_millis(150), "{took:?}");
    assert!(took < Duration::from_secs(5), "{took:?}");
    let after = store.get_job(job.id).await.unwrap();
    assert_eq!((after.state, after.attempts), (JobState::Succeeded, 1));
    let meta = store
        .job_result_meta(&job.result_key)
        .await
        .unwrap()
        .unwrap();
    assert_eq!((meta.job_id, meta.created_at), (job.id, meta.updated_at));
    store.close().await;
    db.drop_database().await.unwrap();
}

/// A worker's local batch: short jobs are reported together and the next batch claimed is
/// twice as large; a long job gives its unstarted batch-mates back to the queue (attempt not
/// counted) and the worker claims one job after it; a draining worker starts nothing more.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batches_are_for_short_jobs_only() {
    let dir = tempfile::tempdir().unwrap();
    let store = store::testing::sqlite_store(dir.path()).await.unwrap();
    let draining = tokio_util::sync::CancellationToken::new();
    let worker = Worker::new(
        store.clone(),
        "batcher".into(),
        Duration::from_secs(10),
        Arc::new(tokio::sync::Semaphore::new(1)),
    )
    .with_draining(draining.clone());
    let noop = |i: usize| NewJob {
        inputs: vec![format!("short-{i}")],
        ..NewJob::new(JobKind::Noop, json!({}))
    };
    store
        .enqueue_many("t", &(0..20).map(noop).collect::<Vec<_>>())
        .await
        .unwrap();
    let batch = worker.claim_many(3).await.unwrap();
    assert_eq!(batch.len(), 3);
    let out = worker.run_batch(batch, true).await.unwrap();
    assert!(!out.long);
    assert_eq!(out.done.len(), 3);
    assert!(
        out.done
            .iter()
            .all(|(_, o)| *o == RunOutcome::Done(Some(JobState::Succeeded)))
    );
    assert_eq!(out.next.len(), 6, "twice the batch");

    // A long job first: its batch-mates go back to the queue while it runs.
    let long = store
        .enqueue(
            "t",
            NewJob {
                priority: 5,
                ..NewJob::new(JobKind::Noop, json!({"sleep_ms": 300}))
            },
        )
        .await
        .unwrap();
    worker.release(&out.next).await;
    let batch = worker.claim_many(4).await.unwrap();
    assert_eq!(batch[0].id, long.id);
    let mates: Vec<_> = batch[1..].iter().map(|j| j.id).collect();
    let out = worker.run_batch(batch, true).await.unwrap();
    assert!(out.long);
    assert_eq!(
        out.done,
        vec![(long.id, RunOutcome::Done(Some(JobState::Succeeded)))]
    );
    for id in &mates {
        let job = store.get_job(*id).await.unwrap();
        assert!(
            (job.state == JobState::Queued && job.attempts == 0)
                || job.lease_owner.as_deref() == Some("batcher"),
            "{job:?}"
        );
    }
    assert_eq!(out.next.len(), 1, "one job at a time after a long one");

    // Draining: the batch starts nothing and gives everything back.
    let mut batch = out.next;
    batch.extend(worker.claim_many(3).await.unwrap());
    draining.cancel();
    let out = worker.run_batch(batch, true).await.unwrap();
    assert!(out.done.is_empty() && out.next.is_empty());
    let (states, _) = store.job_counts().await.unwrap();
    assert!(
        !states.iter().any(|(s, _)| *s == JobState::Running),
        "{states:?}"
    );
}
