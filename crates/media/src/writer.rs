//! Encoding: RGB frames -> OpenH264 -> length-prefixed samples streamed into `mdat`, with the
//! `moov` written at the end. Owns the encoder settings; knows nothing about reading.

use std::io::{Seek, SeekFrom, Write};

use mp4_atom::{Encode, FourCC, Ftyp};
use openh264::OpenH264API;
use openh264::encoder::{
    BitRate, Encoder, EncoderConfig, FrameRate, FrameType, IntraFramePeriod, QpRange,
    RateControlMode, UsageType, VuiConfig,
};
use openh264::formats::{RgbSliceU8, YUVBuffer};

use crate::error::{MediaError, Result};
use crate::fps::Fps;
use crate::nal::{NAL_IDR, NAL_PPS, NAL_SPS, nal_type, push_length_prefixed, split_annex_b};
use crate::tables::{TrackSpec, WrittenSample, build_moov, timing_for};

/// Largest frame side OpenH264 encodes (level 5.2).
const MAX_LONG_SIDE: u32 = 3840;
/// Largest short side OpenH264 encodes.
const MAX_SHORT_SIDE: u32 = 2160;

/// Writes RGB frames as an H.264 (`avc1`) MP4 video track at a constant frame rate.
///
/// Frames are encoded with OpenH264 at high quality (quantiser 14 to 20, no frame skipping)
/// on one thread, with an IDR frame every second, so the same frames always give the same
/// bytes and every second is a seek point.
pub struct Mp4H264Writer<W: Write + Seek> {
    out: W,
    encoder: Encoder,
    width: u32,
    height: u32,
    fps: Fps,
    timescale: u32,
    sample_delta: u32,
    /// Where the `mdat` box starts, to patch its size in `finish`.
    mdat_start: u64,
    /// Where the next sample will be written.
    cursor: u64,
    sps: Option<Vec<u8>>,
    pps: Option<Vec<u8>>,
    samples: Vec<WrittenSample>,
    /// Reused per frame so pushing does not allocate a new sample buffer each time.
    sample_buf: Vec<u8>,
}

impl<W: Write + Seek> std::fmt::Debug for Mp4H264Writer<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mp4H264Writer")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("fps", &self.fps)
            .field("frames", &self.samples.len())
            .finish_non_exhaustive()
    }
}

/// Size of the `mdat` header we write: 32-bit size 1, type, then a 64-bit size, so files over
/// 4 GiB need no rewrite.
const MDAT_HEADER_LEN: u64 = 16;

impl<W: Write + Seek> Mp4H264Writer<W> {
    /// Starts an MP4 at `out`'s current position for `width`×`height` frames at `fps`.
    ///
    /// Both sides must be even (4:2:0 chroma) and within 3840×2160 in either orientation.
    pub fn new(mut out: W, width: u32, height: u32, fps: Fps) -> Result<Self> {
        let (long, short) = (width.max(height), width.min(height));
        if width == 0 || height == 0 || !width.is_multiple_of(2) || !height.is_multiple_of(2) {
            return Err(MediaError::InvalidInput {
                what: format!("frame size {width}x{height}: both sides must be even and non-zero"),
            });
        }
        if long > MAX_LONG_SIDE || short > MAX_SHORT_SIDE {
            return Err(MediaError::InvalidInput {
                what: format!("frame size {width}x{height} exceeds OpenH264's 3840x2160"),
            });
        }
        let (timescale, sample_delta) = timing_for(fps)?;

        // One second between IDR frames, rounded up for fractional rates.
        let gop = u32::try_from(fps.num().div_ceil(fps.den()))
            .unwrap_or(u32::MAX)
            .max(1);
        let target_bps = (u64::from(width) * u64::from(height) * u64::from(gop))
            .clamp(2_000_000, 200_000_000) as u32;
        let config = EncoderConfig::new()
            // OpenH264 rejects the non-real-time camera usage at initialisation; real-time
            // camera usage with rate control off is the same quality at a fixed QP.
            .usage_type(UsageType::CameraVideoRealTime)
            // Quality-mode rate control with the quantiser clamped to 14..=20: the bitrate
            // target (about one bit per pixel) is generous, so the clamp rather than the
            // target sets quality, and a QP of at most 20 keeps coding loss well under the
            // 4:2:0 chroma loss (measured: 42 dB at 640x480 against 39 dB at fixed QP 26).
            .rate_control_mode(RateControlMode::Quality)
            .qp(QpRange::new(14, 20))
            .bitrate(BitRate::from_bps(target_bps))
            .skip_frames(false)
            .adaptive_quantization(false)
            .background_detection(false)
            // Scene-change IDRs would move seek points around; keyframes are periodic only.
            .scene_change_detect(false)
            .intra_frame_period(IntraFramePeriod::from_num_frames(gop))
            .max_frame_rate(FrameRate::from_hz(fps.as_f64() as f32))
            // A single thread: OpenH264's slice threading is the only source of run-to-run
            // differences, and the server runs several encodes side by side anyway.
            .num_threads(1)
            // OpenH264's RGB->YUV conversion uses BT.601 limited-range coefficients; say so.
            .vui(VuiConfig::bt601());
        let encoder =
            Encoder::with_api_config(OpenH264API::from_source(), config).map_err(|e| {
                MediaError::Encoder {
                    what: e.to_string(),
                }
            })?;

        let start = out.stream_position()?;
        let ftyp = Ftyp {
            major_brand: FourCC::new(b"isom"),
            minor_version: 512,
            compatible_brands: vec![
                FourCC::new(b"isom"),
                FourCC::new(b"iso2"),
                FourCC::new(b"avc1"),
                FourCC::new(b"mp41"),
            ],
        };
        let mut head = Vec::new();
        ftyp.encode(&mut head).map_err(|e| MediaError::Encoder {
            what: format!("encoding ftyp: {e}"),
        })?;
        out.write_all(&head)?;
        let mdat_start = start + head.len() as u64;
        // The 64-bit size stays 0 until `finish` patches it, since only then is it known.
        let mut mdat_head = [0u8; MDAT_HEADER_LEN as usize];
        mdat_head[..4].copy_from_slice(&1u32.to_be_bytes());
        mdat_head[4..8].copy_from_slice(b"mdat");
        out.write_all(&mdat_head)?;

        Ok(Self {
            out,
            encoder,
            width,
            height,
            fps,
            timescale,
            sample_delta,
            mdat_start,
            cursor: mdat_start + MDAT_HEADER_LEN,
            sps: None,
            pps: None,
            samples: Vec::new(),
            sample_buf: Vec::new(),
        })
    }

