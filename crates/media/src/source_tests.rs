//! Tests of `open_source` and `probe_source` on real files written here: image directories,
//! zip and tar archives, H.264 MP4s, foreign MP4s and containers, and (on Unix) a shell script
//! standing in for ffmpeg to test our pipe handling.

use std::fs;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use image::{ImageFormat, RgbImage};
use mp4_atom::{Codec, Decode, Encode};

use crate::{
    Fps, MediaError, Mp4H264Reader, Mp4H264Writer, SourceKind, SourceOptions, VideoFrame,
    open_source, probe_source,
};

/// A frame that differs at every pixel from frame `t` of the same size for any other `t`.
fn pattern(width: u32, height: u32, t: u32) -> Vec<u8> {
    let mut rgb = Vec::with_capacity((width * height * 3) as usize);
    for y in 0..height {
        for x in 0..width {
            rgb.extend_from_slice(&[
                (x * 255 / width) as u8,
                (y * 255 / height) as u8,
                (t * 37 % 256) as u8,
            ]);
        }
    }
    rgb
}

fn write_png(path: &Path, width: u32, height: u32, t: u32) {
    RgbImage::from_raw(width, height, pattern(width, height, t))
        .unwrap()
        .save_with_format(path, ImageFormat::Png)
        .unwrap();
}

fn fps25() -> SourceOptions {
    SourceOptions {
        fps: Some(Fps::integer(25).unwrap()),
        ffmpeg: None,
    }
}

/// Frame numbers in the order written, deliberately not sorted; `frame_10` sorts before
/// `frame_2` in byte order, so only natural order gives 1, 2, 3, 10.
const NUMBERS: [u32; 4] = [10, 2, 1, 3];
const SORTED: [u32; 4] = [1, 2, 3, 10];
const W: u32 = 48;
const H: u32 = 32;

/// A directory of PNG frames `frame_N.png` (pattern `N`) plus files that must be ignored.
fn png_dir(root: &Path) -> PathBuf {
    let dir = root.join("cam0");
    fs::create_dir(&dir).unwrap();
    for n in NUMBERS {
        write_png(&dir.join(format!("frame_{n}.png")), W, H, n);
    }
    fs::write(dir.join("notes.txt"), "take 3, camera 0").unwrap();
    fs::write(dir.join(".frame_0.png"), "editor swap file").unwrap();
    fs::create_dir(dir.join("thumbs.png")).unwrap();
    dir
}

fn read_all(path: &Path, opts: &SourceOptions) -> Result<Vec<VideoFrame>, MediaError> {
    let mut source = open_source(path, opts)?;
    let mut frames = Vec::new();
    while let Some(frame) = source.next_frame()? {
        frames.push(frame);
    }
    assert!(source.next_frame()?.is_none(), "None stays None");
    Ok(frames)
}

/// Opens `path`, checks that the probe agrees with the open source, and returns the frames.
fn read_checked(path: &Path, opts: &SourceOptions, kind: SourceKind) -> Vec<VideoFrame> {
    let info = probe_source(path, opts).unwrap();
    let source = open_source(path, opts).unwrap();
    assert_eq!(source.kind(), kind);
    assert_eq!(info.kind, kind);
    assert_eq!(
        (info.width, info.height, info.frame_count),
        (source.width(), source.height(), source.frame_count())
    );
    let timestamps = source.timestamps_secs();
    assert_eq!(timestamps.len(), source.frame_count());
    drop(source);
    let frames = read_all(path, opts).unwrap();
    assert_eq!(frames.len(), info.frame_count);
    for (i, frame) in frames.iter().enumerate() {
        assert_eq!(frame.index, i);
        assert_eq!(frame.pts_secs, timestamps[i]);
        assert_eq!((frame.width, frame.height), (info.width, info.height));
        assert_eq!(frame.rgb.len(), (info.width * info.height * 3) as usize);
    }
    frames
}

