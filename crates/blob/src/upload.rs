//! Resumable uploads (tus): `UploadArea` owns `ROOT/uploads/<id>` files; `UploadFile` appends.
//!
//! An upload's offset is its file's length. Appends hold an exclusive, non-blocking `flock` on
//! the file, so a second concurrent request on one upload fails at once with `Busy`, also
//! across processes. While bytes arrive in order within one process a running SHA-256 is kept
//! in memory, so `finalize` needs no re-read; after a restart, or whenever the kept state does
//! not match the file, `finalize` hashes the file from disk. Nothing here knows tus headers.

use std::fmt;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Read as _, Seek as _, SeekFrom};
use std::path::PathBuf;
use std::str::FromStr;

use sha2::{Digest as _, Sha256};
use uuid::Uuid;

use crate::direct::DirectAppender;
use crate::error::{BlobError, Result, io_err};
use crate::local::{HashState, LocalStore, blocking, sync_dir};
use crate::sink::{HashLane, Sink, ensure_space, file_len};
use crate::{BlobInfo, Sha256Digest};

/// An upload's id: a UUID, printed hyphenated and lowercase; the only input that names an
/// upload file.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Debug)]
pub struct UploadId(Uuid);

/// A string that is not a UUID.
#[derive(Debug, Clone, thiserror::Error)]
#[error("invalid upload id: {0}")]
pub struct UploadIdParseError(#[from] uuid::Error);

impl UploadId {
    /// A fresh random (v4) id.
    pub fn new_random() -> Self {
        Self(Uuid::new_v4())
    }

    /// Wraps an existing UUID.
    pub const fn from_uuid(uuid: Uuid) -> Self {
        Self(uuid)
    }

    /// The UUID.
    pub const fn as_uuid(&self) -> &Uuid {
        &self.0
    }
}

impl FromStr for UploadId {
    type Err = UploadIdParseError;

    /// Accepts the forms `uuid::Uuid` parses (hyphenated, simple, braced, URN).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(Self(Uuid::parse_str(s)?))
    }
}

impl fmt::Display for UploadId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(&self.0.hyphenated(), f)
    }
}

/// The partial uploads of one [`LocalStore`], on the same filesystem as its blobs. Cheap to
/// clone; every handle from one store shares the in-memory hash states.
#[derive(Debug, Clone)]
pub struct UploadArea {
    store: LocalStore,
}

/// Opens an upload file and takes its exclusive lock without waiting.
fn open_locked(path: &PathBuf, id: &UploadId, write: bool) -> Result<File> {
    let file = match OpenOptions::new().read(true).write(write).open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            return Err(BlobError::UploadNotFound(*id));
        }
        Err(e) => return Err(io_err("open", path, e)),
    };
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(fs::TryLockError::WouldBlock) => Err(BlobError::Busy(*id)),
        Err(fs::TryLockError::Error(e)) => Err(io_err("lock", path, e)),
    }
}

impl UploadArea {
    pub(crate) fn new(store: LocalStore) -> Self {
        Self { store }
    }

    fn path(&self, id: &UploadId) -> PathBuf {
        self.store.uploads_dir().join(id.to_string())
    }

    /// Where `finalize` notes which blob an upload became, before it removes the upload's
    /// file: if the process dies before the caller records that, the note tells a later
    /// process (see [`UploadArea::published`]).
    fn marker_path(&self, id: &UploadId) -> PathBuf {
        self.store.uploads_dir().join(format!("{id}.published"))
    }

    /// The blob (digest and length) a finalized upload became, if `finalize` got as far as
    /// publishing it and the note was not yet removed with [`UploadArea::forget`].
    pub async fn published(&self, id: &UploadId) -> Result<Option<(Sha256Digest, u64)>> {
        let path = self.marker_path(id);
        blocking(move || {
            let text = match fs::read_to_string(&path) {
                Ok(t) => t,
                Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
                Err(e) => return Err(io_err("read", &path, e)),
            };
            let mut parts = text.split_whitespace();
            let digest = parts.next().and_then(|d| Sha256Digest::from_hex(d).ok());
            let len = parts.next().and_then(|l| l.parse::<u64>().ok());
            Ok(digest.zip(len))
        })
        .await
    }

    /// Removes the note left by `finalize`, once the caller has recorded the blob.
    pub async fn forget(&self, id: &UploadId) -> Result<()> {
        let path = self.marker_path(id);
        blocking(move || match fs::remove_file(&path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(io_err("remove", &path, e)),
        })
        .await
    }

