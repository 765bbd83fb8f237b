//! `S3Store`: blobs in an S3-compatible object store, staged and verified on local disk first.
//!
//! Nothing reaches S3 before it was verified. Writers and tus uploads land in a local
//! [`LocalStore`] (the staging area under the data directory), which checks length and SHA-256
//! and links the file into its own `sha256/` tree exactly as the local backend does. Only then
//! is the file sent to S3 under its content key `PREFIX/sha256/ab/cd/<64 hex>`, re-hashed as it
//! is read, and the staged copy removed. A staged copy left by a crash is sent at start-up
//! ([`S3Store::publish_leftovers`]). This module speaks S3 through `object_store`; it knows
//! nothing of the server's HTTP API or of SQL.
//!
//! **How a blob becomes visible.** Staging on local disk and then publishing was chosen over
//! streaming client bytes straight into a multipart upload because the tus area must be local
//! anyway (an upload's offset is the length of its file) and one path then serves both the tus
//! uploads and the streaming writer. Publishing:
//! - up to [`SINGLE_PUT_MAX`]: one `PUT` with `If-None-Match: *` (`PutMode::Create`). S3 makes
//!   the object visible whole or not at all and refuses to replace an existing one (412), which
//!   is reported as `created: false`.
//! - larger: a multipart upload straight to the content key, completed only after the bytes
//!   sent hashed to the digest again. S3 shows a multipart object only once
//!   `CompleteMultipartUpload` succeeds, so no partial blob is ever visible; a failed check
//!   aborts the upload. `object_store` cannot send `If-None-Match` with the completion, so a
//!   `HEAD` just before completing skips a blob another process published meanwhile; two
//!   processes racing on one large blob can still both complete, and then the later write
//!   replaces an object with identical, verified bytes. (A staging key plus a conditional copy
//!   would close that window, but doubles the S3-side writes and copies are limited to 5 GiB a
//!   request.)
//! - within one process, publications of one digest are serialised, so concurrent writers of
//!   the same content see exactly one `created: true`.
//!
//! **Checksums.** Every PUT and part carries `x-amz-checksum-sha256`, which the server checks
//! against the bytes it received (for a single PUT that is the blob's own digest), on top of
//! SigV4's signed payload hash. `s3s-fs`, the server the tests run against, checks it too.
//!
//! **Timeouts.** Requests with a bounded size (PUT, parts, HEAD, LIST, DELETE) keep
//! `object_store`'s request timeout (30 s unless `AWS_TIMEOUT` says otherwise). GETs are read at
//! the pace of the client downloading the blob, so they use a second client without an overall
//! request timeout (its connect timeout stays).

use std::collections::HashMap;
use std::fmt;
use std::fs;
use std::io::{self, Read as _};
use std::ops::Range;
use std::path::{Path as FsPath, PathBuf};
use std::pin::Pin;
use std::str::FromStr;
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, ready};

use bytes::Bytes;
use futures_util::future::BoxFuture;
use futures_util::stream::{BoxStream, StreamExt as _, TryStreamExt as _};
use object_store::aws::{AmazonS3Builder, Checksum};
use object_store::path::Path as Key;
use object_store::{
    ClientConfigKey, ClientOptions, GetOptions, GetRange, GetResult, ObjectStore, ObjectStoreExt,
    PutMode, PutPayload, WriteMultipart,
};
use sha2::{Digest as _, Sha256};
use tokio::io::{AsyncRead, AsyncSeek, ReadBuf};
use tokio_util::io::StreamReader;

use crate::error::{BlobError, Result, io_err};
use crate::local::{LocalStore, blocking};
use crate::{BlobInfo, BlobReader, BlobStats, Sha256Digest, StoreConfig};

/// Blobs up to this size are published with one conditional `PUT` (read into memory whole);
/// larger ones with a multipart upload.
pub const SINGLE_PUT_MAX: u64 = 16 << 20;
/// Smallest multipart part; parts grow for very large blobs so that at most 9,000 are needed
/// (S3 allows 10,000).
const MIN_PART: u64 = 16 << 20;
const MAX_PARTS: u64 = 9_000;
/// Parts of one upload in flight at once.
const PARTS_IN_FLIGHT: usize = 4;
/// How much of a staged file is read and hashed at a time.
const READ_CHUNK: usize = 8 << 20;