#[test]
fn png_directory_reads_in_natural_order_pixel_exact() {
    let root = tempfile::tempdir().unwrap();
    let dir = png_dir(root.path());
    let frames = read_checked(&dir, &fps25(), SourceKind::ImageDirectory);
    assert_eq!(frames.len(), 4);
    for (frame, n) in frames.iter().zip(SORTED) {
        assert!(
            frame.rgb == pattern(W, H, n),
            "frame {} is not frame_{n}",
            frame.index
        );
    }
    let secs: Vec<f64> = frames.iter().map(|f| f.pts_secs).collect();
    assert_eq!(secs, [0.0, 1.0 / 25.0, 2.0 / 25.0, 3.0 / 25.0]);
    let info = probe_source(&dir, &SourceOptions::default()).unwrap();
    assert_eq!(info.codec, "png");

    // A fractional rate gives the same times as an MP4 at that rate: i * 1001 / 30000.
    let ntsc = SourceOptions {
        fps: Some(Fps::NTSC_30),
        ffmpeg: None,
    };
    let source = open_source(&dir, &ntsc).unwrap();
    assert_eq!(
        source.timestamps_secs(),
        [0.0, 1001.0 / 30000.0, 2002.0 / 30000.0, 3003.0 / 30000.0]
    );
}

#[test]
fn image_sequence_needs_a_frame_rate_but_probe_does_not() {
    let root = tempfile::tempdir().unwrap();
    let dir = png_dir(root.path());
    let err = open_source(&dir, &SourceOptions::default()).err().unwrap();
    assert!(matches!(err, MediaError::InvalidInput { .. }), "{err}");
    assert!(err.to_string().contains("SourceOptions::fps"), "{err}");
    assert_eq!(
        probe_source(&dir, &SourceOptions::default())
            .unwrap()
            .frame_count,
        4
    );
}

#[test]
fn jpeg_directory_decodes_close_to_its_input() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("jpegs");
    fs::create_dir(&dir).unwrap();
    for n in [1u32, 2, 3] {
        let mut bytes = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 95)
            .encode(&pattern(W, H, n), W, H, image::ExtendedColorType::Rgb8)
            .unwrap();
        // Upper-case extension and the .jpeg spelling are both frames.
        let name = if n == 2 {
            "f_2.JPG".to_string()
        } else {
            format!("f_{n}.jpeg")
        };
        fs::write(dir.join(name), bytes).unwrap();
    }
    let frames = read_checked(&dir, &fps25(), SourceKind::ImageDirectory);
    assert_eq!(probe_source(&dir, &fps25()).unwrap().codec, "jpeg");
    for (frame, n) in frames.iter().zip([1u32, 2, 3]) {
        // Quality 95 on smooth gradients: a mean error of a few levels; a wrong frame (its
        // blue channel off by 37 levels or more) or a channel swap is far above 4.
        let expected = pattern(W, H, n);
        let mean_abs: f64 = frame
            .rgb
            .iter()
            .zip(&expected)
            .map(|(&a, &b)| f64::from(a.abs_diff(b)))
            .sum::<f64>()
            / expected.len() as f64;
        assert!(mean_abs < 4.0, "frame {n}: mean error {mean_abs:.2}");
    }
}

#[test]
fn mixed_sizes_are_refused_naming_the_file() {
    let root = tempfile::tempdir().unwrap();
    let dir = png_dir(root.path());
    write_png(&dir.join("frame_7.png"), W + 2, H, 7);
    for result in [
        probe_source(&dir, &fps25()).map(|_| ()),
        open_source(&dir, &fps25()).map(|_| ()),
    ] {
        match result {
            Err(e @ MediaError::FrameSize { .. }) => {
                let text = e.to_string();
                assert!(text.contains("frame_7.png"), "{text}");
                assert!(text.contains("50x32") && text.contains("48x32"), "{text}");
            }
            other => panic!("expected FrameSize, got {other:?}"),
        }
    }
}

