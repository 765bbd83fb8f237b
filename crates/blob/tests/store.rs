//! Blob store behaviour on real files: round trip, verification, dedup, temp-file hygiene, headroom.

mod common;

use blob::{BlobError, BlobStore, Sha256Digest};
use common::{data, files_under, sha, store};
use tokio::io::{AsyncReadExt as _, AsyncSeekExt as _};

async fn write_all(store: &BlobStore, bytes: &[u8], chunk: usize) -> blob::BlobWriter {
    let mut w = store.writer().await.unwrap();
    for c in bytes.chunks(chunk) {
        w.write(c).await.unwrap();
    }
    w
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn write_verify_read_round_trip() {
    let (dir, store) = store(0).await;
    // 3.5 MiB in odd-sized chunks crosses the 1 MiB dispatch threshold several times.
    let bytes = data(3 * (1 << 20) + 12345, 1);
    let digest = sha(&bytes);
    let w = write_all(&store, &bytes, 100_003).await;
    assert_eq!(w.len(), bytes.len() as u64);
    let info = w
        .finish(Some(digest), Some(bytes.len() as u64))
        .await
        .unwrap();
    assert_eq!(
        info,
        blob::BlobInfo {
            digest,
            len: bytes.len() as u64,
            created: true
        }
    );

    let hex = digest.to_string();
    let expected_path = format!("sha256/{}/{}/{hex}", &hex[..2], &hex[2..4]);
    assert_eq!(files_under(dir.path()), vec![expected_path]);

    let (mut reader, len) = store.open(&digest).await.unwrap();
    assert_eq!(len, bytes.len() as u64);
    let mut back = Vec::new();
    reader.read_to_end(&mut back).await.unwrap();
    assert!(back == bytes, "read-back differs from what was written");
    // Seeking serves range requests.
    reader.seek(std::io::SeekFrom::Start(1000)).await.unwrap();
    let mut ten = [0u8; 10];
    reader.read_exact(&mut ten).await.unwrap();
    assert_eq!(&ten, &bytes[1000..1010]);

    assert!(store.exists(&digest).await.unwrap());
    assert_eq!(store.len(&digest).await.unwrap(), bytes.len() as u64);
    assert_eq!(
        store.stats().await.unwrap(),
        blob::BlobStats {
            count: 1,
            bytes: bytes.len() as u64
        }
    );

    assert!(store.delete(&digest).await.unwrap());
    assert!(!store.delete(&digest).await.unwrap());
    assert!(!store.exists(&digest).await.unwrap());
    assert!(matches!(store.len(&digest).await, Err(BlobError::NotFound(d)) if d == digest));
    assert!(matches!(
        store.open(&digest).await,
        Err(BlobError::NotFound(_))
    ));
    assert_eq!(
        store.stats().await.unwrap(),
        blob::BlobStats { count: 0, bytes: 0 }
    );
}

#[tokio::test]
async fn empty_blob_and_no_expectations() {
    let (_dir, store) = store(0).await;
    let info = store
        .writer()
        .await
        .unwrap()
        .finish(None, None)
        .await
        .unwrap();
    assert_eq!(info.digest, sha(b""));
    assert_eq!(info.len, 0);
    assert!(store.exists(&info.digest).await.unwrap());
}

#[tokio::test]
async fn digest_mismatch_leaves_nothing() {
    let (dir, store) = store(0).await;
    let bytes = data(2 << 20, 2);
    let wrong = sha(b"something else");
    let w = write_all(&store, &bytes, 65536).await;
    match w.finish(Some(wrong), None).await {
        Err(BlobError::DigestMismatch { expected, actual }) => {
            assert_eq!(expected, wrong);
            assert_eq!(actual, sha(&bytes));
        }
        other => panic!("expected DigestMismatch, got {other:?}"),
    }
    assert!(!store.exists(&sha(&bytes)).await.unwrap());
    assert!(!store.exists(&wrong).await.unwrap());
    assert_eq!(files_under(dir.path()), Vec::<String>::new());
}

#[tokio::test]
async fn length_mismatch_leaves_nothing() {
    let (dir, store) = store(0).await;
    let bytes = data(5000, 3);
    let w = write_all(&store, &bytes, 1000).await;
    match w.finish(Some(sha(&bytes)), Some(5001)).await {
        Err(BlobError::LengthMismatch {
            expected: 5001,
            actual: 5000,
        }) => {}
        other => panic!("expected LengthMismatch, got {other:?}"),
    }
    assert_eq!(files_under(dir.path()), Vec::<String>::new());
}

#[tokio::test]
async fn identical_content_is_stored_once() {
    let (dir, store) = store(0).await;
    let bytes = data(300_000, 4);
    let first = write_all(&store, &bytes, 4096)
        .await
        .finish(None, None)
        .await
        .unwrap();
    let second = write_all(&store, &bytes, 77_777)
        .await
        .finish(Some(sha(&bytes)), None)
        .await
        .unwrap();
    assert!(first.created);
    assert!(!second.created);
    assert_eq!(first.digest, second.digest);
    assert_eq!(
        files_under(dir.path()).len(),
        1,
        "one blob file, no temp files left"
    );
    assert_eq!(store.stats().await.unwrap().count, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_identical_writes_create_once() {
    let (dir, store) = store(0).await;
    let bytes = std::sync::Arc::new(data(3 << 20, 5));
    let tasks: Vec<_> = (0..4)
        .map(|_| {
            let (store, bytes) = (store.clone(), bytes.clone());
            tokio::spawn(async move {
                write_all(&store, &bytes, 1 << 20)
                    .await
                    .finish(None, None)
                    .await
                    .unwrap()
            })
        })
        .collect();
    let mut created = 0;
    for t in tasks {
        created += usize::from(t.await.unwrap().created);
    }
    assert_eq!(created, 1);
    assert_eq!(files_under(dir.path()).len(), 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dropped_writer_leaves_nothing_visible() {
    let (dir, store) = store(0).await;
    let bytes = data(3 << 20, 6);
    let w = write_all(&store, &bytes, 1 << 20).await;
    drop(w);
    assert!(!store.exists(&sha(&bytes)).await.unwrap());
    assert_eq!(files_under(&dir.path().join("tmp")), Vec::<String>::new());
    assert_eq!(
        files_under(&dir.path().join("sha256")),
        Vec::<String>::new()
    );
}

#[tokio::test]
async fn cleanup_tmp_removes_stale_temp_files() {
    let (dir, store) = store(0).await;
    let tmp = dir.path().join("tmp");
    std::fs::write(tmp.join("1234-0-99.part"), b"left by a crash").unwrap();
    std::fs::write(tmp.join("other"), b"").unwrap();
    let bytes = data(1000, 7);
    let kept = write_all(&store, &bytes, 100)
        .await
        .finish(None, None)
        .await
        .unwrap();
    assert_eq!(store.cleanup_tmp().await.unwrap(), 2);
    assert_eq!(files_under(&tmp), Vec::<String>::new());
    assert!(
        store.exists(&kept.digest).await.unwrap(),
        "cleanup must not touch blobs"
    );
    assert_eq!(store.cleanup_tmp().await.unwrap(), 0);
}

#[tokio::test]
async fn headroom_refuses_writes_and_leaves_nothing() {
    let (dir, store) = store(u64::MAX / 2).await;
    match store.writer().await {
        Err(BlobError::InsufficientStorage {
            available: Some(_),
            required,
        }) => assert_eq!(required, u64::MAX / 2),
        other => panic!("expected InsufficientStorage, got {other:?}"),
    }
    assert!(matches!(
        store.check_space(0).await,
        Err(BlobError::InsufficientStorage { .. })
    ));
    let id = blob::UploadId::new_random();
    assert!(matches!(
        store.uploads().create(&id).await,
        Err(BlobError::InsufficientStorage { .. })
    ));
    assert_eq!(files_under(dir.path()), Vec::<String>::new());

    // And with no headroom configured, the same disk accepts a write and a size hint.
    let (_dir2, roomy) = common::store(0).await;
    roomy.check_space(1 << 20).await.unwrap();
    assert!(matches!(
        roomy.check_space(u64::MAX).await,
        Err(BlobError::InsufficientStorage { .. })
    ));
}

#[tokio::test]
async fn stats_scan_existing_blobs_on_reopen() {
    let (dir, store) = store(0).await;
    let a = data(1000, 8);
    let b = data(2500, 9);
    write_all(&store, &a, 999)
        .await
        .finish(None, None)
        .await
        .unwrap();
    write_all(&store, &b, 999)
        .await
        .finish(None, None)
        .await
        .unwrap();
    let reopened = BlobStore::Local(common::reopen(dir.path()).await);
    assert_eq!(
        reopened.stats().await.unwrap(),
        blob::BlobStats {
            count: 2,
            bytes: 3500
        }
    );
    let c = data(10, 10);
    write_all(&reopened, &c, 3)
        .await
        .finish(None, None)
        .await
        .unwrap();
    assert_eq!(
        reopened.stats().await.unwrap(),
        blob::BlobStats {
            count: 3,
            bytes: 3510
        }
    );
}

#[test]
fn digest_path_never_leaves_the_root() {
    // The only path input is a validated digest; anything else fails to parse.
    for bad in [
        "..",
        "../../etc/passwd",
        "",
        "ab/cd",
        &"a".repeat(63),
        &"a".repeat(65),
    ] {
        assert!(bad.parse::<Sha256Digest>().is_err(), "{bad:?} parsed");
    }
}
