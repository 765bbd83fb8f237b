//! The canonical joint vocabulary every later stage (pose estimation, Laban, evaluation) speaks, and the
//! name maps from the skeleton conventions archives use: CMU, Mixamo, LAFAN1, Kinect v2, OpenPose
//! BODY_25 / BODY_25B, HALPE_26, COCO_17 and the 15 HumanEva joints.
//!
//! Canonical joints are joint *centres* (a BVH `LeftUpLeg` is the left hip, `LeftForeArm` the elbow),
//! plus the surface landmarks 2D detectors report (eyes, ears, toes, heels, head top).

use serde::{Deserialize, Serialize};

macro_rules! canonical {
    ($($v:ident = $s:literal),* $(,)?) => {
        /// A joint of the canonical set.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        #[serde(rename_all = "snake_case")]
        pub enum CanonicalJoint { $(#[doc = $s] $v),* }

        impl CanonicalJoint {
            /// Every canonical joint, in declaration order.
            pub const ALL: &'static [CanonicalJoint] = &[$(CanonicalJoint::$v),*];
            /// The snake_case name used in JSON and in the query language.
            pub fn name(self) -> &'static str { match self { $(CanonicalJoint::$v => $s),* } }
        }
    };
}

canonical! {
    Pelvis = "pelvis", SpineLower = "spine_lower", SpineMid = "spine_mid", SpineUpper = "spine_upper",
    Neck = "neck", Head = "head", HeadTop = "head_top",
    Nose = "nose", LeftEye = "left_eye", RightEye = "right_eye", LeftEar = "left_ear", RightEar = "right_ear",
    LeftClavicle = "left_clavicle", LeftShoulder = "left_shoulder", LeftElbow = "left_elbow",
    LeftWrist = "left_wrist", LeftHand = "left_hand", LeftHandTip = "left_hand_tip", LeftThumb = "left_thumb",
    RightClavicle = "right_clavicle", RightShoulder = "right_shoulder", RightElbow = "right_elbow",
    RightWrist = "right_wrist", RightHand = "right_hand", RightHandTip = "right_hand_tip",
    RightThumb = "right_thumb",
    LeftHip = "left_hip", LeftKnee = "left_knee", LeftAnkle = "left_ankle", LeftFoot = "left_foot",
    LeftToe = "left_toe", LeftBigToe = "left_big_toe", LeftSmallToe = "left_small_toe", LeftHeel = "left_heel",
    RightHip = "right_hip", RightKnee = "right_knee", RightAnkle = "right_ankle", RightFoot = "right_foot",
    RightToe = "right_toe", RightBigToe = "right_big_toe", RightSmallToe = "right_small_toe",
    RightHeel = "right_heel",
}

use CanonicalJoint as C;

/// The 15 HumanEva evaluation joints, in the order evaluation tables list them.
pub const HUMANEVA_15: [CanonicalJoint; 15] = [
    C::Pelvis,
    C::LeftHip,
    C::LeftKnee,
    C::LeftAnkle,
    C::RightHip,
    C::RightKnee,
    C::RightAnkle,
    C::LeftShoulder,
    C::LeftElbow,
    C::LeftWrist,
    C::RightShoulder,
    C::RightElbow,
    C::RightWrist,
    C::Neck,
    C::HeadTop,
];

/// A skeleton naming convention.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointNaming {
    /// CMU mocap: the cgspeed BVH names and the original ASF bone names.
    Cmu,
    /// Mixamo rigs (`mixamorig:Hips`, …); the prefix is optional.
    Mixamo,
    /// Ubisoft LAFAN1 BVH.
    Lafan1,
    /// Kinect v2 body tracking (25 joints, `JointType` order).
    KinectV2,
    /// OpenPose BODY_25.
    Body25,
    /// OpenPose experimental BODY_25B.
    Body25B,
    /// HALPE 26 (AlphaPose, RTMPose body26).
    Halpe26,
    /// COCO 17 keypoints.
    Coco17,
    /// HumanEva 15 virtual markers.
    HumanEva15,
}

const COCO_17: [CanonicalJoint; 17] = [
    C::Nose,
    C::LeftEye,
    C::RightEye,
    C::LeftEar,
    C::RightEar,
    C::LeftShoulder,
    C::RightShoulder,
    C::LeftElbow,
    C::RightElbow,
    C::LeftWrist,
    C::RightWrist,
    C::LeftHip,
    C::RightHip,
    C::LeftKnee,
    C::RightKnee,
    C::LeftAnkle,
    C::RightAnkle,
];

const HALPE_26: [CanonicalJoint; 26] = [
    C::Nose,
    C::LeftEye,
    C::RightEye,
    C::LeftEar,
    C::RightEar,
    C::LeftShoulder,
    C::RightShoulder,
    C::LeftElbow,
    C::RightElbow,
    C::LeftWrist,
    C::RightWrist,
    C::LeftHip,
    C::RightHip,
    C::LeftKnee,
    C::RightKnee,
    C::LeftAnkle,
    C::RightAnkle,
    C::HeadTop,
    C::Neck,
    C::Pelvis,
    C::LeftBigToe,
    C::RightBigToe,
    C::LeftSmallToe,
    C::RightSmallToe,
    C::LeftHeel,
    C::RightHeel,
];

const BODY_25: [CanonicalJoint; 25] = [
    C::Nose,
    C::Neck,
    C::RightShoulder,
    C::RightElbow,
    C::RightWrist,
    C::LeftShoulder,
    C::LeftElbow,
    C::LeftWrist,
    C::Pelvis, // MidHip
    C::RightHip,
    C::RightKnee,
    C::RightAnkle,
    C::LeftHip,
    C::LeftKnee,
    C::LeftAnkle,
    C::RightEye,
    C::LeftEye,
    C::RightEar,
    C::LeftEar,
    C::LeftBigToe,
    C::LeftSmallToe,
    C::LeftHeel,
    C::RightBigToe,
    C::RightSmallToe,
    C::RightHeel,
];

const BODY_25B: [CanonicalJoint; 25] = [
    C::Nose,
    C::LeftEye,
    C::RightEye,
    C::LeftEar,
    C::RightEar,
    C::LeftShoulder,
    C::RightShoulder,
    C::LeftElbow,
    C::RightElbow,
    C::LeftWrist,
    C::RightWrist,
    C::LeftHip,
    C::RightHip,
    C::LeftKnee,
    C::RightKnee,
    C::LeftAnkle,
    C::RightAnkle,
    C::Neck, // UpperNeck
    C::HeadTop,
    C::LeftBigToe,
    C::LeftSmallToe,
    C::LeftHeel,
    C::RightBigToe,
    C::RightSmallToe,
    C::RightHeel,
];

const KINECT_V2: [CanonicalJoint; 25] = [
    C::Pelvis,   // SpineBase
    C::SpineMid, // SpineMid
    C::Neck,     // Neck
    C::Head,     // Head
    C::LeftShoulder,
    C::LeftElbow,
    C::LeftWrist,
    C::LeftHand,
    C::RightShoulder,
    C::RightElbow,
    C::RightWrist,
    C::RightHand,
    C::LeftHip,
    C::LeftKnee,
    C::LeftAnkle,
    C::LeftFoot,
    C::RightHip,
    C::RightKnee,
    C::RightAnkle,
    C::RightFoot,
    C::SpineUpper, // SpineShoulder
    C::LeftHandTip,
    C::LeftThumb,
    C::RightHandTip,
    C::RightThumb,
];

/// Kinect v2 joint names in `JointType` order (as the SDK and LabanotationSuite spell them).
pub const KINECT_V2_NAMES: [&str; 25] = [
    "SpineBase",
    "SpineMid",
    "Neck",
    "Head",
    "ShoulderLeft",
    "ElbowLeft",
    "WristLeft",
    "HandLeft",
    "ShoulderRight",
    "ElbowRight",
    "WristRight",
    "HandRight",
    "HipLeft",
    "KneeLeft",
    "AnkleLeft",
    "FootLeft",
    "HipRight",
    "KneeRight",
    "AnkleRight",
    "FootRight",
    "SpineShoulder",
    "HandTipLeft",
    "ThumbLeft",
    "HandTipRight",
    "ThumbRight",
];

const CMU: &[(&str, CanonicalJoint)] = &[
    // cgspeed BVH names
    ("Hips", C::Pelvis),
    ("LeftUpLeg", C::LeftHip),
    ("LeftLeg", C::LeftKnee),
    ("LeftFoot", C::LeftAnkle),
    ("LeftToeBase", C::LeftToe),
    ("RightUpLeg", C::RightHip),
    ("RightLeg", C::RightKnee),
    ("RightFoot", C::RightAnkle),
    ("RightToeBase", C::RightToe),
    ("LowerBack", C::SpineLower),
    ("Spine", C::SpineMid),
    ("Spine1", C::SpineUpper),
    ("Neck", C::Neck),
    ("Head", C::Head),
    ("LeftShoulder", C::LeftClavicle),
    ("LeftArm", C::LeftShoulder),
    ("LeftForeArm", C::LeftElbow),
    ("LeftHand", C::LeftWrist),
    ("LThumb", C::LeftThumb),
    ("RightShoulder", C::RightClavicle),
    ("RightArm", C::RightShoulder),
    ("RightForeArm", C::RightElbow),
    ("RightHand", C::RightWrist),
    ("RThumb", C::RightThumb),
    // Orchesis names a BVH End Site `<parent>_End`; the head's is the top of the head.
    ("Head_End", C::HeadTop),
    // ASF/AMC bone names: a bone's name maps to the joint at its proximal end.
    ("root", C::Pelvis),
    ("lfemur", C::LeftHip),
    ("ltibia", C::LeftKnee),
    ("lfoot", C::LeftAnkle),
    ("ltoes", C::LeftToe),
    ("rfemur", C::RightHip),
    ("rtibia", C::RightKnee),
    ("rfoot", C::RightAnkle),
    ("rtoes", C::RightToe),
    ("lowerback", C::SpineLower),
    ("upperback", C::SpineMid),
    ("thorax", C::SpineUpper),
    ("lowerneck", C::Neck),
    ("head", C::Head),
    ("lclavicle", C::LeftClavicle),
    ("lhumerus", C::LeftShoulder),
    ("lradius", C::LeftElbow),
    ("lwrist", C::LeftWrist),
    ("lhand", C::LeftHand),
    ("lthumb", C::LeftThumb),
    ("rclavicle", C::RightClavicle),
    ("rhumerus", C::RightShoulder),
    ("rradius", C::RightElbow),
    ("rwrist", C::RightWrist),
    ("rhand", C::RightHand),
    ("rthumb", C::RightThumb),
];

const MIXAMO: &[(&str, CanonicalJoint)] = &[
    ("Hips", C::Pelvis),
    ("Spine", C::SpineLower),
    ("Spine1", C::SpineMid),
    ("Spine2", C::SpineUpper),
    ("Neck", C::Neck),
    ("Head", C::Head),
    ("HeadTop_End", C::HeadTop),
    ("LeftShoulder", C::LeftClavicle),
    ("LeftArm", C::LeftShoulder),
    ("LeftForeArm", C::LeftElbow),
    ("LeftHand", C::LeftWrist),
    ("LeftHandThumb1", C::LeftThumb),
    ("LeftHandMiddle4", C::LeftHandTip),
    ("RightShoulder", C::RightClavicle),
    ("RightArm", C::RightShoulder),
    ("RightForeArm", C::RightElbow),
    ("RightHand", C::RightWrist),
    ("RightHandThumb1", C::RightThumb),
    ("RightHandMiddle4", C::RightHandTip),
    ("LeftUpLeg", C::LeftHip),
    ("LeftLeg", C::LeftKnee),
    ("LeftFoot", C::LeftAnkle),
    ("LeftToeBase", C::LeftFoot),
    ("LeftToe_End", C::LeftToe),
    ("RightUpLeg", C::RightHip),
    ("RightLeg", C::RightKnee),
    ("RightFoot", C::RightAnkle),
    ("RightToeBase", C::RightFoot),
    ("RightToe_End", C::RightToe),
];

const LAFAN1: &[(&str, CanonicalJoint)] = &[
    ("Hips", C::Pelvis),
    ("LeftUpLeg", C::LeftHip),
    ("LeftLeg", C::LeftKnee),
    ("LeftFoot", C::LeftAnkle),
    ("LeftToe", C::LeftToe),
    ("RightUpLeg", C::RightHip),
    ("RightLeg", C::RightKnee),
    ("RightFoot", C::RightAnkle),
    ("RightToe", C::RightToe),
    ("Spine", C::SpineLower),
    ("Spine1", C::SpineMid),
    ("Spine2", C::SpineUpper),
    ("Neck", C::Neck),
    ("Head", C::Head),
    ("Head_End", C::HeadTop),
    ("LeftShoulder", C::LeftClavicle),
    ("LeftArm", C::LeftShoulder),
    ("LeftForeArm", C::LeftElbow),
    ("LeftHand", C::LeftWrist),
    ("RightShoulder", C::RightClavicle),
    ("RightArm", C::RightShoulder),
    ("RightForeArm", C::RightElbow),
    ("RightHand", C::RightWrist),
];

const HUMANEVA_NAMES: [&str; 15] = [
    "pelvis",
    "lhip",
    "lknee",
    "lankle",
    "rhip",
    "rknee",
    "rankle",
    "lshoulder",
    "lelbow",
    "lwrist",
    "rshoulder",
    "relbow",
    "rwrist",
    "neck",
    "headtop",
];

const BODY25_NAMES: [&str; 25] = [
    "Nose",
    "Neck",
    "RShoulder",
    "RElbow",
    "RWrist",
    "LShoulder",
    "LElbow",
    "LWrist",
    "MidHip",
    "RHip",
    "RKnee",
    "RAnkle",
    "LHip",
    "LKnee",
    "LAnkle",
    "REye",
    "LEye",
    "REar",
    "LEar",
    "LBigToe",
    "LSmallToe",
    "LHeel",
    "RBigToe",
    "RSmallToe",
    "RHeel",
];

impl JointNaming {
    /// The keypoint layout by index, for detector formats whose files carry no names
    /// (BODY_25, BODY_25B, HALPE_26, COCO_17, Kinect v2, HumanEva 15); `None` for name-based rigs.
    pub fn keypoint_layout(self) -> Option<&'static [CanonicalJoint]> {
        match self {
            JointNaming::Coco17 => Some(&COCO_17),
            JointNaming::Halpe26 => Some(&HALPE_26),
            JointNaming::Body25 => Some(&BODY_25),
            JointNaming::Body25B => Some(&BODY_25B),
            JointNaming::KinectV2 => Some(&KINECT_V2),
            JointNaming::HumanEva15 => Some(&HUMANEVA_15),
            JointNaming::Cmu | JointNaming::Mixamo | JointNaming::Lafan1 => None,
        }
    }

    /// Maps a joint name in this convention to the canonical joint (ASCII case-insensitive;
    /// a `mixamorig:`-style namespace prefix is ignored for Mixamo).
    pub fn canonical(self, name: &str) -> Option<CanonicalJoint> {
        let name = name.trim();
        let lookup = |table: &[(&str, CanonicalJoint)], n: &str| {
            table
                .iter()
                .find(|(k, _)| k.eq_ignore_ascii_case(n))
                .map(|&(_, c)| c)
        };
        let by_index = |names: &[&str], layout: &[CanonicalJoint], n: &str| {
            names
                .iter()
                .position(|k| k.eq_ignore_ascii_case(n))
                .map(|i| layout[i])
        };
        match self {
            JointNaming::Cmu => lookup(CMU, name),
            JointNaming::Mixamo => {
                let bare = name.rsplit_once(':').map_or(name, |(_, b)| b);
                lookup(MIXAMO, bare)
            }
            JointNaming::Lafan1 => lookup(LAFAN1, name),
            JointNaming::KinectV2 => by_index(&KINECT_V2_NAMES, &KINECT_V2, name),
            JointNaming::Body25 => by_index(&BODY25_NAMES, &BODY_25, name),
            JointNaming::HumanEva15 => by_index(&HUMANEVA_NAMES, &HUMANEVA_15, name),
            JointNaming::Body25B | JointNaming::Halpe26 | JointNaming::Coco17 => {
                // These files carry no names; accept the canonical names themselves.
                let layout = self.keypoint_layout()?;
                layout
                    .iter()
                    .copied()
                    .find(|c| c.name().eq_ignore_ascii_case(name))
            }
        }
    }

    /// Guesses the naming convention of a name-based skeleton from its joint names: the convention that
    /// maps the most names wins (ties go to the earlier of Mixamo, LAFAN1, CMU).
    pub fn guess<'a>(names: impl IntoIterator<Item = &'a str> + Clone) -> Option<JointNaming> {
        let candidates = [
            JointNaming::Mixamo,
            JointNaming::Lafan1,
            JointNaming::Cmu,
            JointNaming::KinectV2,
        ];
        let mut best: Option<(usize, JointNaming)> = None;
        for c in candidates {
            let hits = names
                .clone()
                .into_iter()
                .filter(|n| c.canonical(n).is_some())
                .count();
            let prefixed = names
                .clone()
                .into_iter()
                .any(|n| n.starts_with("mixamorig"));
            let hits = if c == JointNaming::Mixamo && prefixed {
                hits + 1000
            } else {
                hits
            };
            if hits > 0 && best.is_none_or(|(b, _)| hits > b) {
                best = Some((hits, c));
            }
        }
        best.map(|(_, c)| c)
    }
}

