//! Fits body proportions to a skeleton from elsewhere (BVH from CMU, Mixamo or LAFAN1, in its own
//! units and axes): measures the rest-pose segments the skeleton has, in world metres, and takes the
//! rest from the average-adult ratios of [`Proportions::from_height`]. Owns measuring only.

use motion::{CanonicalJoint as C, JointNaming, Skeleton, SourceFrame, canonical_joints};
use nalgebra::Vector3;

use super::BodyError;
use crate::skeleton::Proportions;

/// Heights of landmarks as shares of standing height in [`crate::body_skeleton`]: skull base (the
/// `Head` joint) and neck base.
const HEAD_SHARE: f64 = 0.910;
const NECK_SHARE: f64 = 0.845;
/// Ankle height as a share of standing height (Drillis & Contini).
const ANKLE_SHARE: f64 = 0.039;
/// Thigh plus shank as a share of standing height.
const LEG_SHARE: f64 = 0.245 + 0.246;

pub(crate) fn fit(skeleton: &Skeleton, source: &SourceFrame) -> Result<Proportions, BodyError> {
    let names: Vec<&str> = skeleton.joints().iter().map(|j| j.name.as_str()).collect();
    let naming = JointNaming::guess(names.iter().copied()).ok_or(BodyError::UnknownNaming)?;
    let map = canonical_joints(skeleton, naming);
    let rest: Vec<Vector3<f64>> = skeleton
        .rest_positions()
        .iter()
        .map(|p| source.to_world(p))
        .collect();
    let at = |c: C| map.iter().position(|m| *m == Some(c)).map(|j| rest[j]);
    let dist = |a: C, b: C| Some((at(a)? - at(b)?).norm());
    // Both sides when the skeleton has them, averaged: the body model is symmetric.
    let both = |l: (C, C), r: (C, C)| {
        let v: Vec<f64> = [dist(l.0, l.1), dist(r.0, r.1)]
            .into_iter()
            .flatten()
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let mean_z = |l: C, r: C| {
        let v: Vec<f64> = [at(l), at(r)].into_iter().flatten().map(|p| p.z).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let thigh = both((C::LeftHip, C::LeftKnee), (C::RightHip, C::RightKnee));
    let shank = both((C::LeftKnee, C::LeftAnkle), (C::RightKnee, C::RightAnkle));
    let upper_arm = both(
        (C::LeftShoulder, C::LeftElbow),
        (C::RightShoulder, C::RightElbow),
    );
    let forearm = both((C::LeftElbow, C::LeftWrist), (C::RightElbow, C::RightWrist));
    let hip_width = dist(C::LeftHip, C::RightHip);
    let shoulder_width = dist(C::LeftShoulder, C::RightShoulder);
    let ankle_z = mean_z(C::LeftAnkle, C::RightAnkle);
    let toe_z = mean_z(C::LeftToe, C::RightToe);

    // The floor: the ball-of-foot joint sits a fifth of the ankle height above it (as
    // `body_skeleton` places it); without toes, the floor is found together with the height below.
    let floor = match (ankle_z, toe_z) {
        (Some(a), Some(t)) if a > t => Some(t - 0.25 * (a - t)),
        _ => None,
    };
    // The highest landmark there is, with the share of height it stands at.
    let landmark = at(C::HeadTop)
        .map(|p| (p.z, 1.0))
        .or_else(|| at(C::Head).map(|p| (p.z, HEAD_SHARE)))
        .or_else(|| at(C::Neck).map(|p| (p.z, NECK_SHARE)));
    let height = match (landmark, floor, ankle_z) {
        (Some((z, share)), Some(f), _) => Some((z - f) / share),
        // Floor = ankle − ANKLE_SHARE·H and H = (z − floor)/share, solved together.
        (Some((z, share)), None, Some(a)) => Some((z - a) / (share - ANKLE_SHARE)),
        _ => match (thigh, shank) {
            (Some(t), Some(s)) => Some((t + s) / LEG_SHARE),
            _ => None,
        },
    };
    let Some(height) = height.filter(|h| h.is_finite() && *h > 0.0) else {
        return Err(BodyError::TooFewJoints {
            naming,
            mapped: map.iter().flatten().map(|c| c.name()).collect(),
        });
    };
    let mut p = Proportions::from_height(height);
    p.thigh_m = thigh.unwrap_or(p.thigh_m);
    p.shank_m = shank.unwrap_or(p.shank_m);
    p.upper_arm_m = upper_arm.unwrap_or(p.upper_arm_m);
    p.forearm_m = forearm.unwrap_or(p.forearm_m);
    p.hip_width_m = hip_width.unwrap_or(p.hip_width_m);
    p.shoulder_width_m = shoulder_width.unwrap_or(p.shoulder_width_m);
    if let (Some(a), Some(f)) = (ankle_z, floor) {
        p.ankle_height_m = a - f;
    }
    p.validate().map_err(BodyError::Proportions)?;
    Ok(p)
}
