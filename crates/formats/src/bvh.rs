//! BVH (Biovision Hierarchy) reader and writer.
//!
//! Reading handles LF and CRLF, tabs or spaces, any rotation order per joint, position channels on any
//! joint (their values replace the matching OFFSET components), End Sites, joint names with colons and
//! spaces, and files of hundreds of MB (the MOTION section is scanned in 1 MiB blocks with a hand-rolled
//! tokenizer and `fast-float2`). A `Frames:` count that disagrees with the motion lines is a warning;
//! NaN, infinities, garbled numbers and rows of the wrong length are errors with their line number.
//!
//! BVH states no unit. Unless the caller gives one, the unit is guessed from the rest-pose height
//! (≥ 300 → mm, ≥ 3 → cm, else m) and the guess is reported as a warning. Axes are Y up.

use std::io::{BufRead, BufReader, Read, Write};

use motion::{Axes, Channel, Joint, Motion, MotionData, Skeleton, SourceFrame};
use nalgebra::Vector3;

use crate::{Error, Imported, Result, num};

const FORMAT: &str = "BVH";

/// Reader options.
#[derive(Debug, Clone)]
pub struct BvhOptions {
    /// Metres per file unit; `None` guesses from the skeleton's size.
    pub metres_per_unit: Option<f64>,
    /// Longest header line accepted, in bytes.
    pub max_line_bytes: usize,
    /// Most joints accepted.
    pub max_joints: usize,
    /// Most values pre-allocated on the strength of the `Frames:` line alone.
    pub max_prealloc_values: usize,
}

impl Default for BvhOptions {
    fn default() -> Self {
        BvhOptions {
            metres_per_unit: None,
            max_line_bytes: 64 * 1024,
            max_joints: 10_000,
            max_prealloc_values: 1 << 20,
        }
    }
}

/// Reads a BVH file with default options.
pub fn read<R: Read>(reader: R) -> Result<Imported> {
    read_with(reader, &BvhOptions::default())
}

/// The parsed hierarchy and MOTION header.
struct Header {
    joints: Vec<Joint>,
    declared_frames: usize,
    frame_time: f64,
    /// Line number of the last header line.
    line: usize,
}

struct LineReader<R> {
    inner: BufReader<R>,
    line: usize,
    buf: Vec<u8>,
    max: usize,
}

impl<R: Read> LineReader<R> {
    /// Reads the next non-blank line, returning its trimmed bytes, or `None` at end of file.
    fn next_line(&mut self) -> Result<Option<(usize, &[u8])>> {
        loop {
            self.buf.clear();
            let n = (&mut self.inner)
                .take(self.max as u64 + 1)
                .read_until(b'\n', &mut self.buf)?;
            if n == 0 {
                return Ok(None);
            }
            self.line += 1;
            if self.buf.len() > self.max {
                return Err(Error::syntax(
                    FORMAT,
                    self.line,
                    format!("a header line of at most {} bytes", self.max),
                    &self.buf,
                ));
            }
            let t = self.buf.trim_ascii();
            if !t.is_empty() {
                // A UTF-8 byte order mark may precede HIERARCHY.
                let t = t.strip_prefix(b"\xEF\xBB\xBF".as_slice()).unwrap_or(t);
                let start = t.as_ptr() as usize - self.buf.as_ptr() as usize;
                return Ok(Some((self.line, &self.buf[start..start + t.len()])));
            }
        }
    }
}

fn split_keyword(line: &[u8]) -> (&[u8], &[u8]) {
    match line.iter().position(|&b| b == b' ' || b == b'\t') {
        Some(i) => (&line[..i], line[i..].trim_ascii()),
        None => (line, &[]),
    }
}

