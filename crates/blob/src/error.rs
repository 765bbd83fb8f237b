//! `BlobError`: the one error type of this crate; the HTTP layer maps each variant to a status.

use std::io;
use std::path::PathBuf;

use crate::{Sha256Digest, UploadId};

/// Everything that can go wrong in the blob store and the upload area.
///
/// Suggested HTTP mapping: `NotFound`/`UploadNotFound` → 404, `DigestMismatch` → 400 (or 460 for
/// tus checksum), `LengthMismatch` → 400, `OffsetMismatch` → 409, `Busy` → 409 (or 423),
/// `UploadExists` → 409, `InsufficientStorage` → 507, `RangeNotSatisfiable` → 416,
/// `Poisoned`/`Io`/`ObjectStore` → 500.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BlobError {
    /// No blob with this digest.
    #[error("blob {0} not found")]
    NotFound(Sha256Digest),
    /// The bytes received hash to something other than what the client announced.
    #[error("digest mismatch: expected {expected}, received bytes hash to {actual}")]
    DigestMismatch {
        /// The digest the client announced.
        expected: Sha256Digest,
        /// The digest of the bytes actually received.
        actual: Sha256Digest,
    },
    /// The number of bytes received differs from what the client announced.
    #[error("length mismatch: expected {expected} bytes, received {actual}")]
    LengthMismatch {
        /// Bytes announced.
        expected: u64,
        /// Bytes received.
        actual: u64,
    },
    /// Free space is below the configured headroom, or the OS reported ENOSPC/EDQUOT.
    /// `available` is `None` when the OS said "full" rather than a headroom check.
    #[error("insufficient storage: {} bytes available, {required} required", display_opt(*.available))]
    InsufficientStorage {
        /// Bytes available to this process on the data filesystem, when known.
        available: Option<u64>,
        /// Bytes the operation needed free (headroom plus incoming bytes), when known; 0 if not.
        required: u64,
    },
    /// No upload with this id (never created, finalised or removed).
    #[error("upload {0} not found")]
    UploadNotFound(UploadId),
    /// `create` was called with an id that already exists.
    #[error("upload {0} already exists")]
    UploadExists(UploadId),
    /// The client's `Upload-Offset` differs from the bytes durably stored.
    #[error("offset mismatch: request says {expected}, {actual} bytes are stored")]
    OffsetMismatch {
        /// The offset the client sent.
        expected: u64,
        /// The bytes stored for the upload.
        actual: u64,
    },
    /// Another request holds this upload (append, finalize or remove in progress). Fails fast.
    #[error("upload {0} is busy with another request")]
    Busy(UploadId),
    /// A writer was used again after one of its writes failed; the first error was returned then.
    #[error("writer unusable after an earlier write error")]
    Poisoned,
    /// A byte range that does not lie within the blob.
    #[error("range {start}..{end} is not within the blob's {len} bytes")]
    RangeNotSatisfiable {
        /// First byte asked for.
        start: u64,
        /// One past the last byte asked for.
        end: u64,
        /// The blob's length.
        len: u64,
    },
    /// The object store (S3) failed or refused a request.
    #[error("object store error while trying to {op} {key}: {source}")]
    ObjectStore {
        /// What was being done ("put", "get", "head", …).
        op: &'static str,
        /// The object key concerned.
        key: String,
        /// The object store's error.
        #[source]
        source: object_store::Error,
    },
    /// Any other I/O failure, with what was being done and where.
    #[error("I/O error while trying to {op} {}: {source}", path.display())]
    Io {
        /// What was being done ("create", "write", "fsync", …).
        op: &'static str,
        /// The file or directory concerned.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: io::Error,
    },
}

fn display_opt(v: Option<u64>) -> String {
    v.map_or_else(|| "unknown".to_owned(), |v| v.to_string())
}

/// `Result` with [`BlobError`].
pub type Result<T, E = BlobError> = std::result::Result<T, E>;

/// Wraps an I/O error with context, turning "disk full" into [`BlobError::InsufficientStorage`].
pub(crate) fn io_err(op: &'static str, path: impl Into<PathBuf>, source: io::Error) -> BlobError {
    match source.kind() {
        io::ErrorKind::StorageFull | io::ErrorKind::QuotaExceeded => {
            BlobError::InsufficientStorage {
                available: None,
                required: 0,
            }
        }
        _ => BlobError::Io {
            op,
            path: path.into(),
            source,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disk_full_and_quota_map_to_insufficient_storage() {
        for kind in [io::ErrorKind::StorageFull, io::ErrorKind::QuotaExceeded] {
            let e = io_err("write", "/x", io::Error::from(kind));
            assert!(
                matches!(
                    e,
                    BlobError::InsufficientStorage {
                        available: None,
                        ..
                    }
                ),
                "{e:?}"
            );
        }
        // ENOSPC as the OS reports it.
        let e = io_err("write", "/x", io::Error::from_raw_os_error(28));
        assert!(matches!(e, BlobError::InsufficientStorage { .. }), "{e:?}");
        let e = io_err(
            "write",
            "/x",
            io::Error::from(io::ErrorKind::PermissionDenied),
        );
        assert!(matches!(e, BlobError::Io { op: "write", .. }), "{e:?}");
    }
}
