//! `POST /api/v1/jobs/{id}/retry`: a job that ended without success runs again with fresh
//! attempts; one that is queued, running or succeeded cannot be retried.

use serde_json::json;

use crate::helpers::{Backend, TestServer};

#[tokio::test]
async fn dead_jobs_can_be_retried_finished_ones_cannot() {
    let server = TestServer::start_with(Backend::Sqlite, &["--workers", "1"])
        .await
        .unwrap();
    let (_, job) = server
        .post_json(
            "/api/v1/jobs",
            &json!({"kind": "noop", "params": {"fail": true}, "max_attempts": 1}),
            &server.admin,
        )
        .await;
    let id = job["id"].as_str().unwrap().to_owned();
    let dead = server.wait_for_job(&id, "dead").await;
    assert_eq!(dead["attempts"], 1);

    let read = server.token(&["read"]).await;
    let (s, _) = server
        .post_json(&format!("/api/v1/jobs/{id}/retry"), &json!({}), &read)
        .await;
    assert_eq!(s, 403, "retrying needs the upload scope");
    let (s, again) = server
        .post_json(
            &format!("/api/v1/jobs/{id}/retry"),
            &json!({}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 200, "{again}");
    assert_eq!(again["attempts"], 0);
    assert!(["queued", "running", "dead"].contains(&again["state"].as_str().unwrap()));
    let dead = server.wait_for_job(&id, "dead").await;
    assert_eq!(
        dead["attempts"], 1,
        "a fresh set of attempts, used again: {dead}"
    );

    let (_, ok) = server
        .post_json("/api/v1/jobs", &json!({"kind": "noop"}), &server.admin)
        .await;
    let ok_id = ok["id"].as_str().unwrap().to_owned();
    server.wait_for_job(&ok_id, "succeeded").await;
    let (s, body) = server
        .post_json(
            &format!("/api/v1/jobs/{ok_id}/retry"),
            &json!({}),
            &server.admin,
        )
        .await;
    assert_eq!(
        (s, body["code"].as_str()),
        (409, Some("conflict")),
        "{body}"
    );
    let (s, _) = server
        .post_json(
            "/api/v1/jobs/0190a0e0-0000-7000-8000-000000000000/retry",
            &json!({}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 404);
    server.stop().await;
}
