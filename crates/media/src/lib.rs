//! H.264 MP4 video: encodes RGB frames into an `avc1` MP4 and decodes such files back to RGB.
//!
//! The crate works over `std::io::{Read, Write, Seek}` and opens no files, reads no clock and
//! starts no threads (OpenH264 is configured single-threaded), so the same frames always give
//! the same bytes. Codecs other than H.264 are refused with [`MediaError::UnsupportedCodec`]:
//! decoding them is left to ffmpeg outside this crate.

mod error;
mod fps;
mod nal;
mod reader;
mod tables;
mod writer;

pub use error::{MediaError, Result};
pub use fps::Fps;
pub use reader::{Frame, Mp4H264Reader};
pub use writer::Mp4H264Writer;
