//! Video that OpenH264 cannot decode, read through an external ffmpeg: ffprobe lists the first
//! video stream's (cover art aside) size and packet timestamps without decoding, then `ffmpeg ... -f rawvideo
//! -pix_fmt rgb24 -` streams the decoded frames through a pipe. Owns finding the programs,
//! parsing their output and the child process; links no part of ffmpeg.

use std::ffi::OsString;
use std::fs::File;
use std::io::{ErrorKind, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

use crate::error::{MediaError, Result};
use crate::source::{FrameSource, SourceInfo, SourceKind, SourceOptions, VideoFrame};

/// How much of ffmpeg's error output is quoted in an error.
const MAX_STDERR_BYTES: u64 = 4 << 10;

/// The two programs, resolved to paths that exist.
#[derive(Debug, Clone)]
struct Tools {
    ffmpeg: PathBuf,
    ffprobe: PathBuf,
}

/// Finds ffmpeg and ffprobe, or says why not (for the hint of the error).
fn find_tools(opts: &SourceOptions) -> std::result::Result<Tools, String> {
    match &opts.ffmpeg {
        Some(ffmpeg) => {
            // ffprobe is taken from beside the configured ffmpeg, with the same naming
            // (`/opt/ff/bin/ffmpeg-7` -> `/opt/ff/bin/ffprobe-7`).
            let name = ffmpeg
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let probe_name = if name.contains("ffmpeg") {
                name.replacen("ffmpeg", "ffprobe", 1)
            } else {
                format!("ffprobe{}", std::env::consts::EXE_SUFFIX)
            };
            let ffprobe = ffmpeg.with_file_name(probe_name);
            let resolve = |p: &Path| {
                if p.components().count() == 1 {
                    on_path(&p.to_string_lossy())
                } else {
                    is_executable(p).then(|| p.to_path_buf())
                }
            };
            match (resolve(ffmpeg), resolve(&ffprobe)) {
                (Some(ffmpeg), Some(ffprobe)) => Ok(Tools { ffmpeg, ffprobe }),
                (None, _) => Err(format!(
                    "the configured ffmpeg `{}` does not exist or is not executable",
                    ffmpeg.display()
                )),
                (_, None) => Err(format!(
                    "`{}`, which must sit beside the configured ffmpeg, does not exist or is \
                     not executable",
                    ffprobe.display()
                )),
            }
        }
        None => {
            let exe = std::env::consts::EXE_SUFFIX;
            match (
                on_path(&format!("ffmpeg{exe}")),
                on_path(&format!("ffprobe{exe}")),
            ) {
                (Some(ffmpeg), Some(ffprobe)) => Ok(Tools { ffmpeg, ffprobe }),
                (None, _) => Err("no `ffmpeg` was found on PATH".to_string()),
                (_, None) => Err("`ffmpeg` is on PATH but `ffprobe` is not".to_string()),
            }
        }
    }
}

/// The first executable file called `name` in a directory of `PATH`.
fn on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join(name))
        .find(|p| is_executable(p))
}

fn is_executable(path: &Path) -> bool {
    let Ok(meta) = std::fs::metadata(path) else {
        return false;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        meta.is_file() && meta.permissions().mode() & 0o111 != 0
    }
    #[cfg(not(unix))]
    {
        meta.is_file()
    }
}

