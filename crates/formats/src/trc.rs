//! TRC marker files (OpenSim, Pose2Sim): tab-separated, five header lines, then
//! `Frame#  Time  X1 Y1 Z1 …` rows. Empty fields are missing samples (NaN in the motion). Axes are Y up
//! (the OpenSim convention); the unit comes from the `Units` field.

use std::io::{BufRead, BufReader, Read, Write};

use motion::{Axes, Joint, Motion, MotionData, Skeleton, SourceFrame};
use nalgebra::Vector3;

use crate::{Error, Imported, Result, num};

const FORMAT: &str = "TRC";

/// Most markers accepted.
pub const MAX_MARKERS: usize = 100_000;
/// Longest line accepted, in bytes.
pub const MAX_LINE: usize = 16 << 20;

struct Lines<R> {
    inner: BufReader<R>,
    line: usize,
    buf: Vec<u8>,
}

impl<R: Read> Lines<R> {
    /// Next line without its terminator; `None` at end of file.
    fn next(&mut self) -> Result<Option<(usize, &[u8])>> {
        self.buf.clear();
        let n = (&mut self.inner)
            .take(MAX_LINE as u64 + 1)
            .read_until(b'\n', &mut self.buf)?;
        if n == 0 {
            return Ok(None);
        }
        self.line += 1;
        if self.buf.len() > MAX_LINE {
            return Err(Error::syntax(
                FORMAT,
                self.line,
                format!("a line under {MAX_LINE} bytes"),
                &self.buf,
            ));
        }
        let mut s = self.buf.as_slice();
        while let Some((&b, rest)) = s.split_last() {
            if b == b'\n' || b == b'\r' {
                s = rest;
            } else {
                break;
            }
        }
        Ok(Some((self.line, s)))
    }
}

fn fields(line: &[u8]) -> Vec<&[u8]> {
    if line.contains(&b'\t') {
        line.split(|&b| b == b'\t')
            .map(<[u8]>::trim_ascii)
            .collect()
    } else {
        line.split(|b| b.is_ascii_whitespace())
            .filter(|t| !t.is_empty())
            .collect()
    }
}

/// Reads a TRC file.
pub fn read<R: Read>(r: R) -> Result<Imported> {
    let mut lines = Lines {
        inner: BufReader::new(r),
        line: 0,
        buf: Vec::new(),
    };
    let mut header: Vec<Vec<Vec<u8>>> = Vec::new();
    for expected in [
        "`PathFileType …`",
        "the header field names",
        "the header values",
        "`Frame#  Time  <markers>`",
        "the X1 Y1 Z1 … line",
    ] {
        let eof = lines.line + 1;
        let Some((_, l)) = lines.next()? else {
            return Err(Error::syntax(FORMAT, eof, expected, ""));
        };
        header.push(fields(l).into_iter().map(<[u8]>::to_vec).collect());
    }
    if !header[0]
        .first()
        .is_some_and(|f| f.eq_ignore_ascii_case(b"PathFileType"))
    {
        return Err(Error::syntax(
            FORMAT,
            1,
            "`PathFileType`",
            header[0].concat(),
        ));
    }
    let field = |name: &str| -> Option<&[u8]> {
        let i = header[1]
            .iter()
            .position(|f| f.eq_ignore_ascii_case(name.as_bytes()))?;
        header[2].get(i).map(Vec::as_slice)
    };
    let rate = field("DataRate")
        .or_else(|| field("CameraRate"))
        .and_then(num::parse_f64);
    let Some(fps) = rate.filter(|&r| r > 0.0) else {
        return Err(Error::syntax(
            FORMAT,
            3,
            "a positive DataRate",
            header[2].join(&b' '),
        ));
    };
    let as_usize =
        |f: Option<&[u8]>| f.and_then(|t| std::str::from_utf8(t).ok()?.parse::<usize>().ok());
    let Some(declared_markers) = as_usize(field("NumMarkers")) else {
        return Err(Error::syntax(
            FORMAT,
            3,
            "a NumMarkers count",
            header[2].join(&b' '),
        ));
    };
    if declared_markers > MAX_MARKERS {
        return Err(Error::TooLarge {
            format: FORMAT,
            what: "marker count",
            declared: declared_markers as u64,
            limit: MAX_MARKERS as u64,
        });
    }
    let declared_frames = as_usize(field("NumFrames"));
    let unit = field("Units")
        .map(|u| String::from_utf8_lossy(u).into_owned())
        .unwrap_or_else(|| "m".into());
    let Some(source) = SourceFrame::from_unit_name(Axes::YUp, &unit) else {
        return Err(Error::syntax(FORMAT, 3, "Units m, cm or mm", unit));
    };
    // Marker names: every non-empty field after Frame# and Time.
    let names: Vec<String> = header[3]
        .iter()
        .skip(2)
        .filter(|n| !n.is_empty())
        .map(|n| String::from_utf8_lossy(n).into_owned())
        .collect();
    if names.len() != declared_markers {
        return Err(Error::syntax(
            FORMAT,
            4,
            format!("{declared_markers} marker names (NumMarkers)"),
            format!("{} names", names.len()),
        ));
    }
    let joints = names
        .into_iter()
        .map(|name| Joint {
            name,
            parent: None,
            offset: Vector3::zeros(),
            channels: vec![],
            end_site: false,
        })
        .collect();
    let skeleton = Skeleton::new(joints)?;
    let n = declared_markers;
    let mut positions: Vec<Vector3<f64>> =
        Vec::with_capacity(declared_frames.unwrap_or(0).saturating_mul(n).min(1 << 22));
    let mut frames = 0usize;
    while let Some((line_no, l)) = lines.next()? {
        if l.trim_ascii().is_empty() {
            continue;
        }
        let f = fields(l);
        // Some writers drop trailing empty fields; more fields than markers is an error.
        if f.len() > 2 + 3 * n && f[2 + 3 * n..].iter().any(|t| !t.is_empty()) {
            return Err(Error::syntax(
                FORMAT,
                line_no,
                format!("{} fields", 2 + 3 * n),
                format!("{} fields", f.len()),
            ));
        }
        if f.len() < 2 {
            return Err(Error::syntax(FORMAT, line_no, "`Frame#  Time  …`", l));
        }
        for k in 0..n {
            let mut p = [f64::NAN; 3];
            for (a, slot) in p.iter_mut().enumerate() {
                let tok = f.get(2 + 3 * k + a).copied().unwrap_or(b"");
                if tok.is_empty() {
                    continue;
                }
                let Some(v) = num::parse_f64(tok) else {
                    return Err(Error::syntax(
                        FORMAT,
                        line_no,
                        "a finite number or an empty field",
                        tok,
                    ));
                };
                *slot = v;
            }
            // A marker is missing as a whole when any coordinate is.
            if p.iter().any(|c| c.is_nan()) {
                p = [f64::NAN; 3];
            }
            positions.push(Vector3::from(p));
        }
        frames += 1;
    }
    let mut warnings = Vec::new();
    if let Some(d) = declared_frames
        && d != frames
    {
        warnings.push(format!(
            "NumFrames {d} disagrees with the {frames} data rows; using {frames}"
        ));
    }
    let data = MotionData::Positions {
        positions,
        confidence: None,
    };
    Ok(Imported {
        motion: Motion::new(skeleton, fps, source, data)?,
        warnings,
    })
}

