//! Any imported motion (BVH, C3D, TRC, keypoints… with joints we can name) onto the body skeleton:
//! body proportions measured from the motion itself, then each frame's bones aimed at where the
//! motion's canonical joints are. The result drives the body model, so synthetic capture can film
//! any archive motion and its ground truth is exactly the body that was filmed.
//!
//! Bones are aimed by their shortest rotation from the rest direction (swing); the pelvis and the
//! chest are oriented from the hip and shoulder lines, the chest's turn shared over the three spine
//! joints. Twist about a limb's own axis is not observable from joint centres and is left at zero.

use motion::{
    CanonicalJoint as C, HUMANEVA_15, JointNaming, Motion, MotionData, SourceFrame,
    canonical_joints,
};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::phrases::euler_zxy_deg;
use crate::skeleton::{Proportions, body_skeleton, joint as J};

/// Why a motion cannot be retargeted.
#[derive(Debug, thiserror::Error)]
pub enum RetargetError {
    /// Joints the body needs are not in the motion (under any naming convention we know).
    #[error("the motion lacks joints the body needs: {0:?}")]
    MissingJoints(Vec<&'static str>),
    /// The motion has no frame where every needed joint is present.
    #[error("no frame of the motion has every joint the body needs")]
    NoCompleteFrame,
    /// The measured proportions are not those of a body.
    #[error("the motion's proportions are not a body's: {0}")]
    Proportions(String),
}

/// Canonical joints the retarget needs: the HumanEva joints but the head top (which only refines
/// the head when present).
const NEEDED: &[C] = HUMANEVA_15.split_at(14).0;

/// Retargets `source` onto a body with proportions measured from it; returns both.
pub fn retarget(source: &Motion) -> Result<(Proportions, Motion), RetargetError> {
    let track = canonical_track(source)?;
    let proportions = measure(&track)?;
    let skeleton = body_skeleton(&proportions);
    let mut values = Vec::with_capacity(track.len() * skeleton.channel_count());
    let mut last_complete: Option<Vec<f64>> = None;
    let mut pending = 0usize;
    for frame in &track {
        match frame_channels(&skeleton, frame) {
            Some(mut ch) => {
                if let Some(prev) = &last_complete {
                    unwrap(&mut ch, prev);
                }
                // Frames before the first complete one copy it.
                for _ in 0..pending {
                    values.extend_from_slice(&ch);
                }
                pending = 0;
                values.extend_from_slice(&ch);
                last_complete = Some(ch);
            }
            None => match &last_complete {
                Some(prev) => values.extend_from_slice(prev),
                None => pending += 1,
            },
        }
    }
    if last_complete.is_none() {
        return Err(RetargetError::NoCompleteFrame);
    }
    let motion = Motion::new(
        skeleton,
        source.fps,
        SourceFrame::WORLD,
        MotionData::Channels { values },
    )
    .expect("every frame has a full set of channels");
    Ok((proportions, motion))
}

type Track = Vec<[Option<Vector3<f64>>; C_COUNT]>;
const C_COUNT: usize = 16;
/// The needed joints, then head and head top (optional).
fn slot(c: C) -> Option<usize> {
    NEEDED.iter().position(|n| *n == c).or(match c {
        C::Head => Some(14),
        C::HeadTop => Some(15),
        _ => None,
    })
}

fn canonical_track(source: &Motion) -> Result<Track, RetargetError> {
    let sk = &source.skeleton;
    let names: Vec<&str> = sk.joints().iter().map(|j| j.name.as_str()).collect();
    let mut candidates: Vec<JointNaming> = JointNaming::guess(names.iter().copied())
        .into_iter()
        .collect();
    candidates.extend([
        JointNaming::Halpe26,
        JointNaming::Body25,
        JointNaming::KinectV2,
        JointNaming::HumanEva15,
    ]);
    let found = |map: &[Option<C>]| NEEDED.iter().filter(|c| map.contains(&Some(**c))).count();
    let map = candidates
        .into_iter()
        .map(|n| canonical_joints(sk, n))
        .max_by_key(|m| found(m))
        .unwrap_or_default();
    let missing: Vec<&'static str> = NEEDED
        .iter()
        .filter(|c| !map.contains(&Some(**c)))
        .map(|c| c.name())
        .collect();
    if !missing.is_empty() {
        return Err(RetargetError::MissingJoints(missing));
    }
    let mut track = Vec::with_capacity(source.frame_count());
    for f in 0..source.frame_count() {
        let w = source
            .world_positions(f)
            .expect("frame index is within the motion");
        let mut row = [None; C_COUNT];
        for (j, c) in map.iter().enumerate() {
            if let Some(s) = c.and_then(slot)
                && w[j].iter().all(|v| v.is_finite())
            {
                row[s] = Some(w[j]);
            }
        }
        track.push(row);
    }
    Ok(track)
}

fn s(c: C) -> usize {
    slot(c).expect("a known slot")
}

/// Median over frames of each segment length; the rest from [`Proportions::from_height`].
fn measure(track: &Track) -> Result<Proportions, RetargetError> {
    let median_len = |a: C, b: C| {
        let mut v: Vec<f64> = track
            .iter()
            .filter_map(|f| Some((f[s(a)]? - f[s(b)]?).norm()))
            .collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied()
    };
    let mean2 = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => Some((a + b) / 2.0),
        (a, b) => a.or(b),
    };
    let thigh = mean2(
        median_len(C::LeftHip, C::LeftKnee),
        median_len(C::RightHip, C::RightKnee),
    );
    let shank = mean2(
        median_len(C::LeftKnee, C::LeftAnkle),
        median_len(C::RightKnee, C::RightAnkle),
    );
    let upper_arm = mean2(
        median_len(C::LeftShoulder, C::LeftElbow),
        median_len(C::RightShoulder, C::RightElbow),
    );
    let forearm = mean2(
        median_len(C::LeftElbow, C::LeftWrist),
        median_len(C::RightElbow, C::RightWrist),
    );
    let (Some(thigh), Some(shank), Some(upper_arm), Some(forearm)) =
        (thigh, shank, upper_arm, forearm)
    else {
        return Err(RetargetError::NoCompleteFrame);
    };
    // Height from the leg (thigh + shank is 0.491 H on average) unless a head top is tracked.
    let leg_height = (thigh + shank) / 0.491;
    let pelvis_neck = median_len(C::Pelvis, C::Neck);
    let height = match (median_len(C::Pelvis, C::HeadTop), pelvis_neck) {
        (Some(top), _) => top + 0.555 * leg_height,
        _ => leg_height,
    };
    let mut p = Proportions::from_height(height);
    p.thigh_m = thigh;
    p.shank_m = shank;
    p.upper_arm_m = upper_arm;
    p.forearm_m = forearm;
    if let Some(w) = median_len(C::LeftHip, C::RightHip) {
        p.hip_width_m = w;
    }
    if let Some(w) = median_len(C::LeftShoulder, C::RightShoulder) {
        p.shoulder_width_m = w;
    }
    p.validate().map_err(RetargetError::Proportions)?;
    Ok(p)
}

