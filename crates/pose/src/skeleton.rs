//! Body proportions and the skeleton they give: 27 joints named as Ubisoft LAFAN1 names them (so
//! every tool that reads BVH, and [`motion::JointNaming`], knows them), in the Orchesis world (Z up,
//! metres), standing in a T-pose facing −Y with the left arm along +X.
//!
//! Default ratios to standing height are Drillis & Contini's segment lengths (as tabulated by
//! Winter, *Biomechanics and Motor Control of Human Movement*, fig. 4.1).

use motion::{Channel, Joint, Skeleton};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Joint indices of [`body_skeleton`], in its depth-first order.
pub mod joint {
    /// Pelvis centre; the root, with six channels.
    pub const HIPS: usize = 0;
    /// Left hip joint.
    pub const LEFT_UP_LEG: usize = 1;
    /// Left knee.
    pub const LEFT_LEG: usize = 2;
    /// Left ankle.
    pub const LEFT_FOOT: usize = 3;
    /// Left ball of the foot.
    pub const LEFT_TOE: usize = 4;
    /// Left toe tip (an End Site).
    pub const LEFT_TOE_END: usize = 5;
    /// Right hip joint.
    pub const RIGHT_UP_LEG: usize = 6;
    /// Right knee.
    pub const RIGHT_LEG: usize = 7;
    /// Right ankle.
    pub const RIGHT_FOOT: usize = 8;
    /// Right ball of the foot.
    pub const RIGHT_TOE: usize = 9;
    /// Right toe tip (an End Site).
    pub const RIGHT_TOE_END: usize = 10;
    /// Lower spine.
    pub const SPINE: usize = 11;
    /// Middle spine.
    pub const SPINE1: usize = 12;
    /// Upper spine (chest).
    pub const SPINE2: usize = 13;
    /// Base of the neck.
    pub const NECK: usize = 14;
    /// Head (top of the neck).
    pub const HEAD: usize = 15;
    /// Top of the head (an End Site).
    pub const HEAD_END: usize = 16;
    /// Left clavicle (sternal end).
    pub const LEFT_SHOULDER: usize = 17;
    /// Left shoulder joint.
    pub const LEFT_ARM: usize = 18;
    /// Left elbow.
    pub const LEFT_FORE_ARM: usize = 19;
    /// Left wrist.
    pub const LEFT_HAND: usize = 20;
    /// Left finger tips (an End Site).
    pub const LEFT_HAND_END: usize = 21;
    /// Right clavicle (sternal end).
    pub const RIGHT_SHOULDER: usize = 22;
    /// Right shoulder joint.
    pub const RIGHT_ARM: usize = 23;
    /// Right elbow.
    pub const RIGHT_FORE_ARM: usize = 24;
    /// Right wrist.
    pub const RIGHT_HAND: usize = 25;
    /// Right finger tips (an End Site).
    pub const RIGHT_HAND_END: usize = 26;
    /// Number of joints.
    pub const COUNT: usize = 27;
}

/// Segment lengths and build of a body, metres. [`Proportions::from_height`] gives an average adult;
/// change single fields for other bodies, or fit them to a skeleton.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Proportions {
    /// Standing height, floor to the top of the head.
    pub height_m: f64,
    /// Hip joint to knee.
    pub thigh_m: f64,
    /// Knee to ankle.
    pub shank_m: f64,
    /// Ankle above the floor.
    pub ankle_height_m: f64,
    /// Heel to toe tip.
    pub foot_m: f64,
    /// Distance between the hip joint centres.
    pub hip_width_m: f64,
    /// Distance between the shoulder joint centres.
    pub shoulder_width_m: f64,
    /// Shoulder joint to elbow.
    pub upper_arm_m: f64,
    /// Elbow to wrist.
    pub forearm_m: f64,
    /// Wrist to finger tips.
    pub hand_m: f64,
    /// Multiplier of every girth (1 = average build; 0.8 slender, 1.3 heavy).
    pub girth: f64,
}

impl Proportions {
    /// An average adult body of the given standing height.
    pub fn from_height(height_m: f64) -> Proportions {
        let h = height_m;
        Proportions {
            height_m: h,
            thigh_m: 0.245 * h,
            shank_m: 0.246 * h,
            ankle_height_m: 0.039 * h,
            foot_m: 0.152 * h,
            hip_width_m: 0.100 * h,
            shoulder_width_m: 0.212 * h,
            upper_arm_m: 0.186 * h,
            forearm_m: 0.146 * h,
            hand_m: 0.108 * h,
            girth: 1.0,
        }
    }