/// For each joint of `skeleton`, its canonical joint under `naming` (by name; for index-based
/// layouts by position when the skeleton has exactly the layout's joint count). Each canonical joint
/// is assigned at most once (the first match wins).
pub fn canonical_joints(
    skeleton: &crate::Skeleton,
    naming: JointNaming,
) -> Vec<Option<CanonicalJoint>> {
    let joints = skeleton.joints();
    let mut out: Vec<Option<CanonicalJoint>> = match naming.keypoint_layout() {
        Some(layout) if layout.len() == joints.len() => layout.iter().copied().map(Some).collect(),
        _ => joints.iter().map(|j| naming.canonical(&j.name)).collect(),
    };
    let mut seen = std::collections::HashSet::new();
    for c in out.iter_mut() {
        if let Some(j) = *c
            && !seen.insert(j)
        {
            *c = None;
        }
    }
    out
}

/// Index of each of the 15 HumanEva joints in `skeleton` (`None` where the convention lacks it).
pub fn humaneva_indices(skeleton: &crate::Skeleton, naming: JointNaming) -> [Option<usize>; 15] {
    let map = canonical_joints(skeleton, naming);
    HUMANEVA_15.map(|h| map.iter().position(|c| *c == Some(h)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_convention_covers_humaneva_except_where_it_lacks_the_landmark() {
        // Detectors without a head-top or pelvis landmark cannot give all 15; the rest must.
        for (naming, missing) in [
            (JointNaming::Halpe26, 0),
            (JointNaming::Body25B, 1),  // no pelvis
            (JointNaming::Body25, 1),   // no head top
            (JointNaming::Coco17, 3),   // no pelvis, neck, head top
            (JointNaming::KinectV2, 1), // no head top
            (JointNaming::HumanEva15, 0),
        ] {
            let layout = naming.keypoint_layout().unwrap();
            let absent = HUMANEVA_15.iter().filter(|j| !layout.contains(j)).count();
            assert_eq!(absent, missing, "{naming:?}");
        }
    }

    #[test]
    fn humaneva_from_a_cmu_like_bvh_skeleton() {
        use crate::{Joint, Skeleton};
        let names = [
            "Hips",
            "LeftUpLeg",
            "LeftLeg",
            "LeftFoot",
            "RightUpLeg",
            "RightLeg",
            "RightFoot",
            "Spine",
            "Neck",
            "Head",
            "Head_End",
            "LeftArm",
            "LeftForeArm",
            "LeftHand",
            "RightArm",
            "RightForeArm",
            "RightHand",
        ];
        let joints = names
            .iter()
            .enumerate()
            .map(|(i, n)| Joint {
                name: (*n).into(),
                parent: if i == 0 { None } else { Some(0) },
                offset: nalgebra::Vector3::zeros(),
                channels: vec![],
                end_site: *n == "Head_End",
            })
            .collect();
        let sk = Skeleton::new(joints).unwrap();
        let idx = humaneva_indices(&sk, JointNaming::Cmu);
        assert!(idx.iter().all(Option::is_some), "{idx:?}");
        assert_eq!(idx[14], Some(10)); // head top = the head's End Site
        assert_eq!(idx[0], Some(0));
    }

    #[test]
    fn name_maps() {
        assert_eq!(
            JointNaming::Mixamo.canonical("mixamorig:LeftForeArm"),
            Some(C::LeftElbow)
        );
        assert_eq!(
            JointNaming::Cmu.canonical("lhumerus"),
            Some(C::LeftShoulder)
        );
        assert_eq!(JointNaming::Lafan1.canonical("RightToe"), Some(C::RightToe));
        assert_eq!(
            JointNaming::KinectV2.canonical("SpineShoulder"),
            Some(C::SpineUpper)
        );
        assert_eq!(JointNaming::Body25.canonical("MidHip"), Some(C::Pelvis));
        assert_eq!(
            JointNaming::Coco17.canonical("left_ankle"),
            Some(C::LeftAnkle)
        );
        assert_eq!(JointNaming::Cmu.canonical("nonsense"), None);
        let names = ["mixamorig:Hips", "mixamorig:Spine"];
        assert_eq!(
            JointNaming::guess(names.iter().copied()),
            Some(JointNaming::Mixamo)
        );
    }

    #[test]
    fn layouts_have_documented_sizes_and_no_duplicates() {
        for (n, size) in [
            (JointNaming::Coco17, 17),
            (JointNaming::Halpe26, 26),
            (JointNaming::Body25, 25),
            (JointNaming::Body25B, 25),
            (JointNaming::KinectV2, 25),
        ] {
            let l = n.keypoint_layout().unwrap();
            assert_eq!(l.len(), size);
            let mut s = l.to_vec();
            s.sort();
            s.dedup();
            assert_eq!(s.len(), size, "{n:?} has duplicates");
        }
    }
}
