//! The crate's one error type; every variant carries what went wrong and where.

/// Errors from encoding, muxing, demuxing and decoding, and from opening a camera's frames.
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

    /// The path given for a camera's frames does not exist.
    #[error("{}: no such file or directory", path.display())]
    NotFound {
        /// The path as given.
        path: std::path::PathBuf,
    },

    /// Reading a named file, directory or program output failed.
    #[error("reading {}: {source}", path.display())]
    File {
        /// The file or directory that could not be read.
        path: std::path::PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },

    /// A directory or archive that holds no PNG or JPEG frame.
    #[error("{}: no PNG or JPEG frames in it (frames are *.png, *.jpg or *.jpeg files)", path.display())]
    NoFrames {
        /// The directory or archive.
        path: std::path::PathBuf,
    },

    /// One image of a sequence does not decode.
    #[error("frame `{file}`: {what}")]
    Image {
        /// The image's path, or `entry in archive` for an archive member.
        file: String,
        /// What the decoder said.
        what: String,
    },

    /// One image of a sequence differs in size from the first.
    #[error(
        "frame `{file}` is {width}x{height} but the first frame `{first}` is \
         {first_width}x{first_height}: every frame of one camera must have the same size"
    )]
    FrameSize {
        /// The odd image, named as in [`MediaError::Image`].
        file: String,
        /// Its width in pixels.
        width: u32,
        /// Its height in pixels.
        height: u32,
        /// The first image of the sequence.
        first: String,
        /// The first image's width in pixels.
        first_width: u32,
        /// The first image's height in pixels.
        first_height: u32,
    },

    /// A zip or tar archive that cannot be read, or whose layout is not one camera's frames.
    #[error("archive {}: {what}", path.display())]
    Archive {
        /// The archive file.
        path: std::path::PathBuf,
        /// What was wrong.
        what: String,
    },

    /// ffmpeg or ffprobe ran but failed, or its output disagrees with itself.
    #[error("{}: {what}", program.display())]
    Ffmpeg {
        /// The program that failed.
        program: std::path::PathBuf,
        /// Its exit status and error output, or what was wrong with its output.
        what: String,
    },
}

/// Result alias for this crate.
pub type Result<T, E = MediaError> = std::result::Result<T, E>;

/// Shorthand for a [`MediaError::Corrupt`] with a formatted description.
pub(crate) fn corrupt(what: impl Into<String>) -> MediaError {
    MediaError::Corrupt { what: what.into() }
}
