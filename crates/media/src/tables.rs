//! The MP4 `moov` of one H.264 video track: built from written samples, and read back into a
//! flat sample list. Pure: no I/O here, so both directions are tested on structures alone.

use mp4_atom::{
    Avc1, Avcc, AvccExt, Co64, Codec, Dinf, Dref, DrefEntry, FixedPoint, FourCC, Hdlr, Mdhd, Mdia,
    Minf, Moov, Mvhd, Stbl, Stco, Stsc, StscEntry, Stsd, Stss, Stsz, StszSamples, Stts, SttsEntry,
    Tkhd, Trak, Url, Visual, Vmhd,
};

use crate::error::{MediaError, Result, corrupt};
use crate::fps::Fps;

/// Where one encoded frame landed in `mdat`, as the writer records it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WrittenSample {
    /// Absolute byte offset of the sample in the stream.
    pub offset: u64,
    /// Sample size in bytes.
    pub size: u32,
    /// Whether the sample is an IDR frame a decoder can start from.
    pub sync: bool,
}

/// Media timescale and per-frame tick count that represent `fps` exactly.
///
/// Whole rates get 1000 ticks per frame (30 fps -> timescale 30000), the common convention that
/// leaves room for later edits; fractional rates use the rational itself (30000/1001 ->
/// timescale 30000, 1001 ticks per frame), so every frame duration is an exact integer.
pub(crate) fn timing_for(fps: Fps) -> Result<(u32, u32)> {
    let too_big = || MediaError::InvalidInput {
        what: format!(
            "frame rate {}/{} does not fit a 32-bit MP4 timescale",
            fps.num(),
            fps.den()
        ),
    };
    let (timescale, delta) = if fps.den() == 1 {
        match fps.num().checked_mul(1000) {
            Some(ts) if ts <= u64::from(u32::MAX) => (ts, 1000),
            _ => (fps.num(), 1),
        }
    } else {
        (fps.num(), fps.den())
    };
    Ok((
        u32::try_from(timescale).map_err(|_| too_big())?,
        u32::try_from(delta).map_err(|_| too_big())?,
    ))
}

/// Frame size, timing and parameter sets of the track being written.
#[derive(Debug, Clone)]
pub(crate) struct TrackSpec<'a> {
    pub width: u16,
    pub height: u16,
    pub timescale: u32,
    pub sample_delta: u32,
    pub sps: &'a [u8],
    pub pps: &'a [u8],
}

/// The `moov` for one constant-frame-rate `avc1` track over `samples`.
///
/// Every creation and modification time is 0 so identical frames give identical files.
pub(crate) fn build_moov(spec: &TrackSpec<'_>, samples: &[WrittenSample]) -> Result<Moov> {
    let count =
        u32::try_from(samples.len()).map_err(|_| corrupt("more than 2^32 samples in one track"))?;
    let duration = u64::from(count) * u64::from(spec.sample_delta);

    let mut avcc = Avcc::new(spec.sps, spec.pps).map_err(|e| MediaError::Encoder {
        what: format!("OpenH264 emitted an SPS mp4-atom rejects: {e}"),
    })?;
    // High-family profiles carry chroma format and bit depth in avcC; 4:2:0 8-bit is all
    // OpenH264 produces.
    if matches!(avcc.avc_profile_indication, 100 | 110 | 122 | 144) {
        avcc.ext = Some(AvccExt::default());
    }

    let avc1 = Avc1 {
        visual: Visual {
            data_reference_index: 1,
            width: spec.width,
            height: spec.height,
            ..Visual::default()
        },
        avcc,
        ..Avc1::default()
    };

    let sync: Vec<u32> = (1..=count)
        .zip(samples)
        .filter(|(_, s)| s.sync)
        .map(|(i, _)| i)
        .collect();
    // Writing stss only when some sample is not sync follows the spec: no stss means "all sync".
    let stss = (sync.len() != samples.len()).then_some(Stss { entries: sync });

    // One sample per chunk: chunk offsets are then the sample offsets, which is simplest to
    // write and to check, at 4-8 bytes per frame.
    let offsets: Vec<u64> = samples.iter().map(|s| s.offset).collect();
    let (stco, co64) = if offsets.iter().all(|&o| o <= u64::from(u32::MAX)) {
        let entries = offsets.iter().map(|&o| o as u32).collect();
        (Some(Stco { entries }), None)
    } else {
        (None, Some(Co64 { entries: offsets }))
    };

    let stbl = Stbl {
        stsd: Stsd {
            codecs: vec![Codec::Avc1(avc1)],
        },
        stts: Stts {
            entries: if count == 0 {
                Vec::new()
            } else {
                vec![SttsEntry {
                    sample_count: count,
                    sample_delta: spec.sample_delta,
                }]
            },
        },
        stss,
        stsc: Stsc {
            entries: vec![StscEntry {
                first_chunk: 1,
                samples_per_chunk: 1,
                sample_description_index: 1,
            }],
        },
        stsz: Stsz {
            samples: StszSamples::Different {
                sizes: samples.iter().map(|s| s.size).collect(),
            },
        },
        stco,
        co64,
        ..Stbl::default()
    };

    let trak = Trak {
        tkhd: Tkhd {
            creation_time: 0,
            modification_time: 0,
            track_id: 1,
            duration,
            enabled: true,
            in_movie: true,
            width: FixedPoint::new(spec.width, 0),
            height: FixedPoint::new(spec.height, 0),
            ..Tkhd::default()
        },
        mdia: Mdia {
            mdhd: Mdhd {
                creation_time: 0,
                modification_time: 0,
                timescale: spec.timescale,
                duration,
                language: "und".to_string(),
            },
            hdlr: Hdlr {
                handler: FourCC::new(b"vide"),
                name: "VideoHandler".to_string(),
            },
            minf: Minf {
                vmhd: Some(Vmhd::default()),
                dinf: Dinf {
                    dref: Dref {
                        entries: vec![DrefEntry::Url(Url {
                            location: String::new(),
                        })],
                    },
                },
                stbl,
                ..Minf::default()
            },
        },
        ..Trak::default()
    };

    Ok(Moov {
        mvhd: Mvhd {
            creation_time: 0,
            modification_time: 0,
            // The movie timescale equals the media timescale, so durations are exact in both.
            timescale: spec.timescale,
            duration,
            rate: FixedPoint::new(1, 0),
            volume: FixedPoint::new(1, 0),
            next_track_id: 2,
            ..Mvhd::default()
        },
        trak: vec![trak],
        ..Moov::default()
    })
}