    /// Checks that every length is finite and positive and that the legs leave room for a torso.
    pub fn validate(&self) -> Result<(), String> {
        let fields = [
            ("height_m", self.height_m),
            ("thigh_m", self.thigh_m),
            ("shank_m", self.shank_m),
            ("ankle_height_m", self.ankle_height_m),
            ("foot_m", self.foot_m),
            ("hip_width_m", self.hip_width_m),
            ("shoulder_width_m", self.shoulder_width_m),
            ("upper_arm_m", self.upper_arm_m),
            ("forearm_m", self.forearm_m),
            ("hand_m", self.hand_m),
            ("girth", self.girth),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a positive number, got {v}"));
            }
        }
        if self.torso_m() < 0.2 * self.height_m {
            return Err(format!(
                "legs of {:.3} m leave no torso in a body {:.3} m tall",
                self.ankle_height_m + self.shank_m + self.thigh_m,
                self.height_m
            ));
        }
        if !(0.5..=2.0).contains(&self.girth) {
            return Err(format!("girth must be within 0.5–2.0, got {}", self.girth));
        }
        Ok(())
    }

    /// Hip joint height above the floor in the rest pose.
    pub fn hip_joint_height_m(&self) -> f64 {
        self.ankle_height_m + self.shank_m + self.thigh_m
    }

    /// Hip joints to the top of the head.
    fn torso_m(&self) -> f64 {
        self.height_m - self.hip_joint_height_m()
    }
}

impl Default for Proportions {
    fn default() -> Self {
        Proportions::from_height(1.70)
    }
}

/// Shares of the hip-joint-to-head-top distance taken by each link of the trunk, from the pelvis up
/// (Drillis & Contini: hip joint 0.530 H, pelvis centre 0.555 H, chest 0.76 H, neck base 0.845 H,
/// skull base 0.91 H, head top 1.0 H).
const TRUNK: [f64; 6] = [0.025, 0.065, 0.070, 0.070, 0.085, 0.065];
/// The head: skull base to the top of the head.
const HEAD: f64 = 0.090;
const TRUNK_TOTAL: f64 = 0.025 + 0.065 + 0.070 + 0.070 + 0.085 + 0.065 + 0.090;
/// The clavicle's sternal end relative to the chest joint, as shares of height (x out, z up).
const CLAVICLE: [f64; 2] = [0.012, 0.045];

/// The skeleton of a body with these proportions, in its T-pose (every channel zero): the root `Hips`
/// has six channels (position in metres, then `Zrotation Xrotation Yrotation` in degrees), every other
/// joint but the End Sites `Zrotation Xrotation Yrotation`. Lengths come out exactly as given; the
/// trunk is shared out so that the top of the head is at `height_m`.
pub fn body_skeleton(p: &Proportions) -> Skeleton {
    let s = p.torso_m() / TRUNK_TOTAL;
    let h = p.height_m;
    let hip_x = p.hip_width_m / 2.0;
    let clav = [CLAVICLE[0] * h, CLAVICLE[1] * h];
    let arm_x = (p.shoulder_width_m / 2.0 - clav[0]).max(0.01);
    // Ball of the foot: three quarters of the foot ahead of the heel, the ankle a quarter.
    let ball = 0.5 * p.foot_m;
    let toe = 0.25 * p.foot_m;
    let z = |v: f64| [0.0, 0.0, v];
    let rot = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
    let root = [
        Channel::Xposition,
        Channel::Yposition,
        Channel::Zposition,
        Channel::Zrotation,
        Channel::Xrotation,
        Channel::Yrotation,
    ];
    let mut joints: Vec<(String, Option<usize>, [f64; 3])> = vec![(
        "Hips".into(),
        None,
        z(p.hip_joint_height_m() + TRUNK[0] * s),
    )];
    for (side, x) in [("Left", hip_x), ("Right", -hip_x)] {
        let base = joints.len();
        joints.push((format!("{side}UpLeg"), Some(0), [x, 0.0, -TRUNK[0] * s]));
        joints.push((format!("{side}Leg"), Some(base), z(-p.thigh_m)));
        joints.push((format!("{side}Foot"), Some(base + 1), z(-p.shank_m)));
        joints.push((
            format!("{side}Toe"),
            Some(base + 2),
            [0.0, -ball, -p.ankle_height_m * 0.8],
        ));
        joints.push((format!("{side}Toe_End"), Some(base + 3), [0.0, -toe, 0.0]));
    }
    joints.push(("Spine".into(), Some(0), z(TRUNK[1] * s)));
    joints.push(("Spine1".into(), Some(11), z(TRUNK[2] * s)));
    joints.push(("Spine2".into(), Some(12), z(TRUNK[3] * s)));
    joints.push(("Neck".into(), Some(13), z(TRUNK[4] * s)));
    joints.push(("Head".into(), Some(14), z(TRUNK[5] * s)));
    joints.push(("Head_End".into(), Some(15), z(HEAD * s)));
    for (side, sign) in [("Left", 1.0), ("Right", -1.0)] {
        let base = joints.len();
        joints.push((
            format!("{side}Shoulder"),
            Some(13),
            [sign * clav[0], 0.0, clav[1]],
        ));
        joints.push((format!("{side}Arm"), Some(base), [sign * arm_x, 0.0, 0.0]));
        joints.push((
            format!("{side}ForeArm"),
            Some(base + 1),
            [sign * p.upper_arm_m, 0.0, 0.0],
        ));
        joints.push((
            format!("{side}Hand"),
            Some(base + 2),
            [sign * p.forearm_m, 0.0, 0.0],
        ));
        joints.push((
            format!("{side}Hand_End"),
            Some(base + 3),
            [sign * p.hand_m, 0.0, 0.0],
        ));
    }
    debug_assert_eq!(joints.len(), joint::COUNT);
    let joints = joints
        .into_iter()
        .map(|(name, parent, offset)| {
            let end_site = name.ends_with("_End");
            Joint {
                name,
                parent,
                offset: Vector3::from(offset),
                channels: match (parent, end_site) {
                    (None, _) => root.to_vec(),
                    (_, true) => vec![],
                    _ => rot.to_vec(),
                },
                end_site,
            }
        })
        .collect();
    Skeleton::new(joints).expect("the body skeleton is a valid tree")
}