    /// Takes the kept hash state if it describes exactly `len` bytes.
    /// The running hash of an upload whose file is `len` bytes long, if this process has it
    /// (waiting for it if it is still catching up). Call on a blocking thread.
    fn take_state(&self, id: &UploadId, len: u64) -> Option<Sha256> {
        self.take_raw_state(id, len).and_then(HashState::resolve)
    }

    /// Like `take_state`, without waiting for a hash that is still catching up.
    fn take_raw_state(&self, id: &UploadId, len: u64) -> Option<HashState> {
        let entry = {
            let mut map = self
                .store
                .upload_hashes()
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            map.remove(id)
        };
        match entry {
            Some((offset, state)) if offset == len => Some(state),
            _ => None,
        }
    }

    fn put_state(&self, id: &UploadId, len: u64, hasher: Sha256) {
        self.put_hash_state(id, len, HashState::Ready(hasher));
    }

    fn put_hash_state(&self, id: &UploadId, len: u64, state: HashState) {
        let mut map = self
            .store
            .upload_hashes()
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        map.insert(*id, (len, state));
    }

    fn drop_state(&self, id: &UploadId) {
        let mut map = self
            .store
            .upload_hashes()
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        map.remove(id);
    }

    /// Creates an empty upload (synced file and directory entry). `UploadExists` if the id is
    /// taken; `InsufficientStorage` if the headroom is gone.
    pub async fn create(&self, id: &UploadId) -> Result<()> {
        let (this, id, path) = (self.clone(), *id, self.path(id));
        blocking(move || {
            ensure_space(this.store.root(), this.store.min_free_bytes(), 0)?;
            let file = match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(f) => f,
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                    return Err(BlobError::UploadExists(id));
                }
                Err(e) => return Err(io_err("create", &path, e)),
            };
            file.sync_all().map_err(|e| io_err("fsync", &path, e))?;
            sync_dir(this.store.uploads_dir())?;
            this.put_state(&id, 0, Sha256::new());
            Ok(())
        })
        .await
    }

    /// Bytes stored for the upload: the file's length. Between `commit`s this counts bytes the
    /// OS holds but has not yet synced; after a crash it is what survived, which is a correct
    /// resume point because bytes are only ever appended in order.
    pub async fn offset(&self, id: &UploadId) -> Result<u64> {
        let path = self.path(id);
        match tokio::fs::metadata(&path).await {
            Ok(m) => Ok(m.len()),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Err(BlobError::UploadNotFound(*id)),
            Err(e) => Err(io_err("stat", path, e)),
        }
    }

    /// Ids of all uploads present, sorted (for expiry sweeps against the metadata store).
    pub async fn list(&self) -> Result<Vec<UploadId>> {
        let dir = self.store.uploads_dir().to_owned();
        blocking(move || {
            let mut ids = Vec::new();
            for entry in fs::read_dir(&dir).map_err(|e| io_err("list", &dir, e))? {
                let entry = entry.map_err(|e| io_err("list", &dir, e))?;
                if let Some(id) = entry
                    .file_name()
                    .to_str()
                    .and_then(|s| s.parse::<UploadId>().ok())
                {
                    ids.push(id);
                }
            }
            ids.sort();
            Ok(ids)
        })
        .await
    }

    /// Starts an append at `expected_offset`: takes the upload's lock (`Busy` if held),
    /// checks the stored length (`OffsetMismatch`) and the headroom (`InsufficientStorage`).
    pub async fn open(&self, id: &UploadId, expected_offset: u64) -> Result<UploadFile> {
        let (this, id, path) = (self.clone(), *id, self.path(id));
        blocking(move || {
            let mut file = open_locked(&path, &id, true)?;
            let actual = file_len(&file, &path)?;
            if actual != expected_offset {
                return Err(BlobError::OffsetMismatch {
                    expected: expected_offset,
                    actual,
                });
            }
            ensure_space(this.store.root(), this.store.min_free_bytes(), 0)?;
            file.seek(SeekFrom::Start(actual))
                .map_err(|e| io_err("seek", &path, e))?;
            let state = this
                .take_raw_state(&id, actual)
                .or_else(|| (actual == 0).then(|| HashState::Ready(Sha256::new())));
            // Kept for a rollback when it is at hand; a hash still catching up is not waited
            // for (after a rollback, finalize re-reads the file instead).
            let start_hasher = match &state {
                Some(HashState::Ready(h)) => Some(h.clone()),
                _ => None,
            };
            let lane = state.and_then(HashLane::spawn);
            let direct = if this.store.direct_io() {
                DirectAppender::open(&path)
            } else {
                None
            };
            let sink = Sink::with_lane(file, lane, direct, actual, path, this.store.space_watch());
            Ok(UploadFile {
                area: this,
                id,
                start: actual,
                start_hasher,
                sink,
            })
        })
        .await
    }

    /// Turns the complete upload into a blob: takes the lock (`Busy`), checks `expected_len`
    /// and `expected`, links the file into the blob store (dedup: `created: false` if the blob
    /// was there), removes the upload and syncs both directories. On a mismatch the upload is
    /// left as it is, for the caller to remove or keep. Before the upload file is removed, a note
    /// names the blob it became ([`UploadArea::published`]); remove it with [`UploadArea::forget`]
    /// once that is recorded.
    pub async fn finalize(
        &self,
        id: &UploadId,
        expected: Option<Sha256Digest>,
        expected_len: Option<u64>,
    ) -> Result<BlobInfo> {
        let (this, id, path) = (self.clone(), *id, self.path(id));
        blocking(move || {
            let mut file = open_locked(&path, &id, false)?;
            let len = file_len(&file, &path)?;
            if let Some(expected) = expected_len
                && expected != len
            {
                return Err(BlobError::LengthMismatch {
                    expected,
                    actual: len,
                });
            }
            let hasher = match this.take_state(&id, len) {
                Some(h) => h,
                None => rehash(&mut file, &path)?,
            };
            // Keep the state until the upload is gone, so a rejected finalize costs no re-read.
            this.put_state(&id, len, hasher.clone());
            let digest = Sha256Digest::from_bytes(hasher.finalize().into());
            if let Some(expected) = expected
                && expected != digest
            {
                return Err(BlobError::DigestMismatch {
                    expected,
                    actual: digest,
                });
            }
            file.sync_all().map_err(|e| io_err("fsync", &path, e))?;
            let created = this.store.publish_blocking(&path, &digest, len)?;
            // Note what the upload became before its file goes, so that a crash before the
            // caller records it loses nothing (the upload may not have declared a digest).
            let marker = this.marker_path(&id);
            fs::write(&marker, format!("{} {len}\n", digest.to_hex()))
                .and_then(|()| File::open(&marker)?.sync_all())
                .map_err(|e| io_err("write", &marker, e))?;
            fs::remove_file(&path).map_err(|e| io_err("remove", &path, e))?;
            sync_dir(this.store.uploads_dir())?;
            this.drop_state(&id);
            drop(file);
            Ok(BlobInfo {
                digest,
                len,
                created,
            })
        })
        .await
    }

    /// Deletes an upload (tus termination, expiry). `Busy` while a request holds it,
    /// `UploadNotFound` if absent.
    pub async fn remove(&self, id: &UploadId) -> Result<()> {
        let (this, id, path) = (self.clone(), *id, self.path(id));
        blocking(move || {
            let file = open_locked(&path, &id, false)?;
            match fs::remove_file(&path) {
                Ok(()) => {}
                Err(e) if e.kind() == io::ErrorKind::NotFound => {
                    return Err(BlobError::UploadNotFound(id));
                }
                Err(e) => return Err(io_err("remove", &path, e)),
            }
            sync_dir(this.store.uploads_dir())?;
            this.drop_state(&id);
            drop(file);
            Ok(())
        })
        .await
    }
}