/// The environment variable naming an S3 location for tests, e.g. `s3://orchesis-test`, with the
/// endpoint and keys in the standard `AWS_*` variables. Tests of the S3 backend run only when
/// it is set (`.ci/run` starts a local S3 server and sets it).
pub const TEST_S3_URL_VAR: &str = "ORCHESIS_TEST_S3_URL";

/// A bucket and a key prefix, parsed from `s3://bucket` or `s3://bucket/some/prefix`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct S3Location {
    bucket: String,
    prefix: Key,
}

/// Why a string is not an `s3://bucket/prefix` URL.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum S3LocationError {
    /// Another scheme, or none.
    #[error("a blob URL has the form s3://bucket/prefix")]
    NotS3,
    /// Not a valid S3 bucket name.
    #[error(
        "bucket name `{0}` is not valid: 3 to 63 characters of a-z, 0-9, `.` and `-`, starting and ending with a letter or digit"
    )]
    Bucket(String),
    /// Not a valid object key prefix.
    #[error("key prefix `{prefix}` is not valid: {reason}")]
    Prefix {
        /// The prefix given.
        prefix: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl S3Location {
    /// The bucket name.
    pub fn bucket(&self) -> &str {
        &self.bucket
    }

    /// The key prefix (empty for the bucket's root).
    pub fn prefix(&self) -> &str {
        self.prefix.as_ref()
    }

    /// The same bucket with `segment` appended to the prefix (tests give each store its own).
    pub fn child(&self, segment: &str) -> Result<Self, S3LocationError> {
        format!("{self}/{segment}").parse()
    }
}

impl FromStr for S3Location {
    type Err = S3LocationError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let rest = s.strip_prefix("s3://").ok_or(S3LocationError::NotS3)?;
        let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
        let edge_ok =
            |c: Option<char>| c.is_some_and(|c| c.is_ascii_lowercase() || c.is_ascii_digit());
        if !(3..=63).contains(&bucket.len())
            || !bucket
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '.' || c == '-')
            || !edge_ok(bucket.chars().next())
            || !edge_ok(bucket.chars().last())
        {
            return Err(S3LocationError::Bucket(bucket.to_owned()));
        }
        let trimmed = prefix.trim_matches('/');
        if trimmed.contains(['?', '#']) {
            return Err(S3LocationError::Prefix {
                prefix: prefix.to_owned(),
                reason: "`?` and `#` are not allowed".to_owned(),
            });
        }
        let prefix = Key::parse(trimmed).map_err(|e| S3LocationError::Prefix {
            prefix: prefix.to_owned(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            bucket: bucket.to_owned(),
            prefix,
        })
    }
}

impl fmt::Display for S3Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.prefix.as_ref().is_empty() {
            write!(f, "s3://{}", self.bucket)
        } else {
            write!(f, "s3://{}/{}", self.bucket, self.prefix)
        }
    }
}

/// Blobs in an S3 bucket, staged in a local store. Cheap to clone (one `Arc`).
#[derive(Debug, Clone)]
pub struct S3Store {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    location: S3Location,
    /// For requests of bounded size: PUT, parts, HEAD, LIST, DELETE.
    store: Arc<dyn ObjectStore>,
    /// For GETs, whose bodies are read as fast as a downloading client reads: no overall timeout.
    reads: Arc<dyn ObjectStore>,
    staging: LocalStore,
    /// One lock per digest being published, so this process publishes each blob once.
    publishing: Mutex<HashMap<Sha256Digest, Arc<tokio::sync::Mutex<()>>>>,
    stats: Stats,
}

/// Blob count and bytes: one listing on first use, then adjusted by this process's own
/// publications and deletions (a metrics gauge, like the local store's).
#[derive(Debug, Default)]
struct Stats {
    listed: tokio::sync::OnceCell<()>,
    count: AtomicI64,
    bytes: AtomicI64,
}

