//! The blob contract: every test runs against the local store and, when `ORCHESIS_TEST_S3_URL`
//! is set (with the endpoint and keys in `AWS_*`), against S3 under a fresh key prefix.

mod common;

use std::path::Path;

use blob::{BlobError, BlobStore, Sha256Digest, StoreConfig, UploadId};
use common::{data, files_under, sha};
use tokio::io::{AsyncReadExt as _, AsyncSeekExt as _};

/// Declares one `#[tokio::test]` per backend for each contract function.
macro_rules! contract {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn local() {
                let dir = tempfile::tempdir().unwrap();
                let store = super::local_store(dir.path()).await;
                super::$name(store).await;
            }

            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn s3() {
                let dir = tempfile::tempdir().unwrap();
                let Some(store) = super::s3_store(dir.path()).await else {
                    eprintln!("{} not set: S3 contract test skipped", blob::s3::TEST_S3_URL_VAR);
                    return;
                };
                super::$name(store).await;
            }
        }
    )*};
}

contract!(
    write_verify_read,
    ranges_and_seeks,
    absent_blobs,
    identical_content_is_stored_once,
    bad_digest_or_length_is_rejected,
    not_visible_before_verified,
    concurrent_writers_of_one_blob_create_it_once,
    large_blob_in_parts,
    empty_blob,
    staged_blob_is_published_on_recovery,
);

fn config(root: &Path) -> StoreConfig {
    StoreConfig {
        root: root.to_owned(),
        min_free_bytes: 0,
        direct_io: true,
    }
}

async fn local_store(root: &Path) -> BlobStore {
    BlobStore::open_local(config(root)).await.unwrap()
}

/// An S3 store under a prefix of its own, staging in `staging`; `None` without a test server.
async fn s3_store(staging: &Path) -> Option<BlobStore> {
    let url = std::env::var(blob::s3::TEST_S3_URL_VAR).ok()?;
    let base: blob::S3Location = url.parse().expect("ORCHESIS_TEST_S3_URL is an s3:// URL");
    let location = base
        .child(&format!("t-{}", uuid::Uuid::new_v4().simple()))
        .unwrap();
    Some(BlobStore::open_s3(location, config(staging)).await.unwrap())
}

/// A second handle on the same blobs, as another process would open it (for S3, with its own
/// staging directory, kept alive by the returned guard).
async fn second_handle(store: &BlobStore) -> (tempfile::TempDir, BlobStore) {
    let dir = tempfile::tempdir().unwrap();
    let other = match store {
        BlobStore::Local(s) => local_store(s.root()).await,
        BlobStore::S3(s) => BlobStore::open_s3(s.location().clone(), config(dir.path()))
            .await
            .unwrap(),
        _ => unreachable!("a backend without a contract test"),
    };
    (dir, other)
}

/// Blobs in the local staging tree of an S3 store: after a publication there are none.
fn staged(store: &BlobStore) -> Vec<String> {
    match store {
        BlobStore::S3(s) => files_under(&s.staging().root().join("sha256")),
        _ => Vec::new(),
    }
}

async fn put(store: &BlobStore, bytes: &[u8], chunk: usize) -> blob::BlobInfo {
    let mut w = store.writer().await.unwrap();
    for c in bytes.chunks(chunk.max(1)) {
        w.write(c).await.unwrap();
    }
    w.finish(Some(sha(bytes)), Some(bytes.len() as u64))
        .await
        .unwrap()
}

async fn read_all(store: &BlobStore, digest: &Sha256Digest) -> Vec<u8> {
    let (mut reader, len) = store.open(digest).await.unwrap();
    let mut back = Vec::new();
    reader.read_to_end(&mut back).await.unwrap();
    assert_eq!(back.len() as u64, len, "length reported by open");
    back
}

async fn read_range(
    store: &BlobStore,
    digest: &Sha256Digest,
    range: std::ops::Range<u64>,
) -> Vec<u8> {
    let (mut reader, _) = store.open_range(digest, range).await.unwrap();
    let mut back = Vec::new();
    reader.read_to_end(&mut back).await.unwrap();
    back
}

