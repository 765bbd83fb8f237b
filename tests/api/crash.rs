//! Crash safety: the real `orchesis serve` binary as a child process, SIGKILLed 20 times
//! while 20 tus uploads of 20 MiB are in flight, restarted on the same data directory each
//! time. Owns the kill schedule and the resume client; it does not test tus rules one by one
//! (that is `tus.rs`).
//!
//! What it asserts: after every restart each upload's `HEAD` offset is at least the highest
//! offset the server ever acknowledged with a 204 (no acknowledged byte is lost); every
//! upload eventually completes; every asset's stored `sha256` and its downloaded content
//! match the source. A SIGKILL keeps the page cache, so this tests the server's own ordering
//! (write, fsync, answer; publish, record), not the disk's behaviour on power loss.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use axum::body::Bytes;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde_json::{Value, json};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

use crate::helpers::{random_bytes, sha256_hex, tus_metadata};

const UPLOADS: usize = 20;
const UPLOAD_BYTES: usize = 20 << 20;
const KILLS: usize = 20;

/// One upload as the client sees it.
struct Tracked {
    location: String,
    data: Bytes,
    sha256: String,
    /// Highest `Upload-Offset` of a 204 answer, over all server lifetimes.
    acked: AtomicU64,
    done: AtomicBool,
    asset: std::sync::Mutex<Option<String>>,
}

/// A running `orchesis serve` child.
struct Server {
    child: Child,
    base: String,
    // Kept open so the child never writes to a closed pipe.
    _stdout: BufReader<tokio::process::ChildStdout>,
}

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_orchesis")
}

async fn start(data_dir: &Path, log: &Path) -> Server {
    let log_file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .expect("server log file");
    let mut child = Command::new(bin())
        .args(["serve", "--listen", "127.0.0.1:0", "--min-free-bytes", "0"])
        .arg("--data-dir")
        .arg(data_dir)
        .env("ORCHESIS_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(log_file)
        .kill_on_drop(true)
        .spawn()
        .expect("orchesis serve starts");
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout piped"));
    let mut line = String::new();
    let base = tokio::time::timeout(Duration::from_secs(30), async {
        loop {
            line.clear();
            let n = stdout.read_line(&mut line).await.expect("read stdout");
            assert!(
                n > 0,
                "server exited before listening; see {}",
                log.display()
            );
            if let Some(url) = line.trim().strip_prefix("orchesis listening on ") {
                return url.to_owned();
            }
        }
    })
    .await
    .expect("server listens within 30 s");
    Server {
        child,
        base,
        _stdout: stdout,
    }
}

impl Server {
    async fn kill(&mut self) {
        // `Child::start_kill` sends SIGKILL on unix.
        self.child.start_kill().expect("SIGKILL");
        let status = self.child.wait().await.expect("wait for child");
        assert!(!status.success(), "the server was killed, not stopped");
    }
}

fn client() -> reqwest::Client {
    // A killed server resets its connections at once; the timeout guards against a hung one.
    reqwest::Client::builder()
        .connect_timeout(Duration::from_secs(5))
        .timeout(Duration::from_secs(60))
        .build()
        .expect("client")
}

fn header_u64(r: &reqwest::Response, name: &str) -> Option<u64> {
    r.headers()
        .get(name)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse().ok())
}

fn header_string(r: &reqwest::Response, name: &str) -> Option<String> {
    r.headers()
        .get(name)
        .and_then(|v| v.to_str().ok())
        .map(str::to_owned)
}

/// How one server lifetime ended for one upload's driver.
enum Stop {
    /// The upload completed.
    Done,
    /// The connection failed (the server was killed).
    Interrupted,
}

/// Per lifetime, for the report: uploads whose `HEAD` after restart was beyond the last
/// acknowledged offset (bytes of a body cut off by the kill were kept).
#[derive(Default)]
struct Counters {
    sent: AtomicU64,
    kept_unacked: AtomicU64,
}