impl Stats {
    fn add(&self, count: i64, len: u64) {
        if !self.listed.initialized() {
            return;
        }
        let bytes = i64::try_from(len).unwrap_or(i64::MAX);
        self.count.fetch_add(count, Ordering::Relaxed);
        self.bytes
            .fetch_add(if count < 0 { -bytes } else { bytes }, Ordering::Relaxed);
    }
}

fn remote(op: &'static str, key: &Key, source: object_store::Error) -> BlobError {
    BlobError::ObjectStore {
        op,
        key: key.to_string(),
        source,
    }
}

/// The HTTP client options named by `AWS_*` variables, read by the rule
/// `AmazonS3Builder::from_env` uses (`AWS_ALLOW_HTTP` → `allow_http`, …). Needed because the read
/// client replaces its options to drop the request timeout, which would otherwise also drop
/// those `from_env` had set.
fn client_options_from_env() -> ClientOptions {
    let mut options = ClientOptions::new();
    for (key, value) in std::env::vars() {
        let Some(name) = key.strip_prefix("AWS_") else {
            continue;
        };
        if let Ok(k) = name.to_ascii_lowercase().parse::<ClientConfigKey>() {
            options = options.with_config(k, value);
        }
    }
    options
}

/// Part size for a multipart upload of `len` bytes: at least 16 MiB, whole MiB, at most 9,000 parts.
fn part_size(len: u64) -> usize {
    let needed = len.div_ceil(MAX_PARTS).div_ceil(1 << 20) << 20;
    usize::try_from(needed.max(MIN_PART)).unwrap_or(usize::MAX)
}

/// Reads until `buf` is full or the file ends; returns the bytes read.
fn read_full(file: &mut fs::File, buf: &mut [u8], path: &FsPath) -> Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(io_err("read", path, e)),
        }
    }
    Ok(n)
}

fn check(expected: &Sha256Digest, len: u64, hasher: Sha256, actual_len: u64) -> Result<()> {
    if actual_len != len {
        return Err(BlobError::LengthMismatch {
            expected: len,
            actual: actual_len,
        });
    }
    let actual = Sha256Digest::from_bytes(hasher.finalize().into());
    if actual != *expected {
        return Err(BlobError::DigestMismatch {
            expected: *expected,
            actual,
        });
    }
    Ok(())
}

impl S3Store {
    /// Connects to the bucket of `location` with the standard AWS environment (`AWS_ACCESS_KEY_ID`,
    /// `AWS_SECRET_ACCESS_KEY`, `AWS_REGION`, `AWS_ENDPOINT_URL`, `AWS_ALLOW_HTTP`, …), opens the
    /// staging store at `staging.root`, and lists the prefix once so that a wrong endpoint,
    /// bucket or key fails here rather than on the first upload.
    pub async fn open(location: S3Location, staging: StoreConfig) -> Result<Self> {
        let staging = LocalStore::open(staging).await?;
        let builder = AmazonS3Builder::from_env()
            .with_bucket_name(location.bucket.clone())
            .with_checksum_algorithm(Checksum::SHA256);
        let root_key = location.prefix.clone();
        let store = builder
            .clone()
            .build()
            .map_err(|e| remote("configure", &root_key, e))?;
        let reads = builder
            .with_client_options(client_options_from_env().with_timeout_disabled())
            .build()
            .map_err(|e| remote("configure", &root_key, e))?;
        let this = Self {
            inner: Arc::new(Inner {
                location,
                store: Arc::new(store),
                reads: Arc::new(reads),
                staging,
                publishing: Mutex::new(HashMap::new()),
                stats: Stats::default(),
            }),
        };
        this.inner
            .store
            .list_with_delimiter(Some(&root_key))
            .await
            .map_err(|e| remote("list", &root_key, e))?;
        Ok(this)
    }

    /// The bucket and prefix.
    pub fn location(&self) -> &S3Location {
        &self.inner.location
    }

    /// The local staging store (writers' temp files, tus uploads, blobs verified but not yet sent).
    pub fn staging(&self) -> &LocalStore {
        &self.inner.staging
    }