/// Why a file goes to ffmpeg, which names it in the error when ffmpeg is missing.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Origin<'a> {
    /// An MP4 whose video sample entry has this fourcc (`vp09`, `hvc1`, ...).
    Mp4Codec(&'a str),
    /// Not an MP4; the file's extension (`mkv`, `webm`, ...) or `unknown`.
    Container(&'a str),
}

/// The error for a file from `origin` when ffmpeg is missing, `why` saying what was looked for.
fn needs_ffmpeg(path: &Path, origin: Origin<'_>, why: &str) -> MediaError {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "in.video".to_string());
    let (codec, what) = match origin {
        Origin::Container(ext) => (
            ext,
            format!("`{name}` is not an MP4 (container `{ext}`), so reading it needs ffmpeg"),
        ),
        Origin::Mp4Codec(fourcc) => (
            fourcc,
            format!("only H.264 (avc1/avc3) is decoded here, so `{fourcc}` needs ffmpeg"),
        ),
    };
    MediaError::UnsupportedCodec {
        codec: codec.to_string(),
        hint: format!(
            "{what}, but {why}. Install ffmpeg (e.g. `apt-get install ffmpeg`) or set \
             SourceOptions::ffmpeg to its path; or, where ffmpeg is available, convert the \
             video to H.264 MP4 (`ffmpeg -i {name} -c:v libx264 -crf 16 -pix_fmt yuv420p \
             out.mp4`) or to a PNG sequence (`ffmpeg -i {name} frames/frame_%06d.png`)"
        ),
    }
}

/// Tools for `path`, or the UnsupportedCodec error naming what `origin` says.
fn tools_for(path: &Path, origin: Origin<'_>, opts: &SourceOptions) -> Result<Tools> {
    find_tools(opts).map_err(|why| needs_ffmpeg(path, origin, &why))
}

/// `file:` + path, so ffmpeg reads a name with a colon or a leading dash as a plain file.
fn file_url(path: &Path) -> OsString {
    let mut url = OsString::from("file:");
    url.push(path.as_os_str());
    url
}

/// What ffprobe says about the first video stream.
#[derive(Debug, Clone, PartialEq)]
struct Probe {
    codec: String,
    width: u32,
    height: u32,
    /// Presentation times in seconds from the first, sorted.
    timestamps_secs: Vec<f64>,
}

fn run_ffprobe(tools: &Tools, path: &Path) -> Result<Probe> {
    let output = Command::new(&tools.ffprobe)
        // `V` rather than `v`: video streams that are not attached pictures (cover art).
        .args(["-v", "error", "-select_streams", "V:0", "-show_entries"])
        .arg("stream=codec_name,width,height,time_base:packet=pts,dts,flags")
        .args(["-of", "flat"])
        .arg(file_url(path))
        .stdin(Stdio::null())
        .output()
        .map_err(|e| MediaError::File {
            path: tools.ffprobe.clone(),
            source: e,
        })?;
    let fail = |what: String| MediaError::Ffmpeg {
        program: tools.ffprobe.clone(),
        what: format!("{}: {what}", path.display()),
    };
    if !output.status.success() {
        return Err(fail(format!(
            "{}: {}",
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        )));
    }
    parse_probe(&String::from_utf8_lossy(&output.stdout)).map_err(fail)
}

#[derive(Debug, Default, Clone)]
struct Packet {
    pts: Option<i64>,
    dts: Option<i64>,
    discard: bool,
}

/// Parses ffprobe's `-of flat` output (`streams.stream.0.width=640`,
/// `packets.packet.7.pts=3003`, strings quoted, `"N/A"` for unknown values).
fn parse_probe(text: &str) -> std::result::Result<Probe, String> {
    let (mut codec, mut width, mut height, mut time_base) = (None, None, None, None);
    let mut packets: Vec<Packet> = Vec::new();
    for line in text.lines() {
        let Some((key, value)) = line.split_once('=') else {
            continue;
        };
        let value = value.trim().trim_matches('"');
        let known = value != "N/A" && !value.is_empty();
        if let Some(field) = key.strip_prefix("streams.stream.0.") {
            match field {
                "codec_name" if known => codec = Some(value.to_string()),
                "width" if known => width = value.parse::<u32>().ok(),
                "height" if known => height = value.parse::<u32>().ok(),
                "time_base" if known => time_base = Some(value.to_string()),
                _ => {}
            }
        } else if let Some(rest) = key.strip_prefix("packets.packet.") {
            let Some((index, field)) = rest.split_once('.') else {
                continue;
            };
            let index: usize = index
                .parse()
                .map_err(|_| format!("ffprobe printed an odd key `{key}`"))?;
            // Keys come in order; a gap would be a malformed listing, not a huge allocation.
            if index > packets.len() {
                return Err(format!("ffprobe skipped packets before `{key}`"));
            }
            if index == packets.len() {
                packets.push(Packet::default());
            }
            let packet = &mut packets[index];
            let number = || {
                value
                    .parse::<i64>()
                    .map_err(|_| format!("ffprobe printed `{line}`"))
            };
            match field {
                "pts" if known => packet.pts = Some(number()?),
                "dts" if known => packet.dts = Some(number()?),
                "flags" => packet.discard = value.contains('D'),
                _ => {}
            }
        }
    }
    let codec = codec.ok_or("ffprobe found no video stream")?;
    let (Some(width), Some(height)) = (width, height) else {
        return Err(format!("ffprobe gave no frame size for the {codec} stream"));
    };
    if width == 0 || height == 0 {
        return Err(format!("ffprobe gave a {width}x{height} frame size"));
    }
    let time_base = time_base.ok_or("ffprobe gave no time base")?;
    let (num, den) = time_base
        .split_once('/')
        .and_then(|(n, d)| Some((n.parse::<i64>().ok()?, d.parse::<i64>().ok()?)))
        .filter(|&(n, d)| n > 0 && d > 0)
        .ok_or_else(|| format!("ffprobe gave time base `{time_base}`"))?;

    let mut ticks = Vec::with_capacity(packets.len());
    for (i, p) in packets.iter().enumerate() {
        if p.discard {
            continue;
        }
        ticks.push(
            p.pts
                .or(p.dts)
                .ok_or_else(|| format!("packet {i} has neither pts nor dts"))?,
        );
    }
    if ticks.is_empty() {
        return Err(format!("the {codec} stream has no packets"));
    }
    ticks.sort_unstable();
    let t0 = ticks[0];
    let timestamps_secs = ticks
        .iter()
        .map(|&t| (i128::from(t) - i128::from(t0)) as f64 * num as f64 / den as f64)
        .collect();
    Ok(Probe {
        codec,
        width,
        height,
        timestamps_secs,
    })
}

/// Kind, size, count and codec of a video read through ffmpeg.
pub(crate) fn probe(path: &Path, origin: Origin<'_>, opts: &SourceOptions) -> Result<SourceInfo> {
    let tools = tools_for(path, origin, opts)?;
    let probe = run_ffprobe(&tools, path)?;
    Ok(SourceInfo {
        kind: SourceKind::Ffmpeg,
        width: probe.width,
        height: probe.height,
        frame_count: probe.timestamps_secs.len(),
        codec: probe.codec,
    })
}

/// Whether this ffmpeg takes `-fps_mode` (5.1 and later) rather than only `-vsync`. A version
/// that does not start with a number is a development build (`N-118000-g...`), newer than both.
fn takes_fps_mode(version_output: &str) -> bool {
    let Some(version) = version_output
        .lines()
        .next()
        .and_then(|l| l.strip_prefix("ffmpeg version "))
    else {
        return true;
    };
    let version = version.trim_start_matches('n');
    if !version.starts_with(|c: char| c.is_ascii_digit()) {
        return true;
    }
    let mut numbers = version
        .split(|c: char| !c.is_ascii_digit())
        .map(|p| p.parse::<u32>().unwrap_or(0));
    let major = numbers.next().unwrap_or(0);
    let minor = numbers.next().unwrap_or(0);
    (major, minor) >= (5, 1)
}

/// Frames decoded by an ffmpeg child process.
pub(crate) struct FfmpegSource {
    path: PathBuf,
    ffmpeg: PathBuf,
    child: Child,
    stdout: ChildStdout,
    /// Where the child writes its error output.
    stderr: File,
    width: u32,
    height: u32,
    frame_len: usize,
    timestamps_secs: Vec<f64>,
    next: usize,
    done: bool,
}

impl FfmpegSource {
    /// Probes `path` and starts ffmpeg on it; `origin` names the file in the error when
    /// ffmpeg is missing.
    pub(crate) fn open(path: &Path, origin: Origin<'_>, opts: &SourceOptions) -> Result<Self> {
        let tools = tools_for(path, origin, opts)?;
        let probe = run_ffprobe(&tools, path)?;
        let frame_len = (probe.width as usize)
            .checked_mul(probe.height as usize)
            .and_then(|n| n.checked_mul(3))
            .ok_or_else(|| MediaError::Ffmpeg {
                program: tools.ffprobe.clone(),
                what: format!("frame size {}x{} is too large", probe.width, probe.height),
            })?;

        let version = Command::new(&tools.ffmpeg)
            .arg("-version")
            .stdin(Stdio::null())
            .stderr(Stdio::null())
            .output()
            .map_err(|e| MediaError::File {
                path: tools.ffmpeg.clone(),
                source: e,
            })?;
        // Without passthrough, ffmpeg's rawvideo output runs at a constant rate and would
        // duplicate or drop frames of a variable-rate video, so frames would no longer match
        // ffprobe's packet timestamps one to one.
        let sync = if takes_fps_mode(&String::from_utf8_lossy(&version.stdout)) {
            "-fps_mode"
        } else {
            "-vsync"
        };

        let stderr = tempfile::tempfile().map_err(|e| MediaError::File {
            path: std::env::temp_dir(),
            source: e,
        })?;
        let child_stderr = stderr.try_clone().map_err(|e| MediaError::File {
            path: std::env::temp_dir(),
            source: e,
        })?;
        let mut child = Command::new(&tools.ffmpeg)
            // -noautorotate: frames come as coded, the same orientation the H.264 path and
            // ffprobe's width and height give.
            .args(["-nostdin", "-v", "error", "-noautorotate", "-i"])
            .arg(file_url(path))
            .args(["-map", "0:V:0", sync, "passthrough"])
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(child_stderr))
            .spawn()
            .map_err(|e| MediaError::File {
                path: tools.ffmpeg.clone(),
                source: e,
            })?;
        let Some(stdout) = child.stdout.take() else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(MediaError::Ffmpeg {
                program: tools.ffmpeg,
                what: "no pipe to its output".to_string(),
            });
        };
        Ok(Self {
            path: path.to_path_buf(),
            ffmpeg: tools.ffmpeg,
            child,
            stdout,
            stderr,
            width: probe.width,
            height: probe.height,
            frame_len,
            timestamps_secs: probe.timestamps_secs,
            next: 0,
            done: false,
        })
    }

    /// The start of what ffmpeg wrote to its error output.
    fn stderr_text(&mut self) -> String {
        let mut text = Vec::new();
        if self.stderr.seek(SeekFrom::Start(0)).is_ok() {
            let _ = (&mut self.stderr)
                .take(MAX_STDERR_BYTES)
                .read_to_end(&mut text);
        }
        String::from_utf8_lossy(&text).trim().to_string()
    }

    /// The error `what`, with ffmpeg's exit status and message. `kill` ends a child that may
    /// still be running; a child that closed its output is exiting, and is only waited for so
    /// that its last words reach the error.
    fn fail(&mut self, what: String, kill: bool) -> MediaError {
        self.done = true;
        if kill {
            let _ = self.child.kill();
        }
        let status = self.child.wait();
        let stderr = self.stderr_text();
        let mut what = format!("{}: {what}", self.path.display());
        if let Ok(status) = status
            && !status.success()
        {
            what.push_str(&format!(" (ffmpeg {status})"));
        }
        if !stderr.is_empty() {
            what.push_str(&format!("; ffmpeg said: {stderr}"));
        }
        MediaError::Ffmpeg {
            program: self.ffmpeg.clone(),
            what,
        }
    }

    /// After the last frame: the stream must end there and ffmpeg must exit cleanly.
    fn finish(&mut self) -> Result<()> {
        let mut extra = [0u8; 1];
        let more = loop {
            match self.stdout.read(&mut extra) {
                Ok(n) => break n > 0,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(self.fail(format!("reading its output: {e}"), true)),
            }
        };
        if more {
            let n = self.timestamps_secs.len();
            return Err(self.fail(
                format!("ffmpeg decoded more than the {n} frames ffprobe listed"),
                true,
            ));
        }
        let status = self.child.wait().map_err(|e| MediaError::File {
            path: self.ffmpeg.clone(),
            source: e,
        })?;
        self.done = true;
        if !status.success() {
            return Err(self.fail("ffmpeg failed after the last frame".to_string(), false));
        }
        Ok(())
    }
}

