//! `orchesis bench ingest`: upload throughput and read latency of the real, SQLite-backed
//! server over loopback, next to the two ceilings an upload cannot beat on this machine —
//! sequential write+fsync on the data disk and SHA-256 in memory. Owns its runtime, its
//! temporary data directory and the client side; it changes nothing in the server.
//!
//! Cases (figures beyond the common `median_ms`/`min_ms`/`max_ms`/`runs`):
//! - `tus_upload_1gib_8mib_chunks`: one tus upload (create, PATCHes of 8 MiB, the last one
//!   verifies the declared SHA-256 and publishes the blob); timing per whole upload;
//!   `mb_per_s` from the median; `ratio` = `mb_per_s` ÷ min(disk, SHA-256).
//! - `get_take_64_clients`: `GET /api/v1/takes/{id}` from 64 clients with one keep-alive
//!   connection each, for a few seconds; the timing fields are over *individual request*
//!   latencies (`runs` = requests); `requests_per_s`, `p99_ms`.
//! - `disk_write_fsync`: 1 GiB written sequentially in 8 MiB chunks with an fsync after
//!   each, as the server does before it acknowledges a chunk, twice: through the page cache
//!   (`mb_per_s_buffered`) and with `O_DIRECT` in 2 MiB requests as uploads write
//!   (`mb_per_s_direct`, absent where the filesystem refuses it). `mb_per_s` and the timing
//!   fields are the faster of the two: the disk's speed. Also `mb_per_s_fsync_at_end`
//!   (buffered, one fsync for the whole file), for comparison.
//! - `sha256`: hashing 8 MiB in-memory buffers; `mb_per_s`.
//!
//! `--quick` uses 64 MiB instead of 1 GiB, one timed run and a one-second read phase.
//! MB are 10^6 bytes.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use axum::body::Bytes;
use clap::Parser;
use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use super::{Record, Timing};
use crate::config::{Cli, Command};

const SUITE: &str = "ingest";
const CHUNK_BYTES: usize = 8 << 20;
const READ_CLIENTS: usize = 64;
/// Request size of the direct disk measurement: the upload path's direct dispatch size.
const DIRECT_REQUEST_BYTES: usize = 2 << 20;

/// Sizes and run counts for one invocation.
struct Plan {
    upload_bytes: usize,
    runs: usize,
    read_secs: f64,
}

pub fn run(quick: bool) -> anyhow::Result<Vec<Record>> {
    let plan = if quick {
        Plan {
            upload_bytes: 64 << 20,
            runs: 1,
            read_secs: 1.0,
        }
    } else {
        Plan {
            upload_bytes: 1 << 30,
            runs: 3,
            read_secs: 5.0,
        }
    };
    let parent = bench_parent()?;
    let dir = tempfile::Builder::new()
        .prefix("orchesis-bench-ingest-")
        .tempdir_in(&parent)
        .with_context(|| format!("creating a temp dir in {}", parent.display()))?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;

    let sha = sha256_case(&plan);
    let disk = disk_case(&plan, dir.path())?;
    let (upload, reads) = runtime.block_on(server_cases(&plan, dir.path()))?;

    let ceiling = f64_field(&disk, "mb_per_s").min(f64_field(&sha, "mb_per_s"));
    let ratio = f64_field(&upload, "mb_per_s") / ceiling;
    let upload = upload.with("ratio", round3(ratio));
    Ok(vec![upload, reads, disk, sha])
}

/// Where the temp data dir goes: `ORCHESIS_BENCH_DIR`, else `./target` (the data disk of a
/// checkout, not a tmpfs `/tmp`), else the current directory.
fn bench_parent() -> anyhow::Result<PathBuf> {
    if let Some(dir) = std::env::var_os("ORCHESIS_BENCH_DIR") {
        return Ok(PathBuf::from(dir));
    }
    let target = PathBuf::from("target");
    if target.is_dir() {
        return Ok(target);
    }
    std::env::current_dir().context("current directory")
}