    /// The object key of a blob: `PREFIX/sha256/ab/cd/<64 hex>`, built only from the digest.
    pub fn key_of(&self, digest: &Sha256Digest) -> Key {
        let hex = digest.to_hex();
        self.inner
            .location
            .prefix
            .clone()
            .join("sha256")
            .join(&hex[0..2])
            .join(&hex[2..4])
            .join(hex.as_str())
    }

    /// The blob's length, or `None` if S3 has no such object.
    async fn head(&self, digest: &Sha256Digest) -> Result<Option<u64>> {
        let key = self.key_of(digest);
        match self.inner.store.head(&key).await {
            Ok(meta) => Ok(Some(meta.size)),
            Err(object_store::Error::NotFound { .. }) => Ok(None),
            Err(e) => Err(remote("head", &key, e)),
        }
    }

    /// Whether the blob exists.
    pub async fn exists(&self, digest: &Sha256Digest) -> Result<bool> {
        Ok(self.head(digest).await?.is_some())
    }

    /// The blob's length in bytes, or `NotFound`.
    pub async fn len(&self, digest: &Sha256Digest) -> Result<u64> {
        self.head(digest).await?.ok_or(BlobError::NotFound(*digest))
    }

    /// Opens a blob for streaming: one GET, whose body is read as the reader is.
    pub async fn open_blob(&self, digest: &Sha256Digest) -> Result<(BlobReader, u64)> {
        let key = self.key_of(digest);
        let got = match self.inner.reads.get_opts(&key, GetOptions::default()).await {
            Ok(got) => got,
            Err(object_store::Error::NotFound { .. }) => return Err(BlobError::NotFound(*digest)),
            Err(e) => return Err(remote("get", &key, e)),
        };
        let len = got.meta.size;
        let reader = RemoteReader::streaming(self.inner.reads.clone(), key, got, len);
        Ok((BlobReader::Remote(reader), len))
    }

    /// A reader of `range` of the blob (one bounded GET, issued on the first read) and the
    /// blob's length. `RangeNotSatisfiable` unless the range lies within the blob.
    pub async fn open_range(
        &self,
        digest: &Sha256Digest,
        range: Range<u64>,
    ) -> Result<(BlobReader, u64)> {
        let len = self.len(digest).await?;
        crate::check_range(&range, len)?;
        let reader = RemoteReader::new(self.inner.reads.clone(), self.key_of(digest), range, len);
        Ok((BlobReader::Remote(reader), len))
    }

    /// Deletes the blob; returns whether it existed.
    pub async fn delete(&self, digest: &Sha256Digest) -> Result<bool> {
        let Some(len) = self.head(digest).await? else {
            return Ok(false);
        };
        let key = self.key_of(digest);
        match self.inner.store.delete(&key).await {
            Ok(()) => {}
            Err(object_store::Error::NotFound { .. }) => return Ok(false),
            Err(e) => return Err(remote("delete", &key, e)),
        }
        self.inner.stats.add(-1, len);
        Ok(true)
    }

    /// Blob count and bytes under the prefix: the first call lists them, later calls are two
    /// atomic loads (see `Stats`).
    pub async fn stats(&self) -> Result<BlobStats> {
        let inner = &self.inner;
        inner
            .stats
            .listed
            .get_or_try_init(|| async {
                let root = inner.location.prefix.clone().join("sha256");
                let mut list = inner.store.list(Some(&root));
                let (mut count, mut bytes) = (0i64, 0i64);
                while let Some(meta) = list.next().await {
                    let meta = meta.map_err(|e| remote("list", &root, e))?;
                    if meta
                        .location
                        .filename()
                        .is_some_and(|n| Sha256Digest::from_hex(n).is_ok())
                    {
                        count += 1;
                        bytes = bytes.saturating_add(i64::try_from(meta.size).unwrap_or(i64::MAX));
                    }
                }
                inner.stats.count.fetch_add(count, Ordering::Relaxed);
                inner.stats.bytes.fetch_add(bytes, Ordering::Relaxed);
                Ok::<(), BlobError>(())
            })
            .await?;
        Ok(BlobStats {
            count: u64::try_from(inner.stats.count.load(Ordering::Relaxed)).unwrap_or(0),
            bytes: u64::try_from(inner.stats.bytes.load(Ordering::Relaxed)).unwrap_or(0),
        })
    }