fn parse_header<R: Read>(lr: &mut LineReader<R>, opts: &BvhOptions) -> Result<Header> {
    let first = lr.next_line()?.map(|(n, l)| (n, l.to_vec()));
    match first {
        Some((_, l)) if l == b"HIERARCHY" => {}
        Some((n, l)) => return Err(Error::syntax(FORMAT, n, "`HIERARCHY`", l)),
        None => return Err(Error::syntax(FORMAT, 1, "`HIERARCHY`", "")),
    }
    let mut joints: Vec<Joint> = Vec::new();
    let mut stack: Vec<usize> = Vec::new();
    // A joint declared but whose `{` has not been seen yet.
    let mut pending: Option<usize> = None;
    loop {
        let eof_line = lr.line + 1;
        let Some((line_no, line)) = lr.next_line()? else {
            return Err(Error::syntax(
                FORMAT,
                eof_line,
                "`MOTION` or more hierarchy",
                "",
            ));
        };
        let (kw, rest) = split_keyword(line);
        match kw {
            b"ROOT" | b"JOINT" | b"End" => {
                if pending.is_some() {
                    return Err(Error::syntax(FORMAT, line_no, "`{`", line));
                }
                let end_site = kw == b"End";
                let (mut name, open) = match rest.strip_suffix(b"{") {
                    Some(n) => (n.trim_ascii(), true),
                    None => (rest, false),
                };
                if end_site {
                    if name != b"Site" {
                        return Err(Error::syntax(FORMAT, line_no, "`End Site`", line));
                    }
                    name = b"";
                }
                let parent = stack.last().copied();
                if kw == b"ROOT" && parent.is_some() {
                    return Err(Error::syntax(
                        FORMAT,
                        line_no,
                        "`JOINT` inside a joint",
                        line,
                    ));
                }
                if kw != b"ROOT" && parent.is_none() {
                    return Err(Error::syntax(FORMAT, line_no, "`ROOT` at top level", line));
                }
                let name = if end_site {
                    let p = parent.map_or("", |p| joints[p].name.as_str());
                    let mut n = format!("{p}_End");
                    while joints.iter().any(|j| j.name == n) {
                        n.push('_');
                    }
                    n
                } else {
                    if name.is_empty() {
                        return Err(Error::syntax(FORMAT, line_no, "a joint name", line));
                    }
                    String::from_utf8_lossy(name).into_owned()
                };
                if let Some(p) = parent
                    && joints[p].end_site
                {
                    return Err(Error::syntax(
                        FORMAT,
                        line_no,
                        "`}` closing the End Site",
                        line,
                    ));
                }
                if joints.len() >= opts.max_joints {
                    return Err(Error::TooLarge {
                        format: FORMAT,
                        what: "joint count",
                        declared: joints.len() as u64 + 1,
                        limit: opts.max_joints as u64,
                    });
                }
                joints.push(Joint {
                    name,
                    parent,
                    offset: Vector3::zeros(),
                    channels: Vec::new(),
                    end_site,
                });
                if open {
                    stack.push(joints.len() - 1);
                } else {
                    pending = Some(joints.len() - 1);
                }
            }
            b"{" => match pending.take() {
                Some(j) => stack.push(j),
                None => return Err(Error::syntax(FORMAT, line_no, "a joint before `{`", line)),
            },
            b"}" => {
                if pending.is_some() || stack.pop().is_none() {
                    return Err(Error::syntax(FORMAT, line_no, "a matching `{`", line));
                }
            }
            b"OFFSET" => {
                let Some(&j) = stack.last() else {
                    return Err(Error::syntax(
                        FORMAT,
                        line_no,
                        "OFFSET inside a joint's braces",
                        line,
                    ));
                };
                let v: Vec<&[u8]> = rest
                    .split(|&b| num::is_blank(b))
                    .filter(|t| !t.is_empty())
                    .collect();
                let vals: Option<Vec<f64>> = v.iter().map(|t| num::parse_f64(t)).collect();
                match vals {
                    Some(vals) if vals.len() == 3 => {
                        joints[j].offset = Vector3::new(vals[0], vals[1], vals[2]);
                    }
                    _ => {
                        return Err(Error::syntax(
                            FORMAT,
                            line_no,
                            "three finite OFFSET numbers",
                            rest,
                        ));
                    }
                }
            }
            b"CHANNELS" => {
                let Some(&j) = stack.last() else {
                    return Err(Error::syntax(
                        FORMAT,
                        line_no,
                        "CHANNELS inside a joint's braces",
                        line,
                    ));
                };
                if joints[j].end_site {
                    return Err(Error::syntax(
                        FORMAT,
                        line_no,
                        "no CHANNELS in an End Site",
                        line,
                    ));
                }
                let mut toks = rest.split(|&b| num::is_blank(b)).filter(|t| !t.is_empty());
                let n = toks
                    .next()
                    .and_then(|t| std::str::from_utf8(t).ok()?.parse::<usize>().ok());
                let Some(n) = n.filter(|&n| n <= 6) else {
                    return Err(Error::syntax(
                        FORMAT,
                        line_no,
                        "a channel count from 0 to 6",
                        rest,
                    ));
                };
                let mut channels = Vec::with_capacity(n);
                for t in toks {
                    let c = std::str::from_utf8(t).ok().and_then(Channel::parse);
                    let Some(c) = c else {
                        return Err(Error::syntax(
                            FORMAT,
                            line_no,
                            "a channel name like `Xrotation`",
                            t,
                        ));
                    };
                    if channels.contains(&c) {
                        return Err(Error::syntax(
                            FORMAT,
                            line_no,
                            "each channel at most once",
                            t,
                        ));
                    }
                    channels.push(c);
                }
                if channels.len() != n {
                    return Err(Error::syntax(
                        FORMAT,
                        line_no,
                        format!("{n} channel names as declared"),
                        format!("{} names", channels.len()),
                    ));
                }
                joints[j].channels = channels;
            }
            b"MOTION" => {
                if pending.is_some() || !stack.is_empty() {
                    return Err(Error::syntax(FORMAT, line_no, "`}` before MOTION", line));
                }
                if joints.is_empty() {
                    return Err(Error::syntax(FORMAT, line_no, "a ROOT before MOTION", line));
                }
                break;
            }
            _ => {
                return Err(Error::syntax(
                    FORMAT,
                    line_no,
                    "ROOT, JOINT, End Site, OFFSET, CHANNELS, `{`, `}` or MOTION",
                    line,
                ));
            }
        }
    }
    let eof_line = lr.line + 1;
    let (line_no, line) = lr.next_line()?.unwrap_or((eof_line, b""));
    let declared_frames = line
        .strip_prefix(b"Frames:")
        .and_then(|r| std::str::from_utf8(r).ok()?.trim().parse::<usize>().ok());
    let Some(declared_frames) = declared_frames else {
        return Err(Error::syntax(FORMAT, line_no, "`Frames: <count>`", line));
    };
    let eof_line = lr.line + 1;
    let (line_no, line) = lr.next_line()?.unwrap_or((eof_line, b""));
    let frame_time = line
        .strip_prefix(b"Frame Time:")
        .and_then(|r| num::parse_f64(r.trim_ascii()));
    let Some(frame_time) = frame_time.filter(|&t| t > 0.0) else {
        return Err(Error::syntax(
            FORMAT,
            line_no,
            "`Frame Time: <positive seconds>`",
            line,
        ));
    };
    Ok(Header {
        joints,
        declared_frames,
        frame_time,
        line: lr.line,
    })
}