fn f64_field(r: &Record, key: &str) -> f64 {
    r.extra.get(key).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn mb_per_s(bytes: usize, ms: f64) -> f64 {
    round3(bytes as f64 / 1e6 / (ms / 1e3))
}

/// Fast deterministic filler (splitmix64): incompressible enough for disks and hashes, and
/// quick to make in gigabytes.
fn pseudo_random(len: usize, seed: u64) -> Vec<u8> {
    let mut state = seed;
    let mut out = Vec::with_capacity(len + 8);
    while out.len() < len {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        out.extend_from_slice(&(z ^ (z >> 31)).to_le_bytes());
    }
    out.truncate(len);
    out
}

fn sha256_case(plan: &Plan) -> Record {
    let buf = pseudo_random(CHUNK_BYTES, 1);
    let buffers = plan.upload_bytes / CHUNK_BYTES;
    let timing = super::time_runs(plan.runs.max(3), || {
        let mut h = Sha256::new();
        for _ in 0..buffers {
            h.update(&buf);
        }
        h.finalize()
    });
    Record::new(SUITE, "sha256", timing)
        .with("bytes", plan.upload_bytes)
        .with("mb_per_s", mb_per_s(plan.upload_bytes, timing.median_ms))
}

fn disk_case(plan: &Plan, dir: &Path) -> anyhow::Result<Record> {
    let chunk = pseudo_random(CHUNK_BYTES, 2);
    let path = dir.join("disk-write-fsync.bin");
    let chunks = plan.upload_bytes / CHUNK_BYTES;
    let write = |fsync_each: bool| -> anyhow::Result<f64> {
        let start = Instant::now();
        let mut f =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        for _ in 0..chunks {
            f.write_all(&chunk).context("writing")?;
            if fsync_each {
                f.sync_all().context("fsync")?;
            }
        }
        f.sync_all().context("fsync")?;
        let ms = start.elapsed().as_secs_f64() * 1e3;
        drop(f);
        std::fs::remove_file(&path).context("removing the disk test file")?;
        Ok(ms)
    };
    // The same bytes through O_DIRECT, as uploads write whole blocks: requests of the store's
    // direct dispatch size from aligned memory, an fsync after each chunk.
    let mut aligned = vec![0u8; CHUNK_BYTES + blob::DIRECT_BLOCK];
    let at = aligned.as_ptr().align_offset(blob::DIRECT_BLOCK);
    aligned[at..at + CHUNK_BYTES].copy_from_slice(&chunk);
    let aligned = &aligned[at..at + CHUNK_BYTES];
    let write_direct = || -> anyhow::Result<Option<f64>> {
        let start = Instant::now();
        let Some(f) = blob::open_direct(&path, true) else {
            return Ok(None);
        };
        for c in 0..chunks {
            for (k, part) in aligned.chunks(DIRECT_REQUEST_BYTES).enumerate() {
                let offset = (c * CHUNK_BYTES + k * DIRECT_REQUEST_BYTES) as u64;
                if std::os::unix::fs::FileExt::write_all_at(&f, part, offset).is_err() {
                    let _ = std::fs::remove_file(&path);
                    return Ok(None); // the filesystem refuses direct writes after all
                }
            }
            f.sync_all().context("fsync")?;
        }
        let ms = start.elapsed().as_secs_f64() * 1e3;
        drop(f);
        std::fs::remove_file(&path).context("removing the disk test file")?;
        Ok(Some(ms))
    };
    write(true)?; // warm-up
    let mut each = Vec::new();
    let mut at_end = Vec::new();
    let mut direct = Vec::new();
    for _ in 0..plan.runs {
        each.push(write(true)?);
        at_end.push(write(false)?);
        if let Some(ms) = write_direct()? {
            direct.push(ms);
        }
    }
    let buffered = Timing::from_samples(each);
    let end = Timing::from_samples(at_end);
    let buffered_mb_s = mb_per_s(plan.upload_bytes, buffered.median_ms);
    let mut record = Record::new(SUITE, "disk_write_fsync", buffered)
        .with("bytes", plan.upload_bytes)
        .with("chunk_bytes", CHUNK_BYTES)
        .with("mb_per_s_buffered", buffered_mb_s)
        .with(
            "mb_per_s_fsync_at_end",
            mb_per_s(plan.upload_bytes, end.median_ms),
        );
    // The disk's speed is the faster way of writing to it: the ceiling must not be the slower
    // path when uploads take the faster one.
    let mut best = buffered_mb_s;
    if !direct.is_empty() {
        let direct = Timing::from_samples(direct);
        let direct_mb_s = mb_per_s(plan.upload_bytes, direct.median_ms);
        record = record.with("mb_per_s_direct", direct_mb_s);
        if direct_mb_s > best {
            best = direct_mb_s;
            record.timing = direct;
        }
    }
    Ok(record.with("mb_per_s", best))
}

/// Starts the server in-process on 127.0.0.1:0 with SQLite in `dir/data`, runs the upload
/// and read cases against it, and stops it.
async fn server_cases(plan: &Plan, dir: &Path) -> anyhow::Result<(Record, Record)> {
    let data_dir = dir.join("data");
    let argv = [
        "orchesis",
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--min-free-bytes",
        "0",
        "--data-dir",
    ];
    let cli = Cli::try_parse_from(
        argv.iter()
            .map(|s| s.to_string())
            .chain([data_dir.display().to_string()]),
    )?;
    let Command::Serve(args) = cli.command else {
        bail!("bench: expected serve arguments");
    };
    let state = crate::build_state(&args).await?;
    let token = state
        .store
        .create_token("bench", "bench", &[store::Scope::Admin])
        .await?
        .secret
        .expose()
        .to_owned();
    let blobs = state.blobs.clone();
    let listener = tokio::net::TcpListener::bind(args.listen).await?;
    let base = format!("http://{}", listener.local_addr()?);
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    // No workers: the bench measures the HTTP path alone.
    let pool = crate::worker::PoolConfig {
        workers: 0,
        ..Default::default()
    };
    let server = tokio::spawn(crate::serve(state, listener, pool, async move {
        let _ = stopped.await;
    }));

    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(600))
        .build()?;
    let take = create_take(&client, &base, &token).await?;
    let upload = upload_case(plan, &client, &base, &token, &take, &blobs).await?;
    let reads = read_case(plan, &base, &token, &take).await?;

    let _ = stop.send(());
    server.await.context("server task")??;
    Ok((upload, reads))
}

