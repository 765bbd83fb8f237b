//! Content-addressed blob store (SHA-256) for uploads; knows nothing of HTTP or SQL.
//!
//! - [`BlobStore`] is the backend enum (local filesystem today; an object store slots in as
//!   another variant). Blobs live at `ROOT/sha256/ab/cd/<64 hex>` and become visible only after
//!   their length and digest were verified, the file synced and linked into place.
//! - [`BlobWriter`] streams one blob without holding it in memory.
//! - [`UploadArea`] / [`UploadFile`] hold tus-style resumable uploads on the same filesystem, so
//!   finalising one is a link, not a copy.
//! - Free-space headroom ([`StoreConfig::min_free_bytes`]) and `ENOSPC` both surface as
//!   [`BlobError::InsufficientStorage`].

mod digest;
mod error;
mod local;
mod reader;
mod sink;
mod upload;
mod writer;

use std::path::PathBuf;

pub use digest::{DigestParseError, Sha256Digest};
pub use error::{BlobError, Result};
pub use local::LocalStore;
pub use reader::BlobReader;
pub use upload::{UploadArea, UploadFile, UploadId, UploadIdParseError};
pub use writer::BlobWriter;

/// Configuration of a local store.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoreConfig {
    /// Root directory; `sha256/`, `tmp/` and `uploads/` are created under it.
    pub root: PathBuf,
    /// Writes are refused (`InsufficientStorage`) when fewer bytes than this would stay free.
    /// Checked before a write starts and every 32 MiB during it.
    pub min_free_bytes: u64,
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

/// The blob store: a closed set of backends. Cheap to clone.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum BlobStore {
    /// Blobs on a local filesystem.
    Local(LocalStore),
}

impl BlobStore {
    /// Opens (creating if needed) a local store.
    pub async fn open_local(config: StoreConfig) -> Result<Self> {
        Ok(Self::Local(LocalStore::open(config).await?))
    }

    /// A streaming writer for one new blob.
    pub async fn writer(&self) -> Result<BlobWriter> {
        match self {
            Self::Local(s) => s.writer().await,
        }
    }

    /// Opens a blob: an async reader and the blob's length. `NotFound` if absent.
    pub async fn open(&self, digest: &Sha256Digest) -> Result<(BlobReader, u64)> {
        match self {
            Self::Local(s) => s.open_blob(digest).await,
        }
    }

    /// Whether the blob exists.
    pub async fn exists(&self, digest: &Sha256Digest) -> Result<bool> {
        match self {
            Self::Local(s) => s.exists(digest).await,
        }
    }

    /// The blob's length; `NotFound` if absent.
    pub async fn len(&self, digest: &Sha256Digest) -> Result<u64> {
        match self {
            Self::Local(s) => s.len(digest).await,
        }
    }

    /// Deletes the blob; returns whether it existed.
    pub async fn delete(&self, digest: &Sha256Digest) -> Result<bool> {
        match self {
            Self::Local(s) => s.delete(digest).await,
        }
    }

    /// Blob count and bytes (first call scans, later calls are cheap; see [`LocalStore::stats`]).
    pub async fn stats(&self) -> Result<BlobStats> {
        match self {
            Self::Local(s) => s.stats().await,
        }
    }

    /// Removes stale temp files; call once at start-up. Returns how many were removed.
    pub async fn cleanup_tmp(&self) -> Result<usize> {
        match self {
            Self::Local(s) => s.cleanup_tmp().await,
        }
    }

    /// `InsufficientStorage` unless `min_free_bytes + incoming` bytes are free.
    pub async fn check_space(&self, incoming: u64) -> Result<()> {
        match self {
            Self::Local(s) => s.check_space(incoming).await,
        }
    }

    /// The resumable-upload area. (An object-store backend would stage uploads on local disk
    /// and finalise by streaming; that is why this goes through the enum.)
    pub fn uploads(&self) -> UploadArea {
        match self {
            Self::Local(s) => s.upload_area(),
        }
    }
}
