//! `BlobWriter`: a streaming, hashing writer whose blob appears only once verified.
//!
//! Bytes go to a temp file in `ROOT/tmp`; `finish` checks length and digest, syncs, links the
//! file into place (or finds the blob already there) and syncs the directory. Any other end —
//! an error, a mismatch, a dropped writer — removes the temp file, so no partial blob is seen.

use std::path::{Path, PathBuf};

use sha2::Digest as _;

use crate::error::{BlobError, Result};
use crate::local::{LocalStore, blocking};
use crate::sink::Sink;
use crate::{BlobInfo, Sha256Digest};

/// A temp file path removed on drop.
#[derive(Debug)]
pub(crate) struct TempPath(PathBuf);

impl TempPath {
    pub(crate) fn new(path: PathBuf) -> Self {
        Self(path)
    }

    pub(crate) fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempPath {
    fn drop(&mut self) {
        // One unlink; if it fails the file is stale and `cleanup_tmp` removes it at start-up.
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Streams one new blob. Create with `BlobStore::writer`, feed with [`BlobWriter::write`], end
/// with [`BlobWriter::finish`]. Dropping it unfinished discards everything written.
#[derive(Debug)]
pub struct BlobWriter {
    inner: WriterInner,
}

#[derive(Debug)]
enum WriterInner {
    Local {
        store: LocalStore,
        sink: Sink,
        temp: TempPath,
    },
}

impl BlobWriter {
    pub(crate) fn local(store: LocalStore, sink: Sink, temp: TempPath) -> Self {
        Self {
            inner: WriterInner::Local { store, sink, temp },
        }
    }

    /// Appends a chunk. Writing and hashing happen on the blocking pool, overlapped with the
    /// caller receiving the next chunk, so an I/O error (including `InsufficientStorage`) may
    /// be reported by a later `write` or by `finish`. After an error the writer is unusable.
    pub async fn write(&mut self, chunk: &[u8]) -> Result<()> {
        match &mut self.inner {
            WriterInner::Local { sink, .. } => sink.write(chunk).await,
        }
    }

    #[cfg(test)]
    fn set_min_free(&mut self, min_free: u64) {
        match &mut self.inner {
            WriterInner::Local { sink, .. } => sink.set_min_free(min_free),
        }
    }

    /// Bytes accepted so far.
    pub fn len(&self) -> u64 {
        match &self.inner {
            WriterInner::Local { sink, .. } => sink.accepted(),
        }
    }

    /// Whether nothing has been written yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Completes the blob: writes what is buffered, checks `expected_len` (`LengthMismatch`)
    /// and `expected` (`DigestMismatch`), fsyncs the file, publishes it (or deduplicates against
    /// an existing blob, `created: false`) and fsyncs the directory. On any error nothing is
    /// published and the temp file is removed.
    pub async fn finish(
        self,
        expected: Option<Sha256Digest>,
        expected_len: Option<u64>,
    ) -> Result<BlobInfo> {
        match self.inner {
            WriterInner::Local { store, sink, temp } => {
                let mut job = sink.finish().await?;
                blocking(move || {
                    let len = job.written;
                    if let Some(expected) = expected_len
                        && expected != len
                    {
                        return Err(BlobError::LengthMismatch {
                            expected,
                            actual: len,
                        });
                    }
                    let Some(hasher) = job.hasher.clone() else {
                        return Err(BlobError::Poisoned);
                    };
                    let digest = Sha256Digest::from_bytes(hasher.finalize().into());
                    if let Some(expected) = expected
                        && expected != digest
                    {
                        return Err(BlobError::DigestMismatch {
                            expected,
                            actual: digest,
                        });
                    }
                    // Verification first: a rejected upload costs no fsync.
                    job.sync()?;
                    drop(job);
                    let created = store.publish_blocking(temp.path(), &digest, len)?;
                    drop(temp);
                    Ok(BlobInfo {
                        digest,
                        len,
                        created,
                    })
                })
                .await
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::StoreConfig;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn headroom_lost_during_a_write_fails_it_and_publishes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let store = LocalStore::open(StoreConfig {
            root: dir.path().to_owned(),
            min_free_bytes: 0,
            direct_io: true,
        })
        .await
        .unwrap();
        let mut w = store.writer().await.unwrap();
        // The up-front check passed; now the disk "fills up" for the periodic check.
        w.set_min_free(u64::MAX / 2);
        let chunk = vec![7u8; 8 << 20];
        let mut result = Ok(());
        for _ in 0..6 {
            result = w.write(&chunk).await;
            if result.is_err() {
                break;
            }
        }
        let result = match result {
            Ok(()) => w.finish(None, None).await.map(|_| ()),
            Err(e) => {
                // A failed writer is unusable; dropping it discards the temp file.
                drop(w);
                Err(e)
            }
        };
        assert!(
            matches!(
                result,
                Err(BlobError::InsufficientStorage {
                    available: Some(_),
                    ..
                })
            ),
            "{result:?}"
        );
        let leftovers: Vec<_> = std::fs::read_dir(dir.path().join("tmp")).unwrap().collect();
        assert!(leftovers.is_empty(), "temp file left: {leftovers:?}");
        assert_eq!(
            std::fs::read_dir(dir.path().join("sha256"))
                .unwrap()
                .count(),
            0
        );
    }
}