/// The body's channel values that put its bones along the frame's joints; `None` when a needed
/// joint is missing in this frame.
fn frame_channels(
    skeleton: &motion::Skeleton,
    f: &[Option<Vector3<f64>>; C_COUNT],
) -> Option<Vec<f64>> {
    let p = |c: C| f[s(c)];
    let pelvis = p(C::Pelvis)?;
    let (lhip, rhip) = (p(C::LeftHip)?, p(C::RightHip)?);
    let (lsh, rsh) = (p(C::LeftShoulder)?, p(C::RightShoulder)?);
    let neck = p(C::Neck)?;
    for &c in NEEDED {
        p(c)?;
    }
    let joints = skeleton.joints();
    let mut local = vec![UnitQuaternion::identity(); joints.len()];
    let mut global = vec![UnitQuaternion::identity(); joints.len()];
    // The pelvis frame: left along the hip line, up towards the neck.
    let root = frame_from(lhip - rhip, neck - pelvis);
    local[J::HIPS] = root;
    global[J::HIPS] = root;
    // The chest frame from the shoulder line, its turn relative to the pelvis shared over the spine.
    let chest = frame_from(lsh - rsh, neck - pelvis);
    let share = UnitQuaternion::identity().slerp(&(root.inverse() * chest), 1.0 / 3.0);
    let mut g = root;
    for j in [J::SPINE, J::SPINE1, J::SPINE2] {
        local[j] = share;
        g *= share;
        global[j] = g;
    }
    let aim = |local: &mut Vec<UnitQuaternion<f64>>,
               global: &mut Vec<UnitQuaternion<f64>>,
               j: usize,
               child: usize,
               from: Vector3<f64>,
               to: Vector3<f64>| {
        let parent = joints[j]
            .parent
            .map_or(UnitQuaternion::identity(), |p| global[p]);
        let want = parent.inverse() * (to - from);
        let rest = joints[child].offset;
        let q =
            UnitQuaternion::rotation_between(&rest, &want).unwrap_or_else(UnitQuaternion::identity);
        local[j] = q;
        global[j] = parent * q;
    };
    // Clavicles stay at rest, so they follow the chest.
    for j in [J::LEFT_SHOULDER, J::RIGHT_SHOULDER] {
        global[j] = global[J::SPINE2];
    }
    let neck_target = p(C::Head).or(p(C::HeadTop));
    if let Some(head) = neck_target {
        aim(&mut local, &mut global, J::NECK, J::HEAD, neck, head);
    } else {
        global[J::NECK] = global[J::SPINE2];
    }
    global[J::HEAD] = global[J::NECK];
    if let (Some(head), Some(top)) = (p(C::Head), p(C::HeadTop)) {
        aim(&mut local, &mut global, J::HEAD, J::HEAD_END, head, top);
    }
    for (up, knee, ankle, hip_c, knee_c, ankle_c) in [
        (
            J::LEFT_UP_LEG,
            J::LEFT_LEG,
            J::LEFT_FOOT,
            C::LeftHip,
            C::LeftKnee,
            C::LeftAnkle,
        ),
        (
            J::RIGHT_UP_LEG,
            J::RIGHT_LEG,
            J::RIGHT_FOOT,
            C::RightHip,
            C::RightKnee,
            C::RightAnkle,
        ),
    ] {
        aim(&mut local, &mut global, up, knee, p(hip_c)?, p(knee_c)?);
        aim(
            &mut local,
            &mut global,
            knee,
            ankle,
            p(knee_c)?,
            p(ankle_c)?,
        );
        global[ankle] = global[knee];
    }
    for (arm, fore, hand, sh_c, el_c, wr_c) in [
        (
            J::LEFT_ARM,
            J::LEFT_FORE_ARM,
            J::LEFT_HAND,
            C::LeftShoulder,
            C::LeftElbow,
            C::LeftWrist,
        ),
        (
            J::RIGHT_ARM,
            J::RIGHT_FORE_ARM,
            J::RIGHT_HAND,
            C::RightShoulder,
            C::RightElbow,
            C::RightWrist,
        ),
    ] {
        aim(&mut local, &mut global, arm, fore, p(sh_c)?, p(el_c)?);
        aim(&mut local, &mut global, fore, hand, p(el_c)?, p(wr_c)?);
    }
    // The root sits where the motion's pelvis is; the body's hip joints hang from it.
    let mut out = Vec::with_capacity(skeleton.channel_count());
    for (j, joint) in joints.iter().enumerate() {
        if joint.channels.is_empty() {
            continue;
        }
        if j == J::HIPS {
            out.extend([pelvis.x, pelvis.y, pelvis.z]);
        }
        out.extend(euler_zxy_deg(&local[j]));
    }
    Some(out)
}

