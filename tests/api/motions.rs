//! Mocap assets become motions through the `import` job, and motions stream out as JSON, BVH,
//! TRC and MCAP.

use std::time::Duration;

use serde_json::{Value, json};

use crate::helpers::{Backend, TestServer, sha256_hex};

/// PUTs `bytes` as asset `name` of `take` with `kind`; returns the asset.
async fn put(server: &TestServer, take: &str, name: &str, kind: &str, bytes: Vec<u8>) -> Value {
    let r = server
        .client
        .put(server.url(&format!("/api/v1/takes/{take}/assets/{name}?kind={kind}")))
        .bearer_auth(&server.admin)
        .header("x-checksum-sha256", sha256_hex(&bytes))
        .body(bytes)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    r.json().await.unwrap()
}

/// The import job of `asset`, once it has ended.
async fn import_job(server: &TestServer, asset: &str) -> Value {
    for _ in 0..400 {
        let (s, jobs) = server
            .get_json("/api/v1/jobs?kind=import&limit=1000", &server.admin)
            .await;
        assert_eq!(s, 200, "{jobs}");
        let job = jobs
            .as_array()
            .unwrap()
            .iter()
            .find(|j| j["params"]["asset"] == asset)
            .cloned();
        if let Some(job) = job
            && ["succeeded", "dead", "failed"].contains(&job["state"].as_str().unwrap())
        {
            return job;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("the import of asset {asset} did not end");
}

fn bvh_bytes(frames: usize) -> (motion::Motion, Vec<u8>) {
    let m = formats::synth::humanoid_take(frames, 60.0);
    let mut out = Vec::new();
    formats::bvh::write(&mut out, &m).unwrap();
    (m, out)
}

async fn upload_imports_and_exports(backend: Backend) {
    let Some(server) = TestServer::start_with(backend, &["--workers", "2"]).await else {
        eprintln!(
            "skipped: {} not configured",
            store::testing::POSTGRES_URL_VAR
        );
        return;
    };
    let take = server.take().await;
    let (original, bytes) = bvh_bytes(240);
    let asset = put(&server, &take, "walk.bvh", "mocap", bytes).await;
    let job = import_job(&server, asset["id"].as_str().unwrap()).await;
    assert_eq!(job["state"], "succeeded", "{job}");

    let (s, page) = server
        .get_json(&format!("/api/v1/motions?take={take}"), &server.admin)
        .await;
    assert_eq!(s, 200, "{page}");
    let items = page["items"].as_array().unwrap();
    assert_eq!(items.len(), 1, "{page}");
    let m = &items[0];
    let id = m["id"].as_str().unwrap().to_owned();
    assert_eq!(m["asset_id"], asset["id"]);
    assert_eq!(m["format"], "bvh");
    assert_eq!(m["data_kind"], "channels");
    assert_eq!(m["frame_count"], 240);
    assert_eq!(m["joint_count"], original.skeleton.joints().len());
    assert_eq!(m["fps"], 60.0);
    let (s, one) = server
        .get_json(&format!("/api/v1/motions/{id}"), &server.admin)
        .await;
    assert_eq!((s, &one["id"]), (200, &m["id"]));

    // Motion JSON: the stored blob, which reads back to the same channels.
    let r = server
        .client
        .get(server.url(&format!("/api/v1/motions/{id}.json")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(
        r.headers()["content-type"],
        "application/vnd.orchesis.motion+json"
    );
    let json_bytes = r.bytes().await.unwrap();
    let back = formats::json::read(&json_bytes[..]).unwrap().motion;
    let channels = |m: &motion::Motion| match &m.data {
        motion::MotionData::Channels { values } => values.clone(),
        other => panic!("expected channels, got {other:?}"),
    };
    let (a, b) = (channels(&original), channels(&back));
    assert_eq!(a.len(), b.len());
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9));
    let doc: Value = serde_json::from_slice(&json_bytes).unwrap();
    assert_eq!(doc["frames"].as_array().unwrap().len(), 240);
    assert!(doc["frames"][0]["positions"].is_array());

    // BVH by suffix and by Accept: the same channels again.
    for (path, accept) in [
        (format!("/api/v1/motions/{id}.bvh"), "*/*"),
        (format!("/api/v1/motions/{id}"), "application/x-bvh"),
    ] {
        let r = server
            .client
            .get(server.url(&path))
            .bearer_auth(&server.admin)
            .header("accept", accept)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{path}");
        assert_eq!(r.headers()["content-type"], "application/x-bvh");
        assert!(
            r.headers()["content-disposition"]
                .to_str()
                .unwrap()
                .contains("walk.bvh")
        );
        let text = r.bytes().await.unwrap();
        let bvh = formats::bvh::read(&text[..]).unwrap().motion;
        let c = channels(&bvh);
        assert!(a.iter().zip(&c).all(|(x, y)| (x - y).abs() < 1e-9));
    }

    // TRC: joint positions for every frame.
    let r = server
        .client
        .get(server.url(&format!("/api/v1/motions/{id}.trc")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let trc = formats::trc::read(&r.bytes().await.unwrap()[..])
        .unwrap()
        .motion;
    assert_eq!(trc.frame_count(), 240);
    let p0 = original.world_positions(17).unwrap();
    let q0 = trc.world_positions(17).unwrap();
    let worst = p0
        .iter()
        .zip(&q0)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "TRC positions differ by {worst} m");

    // MCAP: readable, with one transforms and one scene message per frame.
    let r = server
        .client
        .get(server.url(&format!("/api/v1/motions/{id}.mcap")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "application/x-mcap");
    let mcap_bytes = r.bytes().await.unwrap();
    let mut per_topic = std::collections::BTreeMap::<String, usize>::new();
    for msg in mcap::MessageStream::new(&mcap_bytes).unwrap() {
        *per_topic
            .entry(msg.unwrap().channel.topic.clone())
            .or_default() += 1;
    }
    assert_eq!(per_topic["/skeleton/transforms"], 240);
    assert_eq!(per_topic["/skeleton/scene"], 240);

    // The import enqueued the motion's notation; its score is served as JSON and SVG.
    let mut notated = Value::Null;
    for _ in 0..400 {
        let (_, jobs) = server
            .get_json(
                &format!("/api/v1/jobs?kind=notate&take={take}"),
                &server.admin,
            )
            .await;
        notated = jobs[0].clone();
        if ["succeeded", "failed", "dead"].contains(&notated["state"].as_str().unwrap_or("")) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(notated["state"], "succeeded", "{notated}");
    let (s, score) = server
        .get_json(&format!("/api/v1/motions/{id}/score.json"), &server.admin)
        .await;
    assert_eq!(s, 200, "{score}");
    assert_eq!(score["frames"].as_array().unwrap().len(), 240);
    assert!(!score["symbols"].as_array().unwrap().is_empty(), "{score}");
    let r = server
        .client
        .get(server.url(&format!("/api/v1/motions/{id}/score.svg")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "image/svg+xml");
    assert!(r.text().await.unwrap().contains("<svg"));
    let (s, body) = server
        .get_json(&format!("/api/v1/motions/{id}/score.pdf"), &server.admin)
        .await;
    assert_eq!((s, body["code"].as_str()), (404, Some("not-found")));
    // Once notated, the MCAP export carries the score on its own channel.
    let r = server
        .client
        .get(server.url(&format!("/api/v1/motions/{id}.mcap")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let mcap_bytes = r.bytes().await.unwrap();
    let scores: Vec<Value> = mcap::MessageStream::new(&mcap_bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == "/laban/score")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    assert_eq!(scores.len(), 1);
    assert_eq!(scores[0]["symbols"], score["symbols"]);

    // Importing again with the same parameters replaces the motion rather than adding one.
    let (s, again) = server
        .post_json(
            "/api/v1/jobs",
            &json!({"kind": "import", "params": {"asset": asset["id"]}, "inputs": [asset["sha256"]]}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 201, "{again}");
    let again_id = again["id"].as_str().unwrap().to_owned();
    let mut state = Value::Null;
    for _ in 0..400 {
        let (_, j) = server
            .get_json(&format!("/api/v1/jobs/{again_id}"), &server.admin)
            .await;
        state = j["state"].clone();
        if state == "succeeded" || state == "dead" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(state, "succeeded");
    let (_, page) = server
        .get_json(&format!("/api/v1/motions?take={take}"), &server.admin)
        .await;
    let items = page["items"].as_array().unwrap();
    assert_eq!(items.len(), 1, "still one motion: {page}");
    assert_eq!(items[0]["id"], id.as_str());
    server.stop().await;
}

#[tokio::test]
async fn mocap_upload_imports_and_exports_sqlite() {
    upload_imports_and_exports(Backend::Sqlite).await;
}

#[tokio::test]
async fn mocap_upload_imports_and_exports_postgres() {
    upload_imports_and_exports(Backend::Postgres).await;
}

#[tokio::test]
async fn bad_mocap_fails_its_import_and_bad_requests_get_4xx() {
    let server = TestServer::start().await;
    let take = server.take().await;
    // A BVH whose motion has a garbled number: the import fails at once (no retry can
    // fix a file), naming the line; no motion appears.
    let (_, bytes) = bvh_bytes(10);
    let text = String::from_utf8(bytes).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let bad_line = lines.len() - 3;
    let mut garbled: Vec<String> = lines.iter().map(|l| (*l).to_owned()).collect();
    garbled[bad_line] = garbled[bad_line].replacen(' ', " 1.2.3 ", 1);
    let asset = put(
        &server,
        &take,
        "bad.bvh",
        "mocap",
        garbled.join("\n").into_bytes(),
    )
    .await;
    let job = import_job(&server, asset["id"].as_str().unwrap()).await;
    assert_eq!(job["state"], "failed", "{job}");
    assert_eq!(job["attempts"], 1, "a parse error is not retried: {job}");
    let error = job["last_error"].as_str().unwrap();
    assert!(
        error.contains("bad.bvh") && error.contains(&format!("line {}", bad_line + 1)),
        "{error}"
    );
    // Other kinds of asset are not imported.
    put(&server, &take, "notes.txt", "other", b"hello".to_vec()).await;
    let (_, page) = server
        .get_json(&format!("/api/v1/motions?take={take}"), &server.admin)
        .await;
    assert!(page["items"].as_array().unwrap().is_empty(), "{page}");
    let (_, jobs) = server
        .get_json("/api/v1/jobs?kind=import", &server.admin)
        .await;
    assert_eq!(jobs.as_array().unwrap().len(), 1, "{jobs}");
    let (_, of_take) = server
        .get_json(&format!("/api/v1/jobs?take={take}"), &server.admin)
        .await;
    assert_eq!(of_take, jobs, "the import is listed under its take");

    for (path, status, code) in [
        ("/api/v1/motions/not-a-uuid", 400, "invalid-path"),
        (
            "/api/v1/motions/0190a0e0-0000-7000-8000-000000000000.fbx",
            400,
            "unknown-format",
        ),
        (
            "/api/v1/motions/0190a0e0-0000-7000-8000-000000000000.bvh",
            404,
            "not-found",
        ),
        ("/api/v1/motions?take=nope", 400, "invalid-query"),
    ] {
        let r = server
            .client
            .get(server.url(path))
            .bearer_auth(&server.admin)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), status, "{path}");
        assert_eq!(
            r.headers()["content-type"],
            "application/problem+json",
            "{path}"
        );
        let body: Value = r.json().await.unwrap();
        assert_eq!(body["code"], code, "{path}: {body}");
    }
    server.stop().await;
}

const CALIBRATION: &str = "[cam_01]\nname = \"front\"\nsize = [1920.0, 1080.0]\nmatrix = [[1400.0, 0.0, 960.0], [0.0, 1400.0, 540.0], [0.0, 0.0, 1.0]]\ndistortions = [-0.05, 0.01, 0.0, 0.0]\nrotation = [0.0, 0.0, 0.0]\ntranslation = [0.0, 1.0, 5.0]\n\n[cam_02]\nname = \"side\"\nsize = [1280.0, 720.0]\nmatrix = [[900.0, 0.0, 640.0], [0.0, 900.0, 360.0], [0.0, 0.0, 1.0]]\ndistortions = [0.0, 0.0, 0.0, 0.0]\nrotation = [0.0, 1.5707963267948966, 0.0]\ntranslation = [0.0, 0.0, 4.0]\n";

/// A calibration asset becomes the take's cameras; a later calibration updates them in place.
#[tokio::test]
async fn calibration_upload_creates_and_updates_cameras() {
    let server = TestServer::start().await;
    let take = server.take().await;
    let asset = put(
        &server,
        &take,
        "calib.toml",
        "calibration",
        CALIBRATION.into(),
    )
    .await;
    let job = import_job(&server, asset["id"].as_str().unwrap()).await;
    assert_eq!(job["state"], "succeeded", "{job}");
    let (_, page) = server
        .get_json(&format!("/api/v1/cameras?take={take}"), &server.admin)
        .await;
    let cams = page["items"].as_array().unwrap();
    assert_eq!(cams.len(), 2, "{page}");
    let front = cams.iter().find(|c| c["name"] == "front").unwrap();
    assert_eq!(front["width"], 1920);
    assert_eq!(front["intrinsics"][0], 1400.0);
    assert_eq!(front["distortion_model"], "brown_conrady");
    assert_eq!(front["distortion"], json!([-0.05, 0.01, 0.0, 0.0, 0.0]));
    // World→camera t = (0, 1, 5) with no rotation: the camera sits at −t in the world.
    assert_eq!(
        front["world_from_camera"]["translation"],
        json!([-0.0, -1.0, -5.0])
    );
    let side = cams.iter().find(|c| c["name"] == "side").unwrap();
    assert_eq!(side["distortion_model"], "none");

    // A second calibration of the same cameras replaces their values, keeping their ids.
    let moved = CALIBRATION.replace(
        "translation = [0.0, 1.0, 5.0]",
        "translation = [0.0, 1.0, 6.0]",
    );
    let again = put(
        &server,
        &take,
        "calib-2.toml",
        "calibration",
        moved.into_bytes(),
    )
    .await;
    let job = import_job(&server, again["id"].as_str().unwrap()).await;
    assert_eq!(job["state"], "succeeded", "{job}");
    let (_, page) = server
        .get_json(&format!("/api/v1/cameras?take={take}"), &server.admin)
        .await;
    let cams2 = page["items"].as_array().unwrap();
    assert_eq!(cams2.len(), 2);
    let front2 = cams2.iter().find(|c| c["name"] == "front").unwrap();
    assert_eq!(front2["id"], front["id"]);
    assert_eq!(front2["world_from_camera"]["translation"][2], -6.0);
    assert_eq!(front2["version"], 2);

    // A motion of this take exports to MCAP with the take's cameras.
    let (_, bytes) = bvh_bytes(30);
    let mocap = put(&server, &take, "short.bvh", "mocap", bytes).await;
    let job = import_job(&server, mocap["id"].as_str().unwrap()).await;
    assert_eq!(job["state"], "succeeded", "{job}");
    let (_, page) = server
        .get_json(&format!("/api/v1/motions?take={take}"), &server.admin)
        .await;
    let motion_id = page["items"][0]["id"].as_str().unwrap().to_owned();
    let r = server
        .client
        .get(server.url(&format!("/api/v1/motions/{motion_id}.mcap")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let mcap_bytes = r.bytes().await.unwrap();
    let calibrations: Vec<Value> = mcap::MessageStream::new(&mcap_bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic.ends_with("/calibration"))
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    assert_eq!(calibrations.len(), 2);
    let front_cal = calibrations
        .iter()
        .find(|c| c["frame_id"] == "camera/front")
        .unwrap();
    assert_eq!(front_cal["K"][0], 1400.0);
    assert_eq!(front_cal["width"], 1920);

    // A calibration that does not parse fails its import, naming the file.
    let bad = put(
        &server,
        &take,
        "broken.toml",
        "calibration",
        b"[cam_01]\nmatrix = 3\n".to_vec(),
    )
    .await;
    let job = import_job(&server, bad["id"].as_str().unwrap()).await;
    assert_eq!(job["state"], "failed", "{job}");
    assert!(
        job["last_error"].as_str().unwrap().contains("broken.toml"),
        "{job}"
    );
    // A file with no camera in it is not a calibration.
    let empty = put(
        &server,
        &take,
        "empty.toml",
        "calibration",
        b"[cam_01]\n".to_vec(),
    )
    .await;
    let job = import_job(&server, empty["id"].as_str().unwrap()).await;
    assert_eq!(job["state"], "failed", "{job}");
    assert!(
        job["last_error"].as_str().unwrap().contains("no camera"),
        "{job}"
    );
    server.stop().await;
}
