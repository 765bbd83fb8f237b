//! The `estimate` job through the API: a tiny synthetic take uploaded as a studio would (its
//! calibration, per camera its frames as image-sequence assets or a tar archive, clean plates,
//! keypoints), estimated into a stored motion that is then notated; a job interrupted after its
//! first checkpoint resumes there and stores the same motion, byte for byte, as an uninterrupted
//! one; and takes or parameters that cannot work are refused with a 4xx before anything is queued.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::helpers::{Backend, TestServer};

/// Frames of the test take: three chunks of two.
const FRAMES: usize = 6;

/// Writes a 3-camera, 160×120 take of `FRAMES` frames with keypoints into `dir`.
fn synth(dir: &Path) {
    let out = Command::new(env!("CARGO_BIN_EXE_orchesis"))
        .args([
            "synth",
            "--out",
            dir.to_str().unwrap(),
            "--cameras",
            "3",
            "--size",
            "160x120",
            "--frames",
            &FRAMES.to_string(),
            "--phrase",
            "kick",
            "--keypoints",
            "--seed",
            "5",
        ])
        .output()
        .expect("run orchesis synth");
    assert!(
        out.status.success(),
        "synth failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// PUTs `bytes` as asset `name` of `take`; returns the asset.
async fn put(
    server: &TestServer,
    take: &str,
    name: &str,
    kind: &str,
    camera: Option<&str>,
    bytes: Vec<u8>,
) -> Value {
    let (status, asset) = server.put_asset(take, name, kind, camera, bytes).await;
    assert_eq!(status, 201, "PUT {name}: {asset}");
    asset
}

/// A take at `fps` in a new session; returns its id.
async fn new_take(server: &TestServer, fps: Option<f64>) -> String {
    let (s, session) = server
        .post_json("/api/v1/sessions", &json!({"title": "s"}), &server.admin)
        .await;
    assert_eq!(s, 201, "{session}");
    let mut body = json!({"session_id": session["id"], "name": "take"});
    if let Some(fps) = fps {
        body["fps"] = json!(fps);
    }
    let (s, take) = server
        .post_json("/api/v1/takes", &body, &server.admin)
        .await;
    assert_eq!(s, 201, "{take}");
    take["id"].as_str().unwrap().to_owned()
}

/// The take's cameras by name, once there are `n`.
async fn cameras(server: &TestServer, take: &str, n: usize) -> Vec<(String, String)> {
    for _ in 0..400 {
        let (_, page) = server
            .get_json(&format!("/api/v1/cameras?take={take}"), &server.admin)
            .await;
        let items = page["items"].as_array().unwrap();
        if items.len() == n {
            let mut out: Vec<(String, String)> = items
                .iter()
                .map(|c| {
                    (
                        c["name"].as_str().unwrap().to_owned(),
                        c["id"].as_str().unwrap().to_owned(),
                    )
                })
                .collect();
            out.sort();
            return out;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("the take never had {n} cameras");
}

/// The file names in `dir`, sorted: one per frame of the synthetic take.
fn frame_files(dir: &std::path::Path) -> Vec<String> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    files.sort();
    assert_eq!(files.len(), FRAMES);
    files
}

/// Uploads the synthetic take in `dir` onto a new take: the calibration (whose import makes the
/// cameras), cam_01 and cam_02 as one image-sequence asset per frame, cam_03 as a tar archive,
/// every clean plate (without a camera, named as synth names it) and keypoint file.
async fn upload_take(server: &TestServer, dir: &Path) -> String {
    let take = new_take(server, Some(30.0)).await;
    let cal = std::fs::read(dir.join("calibration.toml")).unwrap();
    put(server, &take, "calibration.toml", "calibration", None, cal).await;
    let cams = cameras(server, &take, 3).await;
    for (name, id) in &cams {
        if name == "cam_03" {
            let tar = dir.join("cam_03.tar");
            let status = Command::new("tar")
                .args(["-C", dir.to_str().unwrap(), "-cf"])
                .arg(&tar)
                .arg("cam_03")
                .status()
                .expect("run tar");
            assert!(status.success());
            let bytes = std::fs::read(&tar).unwrap();
            put(
                server,
                &take,
                "cam_03.tar",
                "image-sequence",
                Some(id),
                bytes,
            )
            .await;
        } else {
            for f in frame_files(&dir.join(name)) {
                let bytes = std::fs::read(dir.join(name).join(&f)).unwrap();
                let asset = format!("{name}.{f}");
                put(server, &take, &asset, "image-sequence", Some(id), bytes).await;
            }
        }
        let plate = format!("{name}_background.png");
        let bytes = std::fs::read(dir.join(&plate)).unwrap();
        put(server, &take, &plate, "other", None, bytes).await;
        let kp_dir = dir.join(format!("{name}_keypoints"));
        for f in frame_files(&kp_dir) {
            let bytes = std::fs::read(kp_dir.join(&f)).unwrap();
            let asset = format!("{name}_keypoints.{f}");
            put(server, &take, &asset, "keypoints", Some(id), bytes).await;
        }
    }
    take
}

/// Polls the job until it has ended (succeeded, failed, dead, cancelled), up to `secs`.
async fn ended(server: &TestServer, id: &str, secs: u64) -> Value {
    let deadline = Instant::now() + Duration::from_secs(secs);
    loop {
        let (_, job) = server
            .get_json(&format!("/api/v1/jobs/{id}"), &server.admin)
            .await;
        if !["queued", "running"].contains(&job["state"].as_str().unwrap()) {
            return job;
        }
        assert!(Instant::now() < deadline, "job {id} did not end: {job}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn start(server: &TestServer, take: &str, body: &Value) -> Value {
    let (s, job) = server
        .post_json(
            &format!("/api/v1/takes/{take}/estimate"),
            body,
            &server.admin,
        )
        .await;
    assert_eq!(s, 201, "{job}");
    assert_eq!(job["kind"], "estimate");
    assert_eq!(job["take_id"], take);
    job
}

async fn result(server: &TestServer, job: &Value) -> Value {
    let (s, r) = server
        .get_json(
            &format!("/api/v1/jobs/{}/result", job["id"].as_str().unwrap()),
            &server.admin,
        )
        .await;
    assert_eq!(s, 200, "{r}");
    r
}

async fn motion_json(server: &TestServer, motion: &str) -> Vec<u8> {
    let r = server
        .client
        .get(server.url(&format!("/api/v1/motions/{motion}.json")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    r.bytes().await.unwrap().to_vec()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estimate_job_stores_a_motion_with_confidence_and_notates_it() {
    end_to_end(TestServer::start().await, "local blobs").await;
}

/// The same on S3 blobs, which the job copies into its temporary directory rather than links
/// (skipped unless the local S3 test server is configured, as `s3.rs` is).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estimate_job_stores_a_motion_with_confidence_and_notates_it_on_s3() {
    let Ok(base) = std::env::var(blob::s3::TEST_S3_URL_VAR) else {
        eprintln!(
            "{} not set: S3 estimate test skipped",
            blob::s3::TEST_S3_URL_VAR
        );
        return;
    };
    let base: blob::S3Location = base.parse().expect("an s3:// URL");
    let location = base
        .child(&format!("estimate-{}", uuid::Uuid::new_v4().simple()))
        .unwrap();
    let url = location.to_string();
    let server = TestServer::start_with(Backend::Sqlite, &["--blob-url", &url])
        .await
        .expect("server starts");
    end_to_end(server, "S3 blobs").await;
}

async fn end_to_end(server: TestServer, label: &str) {
    let started = Instant::now();
    let tmp = tempfile::tempdir().unwrap();
    synth(tmp.path());
    let take = upload_take(&server, tmp.path()).await;

    let job = start(&server, &take, &json!({"seed": 3, "chunk_frames": 2})).await;
    // Every default is written into the job, so equal requests share a result key.
    assert_eq!(
        job["params"],
        json!({"seed": 3, "no_adapt": false, "chunk_frames": 2, "smoothing_frames": 1.2})
    );
    assert_eq!(job["inputs"].as_array().unwrap().len(), 3, "{job}");
    let id = job["id"].as_str().unwrap();
    let done = ended(&server, id, 300).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    // Progress counted frames, and reached the total.
    assert_eq!(done["progress"]["total"], FRAMES, "{done}");
    assert_eq!(done["progress"]["done"], FRAMES, "{done}");

    let r = result(&server, &job).await;
    assert_eq!(r["frames"], FRAMES, "{r}");
    assert_eq!(r["resumed_from_frame"], 0, "{r}");
    assert_eq!(r["cameras"], json!(["cam_01", "cam_02", "cam_03"]));
    // Chunks of two frames: a checkpoint after frames 2 and 4, none after the last.
    assert_eq!(r["checkpoints"], 2, "{r}");
    assert!(r["evaluations"].as_u64().unwrap() > 100, "{r}");
    let mean = r["mean_confidence"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&mean), "{r}");
    let motion = r["motion_id"].as_str().unwrap();

    let (s, record) = server
        .get_json(&format!("/api/v1/motions/{motion}"), &server.admin)
        .await;
    assert_eq!(s, 200, "{record}");
    assert_eq!(record["take_id"], take);
    assert_eq!(record["format"], "estimate");
    assert_eq!(record["data_kind"], "channels");
    assert_eq!(record["frame_count"], FRAMES);
    assert_eq!(record["source_key"], job["result_key"]);
    // The stored motion JSON carries a confidence per frame and joint.
    let doc: Value = serde_json::from_slice(&motion_json(&server, motion).await).unwrap();
    let frames = doc["frames"].as_array().unwrap();
    assert_eq!(frames.len(), FRAMES);
    let joints = doc["skeleton"]["joints"].as_array().unwrap().len();
    for f in frames {
        let c = f["confidence"].as_array().unwrap();
        assert_eq!(c.len(), joints);
        assert!(c.iter().all(|v| (0.0..=1.0).contains(&v.as_f64().unwrap())));
    }

    // Its notate job was enqueued, and writes the score down.
    let (_, jobs) = server
        .get_json(
            &format!("/api/v1/jobs?kind=notate&take={take}"),
            &server.admin,
        )
        .await;
    let notate = jobs
        .as_array()
        .unwrap()
        .iter()
        .find(|j| j["params"]["motion"] == motion)
        .unwrap_or_else(|| panic!("no notate job for the motion: {jobs}"))
        .clone();
    let notated = ended(&server, notate["id"].as_str().unwrap(), 60).await;
    assert_eq!(notated["state"], "succeeded", "{notated}");
    eprintln!(
        "estimate job end to end, {label}: {:.1} s ({} evaluations)",
        started.elapsed().as_secs_f64(),
        r["evaluations"]
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estimate_job_resumes_from_its_last_checkpoint_with_the_same_motion() {
    let started = Instant::now();
    // `interrupt_after_chunks` is a test hook, accepted only with `--test-hooks`.
    let server = TestServer::start_with(Backend::Sqlite, &["--test-hooks"])
        .await
        .expect("server starts");
    let tmp = tempfile::tempdir().unwrap();
    synth(tmp.path());
    let take = upload_take(&server, tmp.path()).await;
    // The test's own view of the server's database, to see the checkpoint itself.
    let db = format!(
        "sqlite://{}",
        server.data_path().join("orchesis.db").display()
    );
    let store = store::Store::connect(&db).await.unwrap();

    // Its first attempt stops after the first checkpoint (frames 0–1), as a crash would there.
    let interrupted = start(
        &server,
        &take,
        &json!({"seed": 3, "chunk_frames": 2, "interrupt_after_chunks": 1, "body_height_m": 1.72, "girth": 1.1}),
    )
    .await;
    // The same estimate in one go, in chunks of another size.
    let through = start(
        &server,
        &take,
        &json!({"seed": 3, "chunk_frames": 4, "body_height_m": 1.72, "girth": 1.1}),
    )
    .await;
    let id = interrupted["id"].as_str().unwrap();
    let key = interrupted["result_key"].as_str().unwrap();
    let deadline = Instant::now() + Duration::from_secs(300);
    let checkpoint = loop {
        let (_, job) = server
            .get_json(&format!("/api/v1/jobs/{id}"), &server.admin)
            .await;
        let error = job["last_error"].as_str().unwrap_or("");
        if !error.is_empty() {
            assert!(error.contains("interrupted after checkpoint 1"), "{job}");
            assert_ne!(job["state"], "failed", "{job}");
            break store.checkpoint(key).await.unwrap();
        }
        assert_ne!(job["state"], "succeeded", "never interrupted: {job}");
        assert!(Instant::now() < deadline, "not interrupted in time: {job}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let checkpoint = checkpoint.expect("the interrupted attempt left a checkpoint");
    assert_eq!(checkpoint.done, 2);
    assert_eq!(checkpoint.data["chunks"].as_array().unwrap().len(), 1);

    // The retry continues at frame 2, and the checkpoint is gone once the motion is stored.
    let done = ended(&server, id, 300).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 2, "{done}");
    let r = result(&server, &interrupted).await;
    assert_eq!(r["resumed_from_frame"], 2, "{r}");
    assert_eq!(r["checkpoints"], 2, "{r}");
    // The build and height given are the ones used, after the resumption too.
    assert_eq!(r["body_height_m"], 1.72, "{r}");
    assert_eq!(r["body_height_estimated"], false, "{r}");
    assert_eq!(r["girth"], 1.1, "{r}");
    assert!(store.checkpoint(key).await.unwrap().is_none());

    let whole = ended(&server, through["id"].as_str().unwrap(), 300).await;
    assert_eq!(whole["state"], "succeeded", "{whole}");
    let w = result(&server, &through).await;
    assert_eq!(w["resumed_from_frame"], 0, "{w}");
    assert_ne!(r["motion_id"], w["motion_id"], "two keys, two motions");
    // Interrupted and resumed, or in one go: the same motion, byte for byte.
    assert_eq!(r["motion_sha256"], w["motion_sha256"]);
    assert_eq!(r["evaluations"], w["evaluations"]);
    let a = motion_json(&server, r["motion_id"].as_str().unwrap()).await;
    let b = motion_json(&server, w["motion_id"].as_str().unwrap()).await;
    assert!(
        a == b,
        "the resumed motion differs from the uninterrupted one"
    );
    eprintln!(
        "estimate job resume: {:.1} s",
        started.elapsed().as_secs_f64()
    );
    store.close().await;
    server.stop().await;
}

/// A camera record of `take` (a plain pinhole at the origin, looking along +z).
fn camera(take: &str, name: &str) -> Value {
    json!({
        "take_id": take, "name": name, "width": 160, "height": 120,
        "intrinsics": [100.0, 0.0, 80.0, 0.0, 100.0, 60.0, 0.0, 0.0, 1.0],
        "distortion_model": "none",
        "world_from_camera": {
            "rotation": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "translation": [0.0, 0.0, 0.0]
        }
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estimate_job_refuses_takes_and_parameters_that_cannot_work() {
    let server = TestServer::start().await;
    let post = |path: String, body: Value, token: String| {
        let server = &server;
        async move { server.post_json(&path, &body, &token).await }
    };
    let admin = server.admin.clone();
    let code = |r: &(u16, Value)| (r.0, r.1["code"].as_str().unwrap_or("").to_owned());

    // An unknown take, and a malformed id.
    let r = post(
        format!("/api/v1/takes/{}/estimate", uuid::Uuid::now_v7()),
        json!({}),
        admin.clone(),
    )
    .await;
    assert_eq!(code(&r), (404, "not-found".into()), "{}", r.1);
    let r = post(
        "/api/v1/takes/nope/estimate".into(),
        json!({}),
        admin.clone(),
    )
    .await;
    assert_eq!(r.0, 400, "{}", r.1);

    // A take without a frame rate, then one without cameras.
    let no_fps = new_take(&server, None).await;
    let r = post(
        format!("/api/v1/takes/{no_fps}/estimate"),
        json!({}),
        admin.clone(),
    )
    .await;
    assert_eq!(code(&r), (409, "take-without-fps".into()), "{}", r.1);
    let take = new_take(&server, Some(30.0)).await;
    let path = format!("/api/v1/takes/{take}/estimate");
    let r = post(path.clone(), json!({}), admin.clone()).await;
    assert_eq!(code(&r), (409, "not-enough-cameras".into()), "{}", r.1);

    // Two cameras without media: the first one named.
    let mut ids = Vec::new();
    for name in ["cam_a", "cam_b"] {
        let (s, c) = server
            .post_json("/api/v1/cameras", &camera(&take, name), &admin)
            .await;
        assert_eq!(s, 201, "{c}");
        ids.push(c["id"].as_str().unwrap().to_owned());
    }
    let r = post(path.clone(), json!({}), admin.clone()).await;
    assert_eq!(code(&r), (409, "camera-without-media".into()), "{}", r.1);
    assert!(r.1["detail"].as_str().unwrap().contains("cam_a"), "{}", r.1);

    // Bad parameters, each named by pointer (checked before the take).
    for (body, status, code_, pointer) in [
        (json!({"seed": -1}), 422, "invalid-field", "/seed"),
        (json!({"seed": "x"}), 422, "invalid-field", "/seed"),
        (json!({"frames": 0}), 422, "invalid-field", "/frames"),
        (
            json!({"chunk_frames": 0}),
            422,
            "invalid-field",
            "/chunk_frames",
        ),
        (
            json!({"smoothing_frames": 11}),
            422,
            "invalid-field",
            "/smoothing_frames",
        ),
        (
            json!({"smoothing_frames": -0.5}),
            422,
            "invalid-field",
            "/smoothing_frames",
        ),
        (
            json!({"body_height_m": 3.1}),
            422,
            "invalid-field",
            "/body_height_m",
        ),
        (json!({"girth": 0.2}), 422, "invalid-field", "/girth"),
        (json!({"views": ["cam_a"]}), 422, "invalid-field", "/views"),
        (
            json!({"views": ["cam_a", "cam_a"]}),
            422,
            "invalid-field",
            "/views/1",
        ),
        (
            json!({"views": ["cam_a", "cam_z"]}),
            422,
            "invalid-field",
            "/views/1",
        ),
        (json!({"bogus": true}), 422, "unknown-field", "/bogus"),
        // The resumption test's hook, on a server not started with `--test-hooks`.
        (
            json!({"interrupt_after_chunks": 1}),
            422,
            "unknown-field",
            "/interrupt_after_chunks",
        ),
        (json!([1, 2]), 422, "invalid-field", ""),
    ] {
        let r = post(path.clone(), body.clone(), admin.clone()).await;
        assert_eq!(code(&r), (status, code_.into()), "{body}: {}", r.1);
        if !pointer.is_empty() {
            assert_eq!(r.1["errors"][0]["path"], pointer, "{body}: {}", r.1);
        }
    }
    let raw = |body: &'static str, content_type: Option<&'static str>| {
        let mut req = server
            .client
            .post(server.url(&path))
            .bearer_auth(&admin)
            .body(body);
        if let Some(ct) = content_type {
            req = req.header("content-type", ct);
        }
        async move { crate::helpers::status_json(req.send().await.unwrap()).await }
    };
    let r = raw("{\"seed\": ", Some("application/json")).await;
    assert_eq!(code(&r), (400, "malformed-json".into()), "{}", r.1);
    let r = raw("seed=1", Some("text/plain")).await;
    assert_eq!(code(&r), (415, "unsupported-media-type".into()), "{}", r.1);
    let r = raw("seed=1", None).await;
    assert_eq!(code(&r), (415, "unsupported-media-type".into()), "{}", r.1);
    // No body at all is the defaults (and meets the missing media).
    let r = raw("", None).await;
    assert_eq!(code(&r), (409, "camera-without-media".into()), "{}", r.1);

    // Scope: reading is not enough.
    let read = server.token(&["read"]).await;
    let r = post(path.clone(), json!({}), read).await;
    assert_eq!(code(&r), (403, "insufficient-scope".into()), "{}", r.1);
    let r = post(path.clone(), json!({}), "orc_nothing".into()).await;
    assert_eq!(r.0, 401, "{}", r.1);

    // Two sources of frames for one camera.
    for n in ["a.mp4", "b.mp4"] {
        put(
            &server,
            &take,
            &format!("cam_a_{n}"),
            "video",
            Some(&ids[0]),
            b"not a video".to_vec(),
        )
        .await;
    }
    let r = post(path.clone(), json!({}), admin.clone()).await;
    assert_eq!(code(&r), (409, "unusable-media".into()), "{}", r.1);

    // The generic job endpoint plans an estimate the same way.
    let r = post(
        "/api/v1/jobs".into(),
        json!({"kind": "estimate", "params": {}}),
        admin.clone(),
    )
    .await;
    assert_eq!(code(&r), (422, "invalid-field".into()), "{}", r.1);
    assert_eq!(r.1["errors"][0]["path"], "/take");
    let r = post(
        "/api/v1/jobs".into(),
        json!({"kind": "estimate", "take": take, "params": {"frames": -2}}),
        admin.clone(),
    )
    .await;
    assert_eq!(r.1["errors"][0]["path"], "/params/frames", "{}", r.1);

    // Media that the records allow but whose bytes do not decode: the job fails at once, for
    // good, with the camera and file named, before any compute.
    let take2 = new_take(&server, Some(30.0)).await;
    for name in ["cam_a", "cam_b"] {
        let (_, c) = server
            .post_json("/api/v1/cameras", &camera(&take2, name), &admin)
            .await;
        put(
            &server,
            &take2,
            &format!("{name}.mp4"),
            "video",
            Some(c["id"].as_str().unwrap()),
            b"not a video at all".to_vec(),
        )
        .await;
    }
    let r = post(
        "/api/v1/jobs".into(),
        json!({"kind": "estimate", "take": take2}),
        admin.clone(),
    )
    .await;
    assert_eq!(r.0, 201, "{}", r.1);
    let failed = ended(&server, r.1["id"].as_str().unwrap(), 60).await;
    assert_eq!(failed["state"], "failed", "{failed}");
    let error = failed["last_error"].as_str().unwrap();
    assert!(
        error.contains("camera `cam_a`") && error.contains("cam_a.mp4"),
        "{failed}"
    );
    assert!(
        !error.contains("orchesis-estimate-"),
        "a temporary path: {error}"
    );
    eprintln!("an undecodable take's job fails with: {error}");

    // The OpenAPI document describes the endpoint, its answers and its parameters.
    let (_, doc) = server.get_json("/api/openapi.json", "").await;
    let op = &doc["paths"]["/api/v1/takes/{id}/estimate"]["post"];
    for status in ["201", "400", "404", "409", "415", "422"] {
        assert!(op["responses"].get(status).is_some(), "no {status}: {op}");
    }
    let conflicts = op["responses"]["409"]["description"].as_str().unwrap();
    for code in [
        "take-without-fps",
        "not-enough-cameras",
        "camera-without-media",
        "unusable-media",
    ] {
        assert!(conflicts.contains(code), "409 does not name {code}");
    }
    let props = &doc["components"]["schemas"]["EstimateParams"]["properties"];
    for p in [
        "seed",
        "views",
        "no_adapt",
        "frames",
        "chunk_frames",
        "smoothing_frames",
        "body_height_m",
        "girth",
    ] {
        assert!(props.get(p).is_some(), "EstimateParams lacks {p}: {props}");
    }
    server.stop().await;
}