/// One sample of the track being read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Sample {
    /// Absolute byte offset in the stream.
    pub offset: u64,
    /// Size in bytes.
    pub size: u32,
    /// Presentation time in media ticks, after the edit list's start offset.
    pub pts: i64,
    /// Whether decoding can start here.
    pub sync: bool,
}

/// What the reader needs from the H.264 video track.
#[derive(Debug, Clone)]
pub(crate) struct VideoTrack {
    pub width: u32,
    pub height: u32,
    pub timescale: u32,
    /// Sum of all sample durations, in media ticks.
    pub duration_ticks: u64,
    /// Bytes in each NAL length prefix (1, 2 or 4).
    pub length_size: usize,
    pub sps: Vec<Vec<u8>>,
    pub pps: Vec<Vec<u8>>,
    /// Samples in decode order.
    pub samples: Vec<Sample>,
}

/// Hint attached to every [`MediaError::UnsupportedCodec`].
const FFMPEG_HINT: &str = "only H.264 (avc1/avc3) is decoded here; transcode with ffmpeg, \
     e.g. `ffmpeg -i in.mp4 -c:v libx264 -crf 16 -pix_fmt yuv420p out.mp4`";

/// The error for a video track in codec `fourcc`.
pub(crate) fn unsupported(fourcc: &str) -> MediaError {
    MediaError::UnsupportedCodec {
        codec: fourcc.to_string(),
        hint: FFMPEG_HINT.to_string(),
    }
}

/// Whether a sample entry fourcc is one of H.264's.
pub(crate) fn is_h264(fourcc: &[u8; 4]) -> bool {
    matches!(fourcc, b"avc1" | b"avc3")
}

/// The fourcc of the first video track's first sample entry, found by walking box headers
/// alone (`moov` box bytes, header included). Used when the full parse fails, so that a
/// foreign codec is named even if its configuration box is unreadable.
pub(crate) fn sniff_video_codec(moov: &[u8]) -> Option<[u8; 4]> {
    let (_, moov_body) = boxes(moov).next()?;
    boxes(moov_body)
        .filter(|(kind, _)| kind == b"trak")
        .find_map(|(_, trak)| {
            let mdia = child(trak, b"mdia")?;
            // hdlr: version/flags (4), pre_defined (4), handler_type (4).
            let handler = child(mdia, b"hdlr")?.get(8..12)?;
            if handler != b"vide" {
                return None;
            }
            let stsd = child(child(child(mdia, b"minf")?, b"stbl")?, b"stsd")?;
            // stsd: version/flags (4), entry_count (4), then the first entry's size and type.
            stsd.get(12..16)?.try_into().ok()
        })
}