    /// Sends the blob `digest` (`len` bytes), verified and staged in the local store, to S3,
    /// unless S3 already has it, then removes the staged copy. `created` tells whether this
    /// call put it there. The staged copy stays if sending fails, for a retry or the next start.
    pub(crate) async fn publish_staged(&self, digest: &Sha256Digest, len: u64) -> Result<BlobInfo> {
        let lock = {
            let mut map = self
                .inner
                .publishing
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            map.entry(*digest).or_default().clone()
        };
        let guard = lock.lock().await;
        let result = self.publish_locked(digest, len).await;
        drop(guard);
        {
            let mut map = self
                .inner
                .publishing
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            // The map's copy and ours: nobody else is waiting, so the entry can go.
            if Arc::strong_count(&lock) == 2 {
                map.remove(digest);
            }
        }
        result
    }

    async fn publish_locked(&self, digest: &Sha256Digest, len: u64) -> Result<BlobInfo> {
        let created = match self.head(digest).await? {
            Some(existing) if existing == len => false,
            existing => {
                if let Some(existing) = existing {
                    // Only a damaged bucket has an object of the wrong length under a content key;
                    // the verified bytes repair it.
                    tracing::warn!(
                        key = %self.key_of(digest),
                        existing,
                        len,
                        "replacing an object of the wrong length"
                    );
                }
                let path = self.inner.staging.path_of(digest);
                self.upload(&path, digest, len, existing.is_some()).await?
            }
        };
        self.inner.staging.delete(digest).await?;
        if created {
            self.inner.stats.add(1, len);
        }
        Ok(BlobInfo {
            digest: *digest,
            len,
            created,
        })
    }

    /// Sends the staged file at `path` to the content key (see the module docs for how);
    /// returns `false` if an object was already there. `replace` overwrites an existing object.
    async fn upload(
        &self,
        path: &FsPath,
        digest: &Sha256Digest,
        len: u64,
        replace: bool,
    ) -> Result<bool> {
        let key = self.key_of(digest);
        if len <= SINGLE_PUT_MAX {
            let (p, d) = (path.to_owned(), *digest);
            let bytes = blocking(move || {
                let bytes = fs::read(&p).map_err(|e| io_err("read", &p, e))?;
                check(&d, len, Sha256::new_with_prefix(&bytes), bytes.len() as u64)?;
                Ok(Bytes::from(bytes))
            })
            .await?;
            let mode = if replace {
                PutMode::Overwrite
            } else {
                PutMode::Create
            };
            return match self
                .inner
                .store
                .put_opts(&key, PutPayload::from(bytes), mode.into())
                .await
            {
                Ok(_) => Ok(true),
                Err(object_store::Error::AlreadyExists { .. }) => Ok(false),
                Err(e) => Err(remote("put", &key, e)),
            };
        }
        let upload = self
            .inner
            .store
            .put_multipart(&key)
            .await
            .map_err(|e| remote("start multipart upload of", &key, e))?;
        let mut parts = WriteMultipart::new_with_chunk_size(upload, part_size(len));
        match self.send_parts(&mut parts, path, digest, len, &key).await {
            Ok(()) => {}
            Err(e) => {
                let _ = parts.abort().await;
                return Err(e);
            }
        }
        // Narrows the window in which two processes both publish one large blob.
        if !replace && self.head(digest).await? == Some(len) {
            let _ = parts.abort().await;
            return Ok(false);
        }
        parts
            .finish()
            .await
            .map_err(|e| remote("complete multipart upload of", &key, e))?;
        Ok(true)
    }

