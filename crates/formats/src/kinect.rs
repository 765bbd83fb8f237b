//! Kinect v2 CSV as LabanotationSuite records it: one row per frame, column 0 a timestamp in 100 ns
//! ticks, then 25 joints × (x, y, z in metres, tracking state), optionally a trailing empty column.
//! Kinect camera space (x towards the sensor's left, y up, z along the sensor's view) is right-handed
//! and Y up. Tracking states become confidences: 2 tracked → 1.0, 1 inferred → 0.5, 0 → 0.0.

use std::io::{BufRead, BufReader, Read};

use motion::{Axes, Joint, JointNaming, Motion, MotionData, Skeleton, SourceFrame};
use nalgebra::Vector3;

use crate::{Error, Imported, Result, num};

const FORMAT: &str = "Kinect CSV";
const JOINTS: usize = 25;

/// Kinect v2 joint names in the column order of the CSV.
pub fn joint_names() -> [&'static str; JOINTS] {
    motion::KINECT_V2_NAMES
}

/// Reads a LabanotationSuite Kinect v2 CSV. The frame rate is the median timestamp step.
pub fn read<R: Read>(r: R) -> Result<Imported> {
    let mut reader = BufReader::new(r);
    let mut buf = Vec::new();
    let mut line_no = 0usize;
    let mut ticks: Vec<i64> = Vec::new();
    let mut positions = Vec::new();
    let mut confidence = Vec::new();
    loop {
        buf.clear();
        let n = (&mut reader).take(1 << 20).read_until(b'\n', &mut buf)?;
        if n == 0 {
            break;
        }
        line_no += 1;
        if buf.len() >= 1 << 20 {
            return Err(Error::syntax(FORMAT, line_no, "a line under 1 MiB", &buf));
        }
        let l = buf.trim_ascii();
        if l.is_empty() {
            continue;
        }
        let mut f: Vec<&[u8]> = l.split(|&b| b == b',').map(<[u8]>::trim_ascii).collect();
        if f.last().is_some_and(|t| t.is_empty()) {
            f.pop();
        }
        if f.len() != 1 + 4 * JOINTS {
            return Err(Error::syntax(
                FORMAT,
                line_no,
                format!(
                    "{} comma-separated fields (timestamp + 25 × x,y,z,state)",
                    1 + 4 * JOINTS
                ),
                format!("{} fields", f.len()),
            ));
        }
        let t = std::str::from_utf8(f[0])
            .ok()
            .and_then(|s| s.parse::<i64>().ok());
        let Some(t) = t else {
            return Err(Error::syntax(
                FORMAT,
                line_no,
                "an integer timestamp in ticks",
                f[0],
            ));
        };
        if ticks.last().is_some_and(|&p| t <= p) {
            return Err(Error::syntax(
                FORMAT,
                line_no,
                "a timestamp after the previous row's",
                f[0],
            ));
        }
        ticks.push(t);
        for j in 0..JOINTS {
            let mut p = [0.0; 3];
            for (a, slot) in p.iter_mut().enumerate() {
                let tok = f[1 + 4 * j + a];
                let Some(v) = num::parse_f64(tok) else {
                    return Err(Error::syntax(FORMAT, line_no, "a finite coordinate", tok));
                };
                *slot = v;
            }
            let state = f[4 + 4 * j];
            let c = match state {
                b"2" => 1.0,
                b"1" => 0.5,
                b"0" => 0.0,
                _ => {
                    return Err(Error::syntax(
                        FORMAT,
                        line_no,
                        "a tracking state 0, 1 or 2",
                        state,
                    ));
                }
            };
            positions.push(Vector3::from(p));
            confidence.push(c);
        }
    }
    let mut steps: Vec<i64> = ticks.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_unstable();
    let fps = match steps.get(steps.len() / 2) {
        Some(&s) => 1e7 / s as f64,
        None => 30.0,
    };
    let mut warnings = Vec::new();
    if steps.is_empty() {
        warnings.push("fewer than two frames; assumed 30 fps".to_owned());
    }
    let joints = joint_names()
        .iter()
        .map(|n| Joint {
            name: (*n).into(),
            parent: None,
            offset: Vector3::zeros(),
            channels: vec![],
            end_site: false,
        })
        .collect();
    debug_assert!(
        JointNaming::KinectV2
            .keypoint_layout()
            .is_some_and(|l| l.len() == JOINTS)
    );
    let skeleton = Skeleton::new(joints)?;
    let source = SourceFrame {
        axes: Axes::YUp,
        metres_per_unit: 1.0,
    };
    let data = MotionData::Positions {
        positions,
        confidence: Some(confidence),
    };
    Ok(Imported {
        motion: Motion::new(skeleton, fps, source, data)?,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_labanotationsuite_recordings_in_place() {
        let dir = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../../shared/data/labanotationsuite"
        );
        for (name, rows) in [
            ("Ges01_wavehand", 154),
            ("Ges02_balancinghands", 161),
            ("Ges03_drawlines", 213),
        ] {
            let file = std::fs::File::open(format!("{dir}/{name}.csv")).unwrap();
            let m = read(file).unwrap().motion;
            assert_eq!(m.frame_count(), rows, "{name}");
            assert!((m.fps - 30.0).abs() < 1.5, "{name}: {} fps", m.fps);
            // Shoulders about 35 cm apart, head above the spine base.
            let w = m.world_positions(0).unwrap();
            let width = (w[4] - w[8]).norm();
            assert!(
                (0.2..0.5).contains(&width),
                "{name}: shoulder width {width}"
            );
            assert!(w[3].z > w[0].z + 0.4, "{name}: head not above spine base");
        }
    }

    #[test]
    fn wrong_field_count_is_an_error() {
        let e = read("123,1,2,3,2,\n".as_bytes()).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("101"), "{e}");
    }
}
