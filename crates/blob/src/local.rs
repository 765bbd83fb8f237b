//! `LocalStore`: the local-filesystem backend — layout, temp files, publishing, reads, stats.
//!
//! Layout under the root: `sha256/ab/cd/<64 hex>` (blobs), `tmp/` (writers' temp files),
//! `uploads/` (resumable uploads). All three share one filesystem, so publishing is a link,
//! never a copy. Paths are built only from a [`Sha256Digest`] or an [`UploadId`], never from
//! client strings. It knows nothing of HTTP or SQL.

use std::collections::HashMap;
use std::fs::{self, File, OpenOptions};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use sha2::Sha256;

use crate::error::{BlobError, Result, io_err};
use crate::sink::{Sink, SpaceWatch, ensure_space};
use crate::upload::{UploadArea, UploadId};
use crate::writer::{BlobWriter, TempPath};
use crate::{BlobReader, BlobStats, Sha256Digest, StoreConfig};

/// A blob store on a local filesystem. Cheap to clone (one `Arc`).
#[derive(Debug, Clone)]
pub struct LocalStore {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    root: PathBuf,
    blobs: PathBuf,
    tmp: PathBuf,
    uploads: PathBuf,
    min_free_bytes: u64,
    direct_io: bool,
    tmp_counter: AtomicU64,
    stats: StatsCell,
    /// Running SHA-256 per upload, valid for the byte count it records (see `upload.rs`).
    upload_hashes: Mutex<HashMap<UploadId, (u64, HashState)>>,
}

/// An upload's running hash: ready, or still catching up on its own thread.
#[derive(Debug)]
pub(crate) enum HashState {
    Ready(Sha256),
    Pending(crate::sink::PendingHash),
}

impl HashState {
    /// The hash, waiting for it if it is still being computed.
    pub(crate) fn resolve(self) -> Option<Sha256> {
        match self {
            Self::Ready(h) => Some(h),
            Self::Pending(p) => p.wait(),
        }
    }
}

/// Blob count and bytes: one lazy scan on first use, then adjusted by this process's own
/// creations and deletions. A blob published or deleted while that first scan runs may be
/// missed, and other processes' changes are not seen; it is a metrics gauge, not an inventory.
#[derive(Debug, Default)]
struct StatsCell {
    scanned: tokio::sync::OnceCell<()>,
    count: AtomicI64,
    bytes: AtomicI64,
}

pub(crate) async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T> + Send + 'static,
) -> Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| BlobError::Io {
            op: "run blocking task",
            path: PathBuf::new(),
            source: e.into(),
        })?
}

/// `fsync` of a directory, so that entries created or removed in it survive a crash.
pub(crate) fn sync_dir(dir: &Path) -> Result<()> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| io_err("fsync directory", dir, e))
}

/// Creates `dir` if missing; if it was created, syncs `parent` so the new entry is durable.
fn ensure_dir(dir: &Path, parent: &Path) -> Result<()> {
    match fs::create_dir(dir) {
        Ok(()) => sync_dir(parent),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(io_err("create directory", dir, e)),
    }
}

impl LocalStore {
    /// Opens (creating if needed) a store at `config.root`. Does not clean `tmp/`: call
    /// [`LocalStore::cleanup_tmp`] at start-up.
    pub async fn open(config: StoreConfig) -> Result<Self> {
        let StoreConfig {
            root,
            min_free_bytes,
            direct_io,
        } = config;
        let inner = Inner {
            blobs: root.join("sha256"),
            tmp: root.join("tmp"),
            uploads: root.join("uploads"),
            root,
            min_free_bytes,
            direct_io,
            tmp_counter: AtomicU64::new(0),
            stats: StatsCell::default(),
            upload_hashes: Mutex::new(HashMap::new()),
        };
        let inner = blocking(move || {
            fs::create_dir_all(&inner.root)
                .map_err(|e| io_err("create directory", &inner.root, e))?;
            for dir in [&inner.blobs, &inner.tmp, &inner.uploads] {
                ensure_dir(dir, &inner.root)?;
            }
            Ok(inner)
        })
        .await?;
        Ok(Self {
            inner: Arc::new(inner),
        })
    }

    /// The root directory.
    pub fn root(&self) -> &Path {
        &self.inner.root
    }

    /// The configured headroom in bytes.
    pub fn min_free_bytes(&self) -> u64 {
        self.inner.min_free_bytes
    }