/// Hashes a whole file from the start, 8 MiB at a time.
fn rehash(file: &mut File, path: &PathBuf) -> Result<Sha256> {
    file.seek(SeekFrom::Start(0))
        .map_err(|e| io_err("seek", path, e))?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 8 << 20];
    loop {
        let n = match file.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(io_err("read", path, e)),
        };
        hasher.update(&buf[..n]);
    }
    Ok(hasher)
}

/// One append to an upload, holding its lock until `commit`, `commit_partial` or `rollback`
/// (or drop). Created by [`UploadArea::open`].
///
/// Dropping it without one of those keeps the bytes that reached the file (buffers already
/// queued for the writer are still written) but loses the receive buffer being filled (up to
/// about 3 MiB) and the in-memory hash state (so `finalize` will re-read the file); the
/// offset reported afterwards is the file's length, which stays a correct resume point.
#[derive(Debug)]
pub struct UploadFile {
    area: UploadArea,
    id: UploadId,
    start: u64,
    start_hasher: Option<Sha256>,
    sink: Sink,
}

impl UploadFile {
    /// The upload's id.
    pub fn id(&self) -> &UploadId {
        &self.id
    }

    /// The offset this append started at.
    pub fn start_offset(&self) -> u64 {
        self.start
    }

    /// Start offset plus the bytes accepted by `write` so far (not all of them durable yet).
    pub fn offset(&self) -> u64 {
        self.sink.accepted()
    }