#[cfg(test)]
mod tests {
    use super::*;
    use motion::{CanonicalJoint, JointNaming, canonical_joints};

    #[test]
    fn lengths_come_out_as_given_and_the_head_top_is_at_height() {
        let p = Proportions::from_height(1.62);
        let sk = body_skeleton(&p);
        let rest = sk.rest_positions();
        assert!((rest[joint::HEAD_END].z - 1.62).abs() < 1e-12);
        let d = |a: usize, b: usize| (rest[a] - rest[b]).norm();
        assert!((d(joint::LEFT_UP_LEG, joint::LEFT_LEG) - p.thigh_m).abs() < 1e-12);
        assert!((d(joint::RIGHT_LEG, joint::RIGHT_FOOT) - p.shank_m).abs() < 1e-12);
        assert!((d(joint::LEFT_ARM, joint::RIGHT_ARM) - p.shoulder_width_m).abs() < 1e-12);
        assert!((d(joint::LEFT_FORE_ARM, joint::LEFT_HAND) - p.forearm_m).abs() < 1e-12);
        assert!((rest[joint::LEFT_FOOT].z - p.ankle_height_m).abs() < 1e-12);
        // T-pose: arms along ±X, the left arm on +X, the toes ahead (−Y).
        assert!(rest[joint::LEFT_HAND].x > 0.5 && rest[joint::RIGHT_HAND].x < -0.5);
        assert!(rest[joint::LEFT_TOE_END].y < -0.1);
        assert!(p.validate().is_ok());
    }

    #[test]
    fn every_joint_but_the_end_sites_maps_to_a_canonical_joint() {
        let sk = body_skeleton(&Proportions::default());
        let names: Vec<&str> = sk.joints().iter().map(|j| j.name.as_str()).collect();
        assert_eq!(
            JointNaming::guess(names.iter().copied()),
            Some(JointNaming::Lafan1)
        );
        let map = canonical_joints(&sk, JointNaming::Lafan1);
        assert_eq!(map[joint::HEAD_END], Some(CanonicalJoint::HeadTop));
        assert_eq!(map[joint::LEFT_HAND], Some(CanonicalJoint::LeftWrist));
        let idx = motion::humaneva_indices(&sk, JointNaming::Lafan1);
        assert!(idx.iter().all(Option::is_some), "{idx:?}");
    }

    #[test]
    fn bad_proportions_are_refused_with_the_field_named() {
        let p = Proportions {
            forearm_m: f64::NAN,
            ..Proportions::default()
        };
        assert!(p.validate().unwrap_err().contains("forearm_m"));
        let p = Proportions {
            thigh_m: 1.2,
            ..Proportions::default()
        };
        assert!(p.validate().unwrap_err().contains("no torso"));
    }
}
