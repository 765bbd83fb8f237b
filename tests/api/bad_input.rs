//! Bad input gets a clear 4xx problem+json with a stable code, and stores nothing.

use serde_json::{Value, json};

use crate::helpers::{TestServer, sha256_hex};

async fn send_raw(
    server: &TestServer,
    path: &str,
    content_type: &str,
    body: impl Into<reqwest::Body>,
) -> (u16, Value, String) {
    let r = server
        .client
        .post(server.url(path))
        .bearer_auth(&server.admin)
        .header("content-type", content_type)
        .body(body)
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    let ct = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_owned())
        .unwrap_or_default();
    let text = r.text().await.unwrap();
    (
        status,
        serde_json::from_str(&text).unwrap_or(Value::String(text)),
        ct,
    )
}

fn camera(take: &str, name: &str) -> Value {
    json!({
        "take_id": take, "name": name, "width": 1920, "height": 1080,
        "intrinsics": [1400.0, 0.0, 960.0, 0.0, 1400.0, 540.0, 0.0, 0.0, 1.0],
        "distortion_model": "brown_conrady", "distortion": [0.0, 0.0, 0.0, 0.0, 0.0],
        "world_from_camera": {"rotation": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "translation": [0.0, -3.0, 1.5]}
    })
}

#[tokio::test]
async fn malformed_bodies() {
    let server = TestServer::start().await;
    let cases: Vec<(&str, &str, Vec<u8>, u16, &str)> = vec![
        (
            "malformed JSON",
            "application/json",
            b"{\"name\": ".to_vec(),
            400,
            "malformed-json",
        ),
        (
            "not an object",
            "application/json",
            b"[1,2]".to_vec(),
            422,
            "invalid-field",
        ),
        (
            "unknown field",
            "application/json",
            br#"{"name":"a","nmae":"b"}"#.to_vec(),
            422,
            "unknown-field",
        ),
        (
            "wrong type",
            "application/json",
            br#"{"name":5}"#.to_vec(),
            422,
            "invalid-field",
        ),
        (
            "missing field",
            "application/json",
            br#"{"notes":"x"}"#.to_vec(),
            422,
            "invalid-field",
        ),
        (
            "wrong content type",
            "text/plain",
            br#"{"name":"a"}"#.to_vec(),
            415,
            "unsupported-media-type",
        ),
        (
            "NaN literal",
            "application/json",
            br#"{"name":"a","birth_year":NaN}"#.to_vec(),
            400,
            "malformed-json",
        ),
        (
            "empty name",
            "application/json",
            br#"{"name":"  "}"#.to_vec(),
            422,
            "invalid-field",
        ),
        (
            "NUL in text",
            "application/json",
            b"{\"name\":\"a\\u0000b\"}".to_vec(),
            422,
            "invalid-field",
        ),
    ];
    for (what, ct, body, status, code) in cases {
        let (s, problem, content_type) = send_raw(&server, "/api/v1/performers", ct, body).await;
        assert_eq!(s, status, "{what}: {problem}");
        assert_eq!(problem["code"], code, "{what}: {problem}");
        assert_eq!(content_type, "application/problem+json", "{what}");
        assert!(
            !problem["detail"].as_str().unwrap_or("").is_empty(),
            "{what} has a detail"
        );
    }
    // Unknown fields name the path.
    let (_, problem, _) = send_raw(
        &server,
        "/api/v1/performers",
        "application/json",
        br#"{"name":"a","nmae":"b"}"#.to_vec(),
    )
    .await;
    assert_eq!(problem["errors"][0]["path"], "/nmae");
    // Oversized body (the JSON limit is 1 MiB by default).
    let big = format!("{{\"name\":\"{}\"}}", "x".repeat(2 << 20));
    let (s, problem, _) = send_raw(&server, "/api/v1/performers", "application/json", big).await;
    assert_eq!((s, problem["code"].as_str()), (413, Some("body-too-large")));
    // Nothing was stored by any of it.
    let (_, page) = server.get_json("/api/v1/performers", &server.admin).await;
    assert!(page["items"].as_array().unwrap().is_empty());
    server.stop().await;
}

#[tokio::test]
async fn ids_queries_and_routes() {
    let server = TestServer::start().await;
    let t = &server.admin;
    let (s, p) = server.get_json("/api/v1/takes/not-a-uuid", t).await;
    assert_eq!((s, p["code"].as_str()), (400, Some("invalid-path")));
    let (s, p) = server.get_json("/api/v1/takes?cursor=zzz", t).await;
    assert_eq!((s, p["code"].as_str()), (400, Some("invalid-query")));
    let (s, p) = server.get_json("/api/v1/takes?colour=red", t).await;
    assert_eq!((s, p["code"].as_str()), (400, Some("invalid-query")));
    let (s, p) = server
        .get_json("/api/v1/sessions?date_from=14/03/2026", t)
        .await;
    assert_eq!((s, p["code"].as_str()), (400, Some("invalid-query")));
    let (s, p) = server
        .get_json(
            "/api/v1/performers?work=01a276a9-7d56-702b-bf6f-4d5f3e772e90",
            t,
        )
        .await;
    assert_eq!((s, p["code"].as_str()), (400, Some("invalid-query")));
    let (s, p) = server.get_json("/api/v1/nothing", t).await;
    assert_eq!((s, p["code"].as_str()), (404, Some("not-found")));
    let r = server
        .client
        .put(server.url("/api/v1/takes"))
        .bearer_auth(t)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 405);
    let r = server
        .client
        .patch(server.url("/api/v1/takes/01a276a9-7d56-702b-bf6f-4d5f3e772e90"))
        .bearer_auth(t)
        .header("content-type", "application/json")
        .body("[]")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    server.stop().await;
}

