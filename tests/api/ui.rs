//! The browser front end as served: the page at `/`, its modules under `/app/`, 404s for
//! anything else, and the two read-only endpoints it uses (`/api/v1/access`, take media).

use serde_json::json;

use crate::helpers::{TestServer, sha256_hex};

#[tokio::test]
async fn the_app_and_its_modules_are_served_with_their_types() {
    let server = TestServer::start().await;
    let get = |path: &str| server.client.get(server.url(path)).send();
    let page = get("/").await.unwrap();
    assert_eq!(page.status(), 200);
    assert_eq!(page.headers()["content-type"], "text/html; charset=utf-8");
    let html = page.text().await.unwrap();
    assert!(
        html.contains(r#"<script type="module" src="/app/js/app.js">"#),
        "{html}"
    );
    for (path, media_type) in [
        ("/app/js/app.js", "text/javascript; charset=utf-8"),
        ("/app/css/app.css", "text/css; charset=utf-8"),
        (
            "/app/vendor/three/three.module.js",
            "text/javascript; charset=utf-8",
        ),
        (
            "/app/vendor/tus-js-client/tus.min.js",
            "text/javascript; charset=utf-8",
        ),
    ] {
        let r = get(path).await.unwrap();
        assert_eq!(r.status(), 200, "{path}");
        assert_eq!(r.headers()["content-type"], media_type, "{path}");
    }
    // A reload revalidates: the same ETag is a 304 without a body.
    let first = get("/app/js/app.js").await.unwrap();
    let etag = first.headers()["etag"].clone();
    let again = server
        .client
        .get(server.url("/app/js/app.js"))
        .header("if-none-match", etag)
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), 304);
    assert!(again.bytes().await.unwrap().is_empty());
    // Unknown files, and attempts to leave the list, are 404 problems.
    for path in [
        "/app/js/nope.js",
        "/app/../Cargo.toml",
        "/app/%2e%2e/Cargo.toml",
        "/app/",
    ] {
        let r = get(path).await.unwrap();
        assert_eq!(r.status(), 404, "{path}");
        assert_eq!(
            r.headers()["content-type"],
            "application/problem+json",
            "{path}"
        );
    }
    // The API docs page still works, and the document names the front end's endpoints.
    assert_eq!(get("/api/docs").await.unwrap().status(), 200);
    let doc: serde_json::Value = get("/api/openapi.json")
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    for path in ["/api/v1/access", "/api/v1/takes/{id}/media"] {
        assert!(doc["paths"].get(path).is_some(), "OpenAPI lacks {path}");
    }
    server.stop().await;
}

#[tokio::test]
async fn access_says_what_the_token_may_do_without_a_401() {
    let server = TestServer::start().await;
    let access = |token: Option<&str>| {
        let mut r = server.client.get(server.url("/api/v1/access"));
        if let Some(t) = token {
            r = r.bearer_auth(t);
        }
        async move {
            let r = r.send().await.unwrap();
            assert_eq!(r.status(), 200);
            r.json::<serde_json::Value>().await.unwrap()
        }
    };
    assert_eq!(
        access(None).await,
        json!({"anonymous_read": false, "token": "none", "scope": null})
    );
    assert_eq!(
        access(Some(&server.admin)).await,
        json!({"anonymous_read": false, "token": "valid", "scope": "admin"})
    );
    let reader = server.token(&["read"]).await;
    assert_eq!(access(Some(&reader)).await["scope"], "read");
    assert_eq!(access(Some("orc_nonsense")).await["token"], "invalid");
    server.stop().await;
}

#[tokio::test]
async fn take_media_groups_frames_by_camera_in_name_order() {
    let server = TestServer::start().await;
    let take = server.take().await;
    let camera = json!({
        "take_id": take, "name": "cam_01", "width": 4, "height": 3,
        "intrinsics": [2.0, 0.0, 2.0, 0.0, 2.0, 1.5, 0.0, 0.0, 1.0],
        "distortion_model": "none", "distortion": [],
        "world_from_camera": {"rotation": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "translation": [0.0, 0.0, 0.0]}
    });
    let (s, camera) = server
        .post_json("/api/v1/cameras", &camera, &server.admin)
        .await;
    assert_eq!(s, 201, "{camera}");
    let cam = camera["id"].as_str().unwrap();
    // Uploaded out of order; listed in name order.
    let mut ids = std::collections::BTreeMap::new();
    for (name, camera) in [
        ("cam_01.000002.png", Some(cam)),
        ("cam_01.000000.png", Some(cam)),
        ("cam_01.000001.png", Some(cam)),
        ("loose.000000.png", None),
        ("notes.txt", None),
    ] {
        let bytes = name.as_bytes();
        let kind = if name.ends_with(".png") {
            "image-sequence"
        } else {
            "other"
        };
        let mut url = format!("/api/v1/takes/{take}/assets/{name}?kind={kind}");
        if let Some(c) = camera {
            url.push_str(&format!("&camera={c}"));
        }
        let r = server
            .client
            .put(server.url(&url))
            .bearer_auth(&server.admin)
            .header("x-checksum-sha256", sha256_hex(bytes))
            .header("content-type", "image/png")
            .body(bytes.to_vec())
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        let v: serde_json::Value = r.json().await.unwrap();
        ids.insert(name, v["id"].as_str().unwrap().to_owned());
    }
    let (s, media) = server
        .get_json(&format!("/api/v1/takes/{take}/media"), &server.admin)
        .await;
    assert_eq!(s, 200, "{media}");
    let views = media["views"].as_array().unwrap();
    assert_eq!(views.len(), 2, "{media}");
    assert_eq!(views[0]["name"], "cam_01");
    assert_eq!(views[0]["frame_count"], 3);
    let frames: Vec<&str> = views[0]["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(
        frames,
        [
            ids["cam_01.000000.png"].as_str(),
            &ids["cam_01.000001.png"],
            &ids["cam_01.000002.png"]
        ]
    );
    assert_eq!(views[1]["camera_id"], serde_json::Value::Null);
    assert_eq!(media["thumbnail"], ids["cam_01.000000.png"].as_str());
    let others: Vec<&str> = media["assets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["name"].as_str().unwrap())
        .collect();
    assert_eq!(others, ["notes.txt"]);
    // A new frame shows at once (the server keeps a take's asset list while nothing was written).
    let bytes = b"one more frame";
    let r = server
        .client
        .put(server.url(&format!(
            "/api/v1/takes/{take}/assets/cam_01.000003.png?kind=image-sequence&camera={cam}"
        )))
        .bearer_auth(&server.admin)
        .header("x-checksum-sha256", sha256_hex(bytes))
        .header("content-type", "image/png")
        .body(bytes.to_vec())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let (_, media) = server
        .get_json(&format!("/api/v1/takes/{take}/media"), &server.admin)
        .await;
    assert_eq!(media["views"][0]["frame_count"], 4, "{media}");
    // Cards ask for counts only.
    let (_, light) = server
        .get_json(
            &format!("/api/v1/takes/{take}/media?frames=false"),
            &server.admin,
        )
        .await;
    assert!(light["views"][0].get("frames").is_none(), "{light}");
    assert_eq!(light["views"][0]["frame_count"], 4);
    server.stop().await;
}