/// Reads a BVH file.
pub fn read_with<R: Read>(reader: R, opts: &BvhOptions) -> Result<Imported> {
    let mut lr = LineReader {
        inner: BufReader::with_capacity(64 * 1024, reader),
        line: 0,
        buf: Vec::new(),
        max: opts.max_line_bytes,
    };
    let header = parse_header(&mut lr, opts)?;
    let skeleton = Skeleton::new(header.joints).map_err(|e| Error::Syntax {
        format: FORMAT,
        line: header.line,
        expected: "a valid hierarchy".into(),
        found: e.to_string(),
    })?;
    let nch = skeleton.channel_count();
    let prealloc = header
        .declared_frames
        .saturating_mul(nch)
        .min(opts.max_prealloc_values);
    let mut values: Vec<f64> = Vec::with_capacity(prealloc);
    let frames = scan_motion(&mut lr.inner, nch, header.line, &mut values)?;

    let mut warnings = Vec::new();
    if frames != header.declared_frames {
        warnings.push(format!(
            "`Frames: {}` disagrees with the {frames} motion lines present; using {frames}",
            header.declared_frames
        ));
    }
    let metres_per_unit = match opts.metres_per_unit {
        Some(m) => m,
        None => {
            let rest = skeleton.rest_positions();
            let (lo, hi) = rest.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                (lo.min(p.y), hi.max(p.y))
            });
            let height = if rest.is_empty() { 0.0 } else { hi - lo };
            let (m, name) = if height >= 300.0 {
                (0.001, "mm")
            } else if height >= 3.0 {
                (0.01, "cm")
            } else {
                (1.0, "m")
            };
            warnings.push(format!(
                "BVH states no unit; assumed {name} from a rest height of {height:.3}"
            ));
            m
        }
    };
    let source = SourceFrame {
        axes: Axes::YUp,
        metres_per_unit,
    };
    let motion = Motion::new(
        skeleton,
        1.0 / header.frame_time,
        source,
        MotionData::Channels { values },
    )?;
    Ok(Imported { motion, warnings })
}

