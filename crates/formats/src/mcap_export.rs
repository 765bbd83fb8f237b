//! MCAP export with Foxglove's JSON schemas: one `foxglove.FrameTransforms` message per frame holding
//! every joint (parent frame → joint frame, metres, the Orchesis world as frame `world`), one
//! `foxglove.SceneUpdate` per frame drawing the skeleton as spheres and a line list in `world`, and a
//! `take` metadata record; where they exist, camera calibrations, `foxglove.CompressedImage` frames per
//! camera (interleaved in time order) and the Laban score on a JSON channel. Chunks are zstd-compressed
//! with message indexes and a summary, so viewers can seek; messages are written frame by frame (the
//! mcap writer holds one chunk at a time), and images are pulled from an iterator as their time comes.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions};
use motion::{Motion, MotionData};

use nalgebra::Vector3;

use crate::Result;
use crate::calibration::Camera;

/// Topic of the per-frame transforms.
pub const TOPIC_TRANSFORMS: &str = "/skeleton/transforms";
/// Topic of the per-frame skeleton drawing.
pub const TOPIC_SCENE: &str = "/skeleton/scene";
/// Topic of the static camera poses.
pub const TOPIC_CAMERAS: &str = "/cameras/transforms";
/// The fixed frame.
pub const WORLD_FRAME: &str = "world";
/// Topic of the Laban score, written once when there is one.
pub const TOPIC_SCORE: &str = "/laban/score";

/// One compressed camera image to interleave with the motion.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImageFrame {
    /// Camera name: the image goes to `/cameras/<name>/image` in frame `camera/<name>`.
    pub camera: String,
    /// Log time, nanoseconds (same clock as [`McapOptions::start_time_nanos`]).
    pub t_ns: u64,
    /// `jpeg`, `png`, `webp` or `avif`.
    pub format: String,
    /// The encoded image.
    pub data: Vec<u8>,
}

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
    /// zstd worker threads; 0 compresses on the calling thread (the default: the caller owns
    /// parallelism).
    pub compression_threads: u32,
    /// Calibrated cameras, written once at the start: `foxglove.CameraCalibration` on
    /// `/cameras/<name>/calibration` and a `world` → `camera/<name>` transform on [`TOPIC_CAMERAS`].
    /// Their extrinsics must be in the Orchesis world (Z up, metres).
    pub cameras: Vec<Camera>,
    /// The take's Laban score (the Orchesis score JSON), written once on [`TOPIC_SCORE`].
    pub score: Option<serde_json::Value>,
}

