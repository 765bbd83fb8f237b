//! Synthetic takes for tests, benchmarks and the CI export: a 31-joint humanoid (CMU-like names,
//! centimetres, Y up) driven by smooth sinusoids, so every frame differs and every channel moves.

use motion::{Axes, Channel, Joint, Motion, MotionData, Skeleton, SourceFrame};
use nalgebra::Vector3;

/// (name, parent, offset in cm) of the 31-joint humanoid; End Sites are the `*_End` entries.
const HUMANOID: &[(&str, Option<usize>, [f64; 3])] = &[
    ("Hips", None, [0.0, 95.0, 0.0]),
    ("LeftUpLeg", Some(0), [9.0, -5.0, 0.0]),
    ("LeftLeg", Some(1), [0.0, -42.0, 0.0]),
    ("LeftFoot", Some(2), [0.0, -40.0, 0.0]),
    ("LeftToeBase", Some(3), [0.0, -5.0, 12.0]),
    ("LeftToe_End", Some(4), [0.0, 0.0, 6.0]),
    ("RightUpLeg", Some(0), [-9.0, -5.0, 0.0]),
    ("RightLeg", Some(6), [0.0, -42.0, 0.0]),
    ("RightFoot", Some(7), [0.0, -40.0, 0.0]),
    ("RightToeBase", Some(8), [0.0, -5.0, 12.0]),
    ("RightToe_End", Some(9), [0.0, 0.0, 6.0]),
    ("Spine", Some(0), [0.0, 10.0, 0.0]),
    ("Spine1", Some(11), [0.0, 12.0, 0.0]),
    ("Spine2", Some(12), [0.0, 12.0, 0.0]),
    ("Neck", Some(13), [0.0, 14.0, 0.0]),
    ("Head", Some(14), [0.0, 9.0, 2.0]),
    ("Head_End", Some(15), [0.0, 18.0, 0.0]),
    ("LeftShoulder", Some(13), [4.0, 11.0, 0.0]),
    ("LeftArm", Some(17), [14.0, 0.0, 0.0]),
    ("LeftForeArm", Some(18), [28.0, 0.0, 0.0]),
    ("LeftHand", Some(19), [25.0, 0.0, 0.0]),
    ("LeftHandIndex1", Some(20), [8.0, 0.0, 0.0]),
    ("LeftHandIndex1_End", Some(21), [5.0, 0.0, 0.0]),
    ("LeftHandThumb1", Some(20), [3.0, 0.0, 4.0]),
    ("RightShoulder", Some(13), [-4.0, 11.0, 0.0]),
    ("RightArm", Some(24), [-14.0, 0.0, 0.0]),
    ("RightForeArm", Some(25), [-28.0, 0.0, 0.0]),
    ("RightHand", Some(26), [-25.0, 0.0, 0.0]),
    ("RightHandIndex1", Some(27), [-8.0, 0.0, 0.0]),
    ("RightHandIndex1_End", Some(28), [-5.0, 0.0, 0.0]),
    ("RightHandThumb1", Some(27), [-3.0, 0.0, 4.0]),
];

/// A 31-joint humanoid skeleton: 6 channels on the root, `ZXY` rotations elsewhere, End Sites at
/// the extremities. Joints are in depth-first order, as a BVH file lists them.
pub fn humanoid() -> Skeleton {
    let joints = HUMANOID
        .iter()
        .map(|&(name, parent, offset)| {
            let end_site = name.ends_with("_End");
            let channels = if parent.is_none() {
                Channel::ALL.to_vec()
            } else if end_site {
                vec![]
            } else {
                vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation]
            };
            Joint {
                name: name.into(),
                parent,
                offset: Vector3::from(offset),
                channels,
                end_site,
            }
        })
        .collect();
    // The table above is valid by construction; a failure here is a bug in it, caught by tests.
    Skeleton::new(joints).unwrap_or_else(|e| panic!("humanoid table is invalid: {e}"))
}

/// A take of `frames` frames at `fps` on [`humanoid`], channels moving sinusoidally (cm, degrees).
pub fn humanoid_take(frames: usize, fps: f64) -> Motion {
    let sk = humanoid();
    let n = sk.channel_count();
    let mut values = Vec::with_capacity(frames * n);
    for f in 0..frames {
        let t = f as f64 / fps;
        for c in 0..n {
            let phase = c as f64 * 0.7;
            let v = match c {
                0 => 100.0 * (0.2 * t).sin(),
                1 => 95.0 + 3.0 * (2.0 * t).sin(),
                2 => 80.0 * (0.15 * t + 1.0).cos(),
                _ => 35.0 * (1.3 * t + phase).sin() + 5.0 * (7.1 * t + phase).cos(),
            };
            values.push(v);
        }
    }
    let source = SourceFrame {
        axes: Axes::YUp,
        metres_per_unit: 0.01,
    };
    Motion::new(sk, fps, source, MotionData::Channels { values })
        .unwrap_or_else(|e| panic!("synthetic take has the wrong shape: {e}"))
}