/// The body of the first child box of kind `kind`.
fn child<'a>(body: &'a [u8], kind: &[u8; 4]) -> Option<&'a [u8]> {
    boxes(body).find(|(k, _)| k == kind).map(|(_, b)| b)
}

/// Iterates `(kind, body)` over consecutive boxes in `bytes`, stopping at the first
/// malformed header.
fn boxes(mut bytes: &[u8]) -> impl Iterator<Item = ([u8; 4], &[u8])> {
    std::iter::from_fn(move || {
        let size32 = u32::from_be_bytes(bytes.get(0..4)?.try_into().ok()?);
        let kind: [u8; 4] = bytes.get(4..8)?.try_into().ok()?;
        let (size, header) = match size32 {
            0 => (bytes.len(), 8),
            1 => (
                usize::try_from(u64::from_be_bytes(bytes.get(8..16)?.try_into().ok()?)).ok()?,
                16,
            ),
            n => (n as usize, 8),
        };
        let body = bytes.get(header..size)?;
        bytes = &bytes[size..];
        Some((kind, body))
    })
}

/// The four-character code of a sample entry.
fn codec_fourcc(codec: &Codec) -> String {
    if let Codec::Unknown(kind, _) = codec {
        return kind.to_string();
    }
    // mp4-atom has no accessor for a known entry's fourcc, but every box encodes as
    // size (4 bytes) + type (4 bytes) + body, so the type is bytes 4..8 of its encoding.
    let mut buf = Vec::new();
    match mp4_atom::Encode::encode(codec, &mut buf) {
        Ok(()) if buf.len() >= 8 => String::from_utf8_lossy(&buf[4..8]).into_owned(),
        _ => "unknown".to_string(),
    }
}

/// Finds the first video track and flattens its sample table, checking every sample lies
/// inside a stream of `stream_len` bytes.
pub(crate) fn video_track(moov: &Moov, stream_len: u64) -> Result<VideoTrack> {
    let trak = moov
        .trak
        .iter()
        .find(|t| t.mdia.hdlr.handler == FourCC::new(b"vide"))
        .ok_or(MediaError::NoVideoTrack)?;
    let stbl = &trak.mdia.minf.stbl;

    let Some(codec) = stbl.stsd.codecs.first() else {
        return Err(corrupt("video track's stsd has no sample entry"));
    };
    let (visual, avcc) = match codec {
        Codec::Avc1(avc1) => (&avc1.visual, &avc1.avcc),
        Codec::Avc3(avc3) => (&avc3.visual, &avc3.avcc),
        other => return Err(unsupported(&codec_fourcc(other))),
    };
    let length_size = usize::from(avcc.length_size);
    if !matches!(length_size, 1 | 2 | 4) {
        return Err(corrupt(format!(
            "avcC NAL length size {length_size} (must be 1, 2 or 4)"
        )));
    }

    let timescale = trak.mdia.mdhd.timescale;
    if timescale == 0 {
        return Err(corrupt("mdhd timescale is 0"));
    }

    let sizes = sample_sizes(&stbl.stsz, stream_len)?;
    let n = sizes.len();
    if n == 0 {
        return Err(corrupt("video track has no samples"));
    }

    // Decode times from stts; each entry's count is bounded by n, so a hostile table cannot
    // make this loop run longer than the sample count.
    let mut dts = Vec::with_capacity(n);
    let mut t: u64 = 0;
    for entry in &stbl.stts.entries {
        for _ in 0..entry.sample_count {
            if dts.len() == n {
                return Err(corrupt(format!("stts lists more samples than stsz's {n}")));
            }
            dts.push(t);
            t = t
                .checked_add(u64::from(entry.sample_delta))
                .ok_or_else(|| corrupt("stts decode times overflow 64 bits"))?;
        }
    }
    if dts.len() != n {
        return Err(corrupt(format!(
            "stts lists {} samples, stsz {n}",
            dts.len()
        )));
    }
    let duration_ticks = t;

    // Composition offsets; absent means presentation order is decode order.
    let mut cts_offsets = vec![0i64; n];
    if let Some(ctts) = &stbl.ctts {
        let mut i = 0usize;
        for entry in &ctts.entries {
            for _ in 0..entry.sample_count {
                let Some(slot) = cts_offsets.get_mut(i) else {
                    return Err(corrupt(format!("ctts lists more samples than stsz's {n}")));
                };
                *slot = entry.sample_offset;
                i += 1;
            }
        }
        if i != n {
            return Err(corrupt(format!("ctts lists {i} samples, stsz {n}")));
        }
    }

    // The first non-empty edit says which media time is shown first (encoders with B-frames
    // shift it by the reorder delay); presentation times are reported relative to it. Empty
    // edits (an initial dwell) are not applied.
    let edit_start = trak
        .edts
        .as_ref()
        .and_then(|e| e.elst.as_ref())
        .and_then(|elst| elst.entries.iter().find_map(|e| e.media_time))
        .map_or(Ok(0i64), |t| {
            i64::try_from(t).map_err(|_| corrupt("edit list media time exceeds 63 bits"))
        })?;

    let offsets = sample_offsets(stbl, &sizes)?;

    let sync_flags = match &stbl.stss {
        None => vec![true; n],
        Some(stss) => {
            let mut flags = vec![false; n];
            for &k in &stss.entries {
                let slot = (k as usize)
                    .checked_sub(1)
                    .and_then(|i| flags.get_mut(i))
                    .ok_or_else(|| corrupt(format!("stss names sample {k} of {n}")))?;
                *slot = true;
            }
            flags
        }
    };

    let mut samples = Vec::with_capacity(n);
    for i in 0..n {
        let (offset, size) = (offsets[i], sizes[i]);
        if offset
            .checked_add(u64::from(size))
            .is_none_or(|end| end > stream_len)
        {
            return Err(corrupt(format!(
                "sample {i} ({size} bytes at offset {offset}) extends past the end of the \
                 {stream_len}-byte stream"
            )));
        }
        let dts_i = i64::try_from(dts[i]).map_err(|_| corrupt("decode time exceeds 63 bits"))?;
        let pts = dts_i
            .checked_add(cts_offsets[i])
            .and_then(|p| p.checked_sub(edit_start))
            .ok_or_else(|| corrupt(format!("sample {i}: presentation time overflows")))?;
        samples.push(Sample {
            offset,
            size,
            pts,
            sync: sync_flags[i],
        });
    }

    Ok(VideoTrack {
        width: u32::from(visual.width),
        height: u32::from(visual.height),
        timescale,
        duration_ticks,
        length_size,
        sps: avcc.sequence_parameter_sets.clone(),
        pps: avcc.picture_parameter_sets.clone(),
        samples,
    })
}