    /// Encodes one frame of packed RGB8 (`width * height * 3` bytes, rows top to bottom).
    pub fn push_rgb(&mut self, rgb: &[u8]) -> Result<()> {
        let (w, h) = (self.width as usize, self.height as usize);
        if rgb.len() != w * h * 3 {
            return Err(MediaError::InvalidInput {
                what: format!(
                    "frame {} has {} bytes; {w}x{h} RGB8 needs {}",
                    self.samples.len(),
                    rgb.len(),
                    w * h * 3
                ),
            });
        }
        // The length and even sides were checked above and in `new`, which is all
        // `RgbSliceU8::new` asserts.
        let yuv = YUVBuffer::from_rgb8_source(RgbSliceU8::new(rgb, (w, h)));

        let index = self.samples.len();
        // u128: index × 1000 × den can pass 2^64 for long takes at fractional rates.
        let millis = u64::try_from(
            (index as u128 * 1000 * u128::from(self.fps.den())) / u128::from(self.fps.num()),
        )
        .unwrap_or(u64::MAX);
        let bitstream = self
            .encoder
            .encode_at(&yuv, openh264::Timestamp::from_millis(millis))
            .map_err(|e| MediaError::Encoder {
                what: format!("frame {index}: {e}"),
            })?;
        if matches!(bitstream.frame_type(), FrameType::Skip | FrameType::Invalid) {
            return Err(MediaError::Encoder {
                what: format!(
                    "frame {index}: OpenH264 returned {:?}",
                    bitstream.frame_type()
                ),
            });
        }

        let annex_b = bitstream.to_vec();
        self.sample_buf.clear();
        let mut sync = false;
        for nal in split_annex_b(&annex_b) {
            match nal_type(nal) {
                // Parameter sets go into avcC, not the samples, as `avc1` requires.
                Some(NAL_SPS) => keep_parameter_set(&mut self.sps, nal, "SPS")?,
                Some(NAL_PPS) => keep_parameter_set(&mut self.pps, nal, "PPS")?,
                kind => {
                    sync |= kind == Some(NAL_IDR);
                    push_length_prefixed(&mut self.sample_buf, nal)?;
                }
            }
        }
        if self.sample_buf.is_empty() {
            return Err(MediaError::Encoder {
                what: format!("frame {index}: OpenH264 produced no slice data"),
            });
        }
        if index == 0 && !sync {
            return Err(MediaError::Encoder {
                what: "the first frame is not an IDR frame".to_string(),
            });
        }

        let size = u32::try_from(self.sample_buf.len()).map_err(|_| MediaError::Encoder {
            what: format!("frame {index} encoded to more than 4 GiB"),
        })?;
        self.out.write_all(&self.sample_buf)?;
        self.samples.push(WrittenSample {
            offset: self.cursor,
            size,
            sync,
        });
        self.cursor += u64::from(size);
        Ok(())
    }

    /// Number of frames pushed so far.
    pub fn frame_count(&self) -> usize {
        self.samples.len()
    }

    /// Patches the `mdat` size, writes the `moov` and returns the stream, positioned at its end.
    ///
    /// At least one frame must have been pushed: the `avcC` needs the encoder's SPS and PPS.
    pub fn finish(mut self) -> Result<W> {
        let (Some(sps), Some(pps)) = (self.sps.as_deref(), self.pps.as_deref()) else {
            return Err(MediaError::InvalidInput {
                what: "no frames were pushed; an H.264 MP4 needs at least one".to_string(),
            });
        };
        let spec = TrackSpec {
            // `new` bounded both sides by 3840.
            width: self.width as u16,
            height: self.height as u16,
            timescale: self.timescale,
            sample_delta: self.sample_delta,
            sps,
            pps,
        };
        let moov = build_moov(&spec, &self.samples)?;
        let mut moov_bytes = Vec::new();
        moov.encode(&mut moov_bytes)
            .map_err(|e| MediaError::Encoder {
                what: format!("encoding moov: {e}"),
            })?;

        let end = self.cursor;
        self.out.seek(SeekFrom::Start(self.mdat_start + 8))?;
        self.out.write_all(&(end - self.mdat_start).to_be_bytes())?;
        self.out.seek(SeekFrom::Start(end))?;
        self.out.write_all(&moov_bytes)?;
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Records the first SPS or PPS and checks later ones repeat it: one `avcC` describes the
/// whole track, so a changed parameter set could not be represented.
fn keep_parameter_set(slot: &mut Option<Vec<u8>>, nal: &[u8], what: &str) -> Result<()> {
    match slot {
        None => {
            *slot = Some(nal.to_vec());
            Ok(())
        }
        Some(first) if first.as_slice() == nal => Ok(()),
        Some(_) => Err(MediaError::Encoder {
            what: format!("OpenH264 changed the {what} mid-stream"),
        }),
    }
}