/// Creates a tus upload holding `bytes`, appended in `chunk`-sized commits.
async fn tus(store: &BlobStore, bytes: &[u8], chunk: usize) -> UploadId {
    let area = store.uploads();
    let id = UploadId::new_random();
    area.create(&id).await.unwrap();
    let mut offset = 0u64;
    for c in bytes.chunks(chunk.max(1)) {
        let mut f = area.open(&id, offset).await.unwrap();
        f.write(c).await.unwrap();
        offset = f.commit().await.unwrap();
    }
    assert_eq!(offset, bytes.len() as u64);
    id
}

async fn write_verify_read(store: BlobStore) {
    // 3.5 MiB in odd-sized chunks.
    let bytes = data(3 * (1 << 20) + 12345, 1);
    let digest = sha(&bytes);
    let info = put(&store, &bytes, 100_003).await;
    assert_eq!(
        info,
        blob::BlobInfo {
            digest,
            len: bytes.len() as u64,
            created: true
        }
    );
    assert!(store.exists(&digest).await.unwrap());
    assert_eq!(store.len(&digest).await.unwrap(), bytes.len() as u64);
    assert!(
        read_all(&store, &digest).await == bytes,
        "read-back differs"
    );
    assert_eq!(
        store.stats().await.unwrap(),
        blob::BlobStats {
            count: 1,
            bytes: bytes.len() as u64
        }
    );
    assert_eq!(
        staged(&store),
        Vec::<String>::new(),
        "staged copy left behind"
    );
    // Another process sees it too.
    let (_guard, other) = second_handle(&store).await;
    assert!(read_all(&other, &digest).await == bytes);
    assert_eq!(other.stats().await.unwrap().count, 1);
}

async fn ranges_and_seeks(store: BlobStore) {
    let bytes = data((1 << 20) + 123, 2);
    let len = bytes.len() as u64;
    let digest = put(&store, &bytes, 1 << 16).await.digest;
    assert_eq!(
        read_range(&store, &digest, 1000..1010).await,
        &bytes[1000..1010]
    );
    assert!(read_range(&store, &digest, 0..len).await == bytes);
    assert_eq!(
        read_range(&store, &digest, len - 1..len).await,
        &bytes[bytes.len() - 1..]
    );
    assert!(read_range(&store, &digest, 7..7).await.is_empty());
    assert!(read_range(&store, &digest, len..len).await.is_empty());
    let (_, total) = store.open_range(&digest, 5..6).await.unwrap();
    assert_eq!(total, len, "open_range reports the whole length");
    // A reversed range (start after end) is refused like one past the end.
    #[allow(clippy::reversed_empty_ranges)]
    let reversed = 10..5;
    for bad in [5..len + 1, len + 1..len + 2, reversed] {
        match store.open_range(&digest, bad.clone()).await {
            Err(BlobError::RangeNotSatisfiable { start, end, len: l }) => {
                assert_eq!((start, end, l), (bad.start, bad.end, len));
            }
            other => panic!("{bad:?}: {other:?}"),
        }
    }
    // Seeking a reader in the middle of a read, forwards, backwards and from the end.
    let (mut reader, _) = store.open(&digest).await.unwrap();
    let mut head = [0u8; 100];
    reader.read_exact(&mut head).await.unwrap();
    assert_eq!(&head[..], &bytes[..100]);
    reader
        .seek(std::io::SeekFrom::Start(500_000))
        .await
        .unwrap();
    let mut ten = [0u8; 10];
    reader.read_exact(&mut ten).await.unwrap();
    assert_eq!(&ten, &bytes[500_000..500_010]);
    reader.seek(std::io::SeekFrom::Current(-20)).await.unwrap();
    reader.read_exact(&mut ten).await.unwrap();
    assert_eq!(&ten, &bytes[499_990..500_000]);
    reader.seek(std::io::SeekFrom::End(-10)).await.unwrap();
    let mut tail = Vec::new();
    reader.read_to_end(&mut tail).await.unwrap();
    assert_eq!(tail, &bytes[bytes.len() - 10..]);
}

