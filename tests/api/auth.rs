//! Every route × every kind of credential: none, revoked, read, upload, admin.

use reqwest::Method;

use crate::helpers::TestServer;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Need {
    Read,
    Upload,
    Admin,
}

#[tokio::test]
async fn every_route_checks_its_scope() {
    let server = TestServer::start().await;
    let take = server.take().await;
    let missing = uuid::Uuid::now_v7();
    let mut routes: Vec<(Method, String, Need)> = Vec::new();
    for c in [
        "performers",
        "works",
        "sessions",
        "takes",
        "cameras",
        "assets",
    ] {
        routes.push((Method::GET, format!("/api/v1/{c}"), Need::Read));
        routes.push((Method::POST, format!("/api/v1/{c}"), Need::Upload));
        routes.push((Method::GET, format!("/api/v1/{c}/{missing}"), Need::Read));
        routes.push((
            Method::PATCH,
            format!("/api/v1/{c}/{missing}"),
            Need::Upload,
        ));
        routes.push((
            Method::DELETE,
            format!("/api/v1/{c}/{missing}"),
            Need::Admin,
        ));
    }
    routes.extend([
        (Method::GET, "/api/v1/tokens".to_owned(), Need::Admin),
        (Method::POST, "/api/v1/tokens".to_owned(), Need::Admin),
        (
            Method::POST,
            format!("/api/v1/tokens/{missing}/revoke"),
            Need::Admin,
        ),
        (Method::GET, "/api/v1/audit".to_owned(), Need::Admin),
        (Method::GET, "/api/v1/webhooks".to_owned(), Need::Admin),
        (Method::POST, "/api/v1/webhooks".to_owned(), Need::Admin),
        (
            Method::GET,
            format!("/api/v1/webhooks/{missing}"),
            Need::Admin,
        ),
        (
            Method::DELETE,
            format!("/api/v1/webhooks/{missing}"),
            Need::Admin,
        ),
        (
            Method::GET,
            format!("/api/v1/webhooks/{missing}/deliveries"),
            Need::Admin,
        ),
        (Method::POST, "/api/v1/uploads".to_owned(), Need::Upload),
        (
            Method::HEAD,
            format!("/api/v1/uploads/{missing}"),
            Need::Upload,
        ),
        (
            Method::GET,
            format!("/api/v1/uploads/{missing}"),
            Need::Read,
        ),
        (
            Method::PATCH,
            format!("/api/v1/uploads/{missing}"),
            Need::Upload,
        ),
        (
            Method::DELETE,
            format!("/api/v1/uploads/{missing}"),
            Need::Upload,
        ),
        (
            Method::PUT,
            format!("/api/v1/takes/{take}/assets/x.bin"),
            Need::Upload,
        ),
        (
            Method::GET,
            format!("/api/v1/assets/{missing}/content"),
            Need::Read,
        ),
        (Method::GET, "/api/v1/jobs".to_owned(), Need::Read),
        (Method::POST, "/api/v1/jobs".to_owned(), Need::Upload),
        (Method::GET, format!("/api/v1/jobs/{missing}"), Need::Read),
        (
            Method::GET,
            format!("/api/v1/jobs/{missing}/result"),
            Need::Read,
        ),
        (
            Method::GET,
            format!("/api/v1/jobs/{missing}/events"),
            Need::Read,
        ),
        (
            Method::POST,
            format!("/api/v1/jobs/{missing}/cancel"),
            Need::Upload,
        ),
        (
            Method::POST,
            format!("/api/v1/jobs/{missing}/retry"),
            Need::Upload,
        ),
        (Method::GET, "/api/v1/motions".to_owned(), Need::Read),
        (
            Method::GET,
            format!("/api/v1/motions/{missing}"),
            Need::Read,
        ),
        (
            Method::GET,
            format!("/api/v1/motions/{missing}.bvh"),
            Need::Read,
        ),
        (
            Method::DELETE,
            format!("/api/v1/motions/{missing}"),
            Need::Admin,
        ),
        (
            Method::GET,
            format!("/api/v1/motions/{missing}/score.svg"),
            Need::Read,
        ),
    ]);

    let read = server.token(&["read"]).await;
    let upload = server.token(&["upload"]).await;
    let admin = server.admin.clone();
    let revoked = server.token(&["admin"]).await;
    let (_, tokens) = server.get_json("/api/v1/tokens", &admin).await;
    let revoked_id = tokens.as_array().unwrap().last().unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let r = server
        .client
        .post(server.url(&format!("/api/v1/tokens/{revoked_id}/revoke")))
        .bearer_auth(&admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);

    let creds: [(&str, Option<&str>, Option<Need>); 5] = [
        ("none", None, None),
        ("revoked", Some(&revoked), None),
        ("read", Some(&read), Some(Need::Read)),
        ("upload", Some(&upload), Some(Need::Upload)),
        ("admin", Some(&admin), Some(Need::Admin)),
    ];
    let mut checked = 0;
    for (method, path, need) in &routes {
        for (label, token, has) in &creds {
            let mut req = server
                .client
                .request(method.clone(), server.url(path))
                .header("tus-resumable", "1.0.0");
            if let Some(t) = token {
                req = req.bearer_auth(t);
            }
            if matches!(*method, Method::POST | Method::PATCH) {
                req = req.header("content-type", "application/json").body("{}");
            }
            let status = req.send().await.unwrap().status().as_u16();
            let want = match has {
                None => Some(401),
                Some(h) if h < need => Some(403),
                Some(_) => None,
            };
            match want {
                Some(code) => assert_eq!(status, code, "{method} {path} with {label} token"),
                None => assert!(
                    status != 401 && status != 403,
                    "{method} {path} with {label} token got {status}"
                ),
            }
            checked += 1;
        }
    }
    assert_eq!(checked, routes.len() * 5);
    eprintln!(
        "scope table: {} routes × 5 credentials checked",
        routes.len()
    );

    // A malformed Authorization header is a 401 too, and it says what is expected.
    let r = server
        .client
        .get(server.url("/api/v1/takes"))
        .header("authorization", "Basic abc")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);
    assert!(r.headers().contains_key("www-authenticate"));
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["code"], "unauthorized");
    server.stop().await;
}