async fn post_json(
    client: &reqwest::Client,
    url: String,
    token: &str,
    body: Value,
) -> anyhow::Result<Value> {
    let r = client
        .post(&url)
        .bearer_auth(token)
        .json(&body)
        .send()
        .await?;
    if r.status() != 201 {
        bail!("POST {url}: {} {}", r.status(), r.text().await?);
    }
    Ok(r.json().await?)
}

async fn create_take(client: &reqwest::Client, base: &str, token: &str) -> anyhow::Result<String> {
    let session = post_json(
        client,
        format!("{base}/api/v1/sessions"),
        token,
        json!({"title": "bench"}),
    )
    .await?;
    let take = post_json(
        client,
        format!("{base}/api/v1/takes"),
        token,
        json!({"session_id": session["id"], "name": "bench", "fps": 60.0}),
    )
    .await?;
    take["id"]
        .as_str()
        .map(str::to_owned)
        .context("take without id")
}

fn tus_metadata(pairs: &[(&str, &str)]) -> String {
    use base64::Engine;
    pairs
        .iter()
        .map(|(k, v)| {
            format!(
                "{k} {}",
                base64::engine::general_purpose::STANDARD.encode(v)
            )
        })
        .collect::<Vec<_>>()
        .join(",")
}

async fn upload_case(
    plan: &Plan,
    client: &reqwest::Client,
    base: &str,
    token: &str,
    take: &str,
    blobs: &blob::BlobStore,
) -> anyhow::Result<Record> {
    let data = Bytes::from(pseudo_random(plan.upload_bytes, 3));
    let mut samples = Vec::new();
    // Run 0 is a warm-up. Each run changes the first bytes so every upload is a new blob
    // (no dedup shortcut), and deletes its blob afterwards to bound disk use.
    for run in 0..=plan.runs {
        let mut head = data[..CHUNK_BYTES].to_vec();
        head[..8].copy_from_slice(&(run as u64).to_le_bytes());
        let head = Bytes::from(head);
        let mut hasher = Sha256::new();
        hasher.update(&head);
        hasher.update(&data[CHUNK_BYTES..]);
        let sha256 = hex_lower(&hasher.finalize());

        let start = Instant::now();
        let r = client
            .post(format!("{base}/api/v1/uploads"))
            .bearer_auth(token)
            .header("Tus-Resumable", "1.0.0")
            .header("Upload-Length", plan.upload_bytes.to_string())
            .header(
                "Upload-Metadata",
                tus_metadata(&[
                    ("take", take),
                    ("filename", &format!("bench-{run}.bin")),
                    ("kind", "video"),
                    ("sha256", &sha256),
                ]),
            )
            .send()
            .await?;
        if r.status() != 201 {
            bail!("tus create: {} {}", r.status(), r.text().await?);
        }
        let location = r
            .headers()
            .get("location")
            .and_then(|v| v.to_str().ok())
            .context("tus create without Location")?
            .to_owned();
        let url = format!("{base}{location}");
        let mut offset = 0;
        let mut asset = None;
        while offset < plan.upload_bytes {
            let end = (offset + CHUNK_BYTES).min(plan.upload_bytes);
            let body = if offset == 0 {
                head.clone()
            } else {
                data.slice(offset..end)
            };
            let r = client
                .patch(&url)
                .bearer_auth(token)
                .header("Tus-Resumable", "1.0.0")
                .header("Content-Type", "application/offset+octet-stream")
                .header("Upload-Offset", offset.to_string())
                .body(body)
                .send()
                .await?;
            if r.status() != 204 {
                bail!("tus PATCH at {offset}: {} {}", r.status(), r.text().await?);
            }
            asset = r
                .headers()
                .get("orchesis-asset-id")
                .and_then(|v| v.to_str().ok())
                .map(str::to_owned);
            offset = end;
        }
        let elapsed_ms = start.elapsed().as_secs_f64() * 1e3;
        if asset.is_none() {
            bail!("the last PATCH named no asset");
        }
        if run > 0 {
            samples.push(elapsed_ms);
        }
        let digest = blob::Sha256Digest::from_hex(&sha256)?;
        blobs.delete(&digest).await?;
    }
    let timing = Timing::from_samples(samples);
    Ok(Record::new(SUITE, "tus_upload_1gib_8mib_chunks", timing)
        .with("bytes", plan.upload_bytes)
        .with("chunk_bytes", CHUNK_BYTES)
        .with("mb_per_s", mb_per_s(plan.upload_bytes, timing.median_ms)))
}

