//! Decoding: finds the H.264 video track of an MP4, reads its samples in decode order and
//! turns them into RGB frames with OpenH264. Knows nothing about encoding.

use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Seek, SeekFrom};

use mp4_atom::{Decode, Moov};
use openh264::OpenH264API;
use openh264::decoder::{DecodedYUV, Decoder, DecoderConfig, Flush};
use openh264::formats::YUVSource;

use crate::error::{MediaError, Result, corrupt};
use crate::fps::Fps;
use crate::nal::{length_prefixed_to_annex_b, push_annex_b};
use crate::tables::{VideoTrack, is_h264, sniff_video_codec, unsupported, video_track};

/// A `moov` larger than this is refused rather than read into memory; an hour at 60 fps
/// needs under 2 MiB of sample tables.
const MAX_MOOV_BYTES: u64 = 256 << 20;

/// One decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Position in presentation order, from 0.
    pub index: usize,
    /// Presentation time in media ticks (see [`Mp4H264Reader::timescale`]).
    pub pts_ticks: i64,
    /// Presentation time in seconds: `pts_ticks / timescale`.
    pub pts_secs: f64,
    /// Packed RGB8, `width * height * 3` bytes, rows top to bottom.
    pub rgb: Vec<u8>,
}

/// Reads the first video track of an MP4 whose codec is H.264 (`avc1` or `avc3`).
pub struct Mp4H264Reader<R: Read + Seek> {
    input: R,
    track: VideoTrack,
    fps: Fps,
    decoder: Decoder,
    /// Presentation times in ticks, sorted: the decoder emits frames in this order.
    presentation: Vec<i64>,
    next_sample: usize,
    frames_out: usize,
    /// Frames the decoder released at the final flush, not yet returned.
    pending: VecDeque<Vec<u8>>,
    flushed: bool,
    sample: Vec<u8>,
    annex_b: Vec<u8>,
}

impl<R: Read + Seek> std::fmt::Debug for Mp4H264Reader<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mp4H264Reader")
            .field("width", &self.track.width)
            .field("height", &self.track.height)
            .field("fps", &self.fps)
            .field("frames", &self.track.samples.len())
            .field("frames_out", &self.frames_out)
            .finish_non_exhaustive()
    }
}

impl<R: Read + Seek> Mp4H264Reader<R> {
    /// Parses the MP4 structure of `input` (offsets are from the start of the stream) and
    /// prepares to decode its video track.
    ///
    /// A video track in another codec gives [`MediaError::UnsupportedCodec`]; a stream that is
    /// not a complete MP4 gives [`MediaError::Corrupt`].
    pub fn new(mut input: R) -> Result<Self> {
        let stream_len = input.seek(SeekFrom::End(0))?;
        let (moov_at, moov_bytes) = read_moov(&mut input, stream_len)?;
        let moov = match Moov::decode(&mut moov_bytes.as_slice()) {
            Ok(moov) => moov,
            // A sample entry the box library cannot parse (a camera's hvc1 with an odd hvcC,
            // or a QuickTime codec it has never heard of) must still be reported as that
            // codec, so the caller knows to reach for ffmpeg rather than a backup copy.
            Err(e) => match sniff_video_codec(&moov_bytes) {
                Some(fourcc) if !is_h264(&fourcc) => {
                    return Err(unsupported(&String::from_utf8_lossy(&fourcc)));
                }
                _ => return Err(corrupt(format!("moov at offset {moov_at}: {e}"))),
            },
        };
        let track = video_track(&moov, stream_len)?;

        if track.duration_ticks == 0 {
            return Err(corrupt("video track's sample durations sum to 0"));
        }
        let n = track.samples.len() as u64;
        let fps = n
            .checked_mul(u64::from(track.timescale))
            .ok_or_else(|| corrupt("frame rate does not fit 64 bits"))
            .and_then(|num| {
                Fps::new(num, track.duration_ticks).map_err(|e| corrupt(e.to_string()))
            })?;

        let mut presentation: Vec<i64> = track.samples.iter().map(|s| s.pts).collect();
        presentation.sort_unstable();

        // No flush after each decode: with B-frames the decoder must hold pictures back to
        // reorder them, and everything left is flushed once after the last sample.
        let config = DecoderConfig::new().flush_after_decode(Flush::NoFlush);
        let decoder = Decoder::with_api_config(OpenH264API::from_source(), config)
            .map_err(|e| corrupt(format!("starting the H.264 decoder: {e}")))?;

        Ok(Self {
            input,
            track,
            fps,
            decoder,
            presentation,
            next_sample: 0,
            frames_out: 0,
            pending: VecDeque::new(),
            flushed: false,
            sample: Vec::new(),
            annex_b: Vec::new(),
        })
    }