    /// Whether uploads may write with `O_DIRECT` (see `direct.rs`).
    pub(crate) fn direct_io(&self) -> bool {
        self.inner.direct_io
    }

    /// Where the blob with this digest lives (it may not exist). For tools that need a path,
    /// such as a media decoder; read-only use only.
    pub fn path_of(&self, digest: &Sha256Digest) -> PathBuf {
        let hex = digest.to_hex();
        self.inner
            .blobs
            .join(&hex[0..2])
            .join(&hex[2..4])
            .join(&hex)
    }

    pub(crate) fn uploads_dir(&self) -> &Path {
        &self.inner.uploads
    }

    pub(crate) fn upload_hashes(&self) -> &Mutex<HashMap<UploadId, (u64, HashState)>> {
        &self.inner.upload_hashes
    }

    pub(crate) fn space_watch(&self) -> SpaceWatch {
        SpaceWatch::new(self.inner.root.clone(), self.inner.min_free_bytes)
    }

    /// Fails with [`BlobError::InsufficientStorage`] unless `min_free_bytes + incoming` bytes are
    /// free. `incoming` is what the caller is about to store (`Content-Length`, `Upload-Length`),
    /// or 0 if unknown; lets the HTTP layer answer 507 before reading a body.
    pub async fn check_space(&self, incoming: u64) -> Result<()> {
        let (root, min_free) = (self.inner.root.clone(), self.inner.min_free_bytes);
        blocking(move || ensure_space(&root, min_free, incoming)).await
    }

    /// Removes every file in `tmp/` and returns how many. Call at start-up, before any writer
    /// exists: temp files of writers still running in another process on this root would go too.
    pub async fn cleanup_tmp(&self) -> Result<usize> {
        let tmp = self.inner.tmp.clone();
        blocking(move || {
            let mut removed = 0;
            let entries = fs::read_dir(&tmp).map_err(|e| io_err("list", &tmp, e))?;
            for entry in entries {
                let entry = entry.map_err(|e| io_err("list", &tmp, e))?;
                let path = entry.path();
                match fs::remove_file(&path) {
                    Ok(()) => removed += 1,
                    Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                    Err(e) => return Err(io_err("remove", path, e)),
                }
            }
            Ok(removed)
        })
        .await
    }

    /// A new streaming writer; fails with `InsufficientStorage` if the headroom is already gone.
    pub async fn writer(&self) -> Result<BlobWriter> {
        let n = self.inner.tmp_counter.fetch_add(1, Ordering::Relaxed);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        // Unique per process by the counter and across processes by the pid; `create_new`
        // makes any collision an error rather than a shared file.
        let path = self
            .inner
            .tmp
            .join(format!("{}-{n}-{nanos}.part", std::process::id()));
        let (root, min_free) = (self.inner.root.clone(), self.inner.min_free_bytes);
        let (file, temp) = blocking(move || {
            ensure_space(&root, min_free, 0)?;
            let file = OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
                .map_err(|e| io_err("create", &path, e))?;
            Ok((file, TempPath::new(path)))
        })
        .await?;
        let sink = Sink::new(
            file,
            Some(sha2::Digest::new()),
            0,
            temp.path().to_owned(),
            self.space_watch(),
        );
        Ok(BlobWriter::local(self.clone(), sink, temp))
    }

    /// Makes the fully written, synced file `src` visible as blob `digest`, unless that blob
    /// already exists (then returns `false` and leaves it untouched). Blocking. Does not remove
    /// `src`. Uses `link`, which never replaces an existing name, so concurrent writers of the
    /// same content agree on exactly one `created = true`.
    pub(crate) fn publish_blocking(
        &self,
        src: &Path,
        digest: &Sha256Digest,
        len: u64,
    ) -> Result<bool> {
        let dest = self.path_of(digest);
        let Some(d2) = dest.parent() else {
            return Err(io_err(
                "publish",
                &dest,
                io::Error::other("blob path has no parent"),
            ));
        };
        let Some(d1) = d2.parent() else {
            return Err(io_err(
                "publish",
                &dest,
                io::Error::other("blob path has no grandparent"),
            ));
        };
        ensure_dir(d1, &self.inner.blobs)?;
        ensure_dir(d2, d1)?;
        match fs::hard_link(src, &dest) {
            Ok(()) => {
                sync_dir(d2)?;
                self.inner.stats.add(1, len);
                Ok(true)
            }
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => Ok(false),
            Err(e) => Err(io_err("link", dest, e)),
        }
    }

