//! Reads our MCAP export back with the `mcap` crate: schemas, channels, message counts, time order,
//! message contents against the motion's own FK, and the summary/metadata that viewers seek with.

use std::io::Cursor;

use formats::mcap_export::{self, McapOptions, TOPIC_SCENE, TOPIC_TRANSFORMS};
use serde_json::Value;

#[test]
fn export_reads_back_with_schemas_channels_counts_and_order() {
    let frames = 300;
    let m = formats::synth::humanoid_take(frames, 120.0);
    let mut file = Cursor::new(Vec::new());
    let stats = mcap_export::write(
        &mut file,
        &m,
        &McapOptions {
            chunk_size: 64 * 1024,
            ..Default::default()
        },
    )
    .unwrap();
    let bytes = file.into_inner();
    assert_eq!(stats.messages, 2 * frames as u64);

    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    let st = summary.stats.as_ref().expect("statistics");
    assert_eq!(st.message_count, 2 * frames as u64);
    assert_eq!(st.channel_count, 2);
    assert_eq!(st.schema_count, 2);
    assert_eq!(st.metadata_count, 1);
    assert!(
        st.chunk_count > 1,
        "expected several chunks, got {}",
        st.chunk_count
    );
    assert!(
        summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd")
    );
    let mut topics: Vec<(String, String, String, String)> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().expect("schema");
            (
                c.topic.clone(),
                c.message_encoding.clone(),
                s.name.clone(),
                s.encoding.clone(),
            )
        })
        .collect();
    topics.sort();
    assert_eq!(
        topics,
        vec![
            (
                TOPIC_SCENE.into(),
                "json".into(),
                "foxglove.SceneUpdate".into(),
                "jsonschema".into()
            ),
            (
                TOPIC_TRANSFORMS.into(),
                "json".into(),
                "foxglove.FrameTransforms".into(),
                "jsonschema".into()
            ),
        ]
    );
    for s in summary.schemas.values() {
        let schema: Value = serde_json::from_slice(&s.data).unwrap();
        assert_eq!(schema["title"], s.name.as_str());
    }
    for count in st.channel_message_counts.values() {
        assert_eq!(*count, frames as u64);
    }

    let mut last = 0u64;
    let mut per_topic = std::collections::HashMap::<String, usize>::new();
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        assert!(msg.log_time >= last, "log times go backwards");
        last = msg.log_time;
        let k = per_topic.entry(msg.channel.topic.clone()).or_default();
        let f = *k;
        *k += 1;
        assert_eq!(msg.log_time, mcap_export::frame_time_nanos(0, f, 120.0));
        let v: Value = serde_json::from_slice(&msg.data).unwrap();
        let world = m.world_positions(f).unwrap();
        if msg.channel.topic == TOPIC_TRANSFORMS {
            let ts = v["transforms"].as_array().unwrap();
            assert_eq!(ts.len(), m.skeleton.len());
            assert_eq!(ts[0]["parent_frame_id"], "world");
            assert_eq!(ts[1]["parent_frame_id"], "Hips");
            assert_eq!(
                ts[0]["timestamp"]["nsec"].as_u64().unwrap()
                    + ts[0]["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000,
                msg.log_time
            );
        } else {
            let spheres = v["entities"][0]["spheres"].as_array().unwrap();
            assert_eq!(spheres.len(), m.skeleton.len());
            for (s, w) in spheres.iter().zip(&world) {
                let p = &s["pose"]["position"];
                let got = [
                    p["x"].as_f64().unwrap(),
                    p["y"].as_f64().unwrap(),
                    p["z"].as_f64().unwrap(),
                ];
                for a in 0..3 {
                    assert!((got[a] - w[a]).abs() < 1e-12);
                }
            }
            let lines = &v["entities"][0]["lines"][0]["points"];
            assert_eq!(lines.as_array().unwrap().len(), 2 * (m.skeleton.len() - 1));
        }
    }
    assert_eq!(per_topic[TOPIC_TRANSFORMS], frames);
    assert_eq!(per_topic[TOPIC_SCENE], frames);
}

#[test]
fn transforms_compose_to_world_positions() {
    // Compose the FrameTransforms chain by hand and compare with FK: checks the axis change at the root.
    let m = formats::synth::humanoid_take(3, 30.0);
    let mut file = Cursor::new(Vec::new());
    mcap_export::write(&mut file, &m, &McapOptions::default()).unwrap();
    let bytes = file.into_inner();
    let msg = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .find(|m| m.channel.topic == TOPIC_TRANSFORMS && m.log_time > 0)
        .unwrap();
    let v: Value = serde_json::from_slice(&msg.data).unwrap();
    use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
    let mut global: std::collections::HashMap<String, Isometry3<f64>> = Default::default();
    global.insert("world".into(), Isometry3::identity());
    let world = m.world_positions(1).unwrap();
    for (i, t) in v["transforms"].as_array().unwrap().iter().enumerate() {
        let g = |o: &Value, k: &str| o[k].as_f64().unwrap();
        let tr = &t["translation"];
        let r = &t["rotation"];
        let local = Isometry3::from_parts(
            Translation3::new(g(tr, "x"), g(tr, "y"), g(tr, "z")),
            UnitQuaternion::from_quaternion(Quaternion::new(
                g(r, "w"),
                g(r, "x"),
                g(r, "y"),
                g(r, "z"),
            )),
        );
        let parent = global[t["parent_frame_id"].as_str().unwrap()];
        let me = parent * local;
        assert!(
            (me.translation.vector - world[i]).norm() < 1e-9,
            "joint {i}"
        );
        global.insert(t["child_frame_id"].as_str().unwrap().into(), me);
    }
}