/// Resumes one upload from `HEAD` and sends chunks of 1–4 MiB until it completes or the
/// server goes away. Any answer the protocol does not allow is an error.
async fn drive(
    client: reqwest::Client,
    base: String,
    token: String,
    up: Arc<Tracked>,
    counters: Arc<Counters>,
    mut rng: StdRng,
) -> Result<Stop, String> {
    let url = format!("{base}{}", up.location);
    let len = up.data.len() as u64;
    let Ok(r) = client
        .head(&url)
        .bearer_auth(&token)
        .header("Tus-Resumable", "1.0.0")
        .send()
        .await
    else {
        return Ok(Stop::Interrupted);
    };
    if r.status() != 200 {
        return Err(format!("HEAD {url} answered {}", r.status()));
    }
    let Some(mut offset) = header_u64(&r, "upload-offset") else {
        return Err(format!("HEAD {url} has no Upload-Offset"));
    };
    let acked = up.acked.load(Ordering::SeqCst);
    if offset < acked {
        return Err(format!(
            "acknowledged bytes lost: {url} was acknowledged up to {acked}, HEAD says {offset}"
        ));
    }
    if offset > len {
        return Err(format!("HEAD {url} offset {offset} > length {len}"));
    }
    if offset > acked {
        counters.kept_unacked.fetch_add(1, Ordering::SeqCst);
    }
    if let Some(asset) = header_string(&r, "orchesis-asset-id") {
        if offset != len {
            return Err(format!("{url} has an asset but offset {offset} of {len}"));
        }
        *up.asset.lock().expect("lock") = Some(asset);
        up.done.store(true, Ordering::SeqCst);
        return Ok(Stop::Done);
    }
    loop {
        // At offset == len (the kill came between the last write and the asset), an empty
        // PATCH asks the server to finish the upload.
        let n = rng
            .gen_range(1usize << 20..=4 << 20)
            .min((len - offset) as usize);
        let start = offset as usize;
        let body = up.data.slice(start..start + n);
        // Stream the chunk in 256 KiB pieces so `sent` tracks what left the client and a
        // kill can land in the middle of a body.
        let pieces: Vec<Bytes> = (0..n)
            .step_by(256 << 10)
            .map(|i| body.slice(i..(i + (256 << 10)).min(n)))
            .collect();
        let c = counters.clone();
        let stream = futures_util::stream::iter(pieces.into_iter().map(move |p| {
            c.sent.fetch_add(p.len() as u64, Ordering::SeqCst);
            Ok::<_, std::io::Error>(p)
        }));
        let Ok(r) = client
            .patch(&url)
            .bearer_auth(&token)
            .header("Tus-Resumable", "1.0.0")
            .header("Content-Type", "application/offset+octet-stream")
            .header("Upload-Offset", offset.to_string())
            .header("Content-Length", n.to_string())
            .body(reqwest::Body::wrap_stream(stream))
            .send()
            .await
        else {
            return Ok(Stop::Interrupted);
        };
        if r.status() != 204 {
            let status = r.status();
            let text = r.text().await.unwrap_or_default();
            return Err(format!(
                "PATCH {url} at {offset} (+{n}) answered {status}: {text}"
            ));
        }
        let Some(new_offset) = header_u64(&r, "upload-offset") else {
            return Err(format!("PATCH {url} answer has no Upload-Offset"));
        };
        if new_offset != offset + n as u64 {
            return Err(format!(
                "PATCH {url} at {offset} (+{n}) acknowledged {new_offset}"
            ));
        }
        up.acked.fetch_max(new_offset, Ordering::SeqCst);
        offset = new_offset;
        if let Some(asset) = header_string(&r, "orchesis-asset-id") {
            *up.asset.lock().expect("lock") = Some(asset);
            up.done.store(true, Ordering::SeqCst);
            return Ok(Stop::Done);
        }
        if offset == len {
            return Err(format!("{url} reached its length without an asset id"));
        }
    }
}