    /// Frame width in pixels, from the sample entry.
    pub fn width(&self) -> u32 {
        self.track.width
    }

    /// Frame height in pixels, from the sample entry.
    pub fn height(&self) -> u32 {
        self.track.height
    }

    /// Number of frames (samples) in the track.
    pub fn frame_count(&self) -> usize {
        self.track.samples.len()
    }

    /// Ticks per second of the track's media timeline.
    pub fn timescale(&self) -> u32 {
        self.track.timescale
    }

    /// Mean frame rate as an exact rational: frames × timescale / total duration in ticks.
    /// For a constant-rate track this is exactly `timescale / sample_delta`.
    pub fn fps(&self) -> Fps {
        self.fps
    }

    /// Presentation time of every frame in ticks, in presentation order.
    pub fn timestamps_ticks(&self) -> &[i64] {
        &self.presentation
    }

    /// Presentation time of every frame in seconds, in presentation order.
    pub fn timestamps_secs(&self) -> Vec<f64> {
        self.presentation
            .iter()
            .map(|&t| self.ticks_to_secs(t))
            .collect()
    }

    /// Decode-order indices of the sync (IDR) samples, where decoding can start.
    pub fn sync_sample_indices(&self) -> Vec<usize> {
        let samples = &self.track.samples;
        (0..samples.len()).filter(|&i| samples[i].sync).collect()
    }

    /// Decodes the next frame in presentation order; `None` after the last one.
    ///
    /// A sample the decoder rejects, or a track that yields fewer pictures than samples, is
    /// [`MediaError::Corrupt`].
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        let (w, h) = (self.track.width, self.track.height);
        loop {
            if let Some(rgb) = self.pending.pop_front() {
                return self.emit(rgb).map(Some);
            }
            if let Some(i) =
                (self.next_sample < self.track.samples.len()).then_some(self.next_sample)
            {
                self.next_sample += 1;
                self.load_annex_b(i)?;
                let decoded = self
                    .decoder
                    .decode(&self.annex_b)
                    .map_err(|e| corrupt(format!("sample {i}: H.264 decoder rejected it: {e}")))?;
                if let Some(yuv) = decoded {
                    let rgb = to_rgb(&yuv, w, h, i)?;
                    return self.emit(rgb).map(Some);
                }
                continue;
            }
            if !self.flushed {
                self.flushed = true;
                let frames = self
                    .decoder
                    .flush_remaining()
                    .map_err(|e| corrupt(format!("flushing the H.264 decoder: {e}")))?;
                let n = self.track.samples.len();
                for yuv in &frames {
                    self.pending.push_back(to_rgb(yuv, w, h, n)?);
                }
                continue;
            }
            let n = self.track.samples.len();
            if self.frames_out < n {
                return Err(corrupt(format!(
                    "the decoder produced {} pictures from {n} samples",
                    self.frames_out
                )));
            }
            return Ok(None);
        }
    }

    /// Wraps the next picture in presentation order with its timestamp.
    fn emit(&mut self, rgb: Vec<u8>) -> Result<Frame> {
        let index = self.frames_out;
        let Some(&pts_ticks) = self.presentation.get(index) else {
            return Err(corrupt(format!(
                "the decoder produced more pictures than the {} samples",
                self.presentation.len()
            )));
        };
        self.frames_out += 1;
        Ok(Frame {
            index,
            pts_ticks,
            pts_secs: self.ticks_to_secs(pts_ticks),
            rgb,
        })
    }

    fn ticks_to_secs(&self, ticks: i64) -> f64 {
        // Both are exact integers in f64 (|ticks| < 2^53 for any real file), so this is the
        // correctly rounded value of the exact rational.
        ticks as f64 / f64::from(self.track.timescale)
    }

    /// Reads sample `i` and converts it to Annex B in `self.annex_b`, with the `avcC`
    /// parameter sets in front of every sync sample so decoding can start at any of them.
    fn load_annex_b(&mut self, i: usize) -> Result<()> {
        let sample = self.track.samples[i];
        self.input.seek(SeekFrom::Start(sample.offset))?;
        self.sample.resize(sample.size as usize, 0);
        self.input
            .read_exact(&mut self.sample)
            .map_err(|e| match e.kind() {
                ErrorKind::UnexpectedEof => corrupt(format!("sample {i}: stream ended inside it")),
                _ => MediaError::Io(e),
            })?;

        self.annex_b.clear();
        if sample.sync || i == 0 {
            for ps in self.track.sps.iter().chain(&self.track.pps) {
                push_annex_b(&mut self.annex_b, ps);
            }
        }
        length_prefixed_to_annex_b(&self.sample, self.track.length_size, i, &mut self.annex_b)
    }
}