    /// Appends a chunk (written and hashed on the blocking pool; an error may surface on a
    /// later call). After an error, end with `commit_partial` or `rollback`.
    pub async fn write(&mut self, chunk: &[u8]) -> Result<()> {
        self.sink.write(chunk).await
    }

    /// Writes what is buffered, fsyncs and returns the new durable offset. If a write failed,
    /// returns that error instead, after syncing whatever did reach the file (ask
    /// `UploadArea::offset` for it).
    pub async fn commit(self) -> Result<u64> {
        let (offset, err) = self.keep().await?;
        match err {
            Some(e) => Err(e),
            None => Ok(offset),
        }
    }

    /// For a request body that broke off: keeps every byte that reached the file, fsyncs and
    /// returns the durable offset. Fails only if the sync itself fails.
    pub async fn commit_partial(self) -> Result<u64> {
        Ok(self.keep().await?.0)
    }

    async fn keep(self) -> Result<(u64, Option<BlobError>)> {
        let Self { area, id, sink, .. } = self;
        // The writer task syncs as its queue closes, so the usual commit costs no second
        // blocking task; after a write error (or with no writer) the sync happens here.
        sink.sync_on_close();
        let (mut job, write_err) = sink.into_job().await?;
        let len = match job.closed.take() {
            Some(synced) => synced?,
            None => {
                let (synced, back) = blocking(move || Ok((job.sync_and_len(), job))).await?;
                job = back;
                synced?
            }
        };
        // The hash may still be catching up; the next append or finalize waits for it.
        match job.lane.take() {
            Some(lane) if job.written == len => {
                area.put_hash_state(&id, len, HashState::Pending(lane.close()))
            }
            _ => area.drop_state(&id),
        }
        // The lock is released here, after the state is in place for the next append.
        drop(job);
        Ok((len, write_err))
    }

    /// Discards everything this append wrote (e.g. its chunk checksum failed): truncates back
    /// to the start offset, fsyncs and returns that offset.
    pub async fn rollback(self) -> Result<u64> {
        let Self {
            area,
            id,
            start,
            start_hasher,
            sink,
        } = self;
        let (mut job, _write_err) = sink.into_job().await?;
        blocking(move || {
            job.discard_unwritten();
            job.file
                .set_len(start)
                .map_err(|e| io_err("truncate", &job.path, e))?;
            job.sync()?;
            match start_hasher {
                Some(h) => area.put_state(&id, start, h),
                None => area.drop_state(&id),
            }
            drop(job);
            Ok(start)
        })
        .await
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::StoreConfig;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn disk_filling_mid_append_fails_commit_and_keeps_a_consistent_upload() {
        let dir = tempfile::tempdir().unwrap();
        let store = LocalStore::open(StoreConfig {
            root: dir.path().to_owned(),
            min_free_bytes: 0,
            direct_io: true,
        })
        .await
        .unwrap();
        let area = store.upload_area();
        let id = UploadId::new_random();
        area.create(&id).await.unwrap();
        let mut f = area.open(&id, 0).await.unwrap();
        f.sink.set_min_free(u64::MAX / 2);
        let chunk = vec![3u8; 8 << 20];
        let mut first_err = None;
        for _ in 0..6 {
            if let Err(e) = f.write(&chunk).await {
                first_err = Some(e);
                break;
            }
        }
        let commit = f.commit().await;
        match first_err {
            // The error surfaced on a write: commit must not pretend all went well.
            Some(e) => {
                assert!(matches!(e, BlobError::InsufficientStorage { .. }), "{e:?}");
                assert!(matches!(commit, Err(BlobError::Poisoned)), "{commit:?}");
            }
            None => assert!(
                matches!(commit, Err(BlobError::InsufficientStorage { .. })),
                "{commit:?}"
            ),
        }
        // Whatever reached the file is the offset, and finalize hashes exactly that.
        let offset = area.offset(&id).await.unwrap();
        assert!(offset < 6 * (8 << 20));
        let info = area.finalize(&id, None, None).await.unwrap();
        let expected = Sha256::digest(vec![3u8; offset as usize]);
        assert_eq!(info.digest, Sha256Digest::from_bytes(expected.into()));
    }
}
