//! Content-addressed blob store (SHA-256) for uploads; knows nothing of the server's HTTP API
//! or of SQL (its S3 backend speaks S3 through `object_store`).
//!
//! - [`BlobStore`] is the backend enum and the one API the server calls: a local filesystem
//!   ([`LocalStore`]), or an S3 bucket ([`S3Store`]) with a local staging store. On either, a
//!   blob becomes visible under its content key (`sha256/ab/cd/<64 hex>`) only after its length
//!   and digest were verified, and an existing blob is never replaced.
//! - [`BlobWriter`] streams one blob without holding it in memory.
//! - [`UploadArea`] / [`UploadFile`] hold tus-style resumable uploads, always on local disk (the
//!   local store, or the S3 store's staging store); [`BlobStore::finalize_upload`] turns one
//!   into a blob of the configured backend.
//! - Free-space headroom ([`StoreConfig::min_free_bytes`]) and `ENOSPC` both surface as
//!   [`BlobError::InsufficientStorage`].

mod digest;
mod direct;
mod error;
mod local;
mod reader;
pub mod s3;
mod sink;
mod upload;
mod writer;

use std::ops::Range;
use std::path::PathBuf;

use tokio::io::AsyncReadExt as _;
use tokio::io::AsyncSeekExt as _;

pub use digest::{DigestParseError, Sha256Digest};
pub use direct::{BLOCK as DIRECT_BLOCK, open_direct};
pub use error::{BlobError, Result};
pub use local::LocalStore;
pub use reader::BlobReader;
pub use s3::{S3Location, S3LocationError, S3Store};
pub use upload::{UploadArea, UploadFile, UploadId, UploadIdParseError};
/// The local backend's writer; [`BlobWriter`] wraps it for every backend.
pub use writer::BlobWriter as LocalWriter;

/// Configuration of a local store.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoreConfig {
    /// Root directory; `sha256/`, `tmp/` and `uploads/` are created under it.
    pub root: PathBuf,
    /// Writes are refused (`InsufficientStorage`) when fewer bytes than this would stay free.
    /// Checked before a write starts and every 32 MiB during it.
    pub min_free_bytes: u64,
    /// Whether uploads write whole blocks with `O_DIRECT` where the filesystem allows it.
    pub direct_io: bool,
}

/// What a completed write or finalised upload produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlobInfo {
    /// SHA-256 of the content.
    pub digest: Sha256Digest,
    /// Length in bytes.
    pub len: u64,
    /// `false` if an identical blob already existed (the new copy was discarded).
    pub created: bool,
}

/// Blob count and total bytes, for metrics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BlobStats {
    /// Number of blobs.
    pub count: u64,
    /// Sum of their lengths.
    pub bytes: u64,
}

/// `RangeNotSatisfiable` unless `range` lies within a blob of `len` bytes.
pub(crate) fn check_range(range: &Range<u64>, len: u64) -> Result<()> {
    if range.start <= range.end && range.end <= len {
        Ok(())
    } else {
        Err(BlobError::RangeNotSatisfiable {
            start: range.start,
            end: range.end,
            len,
        })
    }
}

/// The blob store: a closed set of backends. Cheap to clone.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum BlobStore {
    /// Blobs on a local filesystem.
    Local(LocalStore),
    /// Blobs in an S3 bucket, staged and verified on local disk first.
    S3(S3Store),
}

impl BlobStore {
    /// Opens (creating if needed) a local store.
    pub async fn open_local(config: StoreConfig) -> Result<Self> {
        Ok(Self::Local(LocalStore::open(config).await?))
    }

    /// Connects to an S3 store at `location`, staging at `staging.root` (see [`S3Store::open`]).
    pub async fn open_s3(location: S3Location, staging: StoreConfig) -> Result<Self> {
        Ok(Self::S3(S3Store::open(location, staging).await?))
    }

    /// The local store that receives bytes: the store itself, or the S3 store's staging area.
    fn local(&self) -> &LocalStore {
        match self {
            Self::Local(s) => s,
            Self::S3(s) => s.staging(),
        }
    }

    /// A streaming writer for one new blob.
    pub async fn writer(&self) -> Result<BlobWriter> {
        let remote = match self {
            Self::Local(_) => None,
            Self::S3(s) => Some(s.clone()),
        };
        Ok(BlobWriter {
            local: self.local().writer().await?,
            remote,
        })
    }

    /// Opens a blob: an async reader and the blob's length. `NotFound` if absent.
    pub async fn open(&self, digest: &Sha256Digest) -> Result<(BlobReader, u64)> {
        match self {
            Self::Local(s) => s.open_blob(digest).await,
            Self::S3(s) => s.open_blob(digest).await,
        }
    }

    /// A reader of the bytes `range` of a blob (for HTTP range requests) and the blob's whole
    /// length. `NotFound` if absent, `RangeNotSatisfiable` unless the range lies within it.
    pub async fn open_range(
        &self,
        digest: &Sha256Digest,
        range: Range<u64>,
    ) -> Result<(tokio::io::Take<BlobReader>, u64)> {
        let (reader, len) = match self {
            Self::Local(s) => {
                let (mut reader, len) = s.open_blob(digest).await?;
                check_range(&range, len)?;
                reader
                    .seek(std::io::SeekFrom::Start(range.start))
                    .await
                    .map_err(|e| error::io_err("seek", s.path_of(digest), e))?;
                (reader, len)
            }
            Self::S3(s) => s.open_range(digest, range.clone()).await?,
        };
        Ok((reader.take(range.end - range.start), len))
    }

