//! Anatomical joint limits of the body skeleton: per joint, a range in degrees for each rotation
//! channel, wide enough for trained dancers (turn-out, high extensions, pointed feet). Owns the table
//! and the checks over a channel frame; knows nothing of the mesh.

use motion::Skeleton;
use serde::{Deserialize, Serialize};

use crate::skeleton::joint;

/// Allowed range of each rotation of one joint, degrees, indexed by axis (0 = X, 1 = Y, 2 = Z) as
/// [`motion::Channel::axis`] gives it. The root's rotations and its position are free.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointLimits {
    /// Lowest angle about each axis, degrees.
    pub min_deg: [f64; 3],
    /// Highest angle about each axis, degrees.
    pub max_deg: [f64; 3],
}

impl JointLimits {
    /// No limit (the root, End Sites).
    pub const FREE: JointLimits = JointLimits {
        min_deg: [f64::NEG_INFINITY; 3],
        max_deg: [f64::INFINITY; 3],
    };

    /// Ranges about X, Y and Z, degrees.
    const fn xyz(x: [f64; 2], y: [f64; 2], z: [f64; 2]) -> JointLimits {
        JointLimits {
            min_deg: [x[0], y[0], z[0]],
            max_deg: [x[1], y[1], z[1]],
        }
    }

    /// The same joint on the other side of the body: mirroring in X negates rotations about Y and Z.
    const fn mirrored(self) -> JointLimits {
        JointLimits {
            min_deg: [self.min_deg[0], -self.max_deg[1], -self.max_deg[2]],
            max_deg: [self.max_deg[0], -self.min_deg[1], -self.min_deg[2]],
        }
    }

    /// Whether an angle about `axis` is within range (NaN is not).
    pub fn allows(&self, axis: usize, angle_deg: f64) -> bool {
        angle_deg >= self.min_deg[axis] && angle_deg <= self.max_deg[axis]
    }
}

/// Limits of every joint of [`crate::body_skeleton`], by joint index.
///
/// Signs follow the skeleton's axes (Z up, facing −Y, left arm along +X; rotations
/// right-handed): for the left side, knee flexion is +X (the shank swings back), hip flexion −X, hip
/// abduction −Y, ankle plantar flexion +X, arm elevation −Y, arm forward −Z and elbow flexion −Z
/// (the forearm swings forward about the vertical hinge of a T-pose). The right side mirrors these.
pub(crate) fn body_limits() -> Vec<JointLimits> {
    let mut l = vec![JointLimits::FREE; joint::COUNT];
    let spine = JointLimits::xyz([-30.0, 45.0], [-30.0, 30.0], [-30.0, 30.0]);
    l[joint::SPINE] = spine;
    l[joint::SPINE1] = spine;
    l[joint::SPINE2] = spine;
    l[joint::NECK] = JointLimits::xyz([-40.0, 40.0], [-30.0, 30.0], [-45.0, 45.0]);
    l[joint::HEAD] = JointLimits::xyz([-40.0, 40.0], [-30.0, 30.0], [-45.0, 45.0]);
    let hip = JointLimits::xyz([-160.0, 30.0], [-90.0, 30.0], [-60.0, 60.0]);
    let knee = JointLimits::xyz([-5.0, 150.0], [-5.0, 5.0], [-15.0, 15.0]);
    let ankle = JointLimits::xyz([-30.0, 90.0], [-30.0, 30.0], [-30.0, 30.0]);
    let toe = JointLimits::xyz([-90.0, 40.0], [-10.0, 10.0], [-10.0, 10.0]);
    let clavicle = JointLimits::xyz([-10.0, 10.0], [-30.0, 10.0], [-20.0, 20.0]);
    let arm = JointLimits::xyz([-90.0, 90.0], [-95.0, 95.0], [-135.0, 45.0]);
    let elbow = JointLimits::xyz([-80.0, 80.0], [-5.0, 5.0], [-150.0, 5.0]);
    let wrist = JointLimits::xyz([-10.0, 10.0], [-30.0, 30.0], [-70.0, 70.0]);
    let left = [
        (joint::LEFT_UP_LEG, joint::RIGHT_UP_LEG, hip),
        (joint::LEFT_LEG, joint::RIGHT_LEG, knee),
        (joint::LEFT_FOOT, joint::RIGHT_FOOT, ankle),
        (joint::LEFT_TOE, joint::RIGHT_TOE, toe),
        (joint::LEFT_SHOULDER, joint::RIGHT_SHOULDER, clavicle),
        (joint::LEFT_ARM, joint::RIGHT_ARM, arm),
        (joint::LEFT_FORE_ARM, joint::RIGHT_FORE_ARM, elbow),
        (joint::LEFT_HAND, joint::RIGHT_HAND, wrist),
    ];
    for (left_joint, right_joint, limits) in left {
        l[left_joint] = limits;
        l[right_joint] = limits.mirrored();
    }
    l
}

/// Whether every rotation channel of `frame` is within `limits` (false for a frame of the wrong
/// length or with NaN in it).
pub(crate) fn within(skeleton: &Skeleton, limits: &[JointLimits], frame: &[f64]) -> bool {
    if frame.len() != skeleton.channel_count() {
        return false;
    }
    skeleton.joints().iter().enumerate().all(|(j, jt)| {
        let start = skeleton.channel_start(j);
        jt.channels.iter().enumerate().all(|(k, c)| {
            let v = frame[start + k];
            if c.is_rotation() {
                limits[j].allows(c.axis(), v)
            } else {
                v.is_finite()
            }
        })
    })
}

/// Clamps every rotation channel of `frame` into `limits`; channels past the frame's end (a short
/// frame) are left alone, and NaN stays NaN.
pub(crate) fn clamp(skeleton: &Skeleton, limits: &[JointLimits], frame: &mut [f64]) {
    for (j, jt) in skeleton.joints().iter().enumerate() {
        let start = skeleton.channel_start(j);
        for (k, c) in jt.channels.iter().enumerate() {
            if let Some(v) = frame.get_mut(start + k)
                && c.is_rotation()
            {
                *v = v.clamp(limits[j].min_deg[c.axis()], limits[j].max_deg[c.axis()]);
            }
        }
    }
}
