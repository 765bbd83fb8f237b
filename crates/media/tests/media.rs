//! End-to-end tests of the media crate: encode synthetic frames, decode them back, and feed
//! the reader broken and foreign files.

use std::io::Cursor;

use media::{Fps, MediaError, Mp4H264Reader, Mp4H264Writer};
use mp4_atom::{Codec, Decode, Encode};

/// A horizontal/vertical colour gradient with a white square moving diagonally, so motion
/// compensation and flat and sharp regions are all exercised.
fn pattern(width: usize, height: usize, t: usize) -> Vec<u8> {
    let side = height / 4;
    let sx = (t * 5) % (width - side);
    let sy = (t * 3) % (height - side);
    let mut rgb = Vec::with_capacity(width * height * 3);
    for y in 0..height {
        for x in 0..width {
            if (sx..sx + side).contains(&x) && (sy..sy + side).contains(&y) {
                rgb.extend_from_slice(&[240, 240, 240]);
            } else {
                rgb.extend_from_slice(&[
                    (x * 255 / width) as u8,
                    (y * 255 / height) as u8,
                    (((x + y + 2 * t) * 255) / (width + height)) as u8,
                ]);
            }
        }
    }
    rgb
}

fn encode(width: u32, height: u32, fps: Fps, frames: usize) -> Vec<u8> {
    let mut writer = Mp4H264Writer::new(Cursor::new(Vec::new()), width, height, fps).unwrap();
    for t in 0..frames {
        writer
            .push_rgb(&pattern(width as usize, height as usize, t))
            .unwrap();
    }
    assert_eq!(writer.frame_count(), frames);
    writer.finish().unwrap().into_inner()
}

/// Peak signal-to-noise ratio over all RGB bytes, in dB.
fn psnr(a: &[u8], b: &[u8]) -> f64 {
    assert_eq!(a.len(), b.len());
    let sse: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2))
        .sum();
    let mse = sse / a.len() as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0f64 * 255.0 / mse).log10()
    }
}

/// Encodes 30 frames at 30 fps, decodes them and checks size, count, timing and that every
/// frame's PSNR against its input is at least `min_psnr` dB.
fn round_trip(width: u32, height: u32, min_psnr: f64) {
    let frames = 30;
    let bytes = encode(width, height, Fps::integer(30).unwrap(), frames);
    let mut reader = Mp4H264Reader::new(Cursor::new(bytes)).unwrap();
    assert_eq!((reader.width(), reader.height()), (width, height));
    assert_eq!(reader.frame_count(), frames);
    assert_eq!(reader.fps(), Fps::integer(30).unwrap());
    assert_eq!(reader.timescale(), 30_000);
    let expected_ticks: Vec<i64> = (0..frames as i64).map(|i| i * 1000).collect();
    assert_eq!(reader.timestamps_ticks(), expected_ticks);
    let expected_secs: Vec<f64> = (0..frames).map(|i| i as f64 / 30.0).collect();
    assert_eq!(reader.timestamps_secs(), expected_secs);
    assert_eq!(reader.sync_sample_indices(), [0]);

    let mut worst = f64::INFINITY;
    for (i, &secs) in expected_secs.iter().enumerate() {
        let frame = reader.next_frame().unwrap().expect("a frame per sample");
        assert_eq!(frame.index, i);
        assert_eq!(frame.pts_ticks, i as i64 * 1000);
        assert_eq!(frame.pts_secs, secs);
        assert_eq!(frame.rgb.len(), (width * height * 3) as usize);
        let p = psnr(&frame.rgb, &pattern(width as usize, height as usize, i));
        assert!(
            p >= min_psnr,
            "frame {i} of {width}x{height}: PSNR {p:.2} dB < {min_psnr} dB"
        );
        worst = worst.min(p);
    }
    assert!(reader.next_frame().unwrap().is_none());
    eprintln!("{width}x{height}: worst frame PSNR {worst:.2} dB");
}

// Thresholds: at 160x120 the square's saturated edges and the gradient cap PSNR at about
// 32.3 dB through 4:2:0 chroma subsampling alone (measured with the quantiser at 0..=12), so
// 30 dB is the floor there; at 640x480 those edges are a smaller share of the pixels and the
// encoder measured 42 dB, so 40 dB catches a quality regression without flaking.

#[test]
fn round_trip_160x120() {
    round_trip(160, 120, 30.0);
}

#[test]
fn round_trip_640x480() {
    round_trip(640, 480, 40.0);
}

#[test]
fn round_trip_size_not_multiple_of_16() {
    // 202x94 needs cropping in the SPS on both axes.
    round_trip(202, 94, 30.0);
}