#[test]
fn cameras_are_written_once_with_calibration_and_pose() {
    use formats::calibration::Camera;
    use nalgebra::{Matrix3, Rotation3, Vector3};
    let cam = |name: &str, yaw: f64| Camera {
        name: name.into(),
        size: [1280, 720],
        k: Matrix3::new(900.0, 0.0, 640.0, 0.0, 900.0, 360.0, 0.0, 0.0, 1.0),
        distortion: vec![-0.1, 0.02, 0.0, 0.0],
        fisheye: false,
        camera_from_world: Rotation3::from_euler_angles(-1.5, 0.0, yaw),
        translation_m: Vector3::new(0.1, 1.2, 4.0),
    };
    let m = formats::synth::humanoid_take(10, 30.0);
    let opts = McapOptions {
        cameras: vec![cam("front", 0.0), cam("side", 1.57)],
        ..Default::default()
    };
    let mut file = Cursor::new(Vec::new());
    mcap_export::write(&mut file, &m, &opts).unwrap();
    let bytes = file.into_inner();
    let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .collect();
    let cal: Vec<_> = msgs
        .iter()
        .filter(|m| {
            m.channel.topic.starts_with("/cameras/") && m.channel.topic.ends_with("/calibration")
        })
        .collect();
    assert_eq!(cal.len(), 2);
    let v: Value = serde_json::from_slice(&cal[0].data).unwrap();
    assert_eq!(
        cal[0].channel.schema.as_ref().unwrap().name,
        "foxglove.CameraCalibration"
    );
    assert_eq!(v["distortion_model"], "plumb_bob");
    assert_eq!(v["D"].as_array().unwrap().len(), 5);
    assert_eq!(v["K"][2], 640.0);
    assert_eq!(v["P"].as_array().unwrap().len(), 12);
    let poses: Vec<_> = msgs
        .iter()
        .filter(|m| m.channel.topic == mcap_export::TOPIC_CAMERAS)
        .collect();
    assert_eq!(poses.len(), 1);
    let v: Value = serde_json::from_slice(&poses[0].data).unwrap();
    let t = &v["transforms"][1];
    assert_eq!(t["child_frame_id"], "camera/side");
    let c = opts.cameras[1].centre_world();
    assert!((t["translation"]["x"].as_f64().unwrap() - c.x).abs() < 1e-12);
    // The world origin seen from the camera pose equals the extrinsic translation.
    assert!(
        (opts.cameras[1].camera_from_world * (-c) - opts.cameras[1].translation_m).norm() < 1e-12
    );
}

/// Camera images interleave with the motion in time order on one channel per camera, their
/// bytes survive the JSON (base64) encoding, the score gets its own channel, and images out of
/// time order are refused.
#[test]
fn images_and_score_interleave_in_time_order() {
    use base64::Engine as _;
    use formats::mcap_export::{ImageFrame, TOPIC_SCORE};
    let frames = 40;
    let m = formats::synth::humanoid_take(frames, 100.0);
    let image = |camera: &str, f: usize| ImageFrame {
        camera: camera.into(),
        t_ns: mcap_export::frame_time_nanos(0, f, 100.0) + 1,
        format: "jpeg".into(),
        data: vec![0xff, 0xd8, f as u8, 0xff, 0xd9],
    };
    // Images land between motion frames (1 ns after), and past the last frame.
    let images: Vec<_> = (0..frames + 5)
        .step_by(5)
        .flat_map(|f| [image("a", f), image("b", f)])
        .collect();
    let opts = McapOptions {
        score: Some(serde_json::json!({ "format": "orchesis.score", "symbols": [] })),
        ..Default::default()
    };
    let mut file = Cursor::new(Vec::new());
    let stats =
        mcap_export::write_with_images(&mut file, &m, &opts, images.iter().cloned().map(Ok))
            .unwrap();
    let bytes = file.into_inner();
    assert_eq!(stats.messages, 2 * frames as u64 + images.len() as u64 + 1);
    let mut last = 0;
    let mut seen = std::collections::BTreeMap::<String, Vec<Vec<u8>>>::new();
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        assert!(msg.log_time >= last, "time order");
        last = msg.log_time;
        let topic = msg.channel.topic.clone();
        if topic.ends_with("/image") {
            assert_eq!(
                msg.channel.schema.as_ref().unwrap().name,
                "foxglove.CompressedImage"
            );
            let v: Value = serde_json::from_slice(&msg.data).unwrap();
            assert_eq!(v["format"], "jpeg");
            assert_eq!(
                v["frame_id"],
                format!(
                    "camera/{}",
                    &topic["/cameras/".len()..topic.len() - "/image".len()]
                )
            );
            let data = base64::engine::general_purpose::STANDARD
                .decode(v["data"].as_str().unwrap())
                .unwrap();
            seen.entry(topic).or_default().push(data);
        } else if topic == TOPIC_SCORE {
            let v: Value = serde_json::from_slice(&msg.data).unwrap();
            assert_eq!(v["format"], "orchesis.score");
            seen.entry(topic).or_default().push(Vec::new());
        }
    }
    assert_eq!(seen[TOPIC_SCORE].len(), 1);
    let a: Vec<Vec<u8>> = images
        .iter()
        .filter(|i| i.camera == "a")
        .map(|i| i.data.clone())
        .collect();
    assert_eq!(seen["/cameras/a/image"], a);
    assert_eq!(seen["/cameras/b/image"].len(), a.len());

    let backwards = vec![Ok(image("a", 10)), Ok(image("a", 5))];
    let e = mcap_export::write_with_images(Cursor::new(Vec::new()), &m, &opts, backwards)
        .unwrap_err()
        .to_string();
    assert!(e.contains("time order"), "{e}");
}