    /// Opens a blob for reading; returns the reader and the blob's length.
    pub async fn open_blob(&self, digest: &Sha256Digest) -> Result<(BlobReader, u64)> {
        let path = self.path_of(digest);
        let file = match tokio::fs::File::open(&path).await {
            Ok(f) => f,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                return Err(BlobError::NotFound(*digest));
            }
            Err(e) => return Err(io_err("open", path, e)),
        };
        let len = file
            .metadata()
            .await
            .map_err(|e| io_err("stat", &path, e))?
            .len();
        Ok((BlobReader::Local(file), len))
    }

    /// Whether the blob exists.
    pub async fn exists(&self, digest: &Sha256Digest) -> Result<bool> {
        let path = self.path_of(digest);
        tokio::fs::try_exists(&path)
            .await
            .map_err(|e| io_err("stat", path, e))
    }

    /// The blob's length in bytes, or `NotFound`.
    pub async fn len(&self, digest: &Sha256Digest) -> Result<u64> {
        let path = self.path_of(digest);
        match tokio::fs::metadata(&path).await {
            Ok(m) => Ok(m.len()),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Err(BlobError::NotFound(*digest)),
            Err(e) => Err(io_err("stat", path, e)),
        }
    }

    /// Deletes the blob; returns whether it existed. Readers that already opened it keep
    /// reading the old bytes (POSIX unlink semantics).
    pub async fn delete(&self, digest: &Sha256Digest) -> Result<bool> {
        let path = self.path_of(digest);
        let this = self.clone();
        blocking(move || {
            let len = match fs::metadata(&path) {
                Ok(m) => m.len(),
                Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(false),
                Err(e) => return Err(io_err("stat", path, e)),
            };
            match fs::remove_file(&path) {
                Ok(()) => {}
                Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(false),
                Err(e) => return Err(io_err("remove", path, e)),
            }
            if let Some(dir) = path.parent() {
                sync_dir(dir)?;
            }
            this.inner.stats.add(-1, len);
            Ok(true)
        })
        .await
    }

    /// Blob count and total bytes. The first call scans `sha256/` on the blocking pool; later
    /// calls are two atomic loads. See `StatsCell` for the (gauge-grade) consistency.
    pub async fn stats(&self) -> Result<BlobStats> {
        let this = self.clone();
        self.inner
            .stats
            .scanned
            .get_or_try_init(|| async move {
                let blobs = this.inner.blobs.clone();
                let (count, bytes) = blocking(move || scan(&blobs)).await?;
                this.inner.stats.count.fetch_add(count, Ordering::Relaxed);
                this.inner.stats.bytes.fetch_add(bytes, Ordering::Relaxed);
                Ok::<(), BlobError>(())
            })
            .await?;
        let s = &self.inner.stats;
        Ok(BlobStats {
            count: u64::try_from(s.count.load(Ordering::Relaxed)).unwrap_or(0),
            bytes: u64::try_from(s.bytes.load(Ordering::Relaxed)).unwrap_or(0),
        })
    }

    /// The resumable-upload area of this store.
    pub fn upload_area(&self) -> UploadArea {
        UploadArea::new(self.clone())
    }
}

impl StatsCell {
    /// Applies a change made by this process. Before the first scan there is nothing to adjust:
    /// the scan will see the change itself.
    fn add(&self, count: i64, len: u64) {
        if !self.scanned.initialized() {
            return;
        }
        let bytes = i64::try_from(len).unwrap_or(i64::MAX);
        self.count.fetch_add(count, Ordering::Relaxed);
        self.bytes
            .fetch_add(if count < 0 { -bytes } else { bytes }, Ordering::Relaxed);
    }
}

/// Counts files and bytes in the two-level fan-out under `blobs`.
fn scan(blobs: &Path) -> Result<(i64, i64)> {
    let (mut count, mut bytes) = (0i64, 0i64);
    let list = |dir: &Path| fs::read_dir(dir).map_err(|e| io_err("list", dir, e));
    for d1 in list(blobs)? {
        let d1 = d1.map_err(|e| io_err("list", blobs, e))?.path();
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
                let meta = f.metadata().map_err(|e| io_err("stat", f.path(), e))?;
                if meta.is_file() {
                    count += 1;
                    bytes = bytes.saturating_add(i64::try_from(meta.len()).unwrap_or(i64::MAX));
                }
            }
        }
    }
    Ok((count, bytes))
}