    /// Reads the staged file into the multipart upload, hashing it as it goes; fails (and
    /// sends nothing more) if the bytes are not the verified blob.
    async fn send_parts(
        &self,
        parts: &mut WriteMultipart,
        path: &FsPath,
        digest: &Sha256Digest,
        len: u64,
        key: &Key,
    ) -> Result<()> {
        let p = path.to_owned();
        let file = blocking(move || fs::File::open(&p).map_err(|e| io_err("open", &p, e))).await?;
        let mut state = (file, Sha256::new(), 0u64);
        loop {
            let (mut file, mut hasher, mut total) = state;
            let p: PathBuf = path.to_owned();
            let (file, hasher, total, chunk) = blocking(move || {
                let mut buf = vec![0u8; READ_CHUNK];
                let n = read_full(&mut file, &mut buf, &p)?;
                buf.truncate(n);
                hasher.update(&buf);
                total += n as u64;
                Ok((file, hasher, total, buf))
            })
            .await?;
            if chunk.is_empty() {
                return check(digest, len, hasher, total);
            }
            if total > len {
                return Err(BlobError::LengthMismatch {
                    expected: len,
                    actual: total,
                });
            }
            parts
                .wait_for_capacity(PARTS_IN_FLIGHT)
                .await
                .map_err(|e| remote("upload part of", key, e))?;
            parts.put(Bytes::from(chunk));
            state = (file, hasher, total);
        }
    }

    /// Sends every blob left verified in the staging area (by a process that stopped between
    /// verifying and sending it) and returns how many there were. Call once at start-up.
    pub async fn publish_leftovers(&self) -> Result<usize> {
        let root = self.inner.staging.root().join("sha256");
        let staged = blocking(move || staged_blobs(&root)).await?;
        let n = staged.len();
        for (digest, len) in staged {
            self.publish_staged(&digest, len).await?;
        }
        Ok(n)
    }

    /// The blob's length, first sending a staged copy if S3 lacks it; `None` if neither has it.
    pub(crate) async fn recover(&self, digest: &Sha256Digest) -> Result<Option<u64>> {
        if let Some(len) = self.head(digest).await? {
            return Ok(Some(len));
        }
        match self.inner.staging.len(digest).await {
            Ok(len) => Ok(Some(self.publish_staged(digest, len).await?.len)),
            Err(BlobError::NotFound(_)) => Ok(None),
            Err(e) => Err(e),
        }
    }
}

/// Blobs in the staging store's `sha256/ab/cd/<hex>` tree, with their lengths, sorted.
fn staged_blobs(root: &FsPath) -> Result<Vec<(Sha256Digest, u64)>> {
    let mut out = Vec::new();
    let list = |dir: &FsPath| fs::read_dir(dir).map_err(|e| io_err("list", dir, e));
    for d1 in list(root)? {
        let d1 = d1.map_err(|e| io_err("list", root, e))?.path();
        if !d1.is_dir() {
            continue;
        }
        for d2 in list(&d1)? {
            let d2 = d2.map_err(|e| io_err("list", &d1, e))?.path();
            if !d2.is_dir() {
                continue;
            }
            for f in list(&d2)? {
                let f = f.map_err(|e| io_err("list", &d2, e))?;
                let Some(digest) = f
                    .file_name()
                    .to_str()
                    .and_then(|n| Sha256Digest::from_hex(n).ok())
                else {
                    continue;
                };
                let meta = f.metadata().map_err(|e| io_err("stat", f.path(), e))?;
                if meta.is_file() {
                    out.push((digest, meta.len()));
                }
            }
        }
    }
    out.sort();
    Ok(out)
}

type Body = StreamReader<BoxStream<'static, io::Result<Bytes>>, Bytes>;

/// Reads a blob from S3: one GET from the current position to the end of the range, opened on
/// the first read and again after a seek (so `AsyncSeek` works, as range requests need).
pub struct RemoteReader {
    store: Arc<dyn ObjectStore>,
    key: Key,
    /// Next byte to return, as an offset in the blob.
    pos: u64,
    /// One past the last byte this reader returns.
    end: u64,
    /// The blob's length (for `SeekFrom::End`).
    len: u64,
    state: ReadState,
}

