//! Camera frames: encodes RGB frames into an `avc1` MP4 and decodes such files back to RGB,
//! and reads one camera's frames from whatever holds them ([`source::open_source`]).
//!
//! The codec half (writer, reader) works over `std::io::{Read, Write, Seek}` and opens no
//! files, reads no clock and starts no threads (OpenH264 is configured single-threaded), so
//! the same frames always give the same bytes. The `source` module is the crate's one door to
//! the file system and to other processes: it opens image directories, zip and tar archives
//! and MP4 files, and runs an external ffmpeg for codecs other than H.264; without ffmpeg
//! those are refused with [`MediaError::UnsupportedCodec`]. Nothing here reads the clock.

mod error;
mod ffmpeg;
mod fps;
mod images;
mod nal;
mod reader;
pub mod source;
#[cfg(test)]
mod source_tests;
mod tables;
mod writer;

pub use error::{MediaError, Result};
pub use fps::Fps;
pub use reader::{Frame, Mp4H264Reader};
pub use source::{
    FrameSource, SourceInfo, SourceKind, SourceOptions, VideoFrame, open_source, probe_source,
};
pub use writer::Mp4H264Writer;