async fn absent_blobs(store: BlobStore) {
    let missing = sha(b"never stored");
    assert!(!store.exists(&missing).await.unwrap());
    assert!(matches!(store.len(&missing).await, Err(BlobError::NotFound(d)) if d == missing));
    assert!(matches!(
        store.open(&missing).await,
        Err(BlobError::NotFound(_))
    ));
    assert!(matches!(
        store.open_range(&missing, 0..1).await,
        Err(BlobError::NotFound(_))
    ));
    assert_eq!(store.recover(&missing).await.unwrap(), None);
    assert!(!store.delete(&missing).await.unwrap());
    assert_eq!(store.stats().await.unwrap(), blob::BlobStats::default());
}

async fn identical_content_is_stored_once(store: BlobStore) {
    let a = data(300_000, 3);
    let b = data(300_000, 4);
    assert!(put(&store, &a, 4096).await.created);
    let again = put(&store, &a, 77_777).await;
    assert!(
        !again.created,
        "second write of the same bytes must deduplicate"
    );
    // The same bytes through tus deduplicate too, and so does another process.
    let id = tus(&store, &a, 100_000).await;
    let info = store
        .finalize_upload(&id, Some(sha(&a)), None)
        .await
        .unwrap();
    assert!(!info.created);
    let (_guard, other) = second_handle(&store).await;
    assert!(!put(&other, &a, 1 << 20).await.created);
    assert!(put(&store, &b, 4096).await.created);
    assert_eq!(
        store.stats().await.unwrap(),
        blob::BlobStats {
            count: 2,
            bytes: 600_000
        }
    );
    assert!(read_all(&store, &sha(&a)).await == a);
    assert_eq!(staged(&store), Vec::<String>::new());
    assert!(store.delete(&sha(&a)).await.unwrap());
    assert!(!store.exists(&sha(&a)).await.unwrap());
    assert!(!store.delete(&sha(&a)).await.unwrap());
    assert_eq!(store.stats().await.unwrap().count, 1);
}

async fn bad_digest_or_length_is_rejected(store: BlobStore) {
    let bytes = data(50_000, 5);
    let real = sha(&bytes);
    let wrong = sha(b"something else");
    let mut w = store.writer().await.unwrap();
    w.write(&bytes).await.unwrap();
    match w.finish(Some(wrong), None).await {
        Err(BlobError::DigestMismatch { expected, actual }) => {
            assert_eq!((expected, actual), (wrong, real));
        }
        other => panic!("{other:?}"),
    }
    let mut w = store.writer().await.unwrap();
    w.write(&bytes).await.unwrap();
    match w.finish(Some(real), Some(49_999)).await {
        Err(BlobError::LengthMismatch { expected, actual }) => {
            assert_eq!((expected, actual), (49_999, 50_000));
        }
        other => panic!("{other:?}"),
    }
    // A tus upload with the wrong digest is refused and kept as it was.
    let id = tus(&store, &bytes, 20_000).await;
    assert!(matches!(
        store.finalize_upload(&id, Some(wrong), None).await,
        Err(BlobError::DigestMismatch { actual, .. }) if actual == real
    ));
    assert!(matches!(
        store.finalize_upload(&id, None, Some(1)).await,
        Err(BlobError::LengthMismatch {
            expected: 1,
            actual: 50_000
        })
    ));
    assert_eq!(store.uploads().offset(&id).await.unwrap(), 50_000);
    assert!(!store.exists(&real).await.unwrap());
    assert_eq!(store.stats().await.unwrap().count, 0);
    assert_eq!(staged(&store), Vec::<String>::new());
}

async fn not_visible_before_verified(store: BlobStore) {
    let bytes = data(2 << 20, 6);
    let digest = sha(&bytes);
    let mut w = store.writer().await.unwrap();
    w.write(&bytes).await.unwrap();
    // Every byte is written, but nothing was verified yet.
    assert!(!store.exists(&digest).await.unwrap());
    assert_eq!(store.stats().await.unwrap().count, 0);
    assert!(w.finish(Some(digest), None).await.unwrap().created);
    assert!(store.exists(&digest).await.unwrap());

    let other = data(2 << 20, 7);
    let id = tus(&store, &other, 1 << 20).await;
    assert!(!store.exists(&sha(&other)).await.unwrap());
    let info = store
        .finalize_upload(&id, Some(sha(&other)), Some(other.len() as u64))
        .await
        .unwrap();
    assert!(info.created);
    assert!(read_all(&store, &sha(&other)).await == other);
    // A dropped writer leaves nothing.
    let third = data(10_000, 8);
    let mut w = store.writer().await.unwrap();
    w.write(&third).await.unwrap();
    drop(w);
    assert!(!store.exists(&sha(&third)).await.unwrap());
    assert_eq!(store.stats().await.unwrap().count, 2);
}

