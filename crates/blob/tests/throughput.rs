//! Measurement, not a check: raw write+fsync vs SHA-256 vs `BlobWriter` vs upload path, 1 GiB.
//!
//! Run with `cargo test -p blob --release --test throughput -- --ignored --nocapture`.
//! `BLOB_BENCH_DIR` picks the data disk (default: the system temp dir); `BLOB_BENCH_ROUNDS`
//! the number of interleaved rounds (default 3). Page cache is not dropped, so every "write"
//! figure includes the final fsync that pushes the bytes to the device.

mod common;

use std::io::Write as _;
use std::path::Path;
use std::time::Instant;

use blob::{BlobStore, StoreConfig, UploadId};
use sha2::{Digest as _, Sha256};

const CHUNK: usize = 8 << 20;
const CHUNKS: usize = 128; // 1 GiB

/// This process's user+system CPU seconds so far, from `/proc/self/stat` (0 where absent).
/// CPU time per GiB is the figure that survives a machine shared with other work.
fn cpu_secs() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else {
        return 0.0;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // Linux reports these in USER_HZ, which is 100 on every mainstream configuration.
    (ticks(11) + ticks(12)) / 100.0
}

fn mib_per_s(secs: f64) -> f64 {
    (CHUNK * CHUNKS) as f64 / f64::from(1 << 20) / secs
}

fn raw_write_fsync(dir: &Path, chunk: &[u8]) -> f64 {
    let path = dir.join("raw");
    let t = Instant::now();
    let mut f = std::fs::File::create(&path).unwrap();
    for _ in 0..CHUNKS {
        f.write_all(chunk).unwrap();
    }
    f.sync_all().unwrap();
    let secs = t.elapsed().as_secs_f64();
    std::fs::remove_file(&path).unwrap();
    secs
}

fn sha_in_memory(chunk: &[u8]) -> f64 {
    let t = Instant::now();
    let mut h = Sha256::new();
    for _ in 0..CHUNKS {
        h.update(chunk);
    }
    std::hint::black_box(h.finalize());
    t.elapsed().as_secs_f64()
}

/// The obvious single-threaded baseline: hash then write each chunk, fsync at the end.
fn naive_hash_then_write(dir: &Path, chunk: &[u8]) -> f64 {
    let path = dir.join("naive");
    let t = Instant::now();
    let mut f = std::fs::File::create(&path).unwrap();
    let mut h = Sha256::new();
    for _ in 0..CHUNKS {
        h.update(chunk);
        f.write_all(chunk).unwrap();
    }
    f.sync_all().unwrap();
    std::hint::black_box(h.finalize());
    let secs = t.elapsed().as_secs_f64();
    std::fs::remove_file(&path).unwrap();
    secs
}

async fn blob_writer(store: &BlobStore, chunk: &[u8]) -> f64 {
    let t = Instant::now();
    let mut w = store.writer().await.unwrap();
    for _ in 0..CHUNKS {
        w.write(chunk).await.unwrap();
    }
    let info = w.finish(None, Some((CHUNK * CHUNKS) as u64)).await.unwrap();
    let secs = t.elapsed().as_secs_f64();
    assert!(info.created);
    store.delete(&info.digest).await.unwrap();
    secs
}

/// Upload path: 8 appends of 128 MiB (each open, write, commit with fsync), then finalize
/// from the hash kept in memory.
async fn upload_append_finalize(store: &BlobStore, chunk: &[u8]) -> f64 {
    let area = store.uploads();
    let id = UploadId::new_random();
    let t = Instant::now();
    area.create(&id).await.unwrap();
    let mut offset = 0;
    for _ in 0..8 {
        let mut f = area.open(&id, offset).await.unwrap();
        for _ in 0..CHUNKS / 8 {
            f.write(chunk).await.unwrap();
        }
        offset = f.commit().await.unwrap();
    }
    let info = area.finalize(&id, None, None).await.unwrap();
    let secs = t.elapsed().as_secs_f64();
    assert!(info.created);
    store.delete(&info.digest).await.unwrap();
    secs
}

/// Finalize after a "restart": the hash state is gone, so the file is re-read (warm cache).
/// Returns wall and CPU seconds of the finalize alone, not of writing the upload first.
async fn finalize_rehash(store: &BlobStore, root: &Path, chunk: &[u8]) -> (f64, f64) {
    let area = store.uploads();
    let id = UploadId::new_random();
    area.create(&id).await.unwrap();
    let mut f = area.open(&id, 0).await.unwrap();
    for _ in 0..CHUNKS {
        f.write(chunk).await.unwrap();
    }
    f.commit().await.unwrap();
    let restarted = common::reopen(root).await.upload_area();
    let (t, c0) = (Instant::now(), cpu_secs());
    let info = restarted.finalize(&id, None, None).await.unwrap();
    let (secs, cpu) = (t.elapsed().as_secs_f64(), cpu_secs() - c0);
    store.delete(&info.digest).await.unwrap();
    (secs, cpu)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "measurement: writes several GiB; run by hand with --release --nocapture"]
async fn throughput_1gib_in_8mib_chunks() {
    let base = std::env::var_os("BLOB_BENCH_DIR").map_or_else(std::env::temp_dir, Into::into);
    let rounds: usize = std::env::var("BLOB_BENCH_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let dir = tempfile::tempdir_in(base).unwrap();
    let root = dir.path().join("store");
    let store = BlobStore::open_local(StoreConfig {
        root: root.clone(),
        min_free_bytes: 1 << 30,
        direct_io: true,
    })
    .await
    .unwrap();
    let chunk = common::data(CHUNK, 42);
    #[cfg(target_arch = "x86_64")]
    println!(
        "cpu sha extensions detected: {}",
        std::arch::is_x86_feature_detected!("sha")
    );

    let names = [
        "raw write + fsync (disk alone)",
        "sha-256 in memory (sha2 0.10)",
        "naive: hash then write, one thread, fsync",
        "BlobWriter write..finish (fsync, publish)",
        "UploadFile 8 x (open, write, commit) + finalize",
        "finalize after restart (re-hash, warm cache)",
    ];
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut cpu: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    // Cases interleave so that load from other processes spreads over all of them.
    for _ in 0..rounds {
        for case in 0..names.len() {
            let c0 = cpu_secs();
            let (secs, cpu_used) = match case {
                0 => (raw_write_fsync(dir.path(), &chunk), None),
                1 => (sha_in_memory(&chunk), None),
                2 => (naive_hash_then_write(dir.path(), &chunk), None),
                3 => (blob_writer(&store, &chunk).await, None),
                4 => (upload_append_finalize(&store, &chunk).await, None),
                _ => {
                    let (secs, cpu) = finalize_rehash(&store, &root, &chunk).await;
                    (secs, Some(cpu))
                }
            };
            samples[case].push(secs);
            cpu[case].push(cpu_used.unwrap_or_else(|| cpu_secs() - c0));
        }
    }
    println!(
        "{:<48} {:>10} {:>12} {:>12}  (1 GiB, 8 MiB chunks, {rounds} rounds)",
        "case", "best MiB/s", "median MiB/s", "cpu s/GiB"
    );
    for ((name, mut s), mut c) in names.iter().zip(samples).zip(cpu) {
        s.sort_by(f64::total_cmp);
        c.sort_by(f64::total_cmp);
        println!(
            "{name:<48} {:>10.0} {:>12.0} {:>12.2}",
            mib_per_s(s[0]),
            mib_per_s(s[s.len() / 2]),
            c[c.len() / 2]
        );
    }
}