async fn create_token(data_dir: &Path) -> String {
    // The store flags belong to `admin`, before its subcommand.
    let out = Command::new(bin())
        .arg("admin")
        .arg("--data-dir")
        .arg(data_dir)
        .args(["token", "create", "--scope", "admin", "--name", "crash"])
        .env("ORCHESIS_LOG", "warn")
        .output()
        .await
        .expect("admin token create runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("utf-8")
        .trim()
        .to_owned()
}

async fn post(client: &reqwest::Client, url: String, token: &str, body: Value) -> Value {
    let r = client
        .post(url)
        .bearer_auth(token)
        .json(&body)
        .send()
        .await
        .expect("request");
    assert_eq!(r.status(), 201);
    r.json().await.expect("json")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn crash_sigkill_20_times_loses_no_acknowledged_byte() {
    let seed: u64 = std::env::var("ORCHESIS_CRASH_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_261_214);
    let started = Instant::now();
    let mut rng = StdRng::seed_from_u64(seed);
    let dir = tempfile::tempdir().expect("temp dir");
    let data_dir: PathBuf = dir.path().join("data");
    let log = dir.path().join("server.log");
    println!("crash test: seed {seed}, server log {}", log.display());

    let token = create_token(&data_dir).await;
    let mut server = start(&data_dir, &log).await;
    let http = client();
    let session = post(
        &http,
        format!("{}/api/v1/sessions", server.base),
        &token,
        json!({"title": "crash"}),
    )
    .await;
    let take = post(
        &http,
        format!("{}/api/v1/takes", server.base),
        &token,
        json!({"session_id": session["id"], "name": "crash"}),
    )
    .await;
    let take_id = take["id"].as_str().expect("take id").to_owned();

    let mut uploads = Vec::new();
    for i in 0..UPLOADS {
        let data = Bytes::from(random_bytes(UPLOAD_BYTES, seed ^ (i as u64 + 1)));
        let sha256 = sha256_hex(&data);
        let name = format!("file-{i:02}.bin");
        let r = http
            .post(format!("{}/api/v1/uploads", server.base))
            .bearer_auth(&token)
            .header("Tus-Resumable", "1.0.0")
            .header("Upload-Length", UPLOAD_BYTES.to_string())
            .header(
                "Upload-Metadata",
                tus_metadata(&[
                    ("take", &take_id),
                    ("filename", &name),
                    ("kind", "video"),
                    ("sha256", &sha256),
                ]),
            )
            .send()
            .await
            .expect("create upload");
        assert_eq!(r.status(), 201, "{:?}", r.text().await);
        let location = header_string(&r, "location").expect("Location");
        uploads.push(Arc::new(Tracked {
            location,
            data,
            sha256,
            acked: AtomicU64::new(0),
            done: AtomicBool::new(false),
            asset: std::sync::Mutex::new(None),
        }));
    }

    // Kill points: thresholds on the bytes the client has sent, spread over the whole
    // transfer so that every kill lands while uploads are in flight, each followed by a
    // random 0–40 ms of further running. Resent bytes count too, so the transfer may take
    // a little longer than the thresholds suggest; it can never end before the last one.
    let total = (UPLOADS * UPLOAD_BYTES) as f64;
    let mut thresholds: Vec<u64> = (0..KILLS)
        .map(|_| (rng.gen_range(0.03..0.97) * total) as u64)
        .collect();
    thresholds.sort_unstable();

    let counters = Arc::new(Counters::default());
    let mut kills = 0;
    let mut kills_in_flight = 0;
    for lifetime in 0..=KILLS {
        let http = client();
        let mut tasks = Vec::new();
        for (i, up) in uploads.iter().enumerate() {
            if up.done.load(Ordering::SeqCst) {
                continue;
            }
            let worker_rng = StdRng::seed_from_u64(seed ^ ((lifetime as u64) << 32) ^ i as u64);
            tasks.push(tokio::spawn(drive(
                http.clone(),
                server.base.clone(),
                token.clone(),
                up.clone(),
                counters.clone(),
                worker_rng,
            )));
        }
        // Lifetimes 0..KILLS end in a SIGKILL; the last one runs until every upload is done.
        let kill_at = thresholds.get(lifetime).copied();
        if let Some(threshold) = kill_at {
            let deadline = Instant::now() + Duration::from_secs(120);
            while counters.sent.load(Ordering::SeqCst) < threshold
                && !tasks.iter().all(|t| t.is_finished())
            {
                assert!(Instant::now() < deadline, "no progress for 120 s");
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
            tokio::time::sleep(Duration::from_millis(rng.gen_range(0..=40))).await;
            if !tasks.iter().all(|t| t.is_finished()) {
                kills_in_flight += 1;
            }
            server.kill().await;
            kills += 1;
        }
        for t in tasks {
            match t.await.expect("driver task") {
                Ok(Stop::Done | Stop::Interrupted) => {}
                Err(e) => panic!("lifetime {lifetime}: {e}"),
            }
        }
        if kill_at.is_some() {
            server = start(&data_dir, &log).await;
        }
    }
    let incomplete = uploads
        .iter()
        .filter(|u| !u.done.load(Ordering::SeqCst))
        .count();
    assert_eq!(
        incomplete, 0,
        "uploads still incomplete after the last lifetime"
    );

    let http = client();
    let mut intact = 0;
    for (i, up) in uploads.iter().enumerate() {
        let asset = up.asset.lock().expect("lock").clone().expect("asset id");
        let r = http
            .get(format!("{}/api/v1/assets/{asset}", server.base))
            .bearer_auth(&token)
            .send()
            .await
            .expect("get asset");
        assert_eq!(r.status(), 200);
        let meta: Value = r.json().await.expect("asset json");
        let r = http
            .get(format!("{}/api/v1/assets/{asset}/content", server.base))
            .bearer_auth(&token)
            .send()
            .await
            .expect("get content");
        assert_eq!(r.status(), 200);
        let content = r.bytes().await.expect("content");
        let got = sha256_hex(&content);
        let ok = got == up.sha256
            && meta["sha256"] == up.sha256.as_str()
            && meta["size"] == UPLOAD_BYTES as u64;
        if ok {
            intact += 1;
        } else {
            eprintln!(
                "upload {i}: source {} stored {} downloaded {got} ({} bytes)",
                up.sha256,
                meta["sha256"],
                content.len()
            );
        }
    }
    server.kill().await;
    println!(
        "crash test: {kills} SIGKILLs ({kills_in_flight} with uploads in flight), {} resumes \
         found bytes kept past the last acknowledgement, {:.1} MiB sent for {} MiB stored, {:.1} s",
        counters.kept_unacked.load(Ordering::SeqCst),
        counters.sent.load(Ordering::SeqCst) as f64 / (1 << 20) as f64,
        (UPLOADS * UPLOAD_BYTES) >> 20,
        started.elapsed().as_secs_f64()
    );
    println!("intact {intact}/{UPLOADS}");
    assert_eq!(kills, KILLS);
    assert_eq!(intact, UPLOADS, "intact {intact}/{UPLOADS}");
}

/// The narrowest window of all, made deterministic: the server died after `finalize` linked
/// the blob and removed the upload file, but before it recorded the asset. The next `HEAD`
/// must report the upload complete (with its asset), not 404.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn crash_after_publish_before_record_is_recovered() {
    let server = crate::helpers::TestServer::start().await;
    let take = server.take().await;
    let data = random_bytes(1 << 20, 9);
    let sha256 = sha256_hex(&data);
    let r = server
        .client
        .post(server.url("/api/v1/uploads"))
        .bearer_auth(&server.admin)
        .header("Tus-Resumable", "1.0.0")
        .header("Upload-Length", data.len().to_string())
        .header(
            "Upload-Metadata",
            tus_metadata(&[("take", &take), ("filename", "a.bin"), ("sha256", &sha256)]),
        )
        .send()
        .await
        .expect("create");
    assert_eq!(r.status(), 201);
    let location = header_string(&r, "location").expect("Location");
    let id = location.rsplit('/').next().expect("id").to_owned();

    // Recreate on disk what the dead server left: the published blob, no upload file.
    let blobs = blob::BlobStore::open_local(blob::StoreConfig {
        root: server.data_path().join("blobs"),
        min_free_bytes: 0,
        direct_io: true,
    })
    .await
    .expect("blob store");
    let mut w = blobs.writer().await.expect("writer");
    w.write(&data).await.expect("write");
    let digest = blob::Sha256Digest::from_hex(&sha256).expect("digest");
    w.finish(Some(digest), Some(data.len() as u64))
        .await
        .expect("publish");
    std::fs::remove_file(server.data_path().join("blobs/uploads").join(&id))
        .expect("remove the upload file");

    let r = server
        .client
        .head(server.url(&location))
        .bearer_auth(&server.admin)
        .header("Tus-Resumable", "1.0.0")
        .send()
        .await
        .expect("HEAD");
    assert_eq!(
        r.status(),
        200,
        "HEAD of an upload whose blob was published"
    );
    assert_eq!(header_u64(&r, "upload-offset"), Some(data.len() as u64));
    let asset = header_string(&r, "orchesis-asset-id").expect("asset id");
    let (status, meta) = server
        .get_json(&format!("/api/v1/assets/{asset}"), &server.admin)
        .await;
    assert_eq!(status, 200, "{meta}");
    assert_eq!(meta["sha256"], sha256.as_str());
    server.stop().await;
}
