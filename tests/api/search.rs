//! Search by Laban symbols over HTTP: an imported motion is notated, its score indexed, and a
//! query written from that score finds it where the symbols are; filters, deletion and bad queries.

use std::time::Duration;

use serde_json::{Value, json};

use crate::helpers::{Backend, TestServer};

/// Creates a work of `tradition`, a session of it and a take; returns the take id.
async fn take_of(server: &TestServer, tradition: &str) -> String {
    let (s, work) = server
        .post_json(
            "/api/v1/works",
            &json!({"title": format!("{tradition} piece"), "tradition": tradition}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 201, "{work}");
    let (s, session) = server
        .post_json(
            "/api/v1/sessions",
            &json!({"title": "s", "date": "2026-03-01", "work_id": work["id"]}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 201, "{session}");
    let body = json!({"session_id": session["id"], "name": "take", "fps": 60.0});
    let (s, take) = server
        .post_json("/api/v1/takes", &body, &server.admin)
        .await;
    assert_eq!(s, 201, "{take}");
    take["id"].as_str().unwrap().to_owned()
}

/// Uploads a BVH take as a mocap asset and waits for its motion to be notated; returns the motion.
async fn notated_motion(server: &TestServer, take: &str, seed: usize) -> Value {
    let m = formats::synth::humanoid_take(1200 + 60 * seed, 60.0);
    let mut bytes = Vec::new();
    formats::bvh::write(&mut bytes, &m).unwrap();
    let (status, asset) = server
        .put_asset(take, &format!("dance{seed}.bvh"), "mocap", None, bytes)
        .await;
    assert_eq!(status, 201, "{asset}");
    for _ in 0..600 {
        let (_, page) = server
            .get_json(&format!("/api/v1/motions?take={take}"), &server.admin)
            .await;
        if let Some(m) = page["items"].as_array().and_then(|a| a.first())
            && m["score_sha256"].is_string()
        {
            return m.clone();
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("the motion of take {take} was never notated");
}

/// A sign of a column: direction, level, start beat, beats.
type Sign = (String, String, f64, f64);

/// A query from the stored score: the first three distinct signs of its busiest arm column, with
/// their lengths; returns the query text and the beat where the phrase starts.
fn phrase_from(score: &Value) -> (String, f64) {
    let symbols = score["symbols"].as_array().unwrap();
    let mut best: Option<(String, Vec<Sign>)> = None;
    for part in [
        "right_upper_arm",
        "left_upper_arm",
        "right_forearm",
        "left_forearm",
    ] {
        let mut signs: Vec<Sign> = Vec::new();
        for s in symbols.iter().filter(|s| s["part"] == part) {
            let (dir, level) = (
                s["dir"].as_str().unwrap().to_owned(),
                s["level"].as_str().unwrap().to_owned(),
            );
            let (start, dur) = (
                s["start_beat"].as_f64().unwrap(),
                s["dur_beats"].as_f64().unwrap(),
            );
            match signs.last_mut() {
                Some(last) if last.0 == dir && last.1 == level => last.3 = start + dur - last.2,
                _ => signs.push((dir, level, start, dur)),
            }
        }
        if best.as_ref().is_none_or(|b| signs.len() > b.1.len()) {
            best = Some((part.to_owned(), signs));
        }
    }
    let (part, signs) = best.unwrap();
    assert!(
        signs.len() >= 4,
        "the test motion moves too little: {signs:?}"
    );
    // From the middle of the take, away from the start position.
    let at = signs.len() / 2 - 1;
    let phrase = &signs[at..at + 3];
    let items: Vec<String> = phrase
        .iter()
        .map(|(d, l, _, dur)| format!("{d} {l} {dur}"))
        .collect();
    (format!("{part}: {}", items.join(", ")), phrase[0].2)
}

async fn search(server: &TestServer, q: &str) -> (u16, Value) {
    let r = server
        .client
        .get(server.url("/api/v1/search"))
        .query(&[("q", q)])
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap())
}

async fn finds_what_was_notated(backend: Backend) {
    let Some(server) = TestServer::start_with(backend, &["--workers", "2"]).await else {
        eprintln!(
            "skipped: {} not configured",
            store::testing::POSTGRES_URL_VAR
        );
        return;
    };
    let take = take_of(&server, "Yang Opera, Huaihua, Hunan").await;
    let motion = notated_motion(&server, &take, 0).await;
    let id = motion["id"].as_str().unwrap();
    let (s, score) = server
        .get_json(&format!("/api/v1/motions/{id}/score.json"), &server.admin)
        .await;
    assert_eq!(s, 200, "{score}");
    let (q, start_beat) = phrase_from(&score);

    let (s, found) = search(&server, &q).await;
    assert_eq!(s, 200, "{found}");
    let top = &found["hits"][0];
    assert_eq!(top["motion_id"], motion["id"], "{q}: {found}");
    assert_eq!(top["take_id"].as_str(), Some(take.as_str()));
    assert!(top["similarity"].as_f64().unwrap() > 0.9, "{top}");
    // The take repeats its movement, so the phrase may be found more than once: one hit's window
    // starts where the phrase does, within a beat.
    let beat_ms = 60_000.0 / score["tempo"]["bpm"].as_f64().unwrap();
    let starts: Vec<f64> = found["hits"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["t_start_ms"].as_f64().unwrap())
        .collect();
    assert!(
        starts
            .iter()
            .any(|t0| (t0 - start_beat * beat_ms).abs() <= beat_ms + 1.0),
        "no hit starts near beat {start_beat} ({q}): {found}"
    );
    let t0 = top["t_start_ms"].as_f64().unwrap();
    assert!(top["t_end_ms"].as_f64().unwrap() > t0);
    assert!(!top["symbols"].as_array().unwrap().is_empty(), "{top}");
    assert_eq!(found["scores"], 1);

    // The same query as JSON.
    let parsed = laban::query::parse(&q).unwrap();
    let r = server
        .client
        .post(server.url("/api/v1/search"))
        .bearer_auth(&server.admin)
        .json(&parsed)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let by_json: Value = r.json().await.unwrap();
    assert_eq!(by_json["hits"][0]["motion_id"], motion["id"]);
    assert_eq!(by_json["query"], found["query"]);

    // Metadata filters: the take's tradition matches, another does not.
    let (_, hit) = search(&server, &format!("{q} @where tradition=huaihua")).await;
    assert_eq!(hit["hits"][0]["motion_id"], motion["id"], "{hit}");
    let (s, miss) = search(&server, &format!("{q} @where tradition=flamenco")).await;
    assert_eq!(s, 200);
    assert_eq!(miss["hits"], json!([]), "{miss}");
    let (_, miss) = search(&server, &format!("{q} @where date_from=2026-04-01")).await;
    assert_eq!(miss["hits"], json!([]), "{miss}");

    // The CLI asks the same server: a table by default, the JSON with --json, and a refused
    // query as an error with a caret under the position.
    // (tokio's process, so that the server on this test's runtime goes on answering meanwhile)
    let cli = |args: Vec<String>| {
        let mut c = tokio::process::Command::new(env!("CARGO_BIN_EXE_orchesis"));
        c.args([
            "laban",
            "search",
            "--server",
            &server.url(""),
            "--token",
            &server.admin,
        ])
        .args(args);
        async move { c.output().await.unwrap() }
    };
    let out = cli(vec![q.clone()]).await;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains(id) && table.contains(" for `"), "{table}");
    let out = cli(vec!["--json".into(), q.clone()]).await;
    let answer: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(answer["hits"][0]["motion_id"], motion["id"]);
    let out = cli(vec!["right_arm: sideways high 1".into()]).await;
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("400") && err.contains("\n             ^"),
        "{err}"
    );

    // Anonymous search is refused like any read.
    let r = server
        .client
        .get(server.url("/api/v1/search"))
        .query(&[("q", q.as_str())])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);

    // A deleted motion is found no more.
    let r = server
        .client
        .delete(server.url(&format!("/api/v1/motions/{id}")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let (_, gone) = search(&server, &q).await;
    assert_eq!(gone["hits"], json!([]), "{gone}");
    assert_eq!(gone["scores"], 0);
    server.stop().await;
}

#[tokio::test]
async fn search_finds_what_was_notated_sqlite() {
    finds_what_was_notated(Backend::Sqlite).await;
}

#[tokio::test]
async fn search_finds_what_was_notated_postgres() {
    finds_what_was_notated(Backend::Postgres).await;
}

/// Bad queries are a 400 `invalid-laban-query` naming the position and what was expected.
#[tokio::test]
async fn bad_queries_say_where_and_what() {
    let server = TestServer::start().await;
    let junk = "x".repeat(10 * 1024);
    for (q, at) in [
        ("left_wing: forward high 1", Some(0)),
        ("right_arm: sideways high 1", Some(11)),
        ("right_arm: ", Some(11)),
        ("right_arm: forward high 0", Some(24)),
        ("right_arm: forward high -1", Some(24)),
        ("right_arm: forward high 1 @top=100000", None),
        ("", Some(0)),
        (junk.as_str(), None),
        ("right_arm: forward high 1 ; ", None),
    ] {
        let (s, body) = search(&server, q).await;
        assert_eq!(s, 400, "{q:.40}: {body}");
        assert_eq!(body["code"], "invalid-laban-query", "{q:.40}: {body}");
        assert!(body["position"].is_u64(), "{q:.40}: {body}");
        assert!(
            body["expected"].as_str().is_some_and(|e| !e.is_empty()),
            "{body}"
        );
        if let Some(at) = at {
            assert_eq!(body["position"], at, "{q:.40}: {body}");
        }
    }
    // POST: not JSON, not a query, a value out of range.
    for (body, ct) in [
        ("{", "application/json"),
        ("{\"tracks\": 3}", "application/json"),
        ("{\"tracks\": []}", "application/json"),
        (
            "{\"tracks\": [{\"part\": \"head\", \"items\": [{\"sign\": \"hold\", \"duration\": {\"beats\": -2}}]}]}",
            "application/json",
        ),
    ] {
        let r = server
            .client
            .post(server.url("/api/v1/search"))
            .bearer_auth(&server.admin)
            .header("content-type", ct)
            .body(body)
            .send()
            .await
            .unwrap();
        let s = r.status().as_u16();
        let v: Value = r.json().await.unwrap();
        assert_eq!(
            (s, v["code"].as_str()),
            (400, Some("invalid-laban-query")),
            "{body}: {v}"
        );
    }
    let r = server
        .client
        .post(server.url("/api/v1/search"))
        .bearer_auth(&server.admin)
        .header("content-type", "text/plain")
        .body("right_arm: forward")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 415);
    // Missing q.
    let (s, body) = server.get_json("/api/v1/search", &server.admin).await;
    assert_eq!(
        (s, body["code"].as_str()),
        (400, Some("invalid-query")),
        "{body}"
    );
    server.stop().await;
}
