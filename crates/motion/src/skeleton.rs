//! Skeletons: joints in parent-before-child order, rest offsets, channel layouts (which imply each joint's
//! rotation order) and forward kinematics. Values are in the source frame; see [`crate::SourceFrame`].

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::MotionError;

/// One animated degree of freedom of a joint, as BVH names them.
///
/// Position channels are in source length units and *replace* the matching component of the joint's
/// rest offset; rotation channels are in degrees and compose in the order listed (intrinsic), so
/// `Zrotation Xrotation Yrotation` means `R = Rz · Rx · Ry`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Channel {
    /// Translation along X.
    Xposition,
    /// Translation along Y.
    Yposition,
    /// Translation along Z.
    Zposition,
    /// Rotation about X, degrees.
    Xrotation,
    /// Rotation about Y, degrees.
    Yrotation,
    /// Rotation about Z, degrees.
    Zrotation,
}

impl Channel {
    /// All channels, in the order BVH files usually list them for a root.
    pub const ALL: [Channel; 6] = [
        Channel::Xposition,
        Channel::Yposition,
        Channel::Zposition,
        Channel::Xrotation,
        Channel::Yrotation,
        Channel::Zrotation,
    ];

    /// The BVH spelling of the channel.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    /// Parses a BVH channel name (case-insensitive, as files in the wild vary).
    pub fn parse(s: &str) -> Option<Channel> {
        Channel::ALL
            .into_iter()
            .find(|c| c.name().eq_ignore_ascii_case(s))
    }

    /// The axis index (0 = X, 1 = Y, 2 = Z).
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }

    /// Whether this is a rotation channel.
    pub fn is_rotation(self) -> bool {
        matches!(
            self,
            Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
        )
    }
}

/// A joint of a skeleton.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    /// Name as the source spelled it (may contain colons and spaces).
    pub name: String,
    /// Index of the parent joint; `None` for a root.
    pub parent: Option<usize>,
    /// Rest offset from the parent (the root: from the origin), source units.
    pub offset: Vector3<f64>,
    /// Animated channels in file order.
    pub channels: Vec<Channel>,
    /// True for a BVH `End Site`: a leaf with an offset and no channels.
    pub end_site: bool,
}

impl Joint {
    /// The rotation order of this joint as axis letters in composition order (for example `"ZXY"`).
    pub fn rotation_order(&self) -> String {
        self.channels
            .iter()
            .filter(|c| c.is_rotation())
            .map(|c| ['X', 'Y', 'Z'][c.axis()])
            .collect()
    }
}

/// A skeleton: joints ordered so that every parent precedes its children.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SkeletonRepr", into = "SkeletonRepr")]
pub struct Skeleton {
    joints: Vec<Joint>,
    /// Index of each joint's first channel in a frame's channel vector.
    channel_start: Vec<usize>,
    channel_count: usize,
}

/// The serialised form: only the joints; indexes are rebuilt and checked on load.
#[derive(Serialize, Deserialize)]
struct SkeletonRepr {
    joints: Vec<Joint>,
}

impl TryFrom<SkeletonRepr> for Skeleton {
    type Error = MotionError;
    fn try_from(r: SkeletonRepr) -> Result<Self, MotionError> {
        Skeleton::new(r.joints)
    }
}

impl From<Skeleton> for SkeletonRepr {
    fn from(s: Skeleton) -> Self {
        SkeletonRepr { joints: s.joints }
    }
}

impl Skeleton {
    /// Builds a skeleton, checking parent order and unique names.
    pub fn new(joints: Vec<Joint>) -> Result<Skeleton, MotionError> {
        let mut names = std::collections::HashSet::new();
        for (i, j) in joints.iter().enumerate() {
            if let Some(p) = j.parent
                && p >= i
            {
                return Err(MotionError::BadParent {
                    joint: i,
                    name: j.name.clone(),
                    parent: p,
                });
            }
            if !names.insert(j.name.as_str()) {
                return Err(MotionError::DuplicateName(j.name.clone()));
            }
        }
        let mut channel_start = Vec::with_capacity(joints.len());
        let mut n = 0;
        for j in &joints {
            channel_start.push(n);
            n += j.channels.len();
        }
        Ok(Skeleton {
            joints,
            channel_start,
            channel_count: n,
        })
    }

    /// The joints in order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Number of joints (End Sites included).
    pub fn len(&self) -> usize {
        self.joints.len()
    }