#[test]
fn encoding_is_deterministic_and_has_no_wall_clock() {
    let a = encode(160, 120, Fps::integer(25).unwrap(), 12);
    let b = encode(160, 120, Fps::integer(25).unwrap(), 12);
    assert!(a == b, "two encodes of the same frames differ");

    // mvhd, tkhd and mdhd each start (after version and flags) with creation and
    // modification times, which must be 0 rather than the time of writing.
    for kind in [b"mvhd", b"tkhd", b"mdhd"] {
        let at = a
            .windows(4)
            .position(|w| w == kind)
            .unwrap_or_else(|| panic!("no {kind:?} box"));
        let version = a[at + 4];
        let times_len = if version == 1 { 16 } else { 8 };
        let times = &a[at + 8..at + 8 + times_len];
        assert!(times.iter().all(|&b| b == 0), "{kind:?} times {times:?}");
    }
}

#[test]
fn ntsc_rate_is_exact() {
    let frames = 30;
    let bytes = encode(160, 120, Fps::new(30_000, 1_001).unwrap(), frames);
    let mut reader = Mp4H264Reader::new(Cursor::new(bytes)).unwrap();
    assert_eq!(reader.fps(), Fps::NTSC_30);
    assert_eq!((reader.fps().num(), reader.fps().den()), (30_000, 1_001));
    assert_eq!(reader.timescale(), 30_000);
    let ticks: Vec<i64> = (0..frames as i64).map(|i| i * 1001).collect();
    assert_eq!(reader.timestamps_ticks(), ticks);
    let secs: Vec<f64> = (0..frames).map(|i| (i * 1001) as f64 / 30_000.0).collect();
    assert_eq!(reader.timestamps_secs(), secs);
    // The last frame of 30 starts at 29 * 1001 / 30000 s, not 29 / 29.97 rounded.
    assert_eq!(reader.timestamps_secs()[29], 29_029.0 / 30_000.0);
    let mut n = 0;
    while let Some(frame) = reader.next_frame().unwrap() {
        assert_eq!(frame.pts_secs, secs[frame.index]);
        n += 1;
    }
    assert_eq!(n, frames);
}

#[test]
fn idr_every_second() {
    // 65 frames at 30 fps: IDR frames at 0, 1 s and 2 s.
    let bytes = encode(64, 48, Fps::integer(30).unwrap(), 65);
    let mut reader = Mp4H264Reader::new(Cursor::new(bytes)).unwrap();
    assert_eq!(reader.sync_sample_indices(), [0, 30, 60]);
    let mut n = 0;
    while reader.next_frame().unwrap().is_some() {
        n += 1;
    }
    assert_eq!(n, 65);
}

#[test]
fn writer_refuses_bad_input() {
    let fps = Fps::integer(30).unwrap();
    let new = |w, h| Mp4H264Writer::new(Cursor::new(Vec::new()), w, h, fps);
    assert!(matches!(
        new(161, 120),
        Err(MediaError::InvalidInput { .. })
    ));
    assert!(matches!(new(0, 120), Err(MediaError::InvalidInput { .. })));
    assert!(matches!(
        new(4096, 2160),
        Err(MediaError::InvalidInput { .. })
    ));

    let mut writer = new(160, 120).unwrap();
    let err = writer.push_rgb(&[0; 100]).unwrap_err();
    assert!(matches!(err, MediaError::InvalidInput { .. }), "{err}");
    // Nothing was encoded, so there are no parameter sets to write an avcC from.
    assert!(matches!(
        writer.finish(),
        Err(MediaError::InvalidInput { .. })
    ));
}

/// Splits a file written by `encode` into everything before the moov and the moov itself
/// (the writer puts the moov last).
fn split_moov(bytes: &[u8]) -> (&[u8], mp4_atom::Moov) {
    let at = bytes
        .windows(4)
        .rposition(|w| w == b"moov")
        .expect("a moov box")
        - 4;
    let moov = mp4_atom::Moov::decode(&mut &bytes[at..]).unwrap();
    (&bytes[..at], moov)
}

/// The same file with the video sample entry replaced by `codec`.
fn with_codec(bytes: &[u8], codec: Codec) -> Vec<u8> {
    let (head, mut moov) = split_moov(bytes);
    moov.trak[0].mdia.minf.stbl.stsd.codecs = vec![codec];
    let mut out = head.to_vec();
    moov.encode(&mut out).unwrap();
    out
}

fn assert_unsupported(bytes: Vec<u8>, fourcc: &str) {
    match Mp4H264Reader::new(Cursor::new(bytes)) {
        Err(MediaError::UnsupportedCodec { codec, hint }) => {
            assert_eq!(codec, fourcc);
            assert!(hint.contains("ffmpeg"), "hint: {hint}");
        }
        other => panic!("expected UnsupportedCodec({fourcc}), got {other:?}"),
    }
}