fn hex_lower(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

async fn read_case(plan: &Plan, base: &str, token: &str, take: &str) -> anyhow::Result<Record> {
    let url = Arc::new(format!("{base}/api/v1/takes/{take}"));
    let token = Arc::new(token.to_owned());
    let deadline = Instant::now() + Duration::from_secs_f64(plan.read_secs);
    let start = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..READ_CLIENTS {
        // One client each: its own keep-alive connection, as 64 separate users would have.
        let client = reqwest::Client::builder()
            .timeout(Duration::from_secs(30))
            .pool_max_idle_per_host(1)
            .build()?;
        let (url, token) = (url.clone(), token.clone());
        tasks.push(tokio::spawn(async move {
            let mut latencies_ms = Vec::new();
            while Instant::now() < deadline {
                let t = Instant::now();
                let r = client
                    .get(url.as_str())
                    .bearer_auth(token.as_str())
                    .send()
                    .await?;
                let status = r.status();
                r.bytes().await?;
                if status != 200 {
                    anyhow::bail!("GET take answered {status}");
                }
                latencies_ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            anyhow::Ok(latencies_ms)
        }));
    }
    let mut all = Vec::new();
    for t in tasks {
        all.extend(t.await.context("read client task")??);
    }
    let elapsed = start.elapsed().as_secs_f64();
    let requests = all.len();
    if requests == 0 {
        bail!("no GET request finished within {} s", plan.read_secs);
    }
    all.sort_by(f64::total_cmp);
    let p99 = all[((requests as f64 * 0.99).ceil() as usize).clamp(1, requests) - 1];
    let timing = Timing::from_samples(all);
    Ok(Record::new(SUITE, "get_take_64_clients", timing)
        .with("clients", READ_CLIENTS)
        .with("duration_s", round3(elapsed))
        .with("requests_per_s", round3(requests as f64 / elapsed))
        .with("p99_ms", round3(p99)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filler_is_deterministic_and_not_constant() {
        let a = pseudo_random(1000, 7);
        assert_eq!(a, pseudo_random(1000, 7));
        assert_ne!(a, pseudo_random(1000, 8));
        assert!(a.windows(2).any(|w| w[0] != w[1]));
    }

    #[test]
    fn throughput_is_in_decimal_megabytes() {
        assert_eq!(mb_per_s(1_000_000, 1000.0), 1.0);
    }
}
