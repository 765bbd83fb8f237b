//! One camera's frames, whatever form they come in: a directory or zip/tar archive of PNG/JPEG
//! images, an H.264 MP4 (decoded here with OpenH264), or any other video (decoded by an
//! external ffmpeg). Owns the routing from a path to a [`FrameSource`]; the image and ffmpeg
//! back ends live in `images` and `ffmpeg`. Unlike the codec modules, this one opens files and
//! starts processes, because that is its job.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use crate::error::{MediaError, Result};
use crate::ffmpeg::{self, Origin};
use crate::fps::Fps;
use crate::images;
use crate::reader::Mp4H264Reader;

/// One decoded frame, packed RGB8, rows top to bottom.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoFrame {
    /// Position in presentation order, from 0.
    pub index: usize,
    /// Presentation time in seconds from the first frame's.
    pub pts_secs: f64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

/// How a source's frames are stored and decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceKind {
    /// A directory of PNG/JPEG files.
    ImageDirectory,
    /// A `.zip` of PNG/JPEG files.
    ImageZip,
    /// A `.tar`, `.tar.gz` or `.tgz` of PNG/JPEG files.
    ImageTar,
    /// An MP4/MOV whose video track is H.264, decoded with OpenH264.
    Mp4H264,
    /// Any other video, decoded by an external ffmpeg.
    Ffmpeg,
}

/// What a path alone does not say about how to read it.
#[derive(Debug, Clone, Default)]
pub struct SourceOptions {
    /// Frame rate of an image sequence (timestamps = index / fps); ignored for video, which
    /// has its own timestamps.
    pub fps: Option<Fps>,
    /// The ffmpeg program for codecs OpenH264 cannot decode; None = look for `ffmpeg` (and
    /// `ffprobe`) on PATH.
    pub ffmpeg: Option<PathBuf>,
}

/// A camera's frames, decoded one at a time in presentation order.
pub trait FrameSource: Send {
    /// How the frames are stored.
    fn kind(&self) -> SourceKind;
    /// Frame width in pixels.
    fn width(&self) -> u32;
    /// Frame height in pixels.
    fn height(&self) -> u32;
    /// Number of frames.
    fn frame_count(&self) -> usize;
    /// Presentation time of every frame, seconds from the first frame's, known before
    /// decoding (exact for MP4: from the sample table; for ffmpeg: from ffprobe).
    fn timestamps_secs(&self) -> Vec<f64>;
    /// Next frame in presentation order; None after the last.
    fn next_frame(&mut self) -> Result<Option<VideoFrame>>;
}

/// What [`probe_source`] learns without decoding a frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceInfo {
    /// How the frames are stored.
    pub kind: SourceKind,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// Number of frames.
    pub frame_count: usize,
    /// ffmpeg's name for the codec: `png`, `jpeg` (`jpeg+png` for a mixed sequence), `h264`,
    /// or whatever ffprobe reports (`vp9`, `hevc`, `prores`, `av1`, ...).
    pub codec: String,
}

/// Opens a camera's frames.
///
/// - A directory of PNG/JPEG images, sorted by the numbers in their names (natural order:
///   `frame_2` before `frame_10`); other files and hidden files are ignored. Every image's
///   header is read up front, so a frame of another size is an error naming it before any
///   frame is decoded. Needs [`SourceOptions::fps`] for timestamps.
/// - A `.zip`, `.tar`, `.tar.gz` or `.tgz` holding such images (in one folder), with the same
///   rules; each frame is read and decoded on [`FrameSource::next_frame`]. A gzipped tar is
///   first inflated into an anonymous temporary file so frames can be read in any order.
/// - An MP4/MOV whose video track is H.264 (`avc1`/`avc3`), through [`Mp4H264Reader`].
/// - Any other video (another codec in an MP4, or another container) through ffmpeg: ffprobe
///   for size and timestamps, then `ffmpeg ... -f rawvideo -pix_fmt rgb24 -` over a pipe.
///   Without ffmpeg this is [`MediaError::UnsupportedCodec`] naming the codec (the MP4 sample
///   entry's fourcc, or the file's extension when it is not an MP4) with what to do.
pub fn open_source(path: &Path, opts: &SourceOptions) -> Result<Box<dyn FrameSource>> {
    match classify(path)? {
        Route::Images(store) => {
            let Some(fps) = opts.fps else {
                return Err(MediaError::InvalidInput {
                    what: format!(
                        "{}: an image sequence has no timestamps of its own; set \
                         SourceOptions::fps",
                        path.display()
                    ),
                });
            };
            Ok(Box::new(images::ImageSequence::open(path, store, fps)?))
        }
        Route::Mp4 => match open_mp4(path)? {
            Ok(reader) => Ok(Box::new(Mp4Source {
                path: path.to_path_buf(),
                reader,
            })),
            Err(fourcc) => Ok(Box::new(ffmpeg::FfmpegSource::open(
                path,
                Origin::Mp4Codec(&fourcc),
                opts,
            )?)),
        },
        Route::Other { container } => Ok(Box::new(ffmpeg::FfmpegSource::open(
            path,
            Origin::Container(&container),
            opts,
        )?)),
    }
}

