//! MCAP export with Foxglove's JSON schemas: one `foxglove.FrameTransforms` message per frame holding
//! every joint (parent frame → joint frame, metres, the Orchesis world as frame `world`), one
//! `foxglove.SceneUpdate` per frame drawing the skeleton as spheres and a line list in `world`, and a
//! `take` metadata record. Chunks are zstd-compressed with message indexes and a summary, so viewers can
//! seek; messages are written frame by frame (the mcap writer holds one chunk at a time).

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions};
use motion::{Motion, MotionData};

use crate::Result;
use crate::foxglove::{
    Color, FrameTransform, FrameTransforms, KeyValue, Line, Pose, Quat, SceneEntity, SceneUpdate,
    Sphere, Time, Xyz,
};

/// Topic of the per-frame transforms.
pub const TOPIC_TRANSFORMS: &str = "/skeleton/transforms";
/// Topic of the per-frame skeleton drawing.
pub const TOPIC_SCENE: &str = "/skeleton/scene";
/// The fixed frame.
pub const WORLD_FRAME: &str = "world";

/// Export options.
#[derive(Debug, Clone)]
pub struct McapOptions {
    /// Log time of frame 0, nanoseconds.
    pub start_time_nanos: u64,
    /// Uncompressed chunk size, bytes.
    pub chunk_size: u64,
    /// zstd level (1 is fastest).
    pub zstd_level: u32,
    /// Extra `take` metadata (name, performer, …).
    pub metadata: BTreeMap<String, String>,
    /// Sphere diameter for joints, metres.
    pub joint_diameter_m: f64,
}

impl Default for McapOptions {
    fn default() -> Self {
        McapOptions {
            start_time_nanos: 0,
            chunk_size: 4 << 20,
            zstd_level: 1,
            metadata: BTreeMap::new(),
            joint_diameter_m: 0.04,
        }
    }
}

/// What was written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct McapStats {
    /// Messages written.
    pub messages: u64,
    /// Uncompressed JSON payload bytes.
    pub payload_bytes: u64,
}

/// Log time of frame `f`, nanoseconds.
pub fn frame_time_nanos(start: u64, f: usize, fps: f64) -> u64 {
    start + (f as f64 * 1e9 / fps).round() as u64
}