    /// Whether the skeleton has no joints.
    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    /// Total channels per frame.
    pub fn channel_count(&self) -> usize {
        self.channel_count
    }

    /// Index of the first channel of joint `j` within a frame.
    pub fn channel_start(&self, j: usize) -> usize {
        self.channel_start[j]
    }

    /// Index of the joint with this exact name.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Local transform (parent from joint) of joint `j` given one frame's channel values (source units,
    /// degrees).
    pub fn local_transform(&self, j: usize, frame: &[f64]) -> Isometry3<f64> {
        let joint = &self.joints[j];
        let start = self.channel_start[j];
        let mut t = joint.offset;
        let mut r = UnitQuaternion::identity();
        for (k, c) in joint.channels.iter().enumerate() {
            let v = frame[start + k];
            if c.is_rotation() {
                let axis = match c.axis() {
                    0 => Vector3::x_axis(),
                    1 => Vector3::y_axis(),
                    _ => Vector3::z_axis(),
                };
                r *= UnitQuaternion::from_axis_angle(&axis, v.to_radians());
            } else {
                t[c.axis()] = v;
            }
        }
        Isometry3::from_parts(Translation3::from(t), r)
    }

    /// Forward kinematics of one frame: the global transform of every joint in source coordinates.
    ///
    /// # Panics
    /// If `frame` holds fewer than [`Skeleton::channel_count`] values (a caller bug; [`crate::Motion`]
    /// checks shapes on construction).
    pub fn forward_kinematics(&self, frame: &[f64]) -> Vec<Isometry3<f64>> {
        let mut out = Vec::with_capacity(self.joints.len());
        self.forward_kinematics_into(frame, &mut out);
        out
    }

    /// [`Skeleton::forward_kinematics`] into a buffer the caller reuses across frames (long takes
    /// are notated and exported frame by frame; one allocation per frame showed in profiles).
    ///
    /// # Panics
    /// As [`Skeleton::forward_kinematics`].
    pub fn forward_kinematics_into(&self, frame: &[f64], out: &mut Vec<Isometry3<f64>>) {
        out.clear();
        for (j, joint) in self.joints.iter().enumerate() {
            let local = self.local_transform(j, frame);
            let global = match joint.parent {
                Some(p) => out[p] * local,
                None => local,
            };
            out.push(global);
        }
    }

    /// Rest-pose global positions (all channels zero except that position channels keep the offset).
    pub fn rest_positions(&self) -> Vec<Vector3<f64>> {
        let mut out: Vec<Vector3<f64>> = Vec::with_capacity(self.joints.len());
        for joint in &self.joints {
            let p = match joint.parent {
                Some(p) => out[p] + joint.offset,
                None => joint.offset,
            };
            out.push(p);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joint(name: &str, parent: Option<usize>, offset: [f64; 3], channels: &[Channel]) -> Joint {
        Joint {
            name: name.into(),
            parent,
            offset: Vector3::from(offset),
            channels: channels.to_vec(),
            end_site: false,
        }
    }

    #[test]
    fn rejects_bad_parent_and_duplicates() {
        let a = joint("a", Some(0), [0.0; 3], &[]);
        assert!(matches!(
            Skeleton::new(vec![a]),
            Err(MotionError::BadParent { .. })
        ));
        let r = joint("a", None, [0.0; 3], &[]);
        let r2 = joint("a", Some(0), [0.0; 3], &[]);
        assert_eq!(
            Skeleton::new(vec![r, r2]),
            Err(MotionError::DuplicateName("a".into()))
        );
    }

    #[test]
    fn rotation_then_offset_and_position_override() {
        use Channel::*;
        let sk = Skeleton::new(vec![
            joint(
                "root",
                None,
                [5.0, 5.0, 5.0],
                &[Xposition, Zposition, Zrotation],
            ),
            joint("child", Some(0), [1.0, 0.0, 0.0], &[Yrotation, Xrotation]),
        ])
        .unwrap();
        assert_eq!(sk.joints()[1].rotation_order(), "YX");
        // Root at (1, 5, 3) (Y keeps the offset), rotated 90° about Z: child offset +X goes to +Y.
        let g = sk.forward_kinematics(&[1.0, 3.0, 90.0, 0.0, 0.0]);
        let c = g[1].translation.vector;
        assert!((c - Vector3::new(1.0, 6.0, 3.0)).norm() < 1e-12, "{c}");
    }
}
