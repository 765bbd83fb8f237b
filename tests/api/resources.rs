//! The REST resources over real HTTP: CRUD, ETags, paging, filters, and operations endpoints.

use serde_json::json;

use crate::helpers::{Backend, TestServer};

async fn crud_over_http(server: TestServer) {
    let t = server.admin.clone();
    let (s, work) = server
        .post_json(
            "/api/v1/works",
            &json!({"title": "Nuo dance", "tradition": "Yang Opera, Huaihua, Hunan"}),
            &t,
        )
        .await;
    assert_eq!(s, 201, "{work}");
    let (s, perf) = server
        .post_json("/api/v1/performers", &json!({"name": "Li Wei"}), &t)
        .await;
    assert_eq!(s, 201, "{perf}");
    let body = json!({"title": "Spring", "date": "2026-03-14", "work_id": work["id"], "performer_ids": [perf["id"]]});
    let (s, session) = server.post_json("/api/v1/sessions", &body, &t).await;
    assert_eq!(s, 201, "{session}");
    let sid = session["id"].as_str().unwrap();

    // Read back, with the version as ETag.
    let r = server
        .client
        .get(server.url(&format!("/api/v1/sessions/{sid}")))
        .bearer_auth(&t)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["etag"], "\"1\"");
    let got: serde_json::Value = r.json().await.unwrap();
    assert_eq!(got["title"], "Spring");
    assert_eq!(got["performer_ids"][0], perf["id"]);

    // Merge patch with a matching If-Match, then a stale one.
    let patch = |if_match: &'static str, body: serde_json::Value| {
        server
            .client
            .patch(server.url(&format!("/api/v1/sessions/{sid}")))
            .bearer_auth(&t)
            .header("content-type", "application/merge-patch+json")
            .header("if-match", if_match)
            .body(body.to_string())
            .send()
    };
    let r = patch("\"1\"", json!({"notes": "first day", "place": "Huaihua"}))
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["etag"], "\"2\"");
    let r = patch("\"1\"", json!({"notes": "lost update"}))
        .await
        .unwrap();
    assert_eq!(r.status(), 412);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let (_, now) = server
        .get_json(&format!("/api/v1/sessions/{sid}"), &t)
        .await;
    assert_eq!(now["notes"], "first day");
    // null removes an optional field.
    let r = patch("*", json!({"notes": null})).await.unwrap();
    assert_eq!(r.status(), 200);
    let (_, now) = server
        .get_json(&format!("/api/v1/sessions/{sid}"), &t)
        .await;
    assert!(now["notes"].is_null());
    assert_eq!(now["version"], 3);

    // Filters over HTTP.
    let (s, page) = server
        .get_json("/api/v1/sessions?tradition=huaihua", &t)
        .await;
    assert_eq!(s, 200);
    assert_eq!(page["items"].as_array().unwrap().len(), 1);
    let (_, page) = server
        .get_json("/api/v1/sessions?date_from=2026-04-01", &t)
        .await;
    assert_eq!(page["items"].as_array().unwrap().len(), 0);
    let (_, page) = server
        .get_json(
            &format!(
                "/api/v1/sessions?performer={}",
                perf["id"].as_str().unwrap()
            ),
            &t,
        )
        .await;
    assert_eq!(page["items"].as_array().unwrap().len(), 1);

    // Takes and cameras; cursor paging over 5 takes, 2 at a time.
    for i in 0..5 {
        let (s, _) = server
            .post_json(
                "/api/v1/takes",
                &json!({"session_id": sid, "name": format!("take {i}")}),
                &t,
            )
            .await;
        assert_eq!(s, 201);
    }
    let mut names = Vec::new();
    let mut cursor: Option<String> = None;
    loop {
        let path = match &cursor {
            Some(c) => format!("/api/v1/takes?session={sid}&limit=2&cursor={c}"),
            None => format!("/api/v1/takes?session={sid}&limit=2"),
        };
        let (s, page) = server.get_json(&path, &t).await;
        assert_eq!(s, 200, "{page}");
        names.extend(
            page["items"]
                .as_array()
                .unwrap()
                .iter()
                .map(|i| i["name"].as_str().unwrap().to_owned()),
        );
        match page["next_cursor"].as_str() {
            Some(c) => cursor = Some(c.to_owned()),
            None => break,
        }
    }
    assert_eq!(
        names,
        (0..5).map(|i| format!("take {i}")).collect::<Vec<_>>()
    );

    // Delete needs admin and cascades.
    let r = server
        .client
        .delete(server.url(&format!("/api/v1/sessions/{sid}")))
        .bearer_auth(&t)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let (s, page) = server
        .get_json(&format!("/api/v1/takes?session={sid}"), &t)
        .await;
    assert_eq!(s, 200);
    assert!(page["items"].as_array().unwrap().is_empty());
    let (s, e) = server
        .get_json(&format!("/api/v1/sessions/{sid}"), &t)
        .await;
    assert_eq!((s, e["code"].as_str()), (404, Some("not-found")));

    // The audit log saw the writes.
    let (s, log) = server.get_json("/api/v1/audit", &t).await;
    assert_eq!(s, 200);
    assert!(
        log.as_array()
            .unwrap()
            .iter()
            .any(|e| e["action"] == "delete" && e["entity"] == "session")
    );
    server.stop().await;
}