impl Drop for FfmpegSource {
    fn drop(&mut self) {
        // A source dropped before its last frame leaves ffmpeg blocked on a full pipe; end it
        // and reap it so no zombie is left behind.
        if !self.done {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl FrameSource for FfmpegSource {
    fn kind(&self) -> SourceKind {
        SourceKind::Ffmpeg
    }
    fn width(&self) -> u32 {
        self.width
    }
    fn height(&self) -> u32 {
        self.height
    }
    fn frame_count(&self) -> usize {
        self.timestamps_secs.len()
    }
    fn timestamps_secs(&self) -> Vec<f64> {
        self.timestamps_secs.clone()
    }
    fn next_frame(&mut self) -> Result<Option<VideoFrame>> {
        if self.done {
            return Ok(None);
        }
        let i = self.next;
        let n = self.timestamps_secs.len();
        if i == n {
            self.finish()?;
            return Ok(None);
        }
        let mut rgb = vec![0u8; self.frame_len];
        let mut got = 0;
        while got < rgb.len() {
            match self.stdout.read(&mut rgb[got..]) {
                Ok(0) => break,
                Ok(k) => got += k,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(self.fail(format!("reading frame {i}: {e}"), true)),
            }
        }
        if got < rgb.len() {
            let what = if got == 0 {
                format!("ffmpeg stopped after {i} of the {n} frames ffprobe listed")
            } else {
                format!(
                    "ffmpeg stopped inside frame {i} of {n} ({got} of {} bytes)",
                    rgb.len()
                )
            };
            return Err(self.fail(what, false));
        }
        self.next += 1;
        Ok(Some(VideoFrame {
            index: i,
            pts_secs: self.timestamps_secs[i],
            width: self.width,
            height: self.height,
            rgb,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_flat_output_in_presentation_order() {
        // Packets in decode order with B-frames (pts out of order), one discarded, and a
        // stream whose first pts is not 0.
        let text = r#"packets.packet.0.pts=1024
packets.packet.0.dts=0
packets.packet.0.flags="K__"
packets.packet.1.pts=4096
packets.packet.1.dts=1024
packets.packet.1.flags="___"
packets.packet.2.pts=2048
packets.packet.2.dts=2048
packets.packet.2.flags="___"
packets.packet.3.pts=3072
packets.packet.3.dts="N/A"
packets.packet.3.flags="___"
packets.packet.4.pts=0
packets.packet.4.dts=3072
packets.packet.4.flags="__D"
streams.stream.0.codec_name="vp9"
streams.stream.0.width=64
streams.stream.0.height=48
streams.stream.0.time_base="1/30720"
"#;
        let probe = parse_probe(text).unwrap();
        assert_eq!(probe.codec, "vp9");
        assert_eq!((probe.width, probe.height), (64, 48));
        let expected: Vec<f64> = (0..4).map(|i| f64::from(i * 1024) / 30720.0).collect();
        assert_eq!(probe.timestamps_secs, expected);
    }

    #[test]
    fn refuses_incomplete_output() {
        assert!(parse_probe("").is_err());
        assert!(parse_probe("streams.stream.0.codec_name=\"vp9\"\n").is_err());
        let no_packets = "streams.stream.0.codec_name=\"vp9\"\nstreams.stream.0.width=8\n\
                          streams.stream.0.height=8\nstreams.stream.0.time_base=\"1/30\"\n";
        assert!(parse_probe(no_packets).is_err());
        let gap = format!("{no_packets}packets.packet.5.pts=1\n");
        assert!(parse_probe(&gap).is_err());
    }

    #[test]
    fn fps_mode_by_version() {
        assert!(takes_fps_mode(
            "ffmpeg version 7.1.1 Copyright (c) 2000-2025"
        ));
        assert!(takes_fps_mode("ffmpeg version 5.1.6-0+deb12u1 Copyright"));
        assert!(takes_fps_mode("ffmpeg version n6.0 Copyright"));
        assert!(takes_fps_mode("ffmpeg version N-118000-gabcdef Copyright"));
        assert!(!takes_fps_mode(
            "ffmpeg version 4.4.2-0ubuntu0.22.04.1 Copyright"
        ));
        assert!(!takes_fps_mode("ffmpeg version 5.0.1 Copyright"));
        assert!(takes_fps_mode("ffmpeg version 10.0 Copyright"));
    }
}
