//! The crate's one error type; every variant carries what went wrong and where.

/// Errors from encoding, muxing, demuxing and decoding.
#[derive(Debug, thiserror::Error)]
pub enum MediaError {
    /// Reading or writing the underlying stream failed.
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),

    /// The file's video track uses a codec this crate does not decode.
    #[error("unsupported video codec `{codec}`: {hint}")]
    UnsupportedCodec {
        /// The sample entry's four-character code, e.g. `vp09` or `hvc1`.
        codec: String,
        /// What to do instead.
        hint: String,
    },

    /// The file is not a well-formed MP4 with a decodable H.264 track.
    #[error("corrupt or truncated MP4: {what}")]
    Corrupt {
        /// Which structure was wrong, with offsets or indices where known.
        what: String,
    },

    /// The file has no video track at all.
    #[error("the MP4 has no video track")]
    NoVideoTrack,

    /// The caller passed something the writer cannot encode (odd size, wrong buffer length, ...).
    #[error("invalid input: {what}")]
    InvalidInput {
        /// What was wrong with the argument.
        what: String,
    },

    /// OpenH264 reported a failure while encoding valid input.
    #[error("H.264 encoder failed: {what}")]
    Encoder {
        /// OpenH264's message or what the wrapper found wrong in its output.
        what: String,
    },
}

/// Result alias for this crate.
pub type Result<T, E = MediaError> = std::result::Result<T, E>;

/// Shorthand for a [`MediaError::Corrupt`] with a formatted description.
pub(crate) fn corrupt(what: impl Into<String>) -> MediaError {
    MediaError::Corrupt { what: what.into() }
}