#[tokio::test]
async fn crud_over_http_sqlite() {
    crud_over_http(TestServer::start().await).await;
}

#[tokio::test]
async fn crud_over_http_postgres() {
    match TestServer::start_with(Backend::Postgres, &[]).await {
        Some(server) => crud_over_http(server).await,
        None => eprintln!("ORCHESIS_TEST_POSTGRES_URL not set: skipped"),
    }
}

#[tokio::test]
async fn operations_endpoints() {
    let server = TestServer::start().await;
    let r = server
        .client
        .get(server.url("/healthz"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let (s, ready) = server.get_json("/readyz", "").await;
    assert_eq!(s, 200);
    assert_eq!(ready, json!({"database": "ok", "blobs": "ok"}));

    // OpenAPI 3.1, generated from the code, names every collection.
    let (s, doc) = server.get_json("/api/openapi.json", "").await;
    assert_eq!(s, 200);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"));
    for path in [
        "/api/v1/takes",
        "/api/v1/cameras/{id}",
        "/api/v1/uploads/{id}",
        "/api/v1/takes/{id}/assets/{name}",
        "/api/v1/jobs/{id}/events",
    ] {
        assert!(doc["paths"].get(path).is_some(), "OpenAPI lacks {path}");
    }
    for schema in ["CameraData", "Job", "CreateJob", "Problem", "TakeRecord"] {
        assert!(
            doc["components"]["schemas"].get(schema).is_some(),
            "OpenAPI lacks schema {schema}"
        );
    }
    let r = server
        .client
        .get(server.url("/api/docs"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.text().await.unwrap().contains("/api/openapi.json"));

    // JSON is compressed when asked for.
    let r = server
        .client
        .get(server.url("/api/openapi.json"))
        .header("accept-encoding", "gzip")
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["content-encoding"], "gzip");

    // Metrics count requests by route template and status.
    let take = server.take().await;
    let _ = server
        .get_json(&format!("/api/v1/takes/{take}"), &server.admin)
        .await;
    let r = server
        .client
        .get(server.url("/metrics"))
        .send()
        .await
        .unwrap();
    let text = r.text().await.unwrap();
    assert!(text.contains("orchesis_http_requests_total{method=\"GET\",route=\"/api/v1/takes/{id}\",status=\"200\"} 1"), "{text}");
    assert!(text.contains("orchesis_http_request_duration_seconds_bucket"));
    assert!(text.contains("orchesis_blobs "));

    // Every response carries a request id and security headers.
    let r = server
        .client
        .get(server.url("/healthz"))
        .send()
        .await
        .unwrap();
    assert!(r.headers().contains_key("x-request-id"));
    assert_eq!(r.headers()["x-content-type-options"], "nosniff");
    server.stop().await;
}

#[tokio::test]
async fn anonymous_read_allows_reads_only() {
    let server = TestServer::start_with(Backend::Sqlite, &["--anonymous-read"])
        .await
        .unwrap();
    let take = server.take().await;
    let r = server
        .client
        .get(server.url(&format!("/api/v1/takes/{take}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let r = server
        .client
        .post(server.url("/api/v1/performers"))
        .json(&json!({"name": "x"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);
    let r = server
        .client
        .get(server.url("/api/v1/tokens"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);
    server.stop().await;
}