/// Reads only what is needed to report kind, size and frame count without decoding frames
/// (for up-front validation of a take before any compute starts).
///
/// Image sequences: every image's header is read, so mixed sizes and unreadable headers are
/// found here, but an image whose pixel data is damaged is only found when decoded. MP4: the
/// `moov` only. ffmpeg: one ffprobe run over the packet index. [`SourceOptions::fps`] is not
/// needed.
pub fn probe_source(path: &Path, opts: &SourceOptions) -> Result<SourceInfo> {
    match classify(path)? {
        Route::Images(store) => images::probe(path, store),
        Route::Mp4 => match open_mp4(path)? {
            Ok(reader) => Ok(SourceInfo {
                kind: SourceKind::Mp4H264,
                width: reader.width(),
                height: reader.height(),
                frame_count: reader.frame_count(),
                codec: "h264".to_string(),
            }),
            Err(fourcc) => ffmpeg::probe(path, Origin::Mp4Codec(&fourcc), opts),
        },
        Route::Other { container } => ffmpeg::probe(path, Origin::Container(&container), opts),
    }
}

/// Where a path's frames are read.
enum Route {
    Images(images::StoreKind),
    Mp4,
    /// Not an MP4; `container` names it for errors (the extension, or `unknown`).
    Other {
        container: String,
    },
}

fn classify(path: &Path) -> Result<Route> {
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => MediaError::NotFound {
            path: path.to_path_buf(),
        },
        _ => MediaError::File {
            path: path.to_path_buf(),
            source: e,
        },
    })?;
    if meta.is_dir() {
        return Ok(Route::Images(images::StoreKind::Directory));
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if name.ends_with(".zip") {
        return Ok(Route::Images(images::StoreKind::Zip));
    }
    if name.ends_with(".tar") {
        return Ok(Route::Images(images::StoreKind::Tar));
    }
    if name.ends_with(".tar.gz") || name.ends_with(".tgz") {
        return Ok(Route::Images(images::StoreKind::TarGz));
    }
    let extension = name.rsplit_once('.').map(|(_, e)| e.to_string());
    if let Some(ext) = &extension
        && images::is_image_extension(ext)
    {
        return Err(MediaError::InvalidInput {
            what: format!(
                "{} is a single image; pass the directory or archive holding the sequence",
                path.display()
            ),
        });
    }
    if looks_like_mp4(path)? || matches!(extension.as_deref(), Some("mp4" | "m4v" | "mov")) {
        return Ok(Route::Mp4);
    }
    Ok(Route::Other {
        container: extension.unwrap_or_else(|| "unknown".to_string()),
    })
}

/// Whether the file starts with an ISO base media box header (`ftyp`, or the boxes an old
/// QuickTime file may start with), whatever its name.
fn looks_like_mp4(path: &Path) -> Result<bool> {
    let mut head = [0u8; 8];
    let file = File::open(path).map_err(|e| MediaError::File {
        path: path.to_path_buf(),
        source: e,
    })?;
    let mut n = 0;
    let mut reader = file.take(8);
    while n < 8 {
        match reader.read(&mut head[n..]) {
            Ok(0) => return Ok(false),
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                return Err(MediaError::File {
                    path: path.to_path_buf(),
                    source: e,
                });
            }
        }
    }
    Ok(matches!(
        &head[4..8],
        b"ftyp" | b"moov" | b"mdat" | b"wide" | b"free" | b"skip"
    ))
}

/// Opens an MP4 with the H.264 reader; `Ok(Err(fourcc))` when its video track is in another
/// codec, which the reader names without decoding anything.
fn open_mp4(path: &Path) -> Result<std::result::Result<Mp4H264Reader<BufReader<File>>, String>> {
    let file = File::open(path).map_err(|e| MediaError::File {
        path: path.to_path_buf(),
        source: e,
    })?;
    match Mp4H264Reader::new(BufReader::new(file)) {
        Ok(reader) => Ok(Ok(reader)),
        Err(MediaError::UnsupportedCodec { codec, .. }) => Ok(Err(codec)),
        Err(e) => Err(in_file(path, e)),
    }
}

/// Puts the file's name into a reader error that lacks it.
fn in_file(path: &Path, e: MediaError) -> MediaError {
    match e {
        MediaError::Corrupt { what } => MediaError::Corrupt {
            what: format!("{}: {what}", path.display()),
        },
        MediaError::NoVideoTrack => MediaError::Corrupt {
            what: format!("{}: the MP4 has no video track", path.display()),
        },
        MediaError::Io(source) => MediaError::File {
            path: path.to_path_buf(),
            source,
        },
        other => other,
    }
}

/// An H.264 MP4 decoded by [`Mp4H264Reader`].
struct Mp4Source {
    path: PathBuf,
    reader: Mp4H264Reader<BufReader<File>>,
}

impl FrameSource for Mp4Source {
    fn kind(&self) -> SourceKind {
        SourceKind::Mp4H264
    }
    fn width(&self) -> u32 {
        self.reader.width()
    }
    fn height(&self) -> u32 {
        self.reader.height()
    }
    fn frame_count(&self) -> usize {
        self.reader.frame_count()
    }
    fn timestamps_secs(&self) -> Vec<f64> {
        self.reader.timestamps_secs()
    }
    fn next_frame(&mut self) -> Result<Option<VideoFrame>> {
        let (width, height) = (self.reader.width(), self.reader.height());
        let frame = self
            .reader
            .next_frame()
            .map_err(|e| in_file(&self.path, e))?;
        Ok(frame.map(|f| VideoFrame {
            index: f.index,
            pts_secs: f.pts_secs,
            width,
            height,
            rgb: f.rgb,
        }))
    }
}

/// Presentation time of frame `index` of a sequence at `fps`, as the MP4 reader computes it:
/// an exact integer ratio divided once, so it is the correctly rounded value.
pub(crate) fn sequence_time_secs(index: usize, fps: Fps) -> f64 {
    (index as u128 * u128::from(fps.den())) as f64 / fps.num() as f64
}
