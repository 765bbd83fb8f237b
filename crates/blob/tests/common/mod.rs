//! Shared helpers for the blob store tests: stores in temp dirs, test data, directory listings.
#![allow(dead_code)]

use std::path::Path;

use blob::{BlobStore, LocalStore, Sha256Digest, StoreConfig};
use sha2::{Digest as _, Sha256};

/// A store in a fresh temp dir (kept alive by the returned guard).
pub async fn store(min_free_bytes: u64) -> (tempfile::TempDir, BlobStore) {
    let dir = tempfile::tempdir().unwrap();
    let store = BlobStore::open_local(StoreConfig {
        root: dir.path().to_owned(),
        min_free_bytes,
        direct_io: true,
    })
    .await
    .unwrap();
    (dir, store)
}

/// A second handle on an existing root, as a restarted process would open it.
pub async fn reopen(root: &Path) -> LocalStore {
    LocalStore::open(StoreConfig {
        root: root.to_owned(),
        min_free_bytes: 0,
        direct_io: true,
    })
    .await
    .unwrap()
}

/// Deterministic, non-repeating bytes (xorshift), so chunk boundaries matter to the hash.
pub fn data(len: usize, seed: u64) -> Vec<u8> {
    // Mix the seed so that neighbouring seeds give unrelated streams.
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..len)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect()
}

pub fn sha(bytes: &[u8]) -> Sha256Digest {
    Sha256Digest::from_bytes(Sha256::digest(bytes).into())
}

/// Every regular file below `dir`, recursively, as paths relative to `dir`.
pub fn files_under(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().display().to_string());
            }
        }
    }
    out.sort();
    out
}
