//! The Orchesis motion JSON, version 1: a documented, versioned export of a [`Motion`] that carries the
//! world position of every joint in every frame (Z up, metres) next to the source channels, so that
//! consumers need no forward kinematics and Orchesis can read it back losslessly.
//!
//! ```text
//! {
//!   "format": "orchesis.motion", "version": 1,
//!   "fps": 120.0, "frame_count": 2,
//!   "source": { "axes": "y-up" | "z-up", "unit": "cm", "metres_per_unit": 0.01 },
//!   "data": "channels" | "positions",
//!   "skeleton": { "joints": [ { "name": "Hips", "parent": null, "offset": [0, 90, 0],
//!                               "channels": ["Xposition", …], "end_site": false,
//!                               "canonical": "pelvis" | null } ] },
//!   "frames": [ { "t": 0.0,
//!                 "channels": [ … ],                 // channel data only; source units and degrees
//!                 "positions": [[x, y, z] | null, …], // world metres, joint order; null = missing
//!                 "confidence": [ … ] } ]            // per joint, 0–1, when known
//! }
//! ```
//! `confidence` is written for position data that has confidences, and for motions whose writer
//! gives one per frame and joint ([`write_with_confidence`]: estimated motions). The reader keeps
//! position data's confidences; channel data has no place for them in a [`Motion`], so they are
//! for other readers of the file.
//! `offset` is in source units. For position data the reader converts `positions` back to source
//! coordinates with `source`.

use std::io::{Read, Write};

use motion::{Axes, Channel, Joint, JointNaming, Motion, MotionData, Skeleton, SourceFrame};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::{Error, Imported, Result};

/// The `format` tag of the document.
pub const FORMAT_TAG: &str = "orchesis.motion";
/// The schema version written.
pub const VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct SourceJson {
    axes: Axes,
    unit: String,
    metres_per_unit: f64,
}

#[derive(Serialize, Deserialize)]
struct JointJson {
    name: String,
    parent: Option<usize>,
    offset: [f64; 3],
    #[serde(default)]
    channels: Vec<Channel>,
    #[serde(default)]
    end_site: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    canonical: Option<motion::CanonicalJoint>,
}

#[derive(Serialize, Deserialize)]
struct SkeletonJson {
    joints: Vec<JointJson>,
}

#[derive(Serialize, Deserialize)]
struct FrameJson {
    t: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    channels: Option<Vec<f64>>,
    positions: Vec<Option<[f64; 3]>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    confidence: Option<Vec<f32>>,
}

#[derive(Serialize, Deserialize)]
struct Header {
    format: String,
    version: u32,
    fps: f64,
    frame_count: usize,
    source: SourceJson,
    data: String,
    skeleton: SkeletonJson,
}

#[derive(Deserialize)]
struct Document {
    #[serde(flatten)]
    header: Header,
    frames: Vec<FrameJson>,
}

/// Writes `m` as motion JSON, frame by frame (the whole document is never held in memory).
pub fn write<W: Write>(w: W, m: &Motion) -> Result<()> {
    write_with_confidence(w, m, None)
}

/// [`write`], with `confidence` (frames × joints, frame after frame, each in 0–1) as every frame's
/// `confidence` in place of what the motion carries: how sure an estimator is of each joint.
pub fn write_with_confidence<W: Write>(
    mut w: W,
    m: &Motion,
    confidence: Option<&[f32]>,
) -> Result<()> {
    let n = m.skeleton.len();
    if let Some(c) = confidence
        && c.len() != m.frame_count() * n
    {
        return Err(Error::Unsupported {
            format: "motion JSON",
            reason: format!(
                "{} confidences for {} frames of {n} joints",
                c.len(),
                m.frame_count()
            ),
        });
    }
    let names: Vec<&str> = m
        .skeleton
        .joints()
        .iter()
        .map(|j| j.name.as_str())
        .collect();
    let naming = JointNaming::guess(names.iter().copied());
    let joints = m
        .skeleton
        .joints()
        .iter()
        .map(|j| JointJson {
            name: j.name.clone(),
            parent: j.parent,
            offset: j.offset.into(),
            channels: j.channels.clone(),
            end_site: j.end_site,
            canonical: naming.and_then(|n| n.canonical(&j.name)),
        })
        .collect();
    let is_channels = matches!(m.data, MotionData::Channels { .. });
    let header = Header {
        format: FORMAT_TAG.into(),
        version: VERSION,
        fps: m.fps,
        frame_count: m.frame_count(),
        source: SourceJson {
            axes: m.source.axes,
            unit: m.source.unit_name().into(),
            metres_per_unit: m.source.metres_per_unit,
        },
        data: if is_channels { "channels" } else { "positions" }.into(),
        skeleton: SkeletonJson { joints },
    };
    let head = serde_json::to_vec(&header)?;
    // Re-open the header object so frames can be streamed into it.
    w.write_all(&head[..head.len() - 1])?;
    w.write_all(b",\"frames\":[")?;
    for f in 0..m.frame_count() {
        if f > 0 {
            w.write_all(b",\n")?;
        }
        let positions = m
            .world_positions(f)?
            .iter()
            .map(|p| {
                if p.iter().all(|c| c.is_finite()) {
                    Some([p.x, p.y, p.z])
                } else {
                    None
                }
            })
            .collect();
        let confidence = match (confidence, &m.data) {
            (Some(c), _) => Some(c[f * n..(f + 1) * n].to_vec()),
            (
                None,
                MotionData::Positions {
                    confidence: Some(c),
                    ..
                },
            ) => Some(c[f * n..(f + 1) * n].to_vec()),
            _ => None,
        };
        let frame = FrameJson {
            t: f as f64 / m.fps,
            channels: m.channels(f).map(<[f64]>::to_vec),
            positions,
            confidence,
        };
        serde_json::to_writer(&mut w, &frame)?;
    }
    w.write_all(b"]}\n")?;
    w.flush()?;
    Ok(())
}

