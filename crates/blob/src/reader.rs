//! `BlobReader`: an async reader over one blob, whatever the backend.

use std::io;
use std::pin::Pin;
use std::task::{Context, Poll};

use tokio::io::{AsyncRead, AsyncSeek, ReadBuf};

/// Reads one blob. Implements `AsyncRead` and `AsyncSeek` (for HTTP range requests).
#[derive(Debug)]
#[non_exhaustive]
pub enum BlobReader {
    /// A blob file on the local filesystem.
    Local(tokio::fs::File),
    /// An object in S3, read by GETs (see [`crate::s3::RemoteReader`]).
    Remote(crate::s3::RemoteReader),
}

impl AsyncRead for BlobReader {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        match self.get_mut() {
            Self::Local(f) => Pin::new(f).poll_read(cx, buf),
            Self::Remote(r) => Pin::new(r).poll_read(cx, buf),
        }
    }
}

impl AsyncSeek for BlobReader {
    fn start_seek(self: Pin<&mut Self>, position: io::SeekFrom) -> io::Result<()> {
        match self.get_mut() {
            Self::Local(f) => Pin::new(f).start_seek(position),
            Self::Remote(r) => Pin::new(r).start_seek(position),
        }
    }

    fn poll_complete(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<u64>> {
        match self.get_mut() {
            Self::Local(f) => Pin::new(f).poll_complete(cx),
            Self::Remote(r) => Pin::new(r).poll_complete(cx),
        }
    }
}