enum ReadState {
    Idle,
    Opening(BoxFuture<'static, object_store::Result<GetResult>>),
    Streaming(Body),
}

impl fmt::Debug for RemoteReader {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let state = match self.state {
            ReadState::Idle => "idle",
            ReadState::Opening(_) => "opening",
            ReadState::Streaming(_) => "streaming",
        };
        f.debug_struct("RemoteReader")
            .field("key", &self.key)
            .field("pos", &self.pos)
            .field("end", &self.end)
            .field("len", &self.len)
            .field("state", &state)
            .finish()
    }
}

fn body(got: GetResult) -> Body {
    StreamReader::new(got.into_stream().map_err(io::Error::other).boxed())
}

impl RemoteReader {
    fn new(store: Arc<dyn ObjectStore>, key: Key, range: Range<u64>, len: u64) -> Self {
        Self {
            store,
            key,
            pos: range.start,
            end: range.end,
            len,
            state: ReadState::Idle,
        }
    }

    /// A reader over a whole blob whose GET already answered.
    fn streaming(store: Arc<dyn ObjectStore>, key: Key, got: GetResult, len: u64) -> Self {
        let mut reader = Self::new(store, key, 0..len, len);
        reader.state = ReadState::Streaming(body(got));
        reader
    }
}

impl AsyncRead for RemoteReader {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        if buf.remaining() == 0 {
            return Poll::Ready(Ok(()));
        }
        loop {
            match &mut this.state {
                ReadState::Idle => {
                    if this.pos >= this.end {
                        return Poll::Ready(Ok(()));
                    }
                    let (store, key) = (this.store.clone(), this.key.clone());
                    let options = GetOptions {
                        range: Some(GetRange::Bounded(this.pos..this.end)),
                        ..GetOptions::default()
                    };
                    this.state =
                        ReadState::Opening(Box::pin(
                            async move { store.get_opts(&key, options).await },
                        ));
                }
                ReadState::Opening(fut) => {
                    let got = ready!(fut.as_mut().poll(cx));
                    this.state = ReadState::Idle;
                    let got = got.map_err(io::Error::other)?;
                    if got.range.start != this.pos {
                        return Poll::Ready(Err(io::Error::other(format!(
                            "object store answered from byte {} for a read from {}",
                            got.range.start, this.pos
                        ))));
                    }
                    this.state = ReadState::Streaming(body(got));
                }
                ReadState::Streaming(body) => {
                    let before = buf.filled().len();
                    if let Err(e) = ready!(Pin::new(body).poll_read(cx, buf)) {
                        this.state = ReadState::Idle;
                        return Poll::Ready(Err(e));
                    }
                    let n = (buf.filled().len() - before) as u64;
                    if n == 0 && this.pos < this.end {
                        this.state = ReadState::Idle;
                        return Poll::Ready(Err(io::Error::new(
                            io::ErrorKind::UnexpectedEof,
                            format!("object {} ended at byte {}", this.key, this.pos),
                        )));
                    }
                    this.pos += n;
                    return Poll::Ready(Ok(()));
                }
            }
        }
    }
}