impl Default for McapOptions {
    fn default() -> Self {
        McapOptions {
            start_time_nanos: 0,
            chunk_size: 4 << 20,
            zstd_level: 1,
            metadata: BTreeMap::new(),
            joint_diameter_m: 0.04,
            compression_threads: 0,
            cameras: Vec::new(),
            score: None,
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

/// Appends a finite number in its shortest round-trip form.
fn push_num(buf: &mut Vec<u8>, num: &mut zmij::Buffer, v: f64) {
    buf.extend_from_slice(num.format_finite(v).as_bytes());
}

/// Appends `{"x":…,"y":…,"z":…}`.
fn push_xyz(buf: &mut Vec<u8>, num: &mut zmij::Buffer, p: &Vector3<f64>) {
    buf.extend_from_slice(br#"{"x":"#);
    push_num(buf, num, p.x);
    buf.extend_from_slice(br#","y":"#);
    push_num(buf, num, p.y);
    buf.extend_from_slice(br#","z":"#);
    push_num(buf, num, p.z);
    buf.push(b'}');
}

/// Foxglove's name for a distortion model with `n` coefficients.
fn distortion_model(c: &Camera) -> &'static str {
    if c.fisheye {
        "kannala_brandt"
    } else if c.distortion.len() > 5 {
        "rational_polynomial"
    } else {
        "plumb_bob"
    }
}

/// Writes each camera's calibration and its pose in `world`, once, at `t_ns`; returns the number of
/// messages written.
fn write_cameras<W: Write + Seek>(
    out: &mut mcap::Writer<W>,
    cams: &[Camera],
    t_ns: u64,
) -> Result<u64> {
    if cams.is_empty() {
        return Ok(0);
    }
    let cal_schema = serde_json::to_vec(&crate::foxglove::camera_calibration_schema())?;
    let cal_schema = out.add_schema("foxglove.CameraCalibration", "jsonschema", &cal_schema)?;
    let ft_schema = serde_json::to_vec(&crate::foxglove::frame_transforms_schema())?;
    let ft_schema = out.add_schema("foxglove.FrameTransforms", "jsonschema", &ft_schema)?;
    let poses = out.add_channel(ft_schema, TOPIC_CAMERAS, "json", &BTreeMap::new())?;
    let stamp = serde_json::json!({ "sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000 });
    let mut transforms = Vec::new();
    for c in cams {
        let frame_id = format!("camera/{}", c.name);
        let topic = format!("/cameras/{}/calibration", c.name);
        let channel = out.add_channel(cal_schema, &topic, "json", &BTreeMap::new())?;
        let k: Vec<f64> = (0..3)
            .flat_map(|r| (0..3).map(move |col| (r, col)))
            .map(|(r, col)| c.k[(r, col)])
            .collect();
        // P = K [I | 0] for a monocular camera.
        let p = [
            k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
        ];
        let mut d = c.distortion.clone();
        if !c.fisheye && d.len() < 5 {
            d.resize(5, 0.0);
        }
        let msg = serde_json::json!({
            "timestamp": stamp,
            "frame_id": frame_id,
            "width": c.size[0],
            "height": c.size[1],
            "distortion_model": distortion_model(c),
            "D": d,
            "K": k,
            "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "P": p,
        });
        let header = MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: t_ns,
            publish_time: t_ns,
        };
        out.write_to_known_channel(&header, &serde_json::to_vec(&msg)?)?;
        // The camera's pose in the world is the inverse of its world→camera extrinsics.
        let q = nalgebra::UnitQuaternion::from_rotation_matrix(&c.camera_from_world.inverse());
        let centre = c.centre_world();
        transforms.push(serde_json::json!({
            "timestamp": stamp,
            "parent_frame_id": WORLD_FRAME,
            "child_frame_id": frame_id,
            "translation": { "x": centre.x, "y": centre.y, "z": centre.z },
            "rotation": { "x": q.i, "y": q.j, "z": q.k, "w": q.w },
        }));
    }
    let msg = serde_json::to_vec(&serde_json::json!({ "transforms": transforms }))?;
    let header = MessageHeader {
        channel_id: poses,
        sequence: 0,
        log_time: t_ns,
        publish_time: t_ns,
    };
    out.write_to_known_channel(&header, &msg)?;
    Ok(cams.len() as u64 + 1)
}

/// Writes `m` as MCAP. Messages are formatted by hand (constant fragments once per file) because JSON
/// formatting dominates the export; the read-back tests and the CI validator check them against the
/// schemas.
pub fn write<W: Write + Seek>(w: W, m: &Motion, opts: &McapOptions) -> Result<McapStats> {
    write_with_images(w, m, opts, std::iter::empty())
}

/// Writes the camera images not later than `until_ns` (all with `None`), creating each camera's
/// image channel on first use. Images must come in non-decreasing time order.
struct ImageWriter<I: Iterator<Item = Result<ImageFrame>>> {
    images: std::iter::Peekable<I>,
    schema: Option<u16>,
    channels: BTreeMap<String, (u16, u32)>,
    last_ns: u64,
    text: String,
}

impl<I: Iterator<Item = Result<ImageFrame>>> ImageWriter<I> {
    fn drain<W: Write + Seek>(
        &mut self,
        out: &mut mcap::Writer<W>,
        until_ns: Option<u64>,
        stats: &mut McapStats,
    ) -> Result<()> {
        use base64::Engine as _;
        loop {
            let due = match self.images.peek() {
                None => return Ok(()),
                Some(Err(_)) => true,
                Some(Ok(img)) => until_ns.is_none_or(|t| img.t_ns <= t),
            };
            if !due {
                return Ok(());
            }
            let img = self.images.next().expect("peeked")?;
            if img.t_ns < self.last_ns {
                return Err(crate::Error::Unsupported {
                    format: "MCAP",
                    reason: format!(
                        "camera images must come in time order; {} ns follows {} ns",
                        img.t_ns, self.last_ns
                    ),
                });
            }
            self.last_ns = img.t_ns;
            let schema = match self.schema {
                Some(s) => s,
                None => {
                    let bytes = serde_json::to_vec(&crate::foxglove::compressed_image_schema())?;
                    let s = out.add_schema("foxglove.CompressedImage", "jsonschema", &bytes)?;
                    self.schema = Some(s);
                    s
                }
            };
            let (channel, sequence) = match self.channels.get_mut(&img.camera) {
                Some(entry) => {
                    entry.1 = entry.1.wrapping_add(1);
                    *entry
                }
                None => {
                    let topic = format!("/cameras/{}/image", img.camera);
                    let id = out.add_channel(schema, &topic, "json", &BTreeMap::new())?;
                    self.channels.insert(img.camera.clone(), (id, 0));
                    (id, 0)
                }
            };
            self.text.clear();
            base64::engine::general_purpose::STANDARD.encode_string(&img.data, &mut self.text);
            let msg = serde_json::json!({
                "timestamp": { "sec": img.t_ns / 1_000_000_000, "nsec": img.t_ns % 1_000_000_000 },
                "frame_id": format!("camera/{}", img.camera),
                "data": self.text,
                "format": img.format,
            });
            let bytes = serde_json::to_vec(&msg)?;
            let header = MessageHeader {
                channel_id: channel,
                sequence,
                log_time: img.t_ns,
                publish_time: img.t_ns,
            };
            out.write_to_known_channel(&header, &bytes)?;
            stats.messages += 1;
            stats.payload_bytes += bytes.len() as u64;
        }
    }
}

/// Writes `m` as MCAP with camera images interleaved by time; `images` must yield them in
/// non-decreasing time order (an image read error stops the export with that error).
pub fn write_with_images<W, I>(w: W, m: &Motion, opts: &McapOptions, images: I) -> Result<McapStats>
where
    W: Write + Seek,
    I: IntoIterator<Item = Result<ImageFrame>>,
{
    let mut out = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .compression_level(opts.zstd_level)
        .compression_threads(opts.compression_threads)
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

    // Position data has no hierarchy of rotations: every marker hangs off `world` directly.
    let is_positions = matches!(m.data, MotionData::Positions { .. });
    let bones: Vec<(usize, usize)> = joints
        .iter()
        .enumerate()
        .filter_map(|(i, j)| j.parent.map(|p| (p, i)))
        .collect();
    // JSON fragments that do not change between frames are escaped and formatted once.
    let quoted = |s: &str| serde_json::to_string(s);
    let names: Vec<String> = joints
        .iter()
        .map(|j| quoted(&j.name))
        .collect::<Result<_, _>>()?;
    let world_q = quoted(WORLD_FRAME)?;
    let parents: Vec<&str> = joints
        .iter()
        .map(|j| match (is_positions, j.parent) {
            (false, Some(p)) => names[p].as_str(),
            _ => world_q.as_str(),
        })
        .collect();
    let d = opts.joint_diameter_m;
    let mut num = zmij::Buffer::new();
    let sphere_tail = format!(
        r#","orientation":{{"x":0.0,"y":0.0,"z":0.0,"w":1.0}}}},"size":{{"x":{d},"y":{d},"z":{d}}},"color":{{"r":0.95,"g":0.55,"b":0.2,"a":1.0}}}}"#,
        d = num.format(d)
    );
    let line_head = format!(
        r#"],"lines":[{{"type":2,"pose":{{"position":{{"x":0.0,"y":0.0,"z":0.0}},"orientation":{{"x":0.0,"y":0.0,"z":0.0,"w":1.0}}}},"thickness":{},"scale_invariant":false,"points":["#,
        num.format(d / 3.0)
    );
    let line_tail = r#"],"color":{"r":0.9,"g":0.9,"b":0.95,"a":1.0}}]}]}"#;

    let mut buf: Vec<u8> = Vec::with_capacity(64 * 1024);
    let mut stats = McapStats {
        messages: 0,
        payload_bytes: 0,
    };
    stats.messages += write_cameras(&mut out, &opts.cameras, opts.start_time_nanos)?;
    if let Some(score) = &opts.score {
        let schema = serde_json::json!({
            "title": "orchesis.LabanScore",
            "description": "The Orchesis Labanotation score of the take (see docs)",
            "type": "object"
        });
        let schema = out.add_schema(
            "orchesis.LabanScore",
            "jsonschema",
            &serde_json::to_vec(&schema)?,
        )?;
        let channel = out.add_channel(schema, TOPIC_SCORE, "json", &BTreeMap::new())?;
        let bytes = serde_json::to_vec(score)?;
        let header = MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: opts.start_time_nanos,
            publish_time: opts.start_time_nanos,
        };
        out.write_to_known_channel(&header, &bytes)?;
        stats.messages += 1;
        stats.payload_bytes += bytes.len() as u64;
    }
    let mut images = ImageWriter {
        images: images.into_iter().peekable(),
        schema: None,
        channels: BTreeMap::new(),
        last_ns: 0,
        text: String::new(),
    };
    let mut sequence = 0u32;
    for f in 0..m.frame_count() {
        let t_ns = frame_time_nanos(opts.start_time_nanos, f, m.fps);
        let ts = format!(
            r#"{{"sec":{},"nsec":{}}}"#,
            t_ns / 1_000_000_000,
            t_ns % 1_000_000_000
        );
        images.drain(&mut out, Some(t_ns), &mut stats)?;
        let locals = m.world_local_transforms(f)?;
        // For channel data the world positions are the composed local transforms (one FK pass
        // instead of two); position data carries them directly.
        let world: Vec<Vector3<f64>> = if is_positions {
            m.world_positions(f)?
        } else {
            let mut globals: Vec<nalgebra::Isometry3<f64>> = Vec::with_capacity(locals.len());
            for (i, l) in locals.iter().enumerate() {
                let g = match joints[i].parent {
                    Some(p) => globals[p] * l,
                    None => *l,
                };
                globals.push(g);
            }
            globals.iter().map(|g| g.translation.vector).collect()
        };
        let finite = |i: usize| world[i].iter().all(|c| c.is_finite());

        // foxglove.FrameTransforms: every joint whose pose is known in this frame.
        buf.clear();
        buf.extend_from_slice(br#"{"transforms":["#);
        let mut first = true;
        for (i, iso) in locals.iter().enumerate() {
            let t = if is_positions {
                world[i]
            } else {
                iso.translation.vector
            };
            let q = iso.rotation.quaternion();
            let values = [t.x, t.y, t.z, q.i, q.j, q.k, q.w];
            if !finite(i) || !values.iter().all(|v| v.is_finite()) {
                continue;
            }
            if !first {
                buf.push(b',');
            }
            first = false;
            buf.extend_from_slice(br#"{"timestamp":"#);
            buf.extend_from_slice(ts.as_bytes());
            buf.extend_from_slice(br#","parent_frame_id":"#);
            buf.extend_from_slice(parents[i].as_bytes());
            buf.extend_from_slice(br#","child_frame_id":"#);
            buf.extend_from_slice(names[i].as_bytes());
            buf.extend_from_slice(br#","translation":{"x":"#);
            push_num(&mut buf, &mut num, values[0]);
            buf.extend_from_slice(br#","y":"#);
            push_num(&mut buf, &mut num, values[1]);
            buf.extend_from_slice(br#","z":"#);
            push_num(&mut buf, &mut num, values[2]);
            buf.extend_from_slice(br#"},"rotation":{"x":"#);
            push_num(&mut buf, &mut num, values[3]);
            buf.extend_from_slice(br#","y":"#);
            push_num(&mut buf, &mut num, values[4]);
            buf.extend_from_slice(br#","z":"#);
            push_num(&mut buf, &mut num, values[5]);
            buf.extend_from_slice(br#","w":"#);
            push_num(&mut buf, &mut num, values[6]);
            buf.extend_from_slice(b"}}");
        }
        buf.extend_from_slice(b"]}");
        let header = MessageHeader {
            channel_id: ft_channel,
            sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        out.write_to_known_channel(&header, &buf)?;
        stats.payload_bytes += buf.len() as u64;

        // foxglove.SceneUpdate: one entity with a sphere per joint and a line list of bones, in `world`.
        buf.clear();
        buf.extend_from_slice(br#"{"deletions":[],"entities":[{"timestamp":"#);
        buf.extend_from_slice(ts.as_bytes());
        buf.extend_from_slice(br#","frame_id":"#);
        buf.extend_from_slice(world_q.as_bytes());
        buf.extend_from_slice(br#","id":"skeleton","lifetime":{"sec":0,"nsec":0},"frame_locked":false,"metadata":[{"key":"frame","value":""#);
        buf.extend_from_slice(f.to_string().as_bytes());
        buf.extend_from_slice(br#""}],"spheres":["#);
        let mut first = true;
        for (i, p) in world.iter().enumerate() {
            if !finite(i) {
                continue;
            }
            if !first {
                buf.push(b',');
            }
            first = false;
            buf.extend_from_slice(br#"{"pose":{"position":"#);
            push_xyz(&mut buf, &mut num, p);
            buf.extend_from_slice(sphere_tail.as_bytes());
        }
        buf.extend_from_slice(line_head.as_bytes());
        let mut first = true;
        for &(p, c) in &bones {
            if !(finite(p) && finite(c)) {
                continue;
            }
            for k in [p, c] {
                if !first {
                    buf.push(b',');
                }
                first = false;
                push_xyz(&mut buf, &mut num, &world[k]);
            }
        }
        buf.extend_from_slice(line_tail.as_bytes());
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
    images.drain(&mut out, None, &mut stats)?;
    out.finish()?;
    Ok(stats)
}

/// The topic → schema name pairs this exporter writes (for tests and the CI validator).
pub const TOPICS: [(&str, &str); 2] = [
    (TOPIC_TRANSFORMS, "foxglove.FrameTransforms"),
    (TOPIC_SCENE, "foxglove.SceneUpdate"),
];