#[tokio::test]
async fn camera_validation() {
    let server = TestServer::start().await;
    let take = server.take().await;
    let (s, _) = server
        .post_json("/api/v1/cameras", &camera(&take, "cam01"), &server.admin)
        .await;
    assert_eq!(s, 201);
    // Duplicate name within the take.
    let (s, p) = server
        .post_json("/api/v1/cameras", &camera(&take, "cam01"), &server.admin)
        .await;
    assert_eq!((s, p["code"].as_str()), (409, Some("conflict")), "{p}");
    // Negative focal length, non-orthonormal rotation, wrong coefficient count.
    let mut bad = camera(&take, "cam02");
    bad["intrinsics"][0] = json!(-1400.0);
    bad["world_from_camera"]["rotation"][0] = json!(2.0);
    bad["distortion"] = json!([0.1]);
    let (s, p) = server
        .post_json("/api/v1/cameras", &bad, &server.admin)
        .await;
    assert_eq!((s, p["code"].as_str()), (422, Some("invalid-field")), "{p}");
    let paths: Vec<&str> = p["errors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["path"].as_str().unwrap())
        .collect();
    assert_eq!(
        paths,
        vec![
            "/intrinsics/0",
            "/distortion",
            "/world_from_camera/rotation"
        ]
    );
    // Infinity cannot be written in JSON; a number beyond f64 is refused, not stored as inf.
    let body = serde_json::to_string(&camera(&take, "cam03"))
        .unwrap()
        .replacen("1400.0", "1e999", 1);
    let (s, p, _) = send_raw(&server, "/api/v1/cameras", "application/json", body).await;
    assert!(matches!(s, 400 | 422), "{s} {p}");
    assert!(p["code"].is_string());
    // A camera of a take that does not exist.
    let (s, p) = server
        .post_json(
            "/api/v1/cameras",
            &camera("01a276a9-7d56-702b-bf6f-4d5f3e772e90", "x"),
            &server.admin,
        )
        .await;
    assert_eq!(
        (s, p["errors"][0]["path"].as_str()),
        (422, Some("/take_id"))
    );
    let (_, page) = server
        .get_json(&format!("/api/v1/cameras?take={take}"), &server.admin)
        .await;
    assert_eq!(
        page["items"].as_array().unwrap().len(),
        1,
        "only the valid camera was stored"
    );
    server.stop().await;
}

#[tokio::test]
async fn file_names_and_checksums() {
    let server = TestServer::start().await;
    let take = server.take().await;
    let body = b"calibration".to_vec();
    let sha = sha256_hex(&body);
    let put = |name: &str, header: (&'static str, String)| {
        server
            .client
            .put(server.url(&format!("/api/v1/takes/{take}/assets/{name}")))
            .bearer_auth(&server.admin)
            .header(header.0, header.1)
            .body(body.clone())
            .send()
    };
    for name in ["..%2Fescape", "%2Fetc%2Fpasswd", "a%00b", "sub%5Cdir"] {
        let r = put(name, ("x-checksum-sha256", sha.clone())).await.unwrap();
        assert_eq!(r.status(), 422, "{name}");
        let p: Value = r.json().await.unwrap();
        assert_eq!(p["errors"][0]["path"], "/name", "{name}");
    }
    for (header, value, code) in [
        ("x-checksum-sha256", "zz".repeat(32), "invalid-checksum"),
        ("x-checksum-sha256", "ab".repeat(31), "invalid-checksum"),
        (
            "content-digest",
            "sha-256=:not base64:".to_owned(),
            "invalid-checksum",
        ),
        (
            "content-digest",
            "md5=:AAAA:".to_owned(),
            "invalid-checksum",
        ),
        (
            "x-checksum-sha256",
            sha256_hex(b"other"),
            "checksum-mismatch",
        ),
    ] {
        let r = put("calib.toml", (header, value.clone())).await.unwrap();
        assert_eq!(r.status(), 400, "{header}: {value}");
        let p: Value = r.json().await.unwrap();
        assert_eq!(p["code"], code, "{header}: {value}");
    }
    // No checksum at all is refused too.
    let r = server
        .client
        .put(server.url(&format!("/api/v1/takes/{take}/assets/a.bin")))
        .bearer_auth(&server.admin)
        .body("x")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    // Nothing was stored by any of that.
    let (_, page) = server
        .get_json(&format!("/api/v1/assets?take={take}"), &server.admin)
        .await;
    assert!(page["items"].as_array().unwrap().is_empty());
    let metrics = server
        .client
        .get(server.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(metrics.contains("orchesis_blobs 0"), "{metrics}");

    // RFC 9530 form works, and a retried PUT is harmless.
    use base64::Engine;
    let digest = format!(
        "sha-256=:{}:",
        base64::engine::general_purpose::STANDARD.encode(hex::decode(&sha).unwrap())
    );
    let r = put("calib.toml", ("content-digest", digest.clone()))
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let r = put("calib.toml", ("content-digest", digest)).await.unwrap();
    assert_eq!(r.status(), 200);
    let asset: Value = r.json().await.unwrap();
    let r = server
        .client
        .get(server.url(&format!(
            "/api/v1/assets/{}/content",
            asset["id"].as_str().unwrap()
        )))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.bytes().await.unwrap().as_ref(), body.as_slice());
    server.stop().await;
}