impl AsyncSeek for RemoteReader {
    fn start_seek(self: Pin<&mut Self>, position: io::SeekFrom) -> io::Result<()> {
        let this = self.get_mut();
        let target = match position {
            io::SeekFrom::Start(n) => Some(n),
            io::SeekFrom::End(d) => this.len.checked_add_signed(d),
            io::SeekFrom::Current(d) => this.pos.checked_add_signed(d),
        };
        let Some(target) = target else {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "seek to a negative position",
            ));
        };
        if target != this.pos {
            // The next read opens a new GET from here.
            this.pos = target;
            this.state = ReadState::Idle;
        }
        Ok(())
    }

    fn poll_complete(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<u64>> {
        Poll::Ready(Ok(self.pos))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locations_parse_and_print() {
        let l: S3Location = "s3://orchesis-blobs".parse().unwrap();
        assert_eq!((l.bucket(), l.prefix()), ("orchesis-blobs", ""));
        assert_eq!(l.to_string(), "s3://orchesis-blobs");
        let l: S3Location = "s3://my.bucket-1/archive/2026/".parse().unwrap();
        assert_eq!((l.bucket(), l.prefix()), ("my.bucket-1", "archive/2026"));
        assert_eq!(l.to_string(), "s3://my.bucket-1/archive/2026");
        assert_eq!(
            l.child("t1").unwrap().to_string(),
            "s3://my.bucket-1/archive/2026/t1"
        );
        for bad in ["https://x/y", "s3:/abc", "file:///tmp"] {
            assert_eq!(
                bad.parse::<S3Location>(),
                Err(S3LocationError::NotS3),
                "{bad}"
            );
        }
        for bad in [
            "s3://",
            "s3://ab",
            "s3://Upper",
            "s3://-abc",
            "s3://a_b_c/x",
        ] {
            assert!(
                matches!(bad.parse::<S3Location>(), Err(S3LocationError::Bucket(_))),
                "{bad}"
            );
        }
        for bad in ["s3://abc/a//b", "s3://abc/a/../b", "s3://abc/a?x=1"] {
            assert!(
                matches!(
                    bad.parse::<S3Location>(),
                    Err(S3LocationError::Prefix { .. })
                ),
                "{bad}"
            );
        }
    }

    /// An S3 store under a fresh prefix, or `None` without a test server.
    async fn scratch(staging: &FsPath) -> Option<S3Store> {
        let Ok(url) = std::env::var(TEST_S3_URL_VAR) else {
            eprintln!("{TEST_S3_URL_VAR} not set: S3 test skipped");
            return None;
        };
        let location = url
            .parse::<S3Location>()
            .unwrap()
            .child(&format!("u-{}", uuid::Uuid::new_v4().simple()))
            .unwrap();
        let config = StoreConfig {
            root: staging.to_owned(),
            min_free_bytes: 0,
            direct_io: true,
        };
        Some(S3Store::open(location, config).await.unwrap())
    }

    fn digest_of(bytes: &[u8]) -> Sha256Digest {
        Sha256Digest::from_bytes(Sha256::digest(bytes).into())
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_conditional_put_never_replaces_an_object() {
        let dir = tempfile::tempdir().unwrap();
        let Some(store) = scratch(dir.path()).await else {
            return;
        };
        let bytes = b"content-addressed bytes".to_vec();
        let (digest, len) = (digest_of(&bytes), bytes.len() as u64);
        let path = dir.path().join("staged");
        std::fs::write(&path, &bytes).unwrap();
        assert!(store.upload(&path, &digest, len, false).await.unwrap());
        // As a second process that missed the first one's object on its HEAD would send it:
        // the server refuses (`If-None-Match: *`) and nothing is rewritten.
        assert!(!store.upload(&path, &digest, len, false).await.unwrap());
        assert_eq!(store.len(&digest).await.unwrap(), len);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn staged_bytes_that_changed_are_never_published() {
        let dir = tempfile::tempdir().unwrap();
        let Some(store) = scratch(dir.path()).await else {
            return;
        };
        let path = dir.path().join("staged");
        // Single PUT and multipart: the file no longer hashes to the digest it was verified as.
        for len in [1000usize, SINGLE_PUT_MAX as usize + 1000] {
            let good = vec![7u8; len];
            let digest = digest_of(&good);
            let mut bad = good.clone();
            bad[len / 2] ^= 1;
            std::fs::write(&path, &bad).unwrap();
            let result = store.upload(&path, &digest, len as u64, false).await;
            assert!(
                matches!(result, Err(BlobError::DigestMismatch { expected, .. }) if expected == digest),
                "{len}: {result:?}"
            );
            assert!(!store.exists(&digest).await.unwrap(), "{len}");
        }
    }

    #[test]
    fn parts_stay_within_the_part_limit() {
        assert_eq!(part_size(0), 16 << 20);
        assert_eq!(part_size(100 << 20), 16 << 20);
        for len in [1u64 << 40, (1 << 40) + 1, 5 << 40] {
            let part = part_size(len) as u64;
            assert!(len.div_ceil(part) <= MAX_PARTS, "{len}: {part}");
            assert_eq!(part % (1 << 20), 0);
        }
    }
}