/// Scans the MOTION rows: whitespace-separated numbers, `nch` per line. Returns the frame count.
fn scan_motion<R: Read>(
    r: &mut R,
    nch: usize,
    header_line: usize,
    out: &mut Vec<f64>,
) -> Result<usize> {
    const BLOCK: usize = 1 << 20;
    let mut buf = vec![0u8; BLOCK];
    let mut len = 0usize; // valid bytes in buf
    let mut line = header_line + 1;
    let mut in_row = 0usize;
    let mut frames = 0usize;
    let mut eof = false;
    while !eof {
        let n = r.read(&mut buf[len..])?;
        eof = n == 0;
        len += n;
        // Only tokens followed by a separator are known to be complete; keep the rest for the next block.
        let limit = if eof {
            len
        } else {
            match buf[..len]
                .iter()
                .rposition(|&b| b == b'\n' || num::is_blank(b))
            {
                Some(p) => p + 1,
                None if len == BLOCK => {
                    return Err(Error::syntax(
                        FORMAT,
                        line,
                        "numbers separated by whitespace",
                        &buf[..len],
                    ));
                }
                None => continue,
            }
        };
        let block = &buf[..limit];
        let mut i = 0;
        while i < block.len() {
            let b = block[i];
            if b == b'\n' {
                if in_row != 0 {
                    if in_row != nch {
                        return Err(short_row(line, nch, in_row));
                    }
                    frames += 1;
                    in_row = 0;
                }
                line += 1;
                i += 1;
                continue;
            }
            if num::is_blank(b) {
                i += 1;
                continue;
            }
            let tok_end = block[i..]
                .iter()
                .position(|&b| b == b'\n' || num::is_blank(b))
                .map_or(block.len(), |p| i + p);
            let tok = &block[i..tok_end];
            match fast_float2::parse_partial::<f64, _>(tok) {
                Ok((v, used)) if used == tok.len() && v.is_finite() => {
                    if in_row == nch {
                        return Err(Error::syntax(
                            FORMAT,
                            line,
                            format!("{nch} channel values per line, not more"),
                            tok,
                        ));
                    }
                    out.push(v);
                    in_row += 1;
                }
                _ => return Err(Error::syntax(FORMAT, line, "a finite number", tok)),
            }
            i = tok_end;
        }
        buf.copy_within(limit..len, 0);
        len -= limit;
    }
    if in_row != 0 {
        if in_row != nch {
            return Err(short_row(line, nch, in_row));
        }
        frames += 1;
    }
    if nch == 0 {
        // Without channels every frame is an empty line; the data cannot say how many there were.
        return Ok(0);
    }
    Ok(frames)
}

fn short_row(line: usize, nch: usize, got: usize) -> Error {
    Error::Syntax {
        format: FORMAT,
        line,
        expected: format!("{nch} channel values"),
        found: format!("{got} values"),
    }
}

/// Writes a channel motion as BVH, joints depth-first (the reader's order, so BVH → BVH is exact;
/// numbers use Rust's shortest round-trip formatting). Position-only motions cannot be written.
pub fn write<W: Write>(mut w: W, m: &Motion) -> Result<()> {
    let MotionData::Channels { values } = &m.data else {
        return Err(Error::Unsupported {
            format: FORMAT,
            reason: "the motion holds positions, not joint channels".into(),
        });
    };
    let sk = &m.skeleton;
    let joints = sk.joints();
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); joints.len()];
    let mut roots = Vec::new();
    for (i, j) in joints.iter().enumerate() {
        if j.name.contains(['\n', '\r']) || (!j.end_site && j.name.trim().is_empty()) {
            return Err(Error::Unsupported {
                format: FORMAT,
                reason: format!("joint name {:?}", j.name),
            });
        }
        match j.parent {
            Some(p) => children[p].push(i),
            None => roots.push(i),
        }
        if j.end_site && (!j.channels.is_empty() || j.parent.is_none()) {
            return Err(Error::Unsupported {
                format: FORMAT,
                reason: format!("End Site `{}` has channels or no parent", j.name),
            });
        }
    }
    let mut order = Vec::with_capacity(joints.len());
    let mut out = String::with_capacity(4096);
    out.push_str("HIERARCHY\n");
    fn emit(
        j: usize,
        depth: usize,
        joints: &[Joint],
        children: &[Vec<usize>],
        order: &mut Vec<usize>,
        out: &mut String,
    ) -> Result<()> {
        use std::fmt::Write as _;
        let ind = "\t".repeat(depth);
        let joint = &joints[j];
        if joint.end_site {
            if !children[j].is_empty() {
                return Err(Error::Unsupported {
                    format: FORMAT,
                    reason: format!("End Site `{}` has children", joint.name),
                });
            }
            let _ = writeln!(out, "{ind}End Site");
        } else {
            let kw = if joint.parent.is_none() {
                "ROOT"
            } else {
                "JOINT"
            };
            let _ = writeln!(out, "{ind}{kw} {}", joint.name);
        }
        let _ = writeln!(out, "{ind}{{");
        let o = joint.offset;
        let _ = writeln!(out, "{ind}\tOFFSET {} {} {}", o.x, o.y, o.z);
        if !joint.end_site {
            let _ = write!(out, "{ind}\tCHANNELS {}", joint.channels.len());
            for c in &joint.channels {
                let _ = write!(out, " {}", c.name());
            }
            out.push('\n');
            order.push(j);
        }
        for &c in &children[j] {
            emit(c, depth + 1, joints, children, order, out)?;
        }
        let _ = writeln!(out, "{ind}}}");
        Ok(())
    }
    for &r in &roots {
        emit(r, 0, joints, &children, &mut order, &mut out)?;
    }
    let frames = m.frame_count();
    {
        use std::fmt::Write as _;
        let _ = write!(
            out,
            "MOTION\nFrames: {frames}\nFrame Time: {}\n",
            1.0 / m.fps
        );
    }
    w.write_all(out.as_bytes())?;
    let nch = sk.channel_count();
    let mut row = String::with_capacity(nch * 12);
    for f in 0..frames {
        row.clear();
        let frame = &values[f * nch..(f + 1) * nch];
        let mut first = true;
        for &j in &order {
            let s = sk.channel_start(j);
            for &v in &frame[s..s + joints[j].channels.len()] {
                if !v.is_finite() {
                    return Err(Error::Unsupported {
                        format: FORMAT,
                        reason: format!("non-finite channel value in frame {f}"),
                    });
                }
                if !first {
                    row.push(' ');
                }
                first = false;
                push_f64(&mut row, v);
            }
        }
        row.push('\n');
        w.write_all(row.as_bytes())?;
    }
    w.flush()?;
    Ok(())
}