/// Moves a body motion (channels of [`body_skeleton`]) so its pelvis is, on average, over the world
/// origin and its lowest ankle over the whole take is at the rest ankle height: a motion captured
/// anywhere (a Kinect's camera space, a studio's corner) then stands on the floor in the middle of
/// a capture volume.
pub fn centre_on_floor(m: &mut Motion) {
    let frames = m.frame_count();
    if frames == 0 {
        return;
    }
    let ankle_rest = m.skeleton.rest_positions()[J::LEFT_FOOT].z;
    let mut mean = Vector3::zeros();
    let mut lowest = f64::INFINITY;
    for f in 0..frames {
        let w = m
            .world_positions(f)
            .expect("frame index is within the motion");
        mean += w[J::HIPS];
        lowest = lowest.min(w[J::LEFT_FOOT].z).min(w[J::RIGHT_FOOT].z);
    }
    mean /= frames as f64;
    let shift = [-mean.x, -mean.y, ankle_rest - lowest];
    let n = m.skeleton.channel_count();
    if let MotionData::Channels { values } = &mut m.data {
        // The root's first three channels are its position (see `body_skeleton`).
        for frame in values.chunks_exact_mut(n) {
            for (v, d) in frame.iter_mut().zip(shift) {
                *v += d;
            }
        }
    }
}