/// Converts a decoded picture to packed RGB8, refusing one whose size disagrees with the
/// sample entry (which `write_rgb8` would otherwise assert on).
fn to_rgb(yuv: &DecodedYUV<'_>, width: u32, height: u32, sample: usize) -> Result<Vec<u8>> {
    let (w, h) = (width as usize, height as usize);
    if yuv.dimensions() != (w, h) {
        let (dw, dh) = yuv.dimensions();
        return Err(corrupt(format!(
            "sample {sample}: decoded picture is {dw}x{dh}, the sample entry says {w}x{h}"
        )));
    }
    let mut rgb = vec![0u8; w * h * 3];
    yuv.write_rgb8(&mut rgb);
    Ok(rgb)
}

/// Walks the top-level boxes of the stream and returns the `moov` box (header included) and
/// its offset.
fn read_moov<R: Read + Seek>(input: &mut R, stream_len: u64) -> Result<(u64, Vec<u8>)> {
    let mut pos = 0u64;
    while pos < stream_len {
        let left = stream_len - pos;
        if left < 8 {
            return Err(corrupt(format!(
                "{left} stray bytes at offset {pos}, too few for a box header"
            )));
        }
        input.seek(SeekFrom::Start(pos))?;
        let mut head = [0u8; 8];
        input.read_exact(&mut head)?;
        let size32 = u32::from_be_bytes([head[0], head[1], head[2], head[3]]);
        let kind = [head[4], head[5], head[6], head[7]];
        let (size, header_len) = match size32 {
            0 => (left, 8),
            1 => {
                if left < 16 {
                    return Err(corrupt(format!("box header at offset {pos} is cut off")));
                }
                let mut large = [0u8; 8];
                input.read_exact(&mut large)?;
                (u64::from_be_bytes(large), 16)
            }
            n => (u64::from(n), 8),
        };
        let name = String::from_utf8_lossy(&kind).into_owned();
        if size < header_len {
            return Err(corrupt(format!(
                "box `{name}` at offset {pos} has size {size}"
            )));
        }
        if size > left {
            return Err(corrupt(format!(
                "box `{name}` at offset {pos} declares {size} bytes but only {left} remain \
                 (truncated file?)"
            )));
        }
        if &kind == b"moov" {
            if size > MAX_MOOV_BYTES {
                return Err(corrupt(format!(
                    "moov of {size} bytes is implausibly large"
                )));
            }
            input.seek(SeekFrom::Start(pos))?;
            let mut bytes = vec![0u8; size as usize];
            input.read_exact(&mut bytes)?;
            return Ok((pos, bytes));
        }
        pos += size;
    }
    Err(corrupt("no moov box (truncated or not an MP4)"))
}
