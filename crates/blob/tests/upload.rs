//! Resumable uploads on real files: offsets, rollback, locking, restart, finalize and dedup.

mod common;

use blob::{BlobError, BlobStore, UploadArea, UploadId};
use common::{data, files_under, reopen, sha, store};
use tokio::io::AsyncReadExt as _;

async fn append(area: &UploadArea, id: &UploadId, offset: u64, bytes: &[u8], chunk: usize) -> u64 {
    let mut f = area.open(id, offset).await.unwrap();
    for c in bytes.chunks(chunk) {
        f.write(c).await.unwrap();
    }
    assert_eq!(f.offset(), offset + bytes.len() as u64);
    f.commit().await.unwrap()
}

async fn read_blob(store: &BlobStore, digest: &blob::Sha256Digest) -> Vec<u8> {
    let (mut r, _) = store.open(digest).await.unwrap();
    let mut v = Vec::new();
    r.read_to_end(&mut v).await.unwrap();
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn append_in_parts_then_finalize() {
    let (dir, store) = store(0).await;
    let area = store.uploads();
    let id = UploadId::new_random();
    let bytes = data(5 * (1 << 20) + 17, 11);
    let cut = 2 * (1 << 20) + 5;
    area.create(&id).await.unwrap();
    assert_eq!(area.offset(&id).await.unwrap(), 0);
    assert_eq!(area.list().await.unwrap(), vec![id]);
    assert_eq!(
        append(&area, &id, 0, &bytes[..cut], 70_000).await,
        cut as u64
    );
    assert_eq!(area.offset(&id).await.unwrap(), cut as u64);
    assert_eq!(
        append(&area, &id, cut as u64, &bytes[cut..], 1 << 20).await,
        bytes.len() as u64
    );

    let info = area
        .finalize(&id, Some(sha(&bytes)), Some(bytes.len() as u64))
        .await
        .unwrap();
    assert_eq!(
        info,
        blob::BlobInfo {
            digest: sha(&bytes),
            len: bytes.len() as u64,
            created: true
        }
    );
    assert!(read_blob(&store, &info.digest).await == bytes);
    assert!(matches!(area.offset(&id).await, Err(BlobError::UploadNotFound(i)) if i == id));
    // Until the caller records it, a note says which blob the upload became.
    assert_eq!(
        area.published(&id).await.unwrap(),
        Some((sha(&bytes), bytes.len() as u64))
    );
    area.forget(&id).await.unwrap();
    assert_eq!(area.published(&id).await.unwrap(), None);
    assert_eq!(
        files_under(&dir.path().join("uploads")),
        Vec::<String>::new()
    );
    assert_eq!(area.list().await.unwrap(), Vec::<UploadId>::new());
}

#[tokio::test]
async fn create_twice_and_unknown_ids() {
    let (_dir, store) = store(0).await;
    let area = store.uploads();
    let id = UploadId::new_random();
    area.create(&id).await.unwrap();
    assert!(matches!(area.create(&id).await, Err(BlobError::UploadExists(i)) if i == id));
    let other = UploadId::new_random();
    assert!(matches!(
        area.open(&other, 0).await,
        Err(BlobError::UploadNotFound(_))
    ));
    assert!(matches!(
        area.finalize(&other, None, None).await,
        Err(BlobError::UploadNotFound(_))
    ));
    assert!(matches!(
        area.remove(&other).await,
        Err(BlobError::UploadNotFound(_))
    ));
}

#[tokio::test]
async fn offset_mismatch_is_reported_with_both_offsets() {
    let (_dir, store) = store(0).await;
    let area = store.uploads();
    let id = UploadId::new_random();
    area.create(&id).await.unwrap();
    append(&area, &id, 0, b"hello", 2).await;
    match area.open(&id, 3).await {
        Err(BlobError::OffsetMismatch {
            expected: 3,
            actual: 5,
        }) => {}
        other => panic!("expected OffsetMismatch, got {other:?}"),
    }
    // The failed open released the lock.
    append(&area, &id, 5, b" world", 6).await;
    assert_eq!(
        area.finalize(&id, None, None).await.unwrap().digest,
        sha(b"hello world")
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rollback_truncates_to_the_start_offset() {
    let (_dir, store) = store(0).await;
    let area = store.uploads();
    let id = UploadId::new_random();
    let a = data(100_000, 12);
    let bad = data(2 << 20, 13);
    let c = data(50_000, 14);
    area.create(&id).await.unwrap();
    append(&area, &id, 0, &a, 10_000).await;
    let mut f = area.open(&id, a.len() as u64).await.unwrap();
    f.write(&bad).await.unwrap();
    assert_eq!(f.rollback().await.unwrap(), a.len() as u64);
    assert_eq!(area.offset(&id).await.unwrap(), a.len() as u64);
    append(&area, &id, a.len() as u64, &c, 10_000).await;
    let whole = [a, c].concat();
    let info = area
        .finalize(&id, Some(sha(&whole)), Some(whole.len() as u64))
        .await
        .unwrap();
    assert!(read_blob(&store, &info.digest).await == whole);
}

#[tokio::test]
async fn concurrent_append_on_one_upload_is_busy() {
    let (dir, store) = store(0).await;
    let area = store.uploads();
    let id = UploadId::new_random();
    area.create(&id).await.unwrap();
    let mut first = area.open(&id, 0).await.unwrap();
    first.write(b"abc").await.unwrap();
    assert!(matches!(area.open(&id, 0).await, Err(BlobError::Busy(i)) if i == id));
    assert!(matches!(
        area.finalize(&id, None, None).await,
        Err(BlobError::Busy(_))
    ));
    assert!(matches!(area.remove(&id).await, Err(BlobError::Busy(_))));
    // A second store on the same root (another process) is locked out too.
    let other = reopen(dir.path()).await.upload_area();
    assert!(matches!(other.open(&id, 0).await, Err(BlobError::Busy(_))));
    assert_eq!(first.commit().await.unwrap(), 3);
    append(&area, &id, 3, b"def", 1).await;
    assert_eq!(
        area.finalize(&id, None, None).await.unwrap().digest,
        sha(b"abcdef")
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn racing_opens_yield_exactly_one_winner() {
    let (_dir, store) = store(0).await;
    let area = store.uploads();
    let id = UploadId::new_random();
    area.create(&id).await.unwrap();
    let (a, b) = tokio::join!(area.open(&id, 0), area.open(&id, 0));
    let busy = [&a, &b]
        .iter()
        .filter(|r| matches!(r, Err(BlobError::Busy(_))))
        .count();
    assert_eq!(
        busy, 1,
        "one open must win, the other fail with Busy: {a:?} {b:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn finalize_after_restart_rehashes_from_disk() {
    let (dir, store) = store(0).await;
    let id = UploadId::new_random();
    let a = data(3 << 20, 15);
    let b = data(1 << 20, 16);
    {
        let area = store.uploads();
        area.create(&id).await.unwrap();
        append(&area, &id, 0, &a, 1 << 20).await;
    }
    drop(store);
    // "Restart": a new store instance on the same root has no hash state.
    let restarted = reopen(dir.path()).await;
    let area = restarted.upload_area();
    assert_eq!(area.offset(&id).await.unwrap(), a.len() as u64);
    append(&area, &id, a.len() as u64, &b, 100_000).await;
    let whole = [a, b].concat();
    let wrong = sha(b"nope");
    assert!(matches!(
        area.finalize(&id, Some(wrong), None).await,
        Err(BlobError::DigestMismatch { actual, .. }) if actual == sha(&whole)
    ));
    assert_eq!(
        area.offset(&id).await.unwrap(),
        whole.len() as u64,
        "a rejected finalize keeps the upload"
    );
    let info = area.finalize(&id, Some(sha(&whole)), None).await.unwrap();
    assert_eq!(info.len, whole.len() as u64);
}

#[tokio::test]
async fn in_process_hash_state_avoids_a_reread_and_restart_rereads() {
    // Changing a byte on disk behind the store's back tells the two paths apart: the kept
    // state hashes what was appended, a re-read hashes what is on disk.
    let (dir, store) = store(0).await;
    let bytes = data(10_000, 17);
    let mut tampered = bytes.clone();
    tampered[5000] ^= 0xff;
    let ids = [UploadId::new_random(), UploadId::new_random()];
    let area = store.uploads();
    for id in &ids {
        area.create(id).await.unwrap();
        append(&area, id, 0, &bytes, 3000).await;
        std::fs::write(dir.path().join("uploads").join(id.to_string()), &tampered).unwrap();
    }
    assert_eq!(
        area.finalize(&ids[0], None, None).await.unwrap().digest,
        sha(&bytes)
    );
    let restarted = reopen(dir.path()).await.upload_area();
    assert_eq!(
        restarted
            .finalize(&ids[1], None, None)
            .await
            .unwrap()
            .digest,
        sha(&tampered)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commit_partial_and_drop_keep_received_bytes_consistently() {
    let (_dir, store) = store(0).await;
    let area = store.uploads();
    let id = UploadId::new_random();
    let bytes = data(4 << 20, 18);
    area.create(&id).await.unwrap();
    let mut f = area.open(&id, 0).await.unwrap();
    f.write(&bytes[..1500]).await.unwrap();
    assert_eq!(f.commit_partial().await.unwrap(), 1500);

    // A writer dropped mid-body: whatever reached the file is the new offset, and finalize
    // hashes exactly those bytes.
    let mut f = area.open(&id, 1500).await.unwrap();
    for c in bytes[1500..].chunks(300_000) {
        f.write(c).await.unwrap();
    }
    drop(f);
    // The last write may still be finishing on the blocking pool; wait for the lock to free.
    let mut tries = 0;
    let offset = loop {
        match area.open(&id, 0).await {
            Err(BlobError::OffsetMismatch { actual, .. }) => break actual,
            Err(BlobError::Busy(_)) if tries < 100 => {
                tries += 1;
                tokio::time::sleep(std::time::Duration::from_millis(10)).await;
            }
            other => panic!("unexpected {other:?}"),
        }
    };
    assert!((1500..=bytes.len() as u64).contains(&offset));
    let info = area.finalize(&id, None, None).await.unwrap();
    assert_eq!(info.digest, sha(&bytes[..offset as usize]));
}

#[tokio::test]
async fn finalize_deduplicates_against_an_existing_blob() {
    let (dir, store) = store(0).await;
    let bytes = data(40_000, 19);
    let mut w = store.writer().await.unwrap();
    w.write(&bytes).await.unwrap();
    assert!(w.finish(None, None).await.unwrap().created);
    let area = store.uploads();
    let id = UploadId::new_random();
    area.create(&id).await.unwrap();
    append(&area, &id, 0, &bytes, 4096).await;
    assert!(matches!(
        area.finalize(&id, None, Some(39_999)).await,
        Err(BlobError::LengthMismatch {
            expected: 39_999,
            actual: 40_000
        })
    ));
    let info = area
        .finalize(&id, Some(sha(&bytes)), Some(40_000))
        .await
        .unwrap();
    assert!(!info.created);
    area.forget(&id).await.unwrap();
    assert_eq!(files_under(dir.path()).len(), 1, "one blob, no upload left");
}

#[tokio::test]
async fn remove_deletes_the_upload() {
    let (dir, store) = store(0).await;
    let area = store.uploads();
    let id = UploadId::new_random();
    area.create(&id).await.unwrap();
    append(&area, &id, 0, b"xyz", 1).await;
    area.remove(&id).await.unwrap();
    assert!(matches!(
        area.offset(&id).await,
        Err(BlobError::UploadNotFound(_))
    ));
    assert!(matches!(
        area.remove(&id).await,
        Err(BlobError::UploadNotFound(_))
    ));
    assert_eq!(files_under(dir.path()), Vec::<String>::new());
}

#[test]
fn upload_id_parsing_and_display() {
    let id: UploadId = "67E55044-10B1-426F-9247-BB680E5FE0C8".parse().unwrap();
    assert_eq!(id.to_string(), "67e55044-10b1-426f-9247-bb680e5fe0c8");
    assert_eq!(
        "67e5504410b1426f9247bb680e5fe0c8"
            .parse::<UploadId>()
            .unwrap(),
        id
    );
    for bad in [
        "",
        "../x",
        "67e55044-10b1-426f-9247-bb680e5fe0c",
        "not-a-uuid",
    ] {
        assert!(bad.parse::<UploadId>().is_err(), "{bad:?} parsed");
    }
}

#[tokio::test]
async fn append_refused_for_headroom_changes_nothing() {
    let (dir, store) = store(0).await;
    let area = store.uploads();
    let id = UploadId::new_random();
    area.create(&id).await.unwrap();
    let mut f = area.open(&id, 0).await.unwrap();
    f.write(b"kept").await.unwrap();
    assert_eq!(f.commit().await.unwrap(), 4);
    // Make the next open's headroom impossible via a second store with a huge minimum.
    let strict = blob::LocalStore::open(blob::StoreConfig {
        root: dir.path().to_owned(),
        min_free_bytes: u64::MAX / 2,
        direct_io: true,
    })
    .await
    .unwrap()
    .upload_area();
    assert!(matches!(
        strict.open(&id, 4).await,
        Err(BlobError::InsufficientStorage { .. })
    ));
    assert_eq!(
        area.offset(&id).await.unwrap(),
        4,
        "a refused append changes nothing"
    );
}

/// Frames of every awkward size, over several appends that start at unaligned offsets: small
/// ones, ones that straddle the writer's buffer size, and ones too large for a receive buffer
/// (those are written through the direct handle's staging copy rather than in place). The
/// upload must come out byte for byte, with the hash of exactly those bytes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn awkward_frames_over_several_appends_land_byte_for_byte() {
    let (_dir, store) = store(0).await;
    let area = store.uploads();
    let id = UploadId::new_random();
    area.create(&id).await.unwrap();
    let sizes: [&[usize]; 4] = [
        &[1, 4095, 4097, 700_000, 2 << 20, 13],
        &[4 << 20, 5, (2 << 20) - 1, 4096, 1 << 20],
        &[(5 << 20) + 3],
        &[8191, 1_500_000, 1_500_000, 1_500_000, 77],
    ];
    let mut expect = Vec::new();
    for (k, frames) in sizes.iter().enumerate() {
        let start = expect.len() as u64;
        let mut f = area.open(&id, start).await.unwrap();
        for (i, &n) in frames.iter().enumerate() {
            let bytes = data(n, (k * 16 + i) as u64);
            f.write(&bytes).await.unwrap();
            expect.extend_from_slice(&bytes);
        }
        assert_eq!(f.commit().await.unwrap(), expect.len() as u64);
        assert_eq!(area.offset(&id).await.unwrap(), expect.len() as u64);
    }
    let info = area
        .finalize(&id, Some(sha(&expect)), Some(expect.len() as u64))
        .await
        .unwrap();
    assert_eq!(info.digest, sha(&expect));
    assert!(read_blob(&store, &info.digest).await == expect);
}