/// Sample sizes from stsz. A constant-size table is only expanded when its samples could fit
/// in the stream, so a forged count cannot allocate gigabytes.
fn sample_sizes(stsz: &Stsz, stream_len: u64) -> Result<Vec<u32>> {
    match &stsz.samples {
        StszSamples::Different { sizes } => Ok(sizes.clone()),
        StszSamples::Identical { count, size } => {
            if u64::from(*count) * u64::from(*size) > stream_len {
                return Err(corrupt(format!(
                    "stsz claims {count} samples of {size} bytes in a {stream_len}-byte stream"
                )));
            }
            Ok(vec![*size; *count as usize])
        }
    }
}

/// Absolute offsets of the samples sized `sizes`, from the chunk offsets and stsc's
/// samples-per-chunk runs. Samples within a chunk are contiguous.
fn sample_offsets(stbl: &Stbl, sizes: &[u32]) -> Result<Vec<u64>> {
    let n = sizes.len();
    let chunks: Vec<u64> = match (&stbl.stco, &stbl.co64) {
        (Some(stco), _) => stco.entries.iter().map(|&o| u64::from(o)).collect(),
        (None, Some(co64)) => co64.entries.clone(),
        (None, None) => return Err(corrupt("video track has neither stco nor co64")),
    };
    let runs = &stbl.stsc.entries;
    if runs.first().is_none_or(|r| r.first_chunk != 1) {
        return Err(corrupt("stsc does not start at chunk 1"));
    }
    let mut offsets = Vec::with_capacity(n);
    let mut run = 0usize;
    for (chunk_index, &chunk_offset) in chunks.iter().enumerate() {
        let chunk_number = chunk_index as u64 + 1;
        while let Some(next) = runs.get(run + 1) {
            if u64::from(next.first_chunk) <= chunk_number {
                run += 1;
            } else {
                break;
            }
        }
        let per_chunk = runs[run].samples_per_chunk;
        let mut at = chunk_offset;
        for _ in 0..per_chunk {
            let Some(&size) = sizes.get(offsets.len()) else {
                break;
            };
            offsets.push(at);
            at = at
                .checked_add(u64::from(size))
                .ok_or_else(|| corrupt("sample offset overflows 64 bits"))?;
        }
        if offsets.len() >= n {
            break;
        }
    }
    if offsets.len() < n {
        return Err(corrupt(format!(
            "chunk tables place {} of {n} samples",
            offsets.len()
        )));
    }
    offsets.truncate(n);
    Ok(offsets)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPS: &[u8] = &[0x67, 0x42, 0xc0, 0x1e, 0xda, 0x02];
    const PPS: &[u8] = &[0x68, 0xce, 0x3c, 0x80];

    fn spec(fps: Fps) -> TrackSpec<'static> {
        let (timescale, sample_delta) = timing_for(fps).unwrap();
        TrackSpec {
            width: 160,
            height: 120,
            timescale,
            sample_delta,
            sps: SPS,
            pps: PPS,
        }
    }

    fn samples(n: u64) -> Vec<WrittenSample> {
        (0..n)
            .map(|i| WrittenSample {
                offset: 48 + i * 100,
                size: 100,
                sync: i % 10 == 0,
            })
            .collect()
    }

    #[test]
    fn timing_is_exact() {
        assert_eq!(
            timing_for(Fps::integer(30).unwrap()).unwrap(),
            (30_000, 1000)
        );
        assert_eq!(timing_for(Fps::NTSC_30).unwrap(), (30_000, 1001));
        assert_eq!(timing_for(Fps::new(25, 2).unwrap()).unwrap(), (25, 2));
        assert!(timing_for(Fps::new(1 << 40, 3).unwrap()).is_err());
    }

    #[test]
    fn built_moov_reads_back() {
        let moov = build_moov(&spec(Fps::NTSC_30), &samples(25)).unwrap();
        let track = video_track(&moov, 48 + 25 * 100).unwrap();
        assert_eq!(
            (track.width, track.height, track.timescale),
            (160, 120, 30_000)
        );
        assert_eq!(track.samples.len(), 25);
        assert_eq!(track.duration_ticks, 25 * 1001);
        assert_eq!(track.sps, vec![SPS.to_vec()]);
        for (i, s) in track.samples.iter().enumerate() {
            assert_eq!(s.pts, i as i64 * 1001);
            assert_eq!(s.offset, 48 + i as u64 * 100);
            assert_eq!(s.sync, i % 10 == 0, "sample {i}");
        }
        // One byte short of the last sample's end must be refused.
        assert!(video_track(&moov, 48 + 25 * 100 - 1).is_err());
    }

    #[test]
    fn multi_sample_chunks_are_contiguous() {
        let mut moov = build_moov(&spec(Fps::integer(30).unwrap()), &samples(5)).unwrap();
        let stbl = &mut moov.trak[0].mdia.minf.stbl;
        // Two chunks: three samples, then two.
        stbl.stco = Some(Stco {
            entries: vec![1000, 5000],
        });
        stbl.stsc.entries = vec![
            StscEntry {
                first_chunk: 1,
                samples_per_chunk: 3,
                sample_description_index: 1,
            },
            StscEntry {
                first_chunk: 2,
                samples_per_chunk: 2,
                sample_description_index: 1,
            },
        ];
        let track = video_track(&moov, 10_000).unwrap();
        let offsets: Vec<u64> = track.samples.iter().map(|s| s.offset).collect();
        assert_eq!(offsets, [1000, 1100, 1200, 5000, 5100]);
    }

    #[test]
    fn inconsistent_tables_are_corrupt() {
        let mut moov = build_moov(&spec(Fps::integer(30).unwrap()), &samples(5)).unwrap();
        moov.trak[0].mdia.minf.stbl.stts.entries[0].sample_count = 4;
        assert!(matches!(
            video_track(&moov, 10_000),
            Err(MediaError::Corrupt { .. })
        ));

        let mut moov = build_moov(&spec(Fps::integer(30).unwrap()), &samples(5)).unwrap();
        moov.trak[0].mdia.minf.stbl.stss = Some(Stss { entries: vec![9] });
        assert!(matches!(
            video_track(&moov, 10_000),
            Err(MediaError::Corrupt { .. })
        ));

        let mut moov = build_moov(&spec(Fps::integer(30).unwrap()), &samples(5)).unwrap();
        moov.trak[0].mdia.minf.stbl.stsz.samples = StszSamples::Identical {
            count: u32::MAX,
            size: 1000,
        };
        assert!(matches!(
            video_track(&moov, 10_000),
            Err(MediaError::Corrupt { .. })
        ));
    }
}