#[test]
fn truncated_png_is_an_error_naming_the_file() {
    let root = tempfile::tempdir().unwrap();
    let dir = png_dir(root.path());
    let path = dir.join("frame_3.png");
    let bytes = fs::read(&path).unwrap();
    fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();

    // The header is intact, so the damage is found when the frame is decoded, after the
    // frames before it came back.
    let mut source = open_source(&dir, &fps25()).unwrap();
    assert!(source.next_frame().unwrap().is_some());
    assert!(source.next_frame().unwrap().is_some());
    match source.next_frame() {
        Err(e @ MediaError::Image { .. }) => {
            assert!(e.to_string().contains("frame_3.png"), "{e}");
        }
        other => panic!("expected Image error, got {other:?}"),
    }

    // Cut inside the header: found already when opening.
    fs::write(&path, &bytes[..20]).unwrap();
    match open_source(&dir, &fps25()) {
        Err(e @ MediaError::Image { .. }) => assert!(e.to_string().contains("frame_3.png")),
        other => panic!("expected Image error, got {:?}", other.err()),
    }
}

#[test]
fn missing_empty_and_imageless_paths_are_clear_errors() {
    let root = tempfile::tempdir().unwrap();
    let missing = root.path().join("no-such-camera");
    assert!(matches!(
        open_source(&missing, &fps25()).err(),
        Some(MediaError::NotFound { .. })
    ));
    assert!(matches!(
        probe_source(&missing, &fps25()),
        Err(MediaError::NotFound { .. })
    ));
    let empty = root.path().join("empty");
    fs::create_dir(&empty).unwrap();
    assert!(matches!(
        open_source(&empty, &fps25()).err(),
        Some(MediaError::NoFrames { .. })
    ));
    fs::write(empty.join("notes.txt"), "no frames").unwrap();
    let err = probe_source(&empty, &fps25()).unwrap_err();
    assert!(matches!(err, MediaError::NoFrames { .. }), "{err}");
    assert!(err.to_string().contains("empty"), "{err}");

    let single = root.path().join("one.png");
    write_png(&single, W, H, 0);
    assert!(matches!(
        open_source(&single, &fps25()).err(),
        Some(MediaError::InvalidInput { .. })
    ));
}

/// The directory's frame files as (name, bytes), in the order written.
fn frame_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    NUMBERS
        .iter()
        .map(|n| {
            let name = format!("frame_{n}.png");
            let bytes = fs::read(dir.join(&name)).unwrap();
            (name, bytes)
        })
        .collect()
}