async fn concurrent_writers_of_one_blob_create_it_once(store: BlobStore) {
    let bytes = std::sync::Arc::new(data(1 << 20, 9));
    let digest = sha(&bytes);
    let mut tasks = Vec::new();
    for i in 0..8usize {
        let (store, bytes) = (store.clone(), bytes.clone());
        tasks.push(tokio::spawn(async move {
            if i % 2 == 0 {
                put(&store, &bytes, 65_536 + i).await
            } else {
                let id = tus(&store, &bytes, 300_000 + i).await;
                store
                    .finalize_upload(&id, Some(sha(&bytes)), None)
                    .await
                    .unwrap()
            }
        }));
    }
    let mut created = 0;
    for t in tasks {
        let info = t.await.unwrap();
        assert_eq!((info.digest, info.len), (digest, bytes.len() as u64));
        created += usize::from(info.created);
    }
    assert_eq!(created, 1, "exactly one writer creates the blob");
    assert!(read_all(&store, &digest).await == *bytes);
    assert_eq!(store.stats().await.unwrap().count, 1);
    assert_eq!(staged(&store), Vec::<String>::new());
}

async fn large_blob_in_parts(store: BlobStore) {
    // Past the single-PUT limit, so S3 takes it as a multipart upload.
    let bytes = data(blob::s3::SINGLE_PUT_MAX as usize + (4 << 20) + 5, 10);
    let digest = sha(&bytes);
    let id = tus(&store, &bytes, 7 << 20).await;
    let info = store
        .finalize_upload(&id, Some(digest), Some(bytes.len() as u64))
        .await
        .unwrap();
    assert!(info.created);
    assert!(read_all(&store, &digest).await == bytes);
    // Across the first part boundary (16 MiB).
    let at = 16u64 << 20;
    assert_eq!(
        read_range(&store, &digest, at - 3..at + 3).await,
        &bytes[at as usize - 3..at as usize + 3]
    );
    let mut w = store.writer().await.unwrap();
    w.write(&bytes).await.unwrap();
    assert!(!w.finish(Some(digest), None).await.unwrap().created);
    assert_eq!(staged(&store), Vec::<String>::new());
}

async fn empty_blob(store: BlobStore) {
    let w = store.writer().await.unwrap();
    let info = w.finish(Some(sha(b"")), Some(0)).await.unwrap();
    assert!(info.created);
    assert_eq!(store.len(&info.digest).await.unwrap(), 0);
    assert!(read_all(&store, &info.digest).await.is_empty());
    assert!(read_range(&store, &info.digest, 0..0).await.is_empty());
}

async fn staged_blob_is_published_on_recovery(store: BlobStore) {
    // A process that verified an upload (`UploadArea::finalize`) and stopped before publishing
    // it: the next start, or a recovery of that upload, publishes it.
    let bytes = data(100_000, 11);
    let digest = sha(&bytes);
    let id = tus(&store, &bytes, 30_000).await;
    let info = store
        .uploads()
        .finalize(&id, Some(digest), None)
        .await
        .unwrap();
    assert_eq!(info.digest, digest);
    let sent = store.publish_leftovers().await.unwrap();
    assert!(store.exists(&digest).await.unwrap());
    assert!(read_all(&store, &digest).await == bytes);
    match store {
        BlobStore::S3(_) => assert_eq!(sent, 1),
        _ => assert_eq!(sent, 0, "the local store publishes as it verifies"),
    }
    // The same through `recover`, which an upload's status check uses.
    let more = data(100_000, 12);
    let id = tus(&store, &more, 100_000).await;
    store.uploads().finalize(&id, None, None).await.unwrap();
    assert_eq!(store.recover(&sha(&more)).await.unwrap(), Some(100_000));
    assert!(read_all(&store, &sha(&more)).await == more);
    assert_eq!(staged(&store), Vec::<String>::new());
    assert_eq!(store.publish_leftovers().await.unwrap(), 0);
}
