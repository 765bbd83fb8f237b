//! The crate's error type and the result of an import (a motion plus warnings).

use motion::Motion;

/// Result alias for this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong reading or writing a file.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The underlying reader or writer failed.
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// A text format had something unexpected on a line (1-based).
    #[error("{format} line {line}: expected {expected}, found {found}")]
    Syntax {
        /// Format name (`BVH`, `TRC`, …).
        format: &'static str,
        /// 1-based line number.
        line: usize,
        /// What the reader was looking for.
        expected: String,
        /// What it found (shortened).
        found: String,
    },
    /// A binary format had something unexpected at a byte offset.
    #[error("{format} byte {offset}: {message}")]
    Binary {
        /// Format name.
        format: &'static str,
        /// Byte offset from the start of the file.
        offset: u64,
        /// What was wrong.
        message: String,
    },
    /// A declared size exceeds what the reader accepts or what the file holds.
    #[error("{format}: declared {what} of {declared} exceeds the limit of {limit}")]
    TooLarge {
        /// Format name.
        format: &'static str,
        /// What was declared.
        what: &'static str,
        /// The declared value.
        declared: u64,
        /// The limit.
        limit: u64,
    },
    /// The data read does not form a valid motion.
    #[error("invalid motion: {0}")]
    Motion(#[from] motion::MotionError),
    /// JSON (de)serialisation failed.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The motion cannot be written in the requested format.
    #[error("cannot write {format}: {reason}")]
    Unsupported {
        /// Target format.
        format: &'static str,
        /// Why not.
        reason: String,
    },
    /// The format of a file could not be told from its name or content.
    #[error("{0}")]
    UnknownFormat(String),
    /// MCAP writing failed.
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
}

impl Error {
    /// Builds a [`Error::Syntax`], shortening `found` to a readable excerpt.
    pub(crate) fn syntax(
        format: &'static str,
        line: usize,
        expected: impl Into<String>,
        found: impl AsRef<[u8]>,
    ) -> Error {
        let found = found.as_ref();
        let shown = String::from_utf8_lossy(&found[..found.len().min(60)]);
        let found = if found.is_empty() {
            "end of line".to_owned()
        } else if found.len() > 60 {
            format!("`{shown}…`")
        } else {
            format!("`{shown}`")
        };
        Error::Syntax {
            format,
            line,
            expected: expected.into(),
            found,
        }
    }
}

/// A motion read from a file, with the non-fatal problems found on the way.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The motion.
    pub motion: Motion,
    /// Human-readable warnings (for example a frame count that disagrees with the data).
    pub warnings: Vec<String>,
}