/// Appends the shortest decimal that parses back to exactly `v`.
pub(crate) fn push_f64(s: &mut String, v: f64) {
    s.push_str(zmij::Buffer::new().format(v));
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = "HIERARCHY\r\nROOT Hips\r\n{\r\n\tOFFSET 0 90 0\r\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\r\n\tJOINT mixamorig:Left Up Leg\r\n\t{\r\n  OFFSET 10 0 0\r\n    CHANNELS 3 Yrotation Xrotation Zrotation\r\n\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 -40 0\r\n\t\t}\r\n\t}\r\n}\r\nMOTION\r\nFrames: 3\r\nFrame Time: 0.0333333\r\n1 90 3 0 0 0 10 20 30\r\n1.5 91 3 0 0 90 0 0 0\r\n";

    #[test]
    fn reads_crlf_names_end_sites_and_warns_on_frame_count() {
        let imp = read(SMALL.as_bytes()).unwrap();
        let m = &imp.motion;
        assert_eq!(m.skeleton.len(), 3);
        assert_eq!(m.skeleton.joints()[1].name, "mixamorig:Left Up Leg");
        assert_eq!(m.skeleton.joints()[1].rotation_order(), "YXZ");
        assert!(m.skeleton.joints()[2].end_site);
        assert_eq!(m.frame_count(), 2);
        assert!(
            imp.warnings.iter().any(|w| w.contains("Frames: 3")),
            "{:?}",
            imp.warnings
        );
        assert!((m.fps - 30.0).abs() < 1e-3);
        // Frame 1: root rotated 90° about Y. Leg offset +X (10) maps to −Z.
        let p = m.source_positions(1).unwrap();
        assert!(
            (p[1] - Vector3::new(1.5, 91.0, 3.0 - 10.0)).norm() < 1e-9,
            "{}",
            p[1]
        );
        assert!(
            (p[2] - Vector3::new(1.5, 51.0, -7.0)).norm() < 1e-9,
            "{}",
            p[2]
        );
    }

    #[test]
    fn nan_and_short_rows_name_their_line() {
        let bad = SMALL.replace("1.5 91 3", "1.5 nan 3");
        let e = read(bad.as_bytes()).unwrap_err().to_string();
        assert!(e.contains("line 20") && e.contains("finite number"), "{e}");
        let bad = SMALL.replace("0 0 90 0 0 0", "0 0 90 0 0");
        let e = read(bad.as_bytes()).unwrap_err().to_string();
        assert!(
            e.contains("line 20") && e.contains("9 channel values"),
            "{e}"
        );
    }

    #[test]
    fn write_then_read_is_exact() {
        let m = read(SMALL.as_bytes()).unwrap().motion;
        let mut out = Vec::new();
        write(&mut out, &m).unwrap();
        let opts = BvhOptions {
            metres_per_unit: Some(0.01),
            ..Default::default()
        };
        let back = read_with(out.as_slice(), &opts).unwrap().motion;
        assert_eq!(back.skeleton, m.skeleton);
        assert_eq!(back.data, m.data);
    }
}