/// Writes every joint's global position (source coordinates and unit) as TRC; missing samples are
/// empty fields. Channel motions are written through forward kinematics.
pub fn write<W: Write>(mut w: W, m: &Motion, file_name: &str) -> Result<()> {
    let joints = m.skeleton.joints();
    if let Some(j) = joints
        .iter()
        .find(|j| j.name.contains(['\t', '\n', '\r']) || j.name.is_empty())
    {
        return Err(Error::Unsupported {
            format: FORMAT,
            reason: format!("marker name {:?}", j.name),
        });
    }
    let frames = m.frame_count();
    let n = joints.len();
    let unit = m.source.unit_name();
    if unit == "custom" {
        return Err(Error::Unsupported {
            format: FORMAT,
            reason: "a unit other than m, cm, mm, in, ft".into(),
        });
    }
    let mut out = String::new();
    use std::fmt::Write as _;
    let _ = writeln!(out, "PathFileType\t4\t(X/Y/Z)\t{file_name}");
    out.push_str("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n");
    let fps = m.fps;
    let _ = writeln!(
        out,
        "{fps}\t{fps}\t{frames}\t{n}\t{unit}\t{fps}\t1\t{frames}"
    );
    out.push_str("Frame#\tTime");
    for j in joints {
        let _ = write!(out, "\t{}\t\t", j.name);
    }
    out.push_str("\n\t");
    for k in 1..=n {
        let _ = write!(out, "\tX{k}\tY{k}\tZ{k}");
    }
    out.push_str("\n\n");
    w.write_all(out.as_bytes())?;
    let mut row = String::new();
    for f in 0..frames {
        row.clear();
        let _ = write!(row, "{}\t", f + 1);
        crate::bvh::push_f64(&mut row, f as f64 / fps);
        for p in m.source_positions(f)? {
            for c in p.iter() {
                row.push('\t');
                if c.is_finite() {
                    crate::bvh::push_f64(&mut row, *c);
                }
            }
        }
        row.push('\n');
        w.write_all(row.as_bytes())?;
    }
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const POSE2SIM: &str = "PathFileType\t4\t(X/Y/Z)\ttest.trc\r\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\r\n60.0\t60.0\t3\t2\tm\t60.0\t0\t3\r\nFrame#\tTime\tHip\t\t\tNeck\t\t\r\n\t\tX1\tY1\tZ1\tX2\tY2\tZ2\r\n\r\n0\t0.0\t0.1\t0.9\t0.2\t0.1\t1.5\t0.2\r\n1\t0.0166\t0.1\t0.9\t0.2\t\t\t\r\n";

    #[test]
    fn reads_pose2sim_style_with_missing_marker_and_short_count() {
        let imp = read(POSE2SIM.as_bytes()).unwrap();
        let m = imp.motion;
        assert_eq!(m.frame_count(), 2);
        assert_eq!(m.skeleton.joints()[1].name, "Neck");
        let p = m.source_positions(1).unwrap();
        assert!(p[1].x.is_nan());
        let w = m.world_positions(0).unwrap();
        assert!((w[1] - Vector3::new(0.1, -0.2, 1.5)).norm() < 1e-12);
        assert_eq!(imp.warnings.len(), 1);
    }

    #[test]
    fn garbled_number_names_line() {
        let bad = POSE2SIM.replace("0.9\t0.2\t\t", "0.9\t0.2x\t\t");
        let e = read(bad.as_bytes()).unwrap_err().to_string();
        assert!(e.contains("line 8") && e.contains("0.2x"), "{e}");
    }
}
