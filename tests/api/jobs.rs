//! Jobs through the API and the worker pool: results, progress events, poison jobs, cancel,
//! and `run_one` draining the queue deterministically.

use std::sync::Arc;
use std::time::Duration;

use orchesis::worker::{RunOutcome, Worker};
use serde_json::{Value, json};
use store::jobs::{JobKind, JobState, NewJob};

use crate::helpers::{Backend, TestServer};

async fn wait_for(server: &TestServer, id: &str, want: &str) -> Value {
    for _ in 0..200 {
        let (_, job) = server
            .get_json(&format!("/api/v1/jobs/{id}"), &server.admin)
            .await;
        if job["state"] == want {
            return job;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("job {id} never became {want}");
}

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
    let done = wait_for(&server, &id, "succeeded").await;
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
        .post_json("/api/v1/jobs", &json!({"kind": "estimate"}), &server.admin)
        .await;
    let failed = wait_for(&server, job["id"].as_str().unwrap(), "failed").await;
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
    let dead = wait_for(&server, poison["id"].as_str().unwrap(), "dead").await;
    assert_eq!(dead["attempts"], 3, "exactly max attempts");
    assert!(
        dead["last_error"].as_str().unwrap().contains("panicked"),
        "{dead}"
    );
    for id in &others {
        wait_for(&server, id, "succeeded").await;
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
    wait_for(&server, &id, "running").await;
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
    wait_for(&server, next["id"].as_str().unwrap(), "succeeded").await;
    assert_eq!(
        wait_for(&server, &id, "cancelled").await["state"],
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