    /// Whether the blob exists.
    pub async fn exists(&self, digest: &Sha256Digest) -> Result<bool> {
        match self {
            Self::Local(s) => s.exists(digest).await,
            Self::S3(s) => s.exists(digest).await,
        }
    }

    /// The blob's length; `NotFound` if absent.
    pub async fn len(&self, digest: &Sha256Digest) -> Result<u64> {
        match self {
            Self::Local(s) => s.len(digest).await,
            Self::S3(s) => s.len(digest).await,
        }
    }

    /// The blob's length if it is stored, `None` if not. On S3, a copy that an interrupted
    /// finalize verified and staged but did not send is sent first (crash recovery).
    pub async fn recover(&self, digest: &Sha256Digest) -> Result<Option<u64>> {
        match self {
            Self::Local(s) => match s.len(digest).await {
                Ok(len) => Ok(Some(len)),
                Err(BlobError::NotFound(_)) => Ok(None),
                Err(e) => Err(e),
            },
            Self::S3(s) => s.recover(digest).await,
        }
    }

    /// Deletes the blob; returns whether it existed.
    pub async fn delete(&self, digest: &Sha256Digest) -> Result<bool> {
        match self {
            Self::Local(s) => s.delete(digest).await,
            Self::S3(s) => s.delete(digest).await,
        }
    }

    /// Blob count and bytes (first call scans or lists, later calls are cheap; see
    /// [`LocalStore::stats`]).
    pub async fn stats(&self) -> Result<BlobStats> {
        match self {
            Self::Local(s) => s.stats().await,
            Self::S3(s) => s.stats().await,
        }
    }

    /// Removes stale temp files; call once at start-up. Returns how many were removed.
    pub async fn cleanup_tmp(&self) -> Result<usize> {
        self.local().cleanup_tmp().await
    }

    /// Sends blobs that a stopped process verified and staged but did not send to S3; call
    /// once at start-up, before serving. Returns how many (always 0 for the local backend,
    /// where verifying ends with the blob in place).
    pub async fn publish_leftovers(&self) -> Result<usize> {
        match self {
            Self::Local(_) => Ok(0),
            Self::S3(s) => s.publish_leftovers().await,
        }
    }

    /// `InsufficientStorage` unless `min_free_bytes + incoming` bytes are free on the disk that
    /// receives uploads (the local store, or the S3 store's staging area).
    pub async fn check_space(&self, incoming: u64) -> Result<()> {
        self.local().check_space(incoming).await
    }

    /// The resumable-upload area, always on local disk. Finish an upload with
    /// [`BlobStore::finalize_upload`], which publishes into this store's backend
    /// (`UploadArea::finalize` alone publishes into the local store only).
    pub fn uploads(&self) -> UploadArea {
        self.local().upload_area()
    }

    /// Turns a complete upload into a blob of this store: verifies it (`LengthMismatch`,
    /// `DigestMismatch`, leaving the upload as it is) and publishes it, deduplicating against an
    /// existing blob (`created: false`). See [`UploadArea::finalize`] for the note it leaves.
    pub async fn finalize_upload(
        &self,
        id: &UploadId,
        expected: Option<Sha256Digest>,
        expected_len: Option<u64>,
    ) -> Result<BlobInfo> {
        let info = self.uploads().finalize(id, expected, expected_len).await?;
        match self {
            Self::Local(_) => Ok(info),
            Self::S3(s) => s.publish_staged(&info.digest, info.len).await,
        }
    }
}

/// Streams one new blob into any backend. Create with [`BlobStore::writer`], feed with
/// [`BlobWriter::write`], end with [`BlobWriter::finish`]. Dropping it unfinished discards
/// everything written.
#[derive(Debug)]
pub struct BlobWriter {
    /// The bytes go to the local store (on S3: the staging area), which verifies them.
    local: LocalWriter,
    /// Where a verified blob is then sent, on S3.
    remote: Option<S3Store>,
}

impl BlobWriter {
    /// Appends a chunk (see [`LocalWriter::write`]: errors may surface on a later call).
    pub async fn write(&mut self, chunk: &[u8]) -> Result<()> {
        self.local.write(chunk).await
    }

    /// Bytes accepted so far.
    pub fn len(&self) -> u64 {
        self.local.len()
    }

    /// Whether nothing has been written yet.
    pub fn is_empty(&self) -> bool {
        self.local.is_empty()
    }

    /// Completes the blob: checks `expected_len` (`LengthMismatch`) and `expected`
    /// (`DigestMismatch`), then publishes it (or deduplicates, `created: false`). On any error
    /// nothing is published under the content key.
    pub async fn finish(
        self,
        expected: Option<Sha256Digest>,
        expected_len: Option<u64>,
    ) -> Result<BlobInfo> {
        let info = self.local.finish(expected, expected_len).await?;
        match self.remote {
            None => Ok(info),
            Some(s3) => s3.publish_staged(&info.digest, info.len).await,
        }
    }
}