fn write_zip(path: &Path, files: &[(String, Vec<u8>)], method: zip::CompressionMethod) {
    use std::io::Write;
    let options = zip::write::SimpleFileOptions::default().compression_method(method);
    let mut zip = zip::ZipWriter::new(fs::File::create(path).unwrap());
    zip.add_directory("cam0/", options).unwrap();
    for (name, bytes) in files {
        zip.start_file(format!("cam0/{name}"), options).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.start_file("cam0/notes.txt", options).unwrap();
    zip.write_all(b"not a frame").unwrap();
    // The resource fork macOS adds to zips it makes: a .png name that is not an image.
    zip.start_file("__MACOSX/cam0/._frame_1.png", options)
        .unwrap();
    zip.write_all(b"\0\x05\x16\x07 resource fork").unwrap();
    zip.finish().unwrap();
}

/// A tar of the frames under `prefix` (`cam0/`, or `./` as `tar -C cam0 .` writes), plus a
/// text file.
fn tar_bytes(files: &[(String, Vec<u8>)], prefix: &str) -> Vec<u8> {
    let mut builder = tar::Builder::new(Vec::new());
    for (name, bytes) in files {
        let mut header = tar::Header::new_gnu();
        header.set_size(bytes.len() as u64);
        header.set_mode(0o644);
        header.set_cksum();
        builder
            .append_data(&mut header, format!("{prefix}{name}"), bytes.as_slice())
            .unwrap();
    }
    let mut header = tar::Header::new_gnu();
    header.set_size(3);
    header.set_cksum();
    builder
        .append_data(&mut header, format!("{prefix}notes.txt"), &b"abc"[..])
        .unwrap();
    builder.into_inner().unwrap()
}

#[test]
fn archives_give_the_same_frames_as_the_directory() {
    let root = tempfile::tempdir().unwrap();
    let dir = png_dir(root.path());
    let expected = read_checked(&dir, &fps25(), SourceKind::ImageDirectory);
    let files = frame_files(&dir);

    let stored = root.path().join("cam0.zip");
    write_zip(&stored, &files, zip::CompressionMethod::Stored);
    let deflated = root.path().join("cam0-deflated.ZIP");
    write_zip(&deflated, &files, zip::CompressionMethod::Deflated);
    let tar = root.path().join("cam0.tar");
    fs::write(&tar, tar_bytes(&files, "cam0/")).unwrap();
    let tar_gz = root.path().join("cam0.tar.gz");
    let tgz = root.path().join("cam0.tgz");
    for (path, prefix) in [(&tar_gz, "cam0/"), (&tgz, "./")] {
        use std::io::Write;
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(&tar_bytes(&files, prefix)).unwrap();
        fs::write(path, gz.finish().unwrap()).unwrap();
    }

    for (path, kind) in [
        (&stored, SourceKind::ImageZip),
        (&deflated, SourceKind::ImageZip),
        (&tar, SourceKind::ImageTar),
        (&tar_gz, SourceKind::ImageTar),
        (&tgz, SourceKind::ImageTar),
    ] {
        let frames = read_checked(path, &fps25(), kind);
        assert!(
            frames == expected,
            "{} differs from the directory",
            path.display()
        );
        assert_eq!(probe_source(path, &fps25()).unwrap().codec, "png");
    }
}

#[test]
fn broken_archives_are_clear_errors() {
    let root = tempfile::tempdir().unwrap();
    let dir = png_dir(root.path());
    let files = frame_files(&dir);

    let garbage = root.path().join("garbage.zip");
    fs::write(&garbage, b"this is not a zip archive at all").unwrap();
    assert!(matches!(
        probe_source(&garbage, &fps25()),
        Err(MediaError::Archive { .. })
    ));

    // A tar cut inside the fourth frame's data (each member is a 512-byte header and one
    // 512-byte block of data here): found when listing, before any frame is decoded.
    let bytes = tar_bytes(&files, "cam0/");
    let cut = root.path().join("cut.tar");
    fs::write(&cut, &bytes[..3 * 1024 + 512 + 100]).unwrap();
    for err in [
        probe_source(&cut, &fps25()).unwrap_err(),
        open_source(&cut, &fps25()).err().unwrap(),
    ] {
        assert!(matches!(err, MediaError::Archive { .. }), "{err}");
        assert!(err.to_string().contains("frame_3.png"), "{err}");
    }

    // A gzip stream cut short.
    let cut_gz = root.path().join("cut.tgz");
    {
        use std::io::Write;
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(&bytes).unwrap();
        let gz = gz.finish().unwrap();
        let mut f = fs::File::create(&cut_gz).unwrap();
        f.write_all(&gz[..gz.len() / 2]).unwrap();
    }
    assert!(matches!(
        open_source(&cut_gz, &fps25()).err(),
        Some(MediaError::Archive { .. })
    ));

    // Two cameras in one archive.
    let two = root.path().join("two.zip");
    {
        use std::io::Write;
        let options = zip::write::SimpleFileOptions::default();
        let mut zip = zip::ZipWriter::new(fs::File::create(&two).unwrap());
        for folder in ["cam0", "cam1"] {
            zip.start_file(format!("{folder}/frame_1.png"), options)
                .unwrap();
            zip.write_all(&files[0].1).unwrap();
        }
        zip.finish().unwrap();
    }
    let err = probe_source(&two, &fps25()).unwrap_err();
    assert!(matches!(err, MediaError::Archive { .. }), "{err}");
    assert!(err.to_string().contains("cam1/frame_1.png"), "{err}");

    // A damaged image inside a zip is named with the archive.
    let damaged = root.path().join("damaged.zip");
    let mut bad = files.clone();
    let len = bad[0].1.len();
    bad[0].1.truncate(len / 2);
    write_zip(&damaged, &bad, zip::CompressionMethod::Deflated);
    match read_all(&damaged, &fps25()) {
        Err(e @ MediaError::Image { .. }) => {
            let text = e.to_string();
            assert!(text.contains("cam0/frame_10.png in"), "{text}");
            assert!(text.contains("damaged.zip"), "{text}");
        }
        other => panic!("expected Image error, got {:?}", other.map(|f| f.len())),
    }
}

fn h264_mp4(path: &Path, frames: u32) {
    let file = fs::File::create(path).unwrap();
    let mut writer = Mp4H264Writer::new(file, 64, 48, Fps::NTSC_30).unwrap();
    for t in 0..frames {
        writer.push_rgb(&pattern(64, 48, t)).unwrap();
    }
    writer.finish().unwrap();
}

#[test]
fn h264_mp4_is_read_with_the_readers_timestamps_and_frames() {
    let root = tempfile::tempdir().unwrap();
    // The extension does not matter: an MP4 is known by its boxes.
    let path = root.path().join("cam0.video");
    h264_mp4(&path, 12);
    let frames = read_checked(&path, &SourceOptions::default(), SourceKind::Mp4H264);
    assert_eq!(
        probe_source(&path, &SourceOptions::default())
            .unwrap()
            .codec,
        "h264"
    );

    let mut reader = Mp4H264Reader::new(Cursor::new(fs::read(&path).unwrap())).unwrap();
    let source = open_source(&path, &SourceOptions::default()).unwrap();
    assert_eq!((source.width(), source.height()), (64, 48));
    assert_eq!(source.frame_count(), 12);
    assert_eq!(source.timestamps_secs(), reader.timestamps_secs());
    assert_eq!(source.timestamps_secs()[11], 11.0 * 1001.0 / 30000.0);
    for frame in &frames {
        let expected = reader.next_frame().unwrap().unwrap();
        assert_eq!(frame.index, expected.index);
        assert_eq!(frame.pts_secs, expected.pts_secs);
        assert!(frame.rgb == expected.rgb, "frame {}", frame.index);
    }
    // SourceOptions::fps is for image sequences; a video keeps its own timestamps.
    let at_25 = open_source(&path, &fps25()).unwrap();
    assert_eq!(at_25.timestamps_secs(), reader.timestamps_secs());
}

#[test]
fn corrupt_mp4_is_a_clear_error() {
    let root = tempfile::tempdir().unwrap();
    let good = root.path().join("good.mp4");
    h264_mp4(&good, 4);
    let bytes = fs::read(&good).unwrap();
    let cut = root.path().join("cut.mp4");
    fs::write(&cut, &bytes[..bytes.len() - 50]).unwrap();
    for err in [
        open_source(&cut, &SourceOptions::default()).err().unwrap(),
        probe_source(&cut, &SourceOptions::default()).unwrap_err(),
    ] {
        assert!(matches!(err, MediaError::Corrupt { .. }), "{err}");
        assert!(err.to_string().contains("cut.mp4"), "{err}");
    }
}

/// An MP4 whose video sample entry is `vp09`; the samples are H.264, which does not matter
/// because nothing decodes them before the codec is refused.
fn vp09_mp4(path: &Path) {
    let mut bytes = Vec::new();
    let mut writer =
        Mp4H264Writer::new(Cursor::new(&mut bytes), 64, 48, Fps::integer(30).unwrap()).unwrap();
    for t in 0..3 {
        writer.push_rgb(&pattern(64, 48, t)).unwrap();
    }
    writer.finish().unwrap();
    let at = bytes.windows(4).rposition(|w| w == b"moov").unwrap() - 4;
    let mut moov = mp4_atom::Moov::decode(&mut &bytes[at..]).unwrap();
    let vp09 = mp4_atom::Vp09 {
        visual: mp4_atom::Visual {
            data_reference_index: 1,
            width: 64,
            height: 48,
            ..Default::default()
        },
        ..Default::default()
    };
    moov.trak[0].mdia.minf.stbl.stsd.codecs = vec![Codec::from(vp09)];
    let mut out = bytes[..at].to_vec();
    moov.encode(&mut out).unwrap();
    fs::write(path, out).unwrap();
}

fn no_ffmpeg() -> SourceOptions {
    SourceOptions {
        fps: None,
        ffmpeg: Some("/nonexistent/ffmpeg".into()),
    }
}

#[test]
fn vp09_mp4_without_ffmpeg_names_the_codec_and_what_to_do() {
    let root = tempfile::tempdir().unwrap();
    let path = root.path().join("cam0.mp4");
    vp09_mp4(&path);
    for err in [
        open_source(&path, &no_ffmpeg()).err().unwrap(),
        probe_source(&path, &no_ffmpeg()).unwrap_err(),
    ] {
        let MediaError::UnsupportedCodec { codec, hint } = &err else {
            panic!("expected UnsupportedCodec, got {err:?}");
        };
        assert_eq!(codec, "vp09");
        let text = err.to_string();
        assert!(text.contains("vp09") && text.contains("ffmpeg"), "{text}");
        assert!(hint.contains("/nonexistent/ffmpeg"), "{hint}");
        assert!(hint.contains("apt-get install ffmpeg"), "{hint}");
        assert!(hint.contains("libx264") && hint.contains(".png"), "{hint}");
    }
}

#[test]
fn non_mp4_container_without_ffmpeg_names_the_container() {
    let root = tempfile::tempdir().unwrap();
    let path = root.path().join("cam0.mkv");
    // The EBML magic Matroska files start with, then filler.
    let mut bytes = vec![0x1a, 0x45, 0xdf, 0xa3];
    bytes.extend([0u8; 60]);
    fs::write(&path, bytes).unwrap();
    for err in [
        open_source(&path, &no_ffmpeg()).err().unwrap(),
        probe_source(&path, &no_ffmpeg()).unwrap_err(),
    ] {
        let MediaError::UnsupportedCodec { codec, .. } = &err else {
            panic!("expected UnsupportedCodec, got {err:?}");
        };
        assert_eq!(codec, "mkv");
        let text = err.to_string();
        assert!(text.contains("mkv") && text.contains("ffmpeg"), "{text}");
        assert!(text.contains("not an MP4"), "{text}");
    }
}

/// Tests our pipe handling, not ffmpeg: shell scripts stand in for ffprobe (printing a fixed
/// `-of flat` listing) and ffmpeg (recording its arguments and printing fixed raw frames).
#[cfg(unix)]
#[test]
fn ffmpeg_path_reads_frames_through_the_pipe() {
    use std::os::unix::fs::PermissionsExt;

    let root = tempfile::tempdir().unwrap();
    let bin = root.path().join("bin");
    fs::create_dir(&bin).unwrap();
    let d = bin.display();
    let ffprobe = format!(
        "#!/bin/sh\n# Stand-in for ffprobe (tests our pipe handling, not ffmpeg).\n\
         printf '%s\\n' \"$@\" > '{d}/probe-args.txt'\ncat '{d}/probe.txt'\n"
    );
    let ffmpeg = format!(
        "#!/bin/sh\n# Stand-in for ffmpeg (tests our pipe handling, not ffmpeg).\n\
         if [ \"$1\" = -version ]; then echo 'ffmpeg version 7.1 stand-in'; exit 0; fi\n\
         printf '%s\\n' \"$@\" > '{d}/args.txt'\ncat '{d}/frames.rgb'\n\
         if [ -f '{d}/fail.txt' ]; then cat '{d}/fail.txt' >&2; exit 1; fi\n"
    );
    for (name, text) in [("ffprobe", ffprobe), ("ffmpeg", ffmpeg)] {
        let path = bin.join(name);
        fs::write(&path, text).unwrap();
        fs::set_permissions(&path, fs::Permissions::from_mode(0o755)).unwrap();
    }
    // Three 4x2 frames; packets in decode order with one reordered, time base 1/90000 and a
    // variable frame interval.
    fs::write(
        bin.join("probe.txt"),
        "packets.packet.0.pts=1000\npackets.packet.0.dts=0\npackets.packet.0.flags=\"K__\"\n\
         packets.packet.1.pts=10009\npackets.packet.1.dts=3003\npackets.packet.1.flags=\"___\"\n\
         packets.packet.2.pts=4003\npackets.packet.2.dts=6006\npackets.packet.2.flags=\"___\"\n\
         streams.stream.0.codec_name=\"vp9\"\nstreams.stream.0.width=4\n\
         streams.stream.0.height=2\nstreams.stream.0.time_base=\"1/90000\"\n",
    )
    .unwrap();
    let raw: Vec<Vec<u8>> = (0..3).map(|t| pattern(4, 2, t)).collect();
    fs::write(bin.join("frames.rgb"), raw.concat()).unwrap();

    let video = root.path().join("cam:0.webm");
    fs::write(&video, b"not really webm").unwrap();
    let opts = SourceOptions {
        fps: Some(Fps::integer(25).unwrap()),
        ffmpeg: Some(bin.join("ffmpeg")),
    };
    let info = probe_source(&video, &opts).unwrap();
    assert_eq!(info.codec, "vp9");
    let frames = read_checked(&video, &opts, SourceKind::Ffmpeg);
    assert_eq!((info.width, info.height, info.frame_count), (4, 2, 3));
    let secs: Vec<f64> = frames.iter().map(|f| f.pts_secs).collect();
    assert_eq!(secs, [0.0, 3003.0 / 90000.0, 9009.0 / 90000.0]);
    for (frame, expected) in frames.iter().zip(&raw) {
        assert_eq!(&frame.rgb, expected);
    }
    let args = fs::read_to_string(bin.join("args.txt")).unwrap();
    let args: Vec<&str> = args.lines().collect();
    let input = format!("file:{}", video.display());
    for expected in [
        "-noautorotate",
        input.as_str(),
        "0:V:0",
        "-fps_mode",
        "passthrough",
        "rawvideo",
        "rgb24",
        "-",
    ] {
        assert!(
            args.contains(&expected),
            "ffmpeg args {args:?} lack {expected}"
        );
    }
    let probe_args = fs::read_to_string(bin.join("probe-args.txt")).unwrap();
    assert!(probe_args.lines().any(|l| l == input), "{probe_args}");
    assert!(probe_args.lines().any(|l| l == "V:0"), "{probe_args}");

    // ffmpeg failing part-way: the frames before come back, then its message.
    fs::write(bin.join("frames.rgb"), raw[0].as_slice()).unwrap();
    fs::write(bin.join("fail.txt"), "Error while decoding stream #0:0").unwrap();
    let mut source = open_source(&video, &opts).unwrap();
    assert!(source.next_frame().unwrap().is_some());
    let err = source.next_frame().unwrap_err();
    assert!(matches!(err, MediaError::Ffmpeg { .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("Error while decoding stream"), "{text}");
    assert!(text.contains("after 1 of the 3 frames"), "{text}");

    // More frames than ffprobe listed would misalign every timestamp after the extra one.
    fs::remove_file(bin.join("fail.txt")).unwrap();
    fs::write(
        bin.join("frames.rgb"),
        [raw.concat(), raw[0].clone()].concat(),
    )
    .unwrap();
    let err = read_all(&video, &opts).unwrap_err();
    assert!(err.to_string().contains("more than the 3 frames"), "{err}");

    // A source dropped half-way ends its ffmpeg rather than leaving it blocked.
    fs::write(bin.join("frames.rgb"), raw.concat()).unwrap();
    let mut source = open_source(&video, &opts).unwrap();
    assert!(source.next_frame().unwrap().is_some());
    drop(source);

    // ffprobe missing beside the configured ffmpeg.
    fs::remove_file(bin.join("ffprobe")).unwrap();
    let err = probe_source(&video, &opts).unwrap_err();
    let MediaError::UnsupportedCodec { codec, hint } = &err else {
        panic!("expected UnsupportedCodec, got {err:?}");
    };
    assert_eq!(codec, "webm");
    assert!(hint.contains("ffprobe"), "{hint}");
}
