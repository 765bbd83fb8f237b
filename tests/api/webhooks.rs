//! Webhooks end to end: a real receiver on loopback (a small axum server in the test) gets
//! signed events when jobs end; failures are retried and logged; filters by token and session;
//! events survive the sending process being killed; secrets never appear in GET responses or
//! in the server's log.

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode};
use hmac::{Hmac, Mac};
use serde_json::{Value, json};
use sha2::Sha256;

use crate::helpers::{Backend, TestServer, sha256_hex, status_json};

/// One request the receiver got.
#[derive(Debug, Clone)]
struct Received {
    path: String,
    headers: HeaderMap,
    body: Bytes,
}

impl Received {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body).expect("the event is JSON")
    }

    fn header(&self, name: &str) -> &str {
        self.headers
            .get(name)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
    }
}

#[derive(Clone, Default)]
struct Receiver {
    got: Arc<Mutex<Vec<Received>>>,
    /// Requests per path answered 500 before the path starts answering 200.
    fail_first: Arc<Mutex<HashMap<String, usize>>>,
    seen: Arc<Mutex<HashMap<String, usize>>>,
    /// While > 0, every request is answered 503 (and not counted in `fail_first`).
    down: Arc<AtomicUsize>,
}

impl Receiver {
    /// Starts the receiver on a free loopback port; returns it and its base URL.
    async fn start() -> (Self, String) {
        let receiver = Self::default();
        let app = axum::Router::new()
            .route("/{path}", axum::routing::post(receive))
            .with_state(receiver.clone());
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });
        (receiver, format!("http://{addr}"))
    }

    fn fail(&self, path: &str, times: usize) {
        self.fail_first.lock().unwrap().insert(path.into(), times);
    }

    fn received(&self, path: &str) -> Vec<Received> {
        let got = self.got.lock().unwrap();
        got.iter().filter(|r| r.path == path).cloned().collect()
    }

    /// Waits until `path` got at least `n` requests.
    async fn wait_for(&self, path: &str, n: usize) -> Vec<Received> {
        for _ in 0..300 {
            let got = self.received(path);
            if got.len() >= n {
                return got;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        panic!(
            "/{path} got {} requests, expected {n}",
            self.received(path).len()
        );
    }
}

async fn receive(
    State(r): State<Receiver>,
    Path(path): Path<String>,
    headers: HeaderMap,
    body: Bytes,
) -> StatusCode {
    r.got.lock().unwrap().push(Received {
        path: path.clone(),
        headers,
        body,
    });
    if r.down.load(Ordering::SeqCst) > 0 {
        return StatusCode::SERVICE_UNAVAILABLE;
    }
    let mut seen = r.seen.lock().unwrap();
    let n = seen.entry(path.clone()).or_default();
    *n += 1;
    let fail = r
        .fail_first
        .lock()
        .unwrap()
        .get(&path)
        .copied()
        .unwrap_or(0);
    if *n <= fail {
        StatusCode::INTERNAL_SERVER_ERROR
    } else {
        StatusCode::OK
    }
}

/// Checks `Orchesis-Signature: t=…,v1=…` the way a receiver would: HMAC-SHA256 with the
/// shared secret over `t.body`, compared in constant time, and the timestamp recent.
fn verify_signature(secret: &str, event: &Received) {
    let header = event.header("orchesis-signature");
    let mut t = None;
    let mut v1 = None;
    for part in header.split(',') {
        match part.split_once('=') {
            Some(("t", value)) => t = Some(value.to_owned()),
            Some(("v1", value)) => v1 = Some(value.to_owned()),
            _ => {}
        }
    }
    let (t, v1) = (
        t.expect("t= in the signature"),
        v1.expect("v1= in the signature"),
    );
    let mut mac = Hmac::<Sha256>::new_from_slice(secret.as_bytes()).unwrap();
    mac.update(t.as_bytes());
    mac.update(b".");
    mac.update(&event.body);
    mac.verify_slice(&hex::decode(&v1).expect("hex signature"))
        .unwrap_or_else(|_| panic!("signature {header} does not verify"));
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs() as i64;
    let t: i64 = t.parse().unwrap();
    assert!((now - t).abs() < 300, "timestamp {t} is not recent ({now})");

    // A tampered body, or another secret, must not verify: the check above can fail.
    let mut tampered = Hmac::<Sha256>::new_from_slice(secret.as_bytes()).unwrap();
    tampered.update(format!("{t}.").as_bytes());
    tampered.update(&event.body[1..]);
    assert!(tampered.verify_slice(&hex::decode(&v1).unwrap()).is_err());
    let mut other = Hmac::<Sha256>::new_from_slice(b"another secret, 16+").unwrap();
    other.update(format!("{t}.").as_bytes());
    other.update(&event.body);
    assert!(other.verify_slice(&hex::decode(&v1).unwrap()).is_err());
}

async fn wait_job(server: &TestServer, id: &str, want: &str) {
    for _ in 0..300 {
        let (_, job) = server
            .get_json(&format!("/api/v1/jobs/{id}"), &server.admin)
            .await;
        if job["state"] == want {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("job {id} never became {want}");
}

async fn signed_events_retries_and_log(backend: Backend) {
    let Some(server) = TestServer::start_with(
        backend,
        &["--workers", "1", "--webhook-retry-base-ms", "100"],
    )
    .await
    else {
        eprintln!("PostgreSQL not configured: skipped");
        return;
    };
    let (receiver, base) = Receiver::start().await;
    receiver.fail("flaky", 2);

    let secret = "whsec_test-0123456789abcdef";
    let (s, ok_hook) = server
        .post_json(
            "/api/v1/webhooks",
            &json!({"url": format!("{base}/ok"), "secret": secret, "description": "studio automation"}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 201, "{ok_hook}");
    assert_eq!(
        ok_hook["secret"], secret,
        "the secret is returned on creation"
    );
    let (s, flaky_hook) = server
        .post_json(
            "/api/v1/webhooks",
            &json!({"url": format!("{base}/flaky")}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 201, "{flaky_hook}");
    let flaky_secret = flaky_hook["secret"].as_str().unwrap().to_owned();
    assert!(
        flaky_secret.len() >= 32,
        "a generated secret: {flaky_secret}"
    );

    // Neither secret is ever read back.
    let ok_id = ok_hook["id"].as_str().unwrap().to_owned();
    let flaky_id = flaky_hook["id"].as_str().unwrap().to_owned();
    for path in [
        "/api/v1/webhooks".to_owned(),
        format!("/api/v1/webhooks/{ok_id}"),
        format!("/api/v1/webhooks/{flaky_id}"),
    ] {
        let text = server
            .client
            .get(server.url(&path))
            .bearer_auth(&server.admin)
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        assert!(text.contains(&ok_id) || text.contains(&flaky_id), "{text}");
        assert!(
            !text.contains(secret) && !text.contains(&flaky_secret) && !text.contains("\"secret\""),
            "{path} shows a secret: {text}"
        );
    }

    let (s, job) = server
        .post_json(
            "/api/v1/jobs",
            &json!({"kind": "noop", "params": {"sleep_ms": 20}}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 201);
    let job_id = job["id"].as_str().unwrap().to_owned();

    let event = receiver.wait_for("ok", 1).await.remove(0);
    verify_signature(secret, &event);
    let body = event.json();
    assert_eq!(body["type"], "job.succeeded");
    assert_eq!(body["job"]["id"], job_id.as_str());
    assert_eq!(body["job"]["kind"], "noop");
    assert_eq!(body["job"]["state"], "succeeded");
    assert_eq!(body["job"]["result"], json!({"slept_ms": 20}));
    assert_eq!(body["attempt"], 1);
    assert_eq!(body["webhook_id"], ok_id.as_str());
    assert!(body["delivered_at"].is_string());
    assert_eq!(event.header("orchesis-event"), "job.succeeded");
    assert_eq!(
        event.header("orchesis-event-id"),
        body["id"].as_str().unwrap()
    );
    assert_eq!(event.header("content-type"), "application/json");

    // The flaky receiver answers 500 twice, then 200: three attempts, one event.
    let attempts = receiver.wait_for("flaky", 3).await;
    let event_id = attempts[0].header("orchesis-event-id").to_owned();
    for (i, a) in attempts.iter().enumerate() {
        verify_signature(&flaky_secret, a);
        assert_eq!(a.header("orchesis-event-id"), event_id, "the same event");
        assert_eq!(a.json()["attempt"], i as u64 + 1);
        assert_eq!(a.header("orchesis-delivery-attempt"), (i + 1).to_string());
    }
    // The log is written just after each answer; give the third a moment.
    let mut log = Value::Null;
    for _ in 0..100 {
        let (s, l) = server
            .get_json(
                &format!("/api/v1/webhooks/{flaky_id}/deliveries"),
                &server.admin,
            )
            .await;
        assert_eq!(s, 200, "{l}");
        log = l;
        if log["items"].as_array().unwrap().len() == 3
            && log["items"][2]["delivery_state"] == "delivered"
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let items = log["items"].as_array().unwrap();
    assert_eq!(items.len(), 3, "{log}");
    let codes: Vec<i64> = items
        .iter()
        .map(|i| i["status_code"].as_i64().unwrap())
        .collect();
    assert_eq!(codes, [500, 500, 200]);
    for (i, item) in items.iter().enumerate() {
        assert_eq!(item["attempt"], i as u64 + 1);
        assert_eq!(item["delivery_id"], event_id.as_str());
        assert_eq!(item["job_id"], job_id.as_str());
        assert_eq!(item["event"], "job.succeeded");
        assert_eq!(item["delivery_state"], "delivered");
        assert!(item["started_at"].is_string() && item["finished_at"].is_string());
    }
    assert!(items[0]["error"].as_str().unwrap().contains("500"), "{log}");
    assert!(items[2]["error"].is_null());
    assert!(log["next_cursor"].is_null());
    // Pages: one item at a time, following the cursor.
    let (_, page) = server
        .get_json(
            &format!("/api/v1/webhooks/{flaky_id}/deliveries?limit=2"),
            &server.admin,
        )
        .await;
    assert_eq!(page["items"].as_array().unwrap().len(), 2);
    let cursor = page["next_cursor"].as_str().unwrap();
    let (_, rest) = server
        .get_json(
            &format!("/api/v1/webhooks/{flaky_id}/deliveries?limit=2&cursor={cursor}"),
            &server.admin,
        )
        .await;
    assert_eq!(rest["items"][0]["status_code"], 200);
    let (_, hook) = server
        .get_json(&format!("/api/v1/webhooks/{flaky_id}"), &server.admin)
        .await;
    assert_eq!(
        hook["deliveries"],
        json!({"pending": 0, "delivered": 1, "failed": 0})
    );

    // Deleting a webhook removes it and its log.
    let r = server
        .client
        .delete(server.url(&format!("/api/v1/webhooks/{flaky_id}")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let (s, p) = server
        .get_json(
            &format!("/api/v1/webhooks/{flaky_id}/deliveries"),
            &server.admin,
        )
        .await;
    assert_eq!((s, p["code"].as_str()), (404, Some("not-found")));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn signed_events_retries_and_log_sqlite() {
    signed_events_retries_and_log(Backend::Sqlite).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn signed_events_retries_and_log_postgres() {
    signed_events_retries_and_log(Backend::Postgres).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_registrations_are_refused_clearly() {
    let server = TestServer::start().await;
    let missing = uuid::Uuid::now_v7();
    let cases = [
        (json!({"url": "ftp://example.org/x"}), "/url"),
        (json!({"url": "file:///etc/passwd"}), "/url"),
        (json!({"url": "127.0.0.1:9000/hook"}), "/url"),
        (json!({"url": "https://user:pw@example.org/hook"}), "/url"),
        (
            json!({"url": "http://127.0.0.1:9/x", "secret": "short"}),
            "/secret",
        ),
        (
            json!({"url": "http://127.0.0.1:9/x", "session_id": missing}),
            "/session_id",
        ),
        (
            json!({"url": "http://127.0.0.1:9/x", "token_id": missing}),
            "/token_id",
        ),
    ];
    for (body, path) in cases {
        let (s, p) = server
            .post_json("/api/v1/webhooks", &body, &server.admin)
            .await;
        assert_eq!(s, 422, "{body}: {p}");
        assert_eq!(p["code"], "invalid-field", "{p}");
        assert_eq!(p["errors"][0]["path"], path, "{p}");
    }
    let (s, p) = server
        .post_json(
            "/api/v1/webhooks",
            &json!({"url": "http://127.0.0.1:9/x", "events": ["all"]}),
            &server.admin,
        )
        .await;
    assert_eq!((s, p["code"].as_str()), (422, Some("unknown-field")));
    let (s, p) = server
        .post_json("/api/v1/webhooks", &json!({}), &server.admin)
        .await;
    assert_eq!(s, 422, "{p}");
    let (s, p) = server
        .get_json(&format!("/api/v1/webhooks/{missing}"), &server.admin)
        .await;
    assert_eq!((s, p["code"].as_str()), (404, Some("not-found")));
    let (s, p) = server
        .get_json("/api/v1/webhooks/not-a-uuid", &server.admin)
        .await;
    assert_eq!((s, p["code"].as_str()), (400, Some("invalid-path")));
    let r = server
        .client
        .delete(server.url(&format!("/api/v1/webhooks/{missing}")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    // The OpenAPI document describes the routes, and every schema it refers to exists.
    let (_, doc) = server.get_json("/api/openapi.json", "").await;
    for (path, methods) in [
        ("/api/v1/webhooks", &["get", "post"][..]),
        ("/api/v1/webhooks/{id}", &["get", "delete"][..]),
        ("/api/v1/webhooks/{id}/deliveries", &["get"][..]),
    ] {
        for m in methods {
            assert!(
                doc["paths"][path].get(*m).is_some(),
                "OpenAPI lacks {m} {path}"
            );
        }
    }
    let mut refs = Vec::new();
    fn collect(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::Object(m) => {
                if let Some(Value::String(r)) = m.get("$ref") {
                    out.push(r.clone());
                }
                m.values().for_each(|v| collect(v, out));
            }
            Value::Array(a) => a.iter().for_each(|v| collect(v, out)),
            _ => {}
        }
    }
    collect(&doc, &mut refs);
    for name in ["Webhook", "CreateWebhook", "CreatedWebhook", "DeliveryLog"] {
        assert!(
            refs.contains(&format!("#/components/schemas/{name}")),
            "nothing refers to {name}"
        );
    }
    for r in &refs {
        let name = r.trim_start_matches("#/components/schemas/");
        assert!(
            doc["components"]["schemas"].get(name).is_some(),
            "{r} does not resolve"
        );
    }

    // Upload scope is not enough to register a webhook.
    let upload = server.token(&["upload"]).await;
    let (s, _) = server
        .post_json(
            "/api/v1/webhooks",
            &json!({"url": "http://127.0.0.1:9/x"}),
            &upload,
        )
        .await;
    assert_eq!(s, 403);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_job_end_is_told_to_the_matching_webhooks() {
    let server = TestServer::start_with(Backend::Sqlite, &["--workers", "2"])
        .await
        .unwrap();
    let (receiver, base) = Receiver::start().await;

    // A session with an asset whose blob will be a job input.
    let take = server.take().await;
    let (_, take_json) = server
        .get_json(&format!("/api/v1/takes/{take}"), &server.admin)
        .await;
    let session = take_json["session_id"].as_str().unwrap().to_owned();
    let content = b"[cam_01]\n";
    let sha = sha256_hex(content);
    let r = server
        .client
        .put(server.url(&format!(
            "/api/v1/takes/{take}/assets/calibration.toml?kind=other"
        )))
        .bearer_auth(&server.admin)
        .header("x-checksum-sha256", &sha)
        .header("content-type", "application/toml")
        .body(content.to_vec())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);

    let studio = server
        .post_json(
            "/api/v1/tokens",
            &json!({"name": "studio", "scopes": ["upload"]}),
            &server.admin,
        )
        .await
        .1;
    let (studio_id, studio_secret) = (
        studio["id"].as_str().unwrap().to_owned(),
        studio["secret"].as_str().unwrap().to_owned(),
    );
    for (path, filter) in [
        ("all", json!({})),
        ("token", json!({"token_id": studio_id})),
        ("session", json!({"session_id": session})),
    ] {
        let mut body = filter;
        body["url"] = json!(format!("{base}/{path}"));
        let (s, p) = server
            .post_json("/api/v1/webhooks", &body, &server.admin)
            .await;
        assert_eq!(s, 201, "{p}");
    }

    let enqueue = |body: Value, token: String| {
        let server = &server;
        async move {
            let (s, j) = server.post_json("/api/v1/jobs", &body, &token).await;
            assert_eq!(s, 201, "{j}");
            j["id"].as_str().unwrap().to_owned()
        }
    };
    let dead = enqueue(
        json!({"kind": "noop", "params": {"fail": true}, "max_attempts": 1}),
        server.admin.clone(),
    )
    .await;
    let by_studio = enqueue(json!({"kind": "noop"}), studio_secret.clone()).await;
    let of_session = enqueue(
        json!({"kind": "noop", "inputs": [sha]}),
        server.admin.clone(),
    )
    .await;
    let failed = enqueue(json!({"kind": "export"}), server.admin.clone()).await;
    let long = enqueue(
        json!({"kind": "noop", "params": {"sleep_ms": 30000}}),
        server.admin.clone(),
    )
    .await;
    wait_job(&server, &long, "running").await;
    let (s, _) = server
        .post_json(
            &format!("/api/v1/jobs/{long}/cancel"),
            &json!({}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 200);

    let all = receiver.wait_for("all", 5).await;
    let mut told: Vec<(String, String)> = all
        .iter()
        .map(|r| {
            let b = r.json();
            (
                b["job"]["id"].as_str().unwrap().to_owned(),
                b["type"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    told.sort();
    let mut want = vec![
        (dead.clone(), "job.dead".to_owned()),
        (by_studio.clone(), "job.succeeded".to_owned()),
        (of_session.clone(), "job.succeeded".to_owned()),
        (failed.clone(), "job.failed".to_owned()),
        (long.clone(), "job.cancelled".to_owned()),
    ];
    want.sort();
    assert_eq!(told, want);
    let dead_event = all
        .iter()
        .map(Received::json)
        .find(|b| b["job"]["id"] == dead.as_str())
        .unwrap();
    assert!(
        dead_event["job"]["last_error"]
            .as_str()
            .unwrap()
            .contains("asked to fail"),
        "{dead_event}"
    );

    // The filtered webhooks heard only of their jobs. Wait a little for strays.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let token_events: Vec<Value> = receiver
        .received("token")
        .iter()
        .map(Received::json)
        .collect();
    assert_eq!(token_events.len(), 1, "{token_events:?}");
    assert_eq!(token_events[0]["job"]["id"], by_studio.as_str());
    let session_events: Vec<Value> = receiver
        .received("session")
        .iter()
        .map(Received::json)
        .collect();
    assert_eq!(session_events.len(), 1, "{session_events:?}");
    assert_eq!(session_events[0]["job"]["id"], of_session.as_str());
    assert_eq!(receiver.received("all").len(), 5, "one event per job end");
    server.stop().await;
}

fn spawn_serve(dir: &str, log: Arc<Mutex<String>>) -> (Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_orchesis"))
        .args([
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--data-dir",
            dir,
            "--min-free-bytes",
            "0",
            "--workers",
            "1",
            // Retries a second or two apart: the test kills the server between two attempts.
            "--webhook-retry-base-ms",
            "2000",
        ])
        .env_remove("ORCHESIS_DATABASE_URL")
        .env_remove("ORCHESIS_DATA_DIR")
        // Everything the server logs, at the most talkative level it has.
        .env("ORCHESIS_LOG", "debug")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start orchesis serve");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let base = line
        .trim()
        .strip_prefix("orchesis listening on ")
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .to_owned();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let mut log = log.lock().unwrap();
            log.push_str(&line);
            log.push('\n');
        }
    });
    (child, base)
}

/// The server as a child process: the event survives a SIGKILL of the process that was
/// sending it (the outbox row is in the database), and the secret never reaches its log.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn events_survive_a_killed_server_and_secrets_stay_out_of_logs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap().to_owned();
    let log = Arc::new(Mutex::new(String::new()));
    let (mut child, base) = spawn_serve(&d, log.clone());
    // The first start prints an admin token on stderr; wait for it.
    let mut admin = None;
    for _ in 0..100 {
        admin = log
            .lock()
            .unwrap()
            .lines()
            .map(str::trim)
            .find(|l| l.starts_with("orc_"))
            .map(str::to_owned);
        if admin.is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let admin = admin.expect("bootstrap token on stderr");
    let client = reqwest::Client::new();
    let (receiver, hook_base) = Receiver::start().await;
    receiver.down.store(1, Ordering::SeqCst);

    let secret = "whsec_never-in-logs-7d1f0c9a";
    let r = client
        .post(format!("{base}/api/v1/webhooks"))
        .bearer_auth(&admin)
        .json(&json!({"url": format!("{hook_base}/hook"), "secret": secret}))
        .send()
        .await
        .unwrap();
    let (s, hook) = status_json(r).await;
    assert_eq!(s, 201, "{hook}");
    let hook_id = hook["id"].as_str().unwrap().to_owned();
    let r = client
        .post(format!("{base}/api/v1/jobs"))
        .bearer_auth(&admin)
        .json(&json!({"kind": "noop"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);

    // The receiver is down: the first attempt fails. Once that attempt is logged (and before
    // the retry, a second or more later), SIGKILL the server.
    let first = receiver.wait_for("hook", 1).await.remove(0);
    let event_id = first.header("orchesis-event-id").to_owned();
    let mut logged = false;
    for _ in 0..100 {
        let r = client
            .get(format!("{base}/api/v1/webhooks/{hook_id}/deliveries"))
            .bearer_auth(&admin)
            .send()
            .await
            .unwrap();
        if status_json(r).await.1["items"]
            .as_array()
            .is_some_and(|a| !a.is_empty())
        {
            logged = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(logged, "the failed attempt is logged");
    child.kill().unwrap();
    let _ = child.wait();
    receiver.down.store(0, Ordering::SeqCst);

    // A new process on the same archive finds the event in the outbox and delivers it.
    let (mut child, base) = spawn_serve(&d, log.clone());
    let mut delivered = None;
    for _ in 0..300 {
        let got = receiver.received("hook");
        delivered = got
            .iter()
            .skip(1)
            .find(|r| r.header("orchesis-event-id") == event_id)
            .cloned();
        if delivered.is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let delivered = delivered.expect("the restarted server delivers the event");
    verify_signature(secret, &delivered);
    assert!(delivered.json()["attempt"].as_i64().unwrap() >= 2);
    let mut log_items = Value::Null;
    for _ in 0..100 {
        let r = client
            .get(format!("{base}/api/v1/webhooks/{hook_id}/deliveries"))
            .bearer_auth(&admin)
            .send()
            .await
            .unwrap();
        log_items = status_json(r).await.1;
        if log_items["items"]
            .as_array()
            .is_some_and(|a| a.last().is_some_and(|i| i["status_code"] == 200))
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let items = log_items["items"].as_array().unwrap();
    assert_eq!(items.last().unwrap()["delivery_state"], "delivered");
    assert!(items.iter().all(|i| i["delivery_id"] == event_id.as_str()));
    assert_eq!(items[0]["status_code"], 503);

    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let _ = child.wait();
    let log = log.lock().unwrap().clone();
    assert!(
        log.contains("webhook delivered") && log.contains("webhook delivery failed"),
        "the log covers the deliveries: {log}"
    );
    assert!(!log.contains(secret), "the secret reached the log:\n{log}");
    for r in receiver.received("hook") {
        assert!(
            !String::from_utf8_lossy(&r.body).contains(secret)
                && !format!("{:?}", r.headers).contains(secret),
            "the secret was sent to the receiver"
        );
    }
}