/// Writes `m` as MCAP.
pub fn write<W: Write + Seek>(w: W, m: &Motion, opts: &McapOptions) -> Result<McapStats> {
    let mut out = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .compression_level(opts.zstd_level)
        .chunk_size(Some(opts.chunk_size))
        .profile("")
        .library(concat!("orchesis-formats/", env!("CARGO_PKG_VERSION")))
        .create(w)?;
    let ft_schema = serde_json::to_vec(&crate::foxglove::frame_transforms_schema())?;
    let su_schema = serde_json::to_vec(&crate::foxglove::scene_update_schema())?;
    let ft_schema = out.add_schema("foxglove.FrameTransforms", "jsonschema", &ft_schema)?;
    let su_schema = out.add_schema("foxglove.SceneUpdate", "jsonschema", &su_schema)?;
    let ft_channel = out.add_channel(ft_schema, TOPIC_TRANSFORMS, "json", &BTreeMap::new())?;
    let su_channel = out.add_channel(su_schema, TOPIC_SCENE, "json", &BTreeMap::new())?;

    let joints = m.skeleton.joints();
    let mut meta = opts.metadata.clone();
    meta.insert("fps".into(), m.fps.to_string());
    meta.insert("frames".into(), m.frame_count().to_string());
    meta.insert("joints".into(), joints.len().to_string());
    meta.insert("source_unit".into(), m.source.unit_name().into());
    meta.insert("source_axes".into(), format!("{:?}", m.source.axes));
    meta.insert("world".into(), "right-handed, Z up, metres".into());
    out.write_metadata(&mcap::records::Metadata {
        name: "take".into(),
        metadata: meta,
    })?;

    // Position data has no hierarchy; draw bones only where parents exist.
    let bones: Vec<(usize, usize)> = joints
        .iter()
        .enumerate()
        .filter_map(|(i, j)| j.parent.map(|p| (p, i)))
        .collect();
    let is_positions = matches!(m.data, MotionData::Positions { .. });
    let identity = Quat {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };
    let origin = Pose {
        position: Xyz {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        },
        orientation: identity,
    };
    let parents: Vec<&str> = joints
        .iter()
        .map(|j| j.parent.map_or(WORLD_FRAME, |p| joints[p].name.as_str()))
        .collect();
    let mut buf = Vec::with_capacity(64 * 1024);
    let mut stats = McapStats {
        messages: 0,
        payload_bytes: 0,
    };
    let mut sequence = 0u32;
    for f in 0..m.frame_count() {
        let t_ns = frame_time_nanos(opts.start_time_nanos, f, m.fps);
        let timestamp = Time::from_nanos(t_ns);
        let locals = m.world_local_transforms(f)?;
        let world = m.world_positions(f)?;
        let finite = |i: usize| world[i].iter().all(|c| c.is_finite());
        let transforms = locals
            .iter()
            .enumerate()
            // A missing marker has no frame in this instant (and for position data, neither do the
            // relative transforms of its children, which are absolute in `world` anyway).
            .filter(|&(i, _)| finite(i))
            .map(|(i, iso)| {
                let t = iso.translation.vector;
                let q = iso.rotation.quaternion();
                let (parent, t) = if is_positions {
                    (WORLD_FRAME, world[i])
                } else {
                    (parents[i], t)
                };
                FrameTransform {
                    timestamp,
                    parent_frame_id: parent,
                    child_frame_id: joints[i].name.as_str(),
                    translation: Xyz {
                        x: t.x,
                        y: t.y,
                        z: t.z,
                    },
                    rotation: Quat {
                        x: q.i,
                        y: q.j,
                        z: q.k,
                        w: q.w,
                    },
                }
            })
            .collect();
        buf.clear();
        serde_json::to_writer(&mut buf, &FrameTransforms { transforms })?;
        let header = MessageHeader {
            channel_id: ft_channel,
            sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        out.write_to_known_channel(&header, &buf)?;
        stats.payload_bytes += buf.len() as u64;

        let d = opts.joint_diameter_m;
        let spheres = (0..joints.len())
            .filter(|&i| finite(i))
            .map(|i| Sphere {
                pose: Pose {
                    position: Xyz {
                        x: world[i].x,
                        y: world[i].y,
                        z: world[i].z,
                    },
                    orientation: identity,
                },
                size: Xyz { x: d, y: d, z: d },
                color: Color {
                    r: 0.95,
                    g: 0.55,
                    b: 0.2,
                    a: 1.0,
                },
            })
            .collect();
        let points = bones
            .iter()
            .filter(|&&(p, c)| finite(p) && finite(c))
            .flat_map(|&(p, c)| [world[p], world[c]])
            .map(|v| Xyz {
                x: v.x,
                y: v.y,
                z: v.z,
            })
            .collect();
        let entity = SceneEntity {
            timestamp,
            frame_id: WORLD_FRAME,
            id: "skeleton",
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: vec![KeyValue {
                key: "frame".into(),
                value: f.to_string(),
            }],
            spheres,
            lines: vec![Line {
                kind: 2,
                pose: origin,
                thickness: d / 3.0,
                scale_invariant: false,
                points,
                color: Color {
                    r: 0.9,
                    g: 0.9,
                    b: 0.95,
                    a: 1.0,
                },
            }],
        };
        buf.clear();
        serde_json::to_writer(
            &mut buf,
            &SceneUpdate {
                deletions: vec![],
                entities: vec![entity],
            },
        )?;
        let header = MessageHeader {
            channel_id: su_channel,
            sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        out.write_to_known_channel(&header, &buf)?;
        stats.payload_bytes += buf.len() as u64;
        stats.messages += 2;
        sequence = sequence.wrapping_add(1);
    }
    out.finish()?;
    Ok(stats)
}

/// The topic → schema name pairs this exporter writes (for tests and the CI validator).
pub const TOPICS: [(&str, &str); 2] = [
    (TOPIC_TRANSFORMS, "foxglove.FrameTransforms"),
    (TOPIC_SCENE, "foxglove.SceneUpdate"),
];