/// The rotation whose X axis is along `left` and whose Z axis is `up` made orthogonal to it.
fn frame_from(left: Vector3<f64>, up: Vector3<f64>) -> UnitQuaternion<f64> {
    let x = left.normalize();
    let z = (up - x * x.dot(&up)).normalize();
    let y = z.cross(&x);
    let m = Matrix3::from_columns(&[x, y, z]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

fn unwrap(frame: &mut [f64], previous: &[f64]) {
    // Root positions are the first three values; every other value is an angle in degrees.
    for (v, p) in frame.iter_mut().zip(previous).skip(3) {
        *v -= 360.0 * ((*v - *p) / 360.0).round();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::phrases::{Phrase, Variation, phrase_motion};

    #[test]
    fn a_body_motion_retargets_onto_itself() {
        let p = Proportions::from_height(1.8);
        let m = phrase_motion(&[Phrase::Bow], &Variation::default(), &p, 30.0, Some(60));
        let (q, r) = retarget(&m).unwrap();
        assert!((q.thigh_m - p.thigh_m).abs() < 1e-9);
        assert!((q.forearm_m - p.forearm_m).abs() < 1e-9);
        // Every HumanEva joint lands where it was, within a few millimetres (the head top is
        // estimated from the pelvis-to-head-top distance and the leg).
        let e = crate::eval::evaluate_motions(&r, &m).unwrap();
        assert!(e.mpjpe_mm < 5.0, "{}", e.mpjpe_mm);
    }

    #[test]
    fn a_centimetre_y_up_bvh_take_retargets_and_bad_motions_are_refused() {
        // A CMU-like 31-joint skeleton in centimetres, Y up, driven by sinusoids.
        let m = formats::synth::humanoid_take(40, 30.0);
        let (p, mut r) = retarget(&m).unwrap();
        assert_eq!(r.frame_count(), 40);
        // Its thigh is 42 cm, its forearm 25 cm.
        assert!((p.thigh_m - 0.42).abs() < 1e-6, "{}", p.thigh_m);
        assert!((p.forearm_m - 0.25).abs() < 1e-6, "{}", p.forearm_m);
        // Every limb segment of the body points where the take's does. (Joint positions differ
        // by the trunk: the body's is shared out from its height, not copied.)
        let src = motion::humaneva_indices(&m.skeleton, JointNaming::Cmu);
        let dst = motion::humaneva_indices(&r.skeleton, JointNaming::Lafan1);
        // HumanEva order: hips 1/4, knees 2/5, ankles 3/6, shoulders 7/10, elbows 8/11, wrists 9/12.
        let segments = [
            (1, 2),
            (2, 3),
            (4, 5),
            (5, 6),
            (7, 8),
            (8, 9),
            (10, 11),
            (11, 12),
        ];
        for f in [0, 13, 39] {
            let (ws, wd) = (m.world_positions(f).unwrap(), r.world_positions(f).unwrap());
            for (a, b) in segments {
                let ds = ws[src[b].unwrap()] - ws[src[a].unwrap()];
                let dd = wd[dst[b].unwrap()] - wd[dst[a].unwrap()];
                let angle = ds.angle(&dd).to_degrees();
                assert!(angle < 0.01, "frame {f} segment {a}-{b}: {angle}°");
                assert!((ds.norm() - dd.norm()).abs() < 1e-6);
            }
        }
        // Centred, it stands on the floor at the origin.
        centre_on_floor(&mut r);
        let ankle = r.skeleton.rest_positions()[J::LEFT_FOOT].z;
        let (mut low, mut mean) = (f64::INFINITY, Vector3::zeros());
        for f in 0..40 {
            let w = r.world_positions(f).unwrap();
            low = low.min(w[J::LEFT_FOOT].z).min(w[J::RIGHT_FOOT].z);
            mean += w[J::HIPS] / 40.0;
        }
        assert!((low - ankle).abs() < 1e-9 && mean.xy().norm() < 1e-9);
        let missing = Motion::new(
            motion::Skeleton::new(vec![motion::Joint {
                name: "Hips".into(),
                parent: None,
                offset: Vector3::zeros(),
                channels: vec![],
                end_site: false,
            }])
            .unwrap(),
            30.0,
            SourceFrame::WORLD,
            MotionData::Positions {
                positions: vec![Vector3::zeros()],
                confidence: None,
            },
        )
        .unwrap();
        assert!(matches!(
            retarget(&missing),
            Err(RetargetError::MissingJoints(_))
        ));
    }
}