#[test]
fn other_codecs_are_refused_by_name() {
    let bytes = encode(64, 48, Fps::integer(30).unwrap(), 2);
    let visual = mp4_atom::Visual {
        data_reference_index: 1,
        width: 64,
        height: 48,
        ..Default::default()
    };
    // Well-formed sample entries written by the box library.
    let vp09 = mp4_atom::Vp09 {
        visual: visual.clone(),
        ..Default::default()
    };
    assert_unsupported(with_codec(&bytes, vp09.into()), "vp09");
    let hvc1 = mp4_atom::Hvc1 {
        visual: visual.clone(),
        ..Default::default()
    };
    assert_unsupported(with_codec(&bytes, hvc1.into()), "hvc1");
    let av01 = mp4_atom::Av01 {
        visual,
        ..Default::default()
    };
    assert_unsupported(with_codec(&bytes, av01.into()), "av01");

    // Patched fourccs: the avc1 entry's body then does not parse as the named codec (no
    // hvcC, no av1C), or the codec is unknown to the box library (ProRes `apcn`); the reader
    // must still name the codec rather than call the file corrupt.
    for fourcc in ["apcn", "hev1", "av01", "vp09"] {
        let mut patched = bytes.clone();
        let at = patched.windows(4).rposition(|w| w == b"avc1").unwrap();
        patched[at..at + 4].copy_from_slice(fourcc.as_bytes());
        assert_unsupported(patched, fourcc);
    }
}

/// Reads every frame; returns the first error, if any.
fn read_all(bytes: Vec<u8>) -> Result<usize, MediaError> {
    let mut reader = Mp4H264Reader::new(Cursor::new(bytes))?;
    let mut n = 0;
    while reader.next_frame()?.is_some() {
        n += 1;
    }
    Ok(n)
}

/// Deterministic pseudo-random bytes (64-bit LCG), so failures reproduce.
fn garbage(len: usize, seed: u64) -> Vec<u8> {
    let mut state = seed;
    (0..len)
        .map(|_| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 56) as u8
        })
        .collect()
}

#[test]
fn truncated_files_are_corrupt() {
    let bytes = encode(160, 120, Fps::integer(30).unwrap(), 10);
    assert_eq!(read_all(bytes.clone()).unwrap(), 10);
    let len = bytes.len();
    let (before_moov, _) = split_moov(&bytes);
    let moov_at = before_moov.len();
    for cut in [
        0,
        1,
        7,
        8,
        20,
        40,
        len / 4,
        len / 2,
        moov_at - 1,
        moov_at,
        moov_at + 9,
        moov_at + 200,
        len - 100,
        len - 1,
    ] {
        match read_all(bytes[..cut].to_vec()) {
            Err(MediaError::Corrupt { .. }) => {}
            other => panic!("cut at {cut} of {len}: expected Corrupt, got {other:?}"),
        }
    }
}

#[test]
fn garbage_is_corrupt() {
    for (len, seed) in [(1, 1), (9, 2), (100, 3), (4096, 4), (100_000, 5)] {
        match read_all(garbage(len, seed)) {
            Err(MediaError::Corrupt { .. }) => {}
            other => panic!("{len} garbage bytes: expected Corrupt, got {other:?}"),
        }
    }
    // A real ftyp followed by garbage.
    let mut bytes = encode(64, 48, Fps::integer(30).unwrap(), 1)[..32].to_vec();
    bytes.extend(garbage(5000, 6));
    assert!(matches!(read_all(bytes), Err(MediaError::Corrupt { .. })));
}

#[test]
fn mdat_cut_short_under_an_intact_moov_is_corrupt() {
    // The first few samples survive, the rest lie past the end of the stream.
    let bytes = encode(160, 120, Fps::integer(30).unwrap(), 10);
    let (before_moov, moov) = split_moov(&bytes);
    let mut cut = before_moov[..before_moov.len() / 2].to_vec();
    let mut moov_bytes = Vec::new();
    moov.encode(&mut moov_bytes).unwrap();
    cut.extend(&moov_bytes);
    match read_all(cut) {
        Err(MediaError::Corrupt { .. }) => {}
        other => panic!("expected Corrupt, got {other:?}"),
    }
}

#[test]
fn damaged_sample_payloads_do_not_panic() {
    // Overwrite bytes inside the mdat, sparing the length prefixes' positions only by
    // chance: the reader must either decode something or report Corrupt, never panic.
    let bytes = encode(160, 120, Fps::integer(30).unwrap(), 10);
    let (before_moov, _) = split_moov(&bytes);
    let mdat_body = 48..before_moov.len();
    for seed in 0..8u64 {
        let mut damaged = bytes.clone();
        let noise = garbage(64, seed + 100);
        let span = mdat_body.end - mdat_body.start;
        for (k, &b) in noise.iter().enumerate() {
            let at = mdat_body.start + (k * 7919 + seed as usize * 104_729) % span;
            damaged[at] = b;
        }
        match read_all(damaged) {
            Ok(_) | Err(MediaError::Corrupt { .. }) => {}
            Err(other) => panic!("seed {seed}: expected Ok or Corrupt, got {other:?}"),
        }
    }
}