fn invalid(msg: impl Into<String>) -> Error {
    Error::Syntax {
        format: "motion JSON",
        line: 0,
        expected: msg.into(),
        found: "something else".into(),
    }
}

/// Reads motion JSON written by [`write`] (version 1).
pub fn read<R: Read>(r: R) -> Result<Imported> {
    let doc: Document = serde_json::from_reader(std::io::BufReader::new(r))?;
    let h = doc.header;
    if h.format != FORMAT_TAG {
        return Err(invalid(format!("\"format\": \"{FORMAT_TAG}\"")));
    }
    if h.version != VERSION {
        return Err(invalid(format!(
            "\"version\": {VERSION} (this reader knows no other)"
        )));
    }
    let joints = h
        .skeleton
        .joints
        .into_iter()
        .map(|j| Joint {
            name: j.name,
            parent: j.parent,
            offset: Vector3::from(j.offset),
            channels: j.channels,
            end_site: j.end_site,
        })
        .collect();
    let skeleton = Skeleton::new(joints)?;
    let source = SourceFrame {
        axes: h.source.axes,
        metres_per_unit: h.source.metres_per_unit,
    };
    if !(source.metres_per_unit.is_finite() && source.metres_per_unit > 0.0) {
        return Err(invalid("a positive metres_per_unit"));
    }
    let mut warnings = Vec::new();
    if doc.frames.len() != h.frame_count {
        warnings.push(format!(
            "frame_count {} disagrees with {} frames present; using the frames",
            h.frame_count,
            doc.frames.len()
        ));
    }
    let n = skeleton.len();
    let data = match h.data.as_str() {
        "channels" => {
            let nch = skeleton.channel_count();
            let mut values = Vec::with_capacity(doc.frames.len().saturating_mul(nch));
            for (i, f) in doc.frames.into_iter().enumerate() {
                match f.channels {
                    Some(c) if c.len() == nch => values.extend(c),
                    _ => return Err(invalid(format!("frame {i} with {nch} channel values"))),
                }
            }
            MotionData::Channels { values }
        }
        "positions" => {
            let mut positions = Vec::with_capacity(doc.frames.len().saturating_mul(n));
            let mut conf: Option<Vec<f32>> = None;
            for (i, f) in doc.frames.into_iter().enumerate() {
                if f.positions.len() != n {
                    return Err(invalid(format!("frame {i} with {n} positions")));
                }
                positions.extend(f.positions.iter().map(|p| match p {
                    Some(p) => source.from_world(&Vector3::from(*p)),
                    None => Vector3::repeat(f64::NAN),
                }));
                match (f.confidence, &mut conf, i) {
                    (Some(c), None, 0) if c.len() == n => conf = Some(c),
                    (Some(c), Some(all), _) if c.len() == n => all.extend(c),
                    (None, None, _) => {}
                    _ => {
                        return Err(invalid(format!(
                            "frame {i} with {n} confidences like frame 0"
                        )));
                    }
                }
            }
            MotionData::Positions {
                positions,
                confidence: conf,
            }
        }
        _ => return Err(invalid("\"data\": \"channels\" or \"positions\"")),
    };
    Ok(Imported {
        motion: Motion::new(skeleton, h.fps, source, data)?,
        warnings,
    })
}
