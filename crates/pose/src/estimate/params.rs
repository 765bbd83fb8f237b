//! The search space of the tracker: a reduced set of pose parameters (30 of the body skeleton's 69
//! channels) and how each one writes into a channel frame, with its limits, its first diffusion
//! step and the body part it belongs to.
//!
//! The reduction is anatomical, not a tuning: the three spine joints bend together (each takes a
//! third), wrists, toes and clavicles stay at rest (they move no HumanEva joint and barely change a
//! silhouette at the working resolution), the knee and elbow are hinges and the forearm's twist is
//! left out (it turns the hand about the forearm's own axis, invisible to silhouettes).

use motion::Skeleton;

use crate::body::BodyModel;
use crate::skeleton::joint as J;

/// The parts of the hierarchical search, in search order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Part {
    /// Pelvis position and orientation, and the spine's bend.
    Torso,
    /// Left hip, knee and ankle.
    LeftLeg,
    /// Right hip, knee and ankle.
    RightLeg,
    /// Left shoulder (arm) and elbow.
    LeftArm,
    /// Right shoulder (arm) and elbow.
    RightArm,
    /// Neck turn and head nod and tilt.
    Head,
}

impl Part {
    /// Every part, in the order the hierarchical search visits them: the torso first (everything
    /// hangs from it), then the limbs, then the head.
    pub const ALL: [Part; 6] = [
        Part::Torso,
        Part::LeftLeg,
        Part::RightLeg,
        Part::LeftArm,
        Part::RightArm,
        Part::Head,
    ];

    /// Name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Part::Torso => "torso",
            Part::LeftLeg => "left_leg",
            Part::RightLeg => "right_leg",
            Part::LeftArm => "left_arm",
            Part::RightArm => "right_arm",
            Part::Head => "head",
        }
    }

    /// The joint whose world position best summarises where this part is (KLD-sampling's key).
    pub fn end_joint(self) -> usize {
        match self {
            Part::Torso => J::SPINE2,
            Part::LeftLeg => J::LEFT_FOOT,
            Part::RightLeg => J::RIGHT_FOOT,
            Part::LeftArm => J::LEFT_HAND,
            Part::RightArm => J::RIGHT_HAND,
            Part::Head => J::HEAD_END,
        }
    }
}

/// One search parameter.
#[derive(Debug, Clone)]
pub struct Dof {
    /// What it is, for reports (`"left_knee.x"`).
    pub name: String,
    /// The part it belongs to.
    pub part: Part,
    /// Channel indices it writes, each with the factor it is multiplied by.
    pub channels: Vec<(usize, f64)>,
    /// Lowest and highest value (degrees, or metres for the root position).
    pub lo: f64,
    /// See `lo`.
    pub hi: f64,
    /// Standard deviation of the first diffusion step between frames (degrees or metres).
    pub sigma: f64,
}

/// The search space over one body.
#[derive(Debug, Clone)]
pub struct Space {
    dofs: Vec<Dof>,
    /// The channel frame every parameter vector starts from (the rest pose).
    base: Vec<f64>,
}

impl Space {
    /// The 30-parameter space of `body`.
    pub fn new(body: &BodyModel) -> Space {
        let sk = body.skeleton();
        let limits = body.limits();
        let mut dofs = Vec::new();
        // Channel index of joint j's rotation about `axis` (channels are Z X Y for every rotating
        // joint; the root has three positions first).
        let rot = |sk: &Skeleton, j: usize, axis: usize| -> usize {
            let start = sk.channel_start(j) + if j == J::HIPS { 3 } else { 0 };
            start
                + match axis {
                    2 => 0,
                    0 => 1,
                    _ => 2,
                }
        };
        let axis_name = ["x", "y", "z"];
        let inf = f64::INFINITY;
        for (k, sigma) in [(0usize, 0.05), (1, 0.05), (2, 0.03)] {
            dofs.push(Dof {
                name: format!("root.p{}", axis_name[k]),
                part: Part::Torso,
                channels: vec![(sk.channel_start(J::HIPS) + k, 1.0)],
                lo: -inf,
                hi: inf,
                sigma,
            });
        }
        for (axis, sigma) in [(2usize, 8.0), (0, 4.0), (1, 4.0)] {
            dofs.push(Dof {
                name: format!("root.r{}", axis_name[axis]),
                part: Part::Torso,
                channels: vec![(rot(sk, J::HIPS, axis), 1.0)],
                lo: -inf,
                hi: inf,
                sigma,
            });
        }
        // The spine bends as one: each of its three joints takes a third of the angle.
        for axis in [0usize, 1, 2] {
            let l = &limits[J::SPINE];
            dofs.push(Dof {
                name: format!("spine.{}", axis_name[axis]),
                part: Part::Torso,
                channels: [J::SPINE, J::SPINE1, J::SPINE2]
                    .iter()
                    .map(|&j| (rot(sk, j, axis), 1.0 / 3.0))
                    .collect(),
                lo: 3.0 * l.min_deg[axis],
                hi: 3.0 * l.max_deg[axis],
                sigma: 4.0,
            });
        }
        let mut single = |part: Part, name: &str, j: usize, axis: usize, sigma: f64| {
            let l = &limits[j];
            dofs.push(Dof {
                name: format!("{name}.{}", axis_name[axis]),
                part,
                channels: vec![(rot(sk, j, axis), 1.0)],
                lo: l.min_deg[axis],
                hi: l.max_deg[axis],
                sigma,
            });
        };
        for (part, side, hip, knee, ankle) in [
            (
                Part::LeftLeg,
                "left",
                J::LEFT_UP_LEG,
                J::LEFT_LEG,
                J::LEFT_FOOT,
            ),
            (
                Part::RightLeg,
                "right",
                J::RIGHT_UP_LEG,
                J::RIGHT_LEG,
                J::RIGHT_FOOT,
            ),
        ] {
            single(part, &format!("{side}_hip"), hip, 0, 8.0);
            single(part, &format!("{side}_hip"), hip, 1, 6.0);
            single(part, &format!("{side}_hip"), hip, 2, 6.0);
            single(part, &format!("{side}_knee"), knee, 0, 8.0);
            single(part, &format!("{side}_ankle"), ankle, 0, 6.0);
        }
        for (part, side, arm, elbow) in [
            (Part::LeftArm, "left", J::LEFT_ARM, J::LEFT_FORE_ARM),
            (Part::RightArm, "right", J::RIGHT_ARM, J::RIGHT_FORE_ARM),
        ] {
            single(part, &format!("{side}_shoulder"), arm, 0, 10.0);
            single(part, &format!("{side}_shoulder"), arm, 1, 10.0);
            single(part, &format!("{side}_shoulder"), arm, 2, 10.0);
            single(part, &format!("{side}_elbow"), elbow, 2, 10.0);
        }
        single(Part::Head, "neck", J::NECK, 2, 6.0);
        single(Part::Head, "head", J::HEAD, 0, 6.0);
        single(Part::Head, "head", J::HEAD, 1, 4.0);
        Space {
            dofs,
            base: body.rest_frame(),
        }
    }

    /// The parameters.
    pub fn dofs(&self) -> &[Dof] {
        &self.dofs
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.dofs.len()
    }

    /// Whether there are none (never, for a body).
    pub fn is_empty(&self) -> bool {
        self.dofs.is_empty()
    }

    /// Indices of the parameters of `part`.
    pub fn of_part(&self, part: Part) -> Vec<usize> {
        (0..self.dofs.len())
            .filter(|&i| self.dofs[i].part == part)
            .collect()
    }

    /// Writes the channel frame of parameters `x` into `frame` (resized to the skeleton's channels).
    pub fn to_frame(&self, x: &[f64], frame: &mut Vec<f64>) {
        frame.clear();
        frame.extend_from_slice(&self.base);
        for (d, &v) in self.dofs.iter().zip(x) {
            for &(c, f) in &d.channels {
                frame[c] = self.base[c] + f * v;
            }
        }
    }

    /// The parameters of a channel frame: each parameter read from its first channel (the spine's
    /// share undone). The inverse of [`Space::to_frame`] on frames it produced.
    pub fn from_frame(&self, frame: &[f64]) -> Vec<f64> {
        self.dofs
            .iter()
            .map(|d| {
                let (c, f) = d.channels[0];
                (frame[c] - self.base[c]) / f
            })
            .collect()
    }

    /// Clamps every parameter into its limits.
    pub fn clamp(&self, x: &mut [f64]) {
        for (d, v) in self.dofs.iter().zip(x.iter_mut()) {
            *v = v.clamp(d.lo, d.hi);
        }
    }

    /// Parameters of the rest pose (all zero: the rest frame is the base).
    pub fn rest(&self) -> Vec<f64> {
        vec![0.0; self.dofs.len()]
    }

    /// `x` with part `to` in the pose of part `from` mirrored in the pelvis's sagittal plane (the
    /// arms or the legs; see [`Space::exchange_legs`] for the signs); `from` and the rest stay.
    /// Clamped into the limits.
    pub fn mirror_onto(&self, x: &[f64], from: Part, to: Part) -> Vec<f64> {
        let mut y = x.to_vec();
        for (&f, &t) in self.of_part(from).iter().zip(&self.of_part(to)) {
            debug_assert_eq!(
                self.dofs[f].name.split_once('_').map(|p| p.1),
                self.dofs[t].name.split_once('_').map(|p| p.1)
            );
            y[t] = self.mirror_sign(f) * x[f];
        }
        self.clamp(&mut y);
        y
    }

    /// `x` with the legs exchanged: the left leg takes the right leg's pose mirrored in the
    /// pelvis's sagittal plane and the other way round; torso, arms and head stay. The skeleton's
    /// sides differ by the sign of the lateral axis x, so mirroring keeps a rotation about x (a
    /// hip's or knee's flexion) and negates one about y or z. Clamped into the limits.
    pub fn exchange_legs(&self, x: &[f64]) -> Vec<f64> {
        let mut y = x.to_vec();
        let left = self.of_part(Part::LeftLeg);
        let right = self.of_part(Part::RightLeg);
        for (&l, &r) in left.iter().zip(&right) {
            debug_assert_eq!(
                self.dofs[l].name.trim_start_matches("left_"),
                self.dofs[r].name.trim_start_matches("right_")
            );
            let sign = self.mirror_sign(l);
            y[l] = sign * x[r];
            y[r] = sign * x[l];
        }
        self.clamp(&mut y);
        y
    }

    /// How parameter `d` of a limb maps onto the other side's: the skeleton's sides differ by the
    /// sign of the lateral axis x, so a rotation about x is kept and one about y or z negated.
    fn mirror_sign(&self, d: usize) -> f64 {
        if self.dofs[d].name.ends_with(".x") {
            1.0
        } else {
            -1.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Proportions;

    #[test]
    fn parameters_round_trip_through_frames_and_cover_every_part() {
        let body = BodyModel::new(&Proportions::default()).unwrap();
        let space = Space::new(&body);
        assert_eq!(space.len(), 30);
        for part in Part::ALL {
            assert!(!space.of_part(part).is_empty(), "{part:?}");
        }
        let x: Vec<f64> = (0..space.len()).map(|i| 0.1 * i as f64 - 1.0).collect();
        let mut frame = Vec::new();
        space.to_frame(&x, &mut frame);
        assert_eq!(frame.len(), body.skeleton().channel_count());
        let back = space.from_frame(&frame);
        for (a, b) in x.iter().zip(&back) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        // Limits are the body's: a knee cannot bend forward.
        let knee = space
            .dofs()
            .iter()
            .position(|d| d.name == "left_knee.x")
            .unwrap();
        let mut y = space.rest();
        y[knee] = -90.0;
        space.clamp(&mut y);
        assert!(y[knee] >= -5.0);
    }

    #[test]
    fn exchanging_the_legs_and_mirroring_an_arm_put_each_on_the_other_side() {
        let body = BodyModel::new(&Proportions::default()).unwrap();
        let space = Space::new(&body);
        let at = |name: &str| space.dofs().iter().position(|d| d.name == name).unwrap();
        let mut x = space.rest();
        // A turned, tilted pelvis; a kick forward and out with the left leg, the right knee bent.
        x[at("root.rz")] = 40.0;
        x[at("root.rx")] = 5.0;
        for (name, v) in [
            ("left_hip.x", -35.0),
            ("left_hip.y", 10.0),
            ("left_hip.z", -12.0),
            ("left_knee.x", 20.0),
            ("left_ankle.x", 10.0),
            ("right_hip.x", -10.0),
            ("right_hip.y", -4.0),
            ("right_hip.z", 6.0),
            ("right_knee.x", 45.0),
            ("right_ankle.x", -5.0),
            ("left_shoulder.x", 30.0),
            ("left_shoulder.z", -40.0),
            ("left_elbow.z", -30.0),
        ] {
            x[at(name)] = v;
        }
        let mut within = x.clone();
        space.clamp(&mut within);
        assert_eq!(within, x, "the test pose is within the limits");
        // Joint positions in the pelvis's frame.
        let local = |x: &[f64]| {
            let mut frame = Vec::new();
            space.to_frame(x, &mut frame);
            let fk = body.skeleton().forward_kinematics(&frame);
            let pelvis = fk[J::HIPS].inverse();
            fk.iter()
                .map(|t| pelvis.transform_point(&t.translation.vector.into()).coords)
                .collect::<Vec<_>>()
        };
        let y = space.exchange_legs(&x);
        let (before, after) = (local(&x), local(&y));
        let mirrored = |v: &nalgebra::Vector3<f64>| nalgebra::Vector3::new(-v.x, v.y, v.z);
        for (l, r) in [
            (J::LEFT_LEG, J::RIGHT_LEG),
            (J::LEFT_FOOT, J::RIGHT_FOOT),
            (J::LEFT_TOE_END, J::RIGHT_TOE_END),
        ] {
            assert!((after[l] - mirrored(&before[r])).norm() < 1e-9, "joint {l}");
            assert!((after[r] - mirrored(&before[l])).norm() < 1e-9, "joint {r}");
        }
        // Everything above the legs stays where it was; twice is the identity.
        for j in [J::HIPS, J::LEFT_HAND, J::RIGHT_HAND, J::HEAD] {
            assert!((after[j] - before[j]).norm() < 1e-12, "joint {j}");
        }
        let back = space.exchange_legs(&y);
        for (a, b) in x.iter().zip(&back) {
            assert!((a - b).abs() < 1e-12);
        }
        // The right arm put in the left arm's pose, mirrored; the left arm and the rest stay.
        let z = local(&space.mirror_onto(&x, Part::LeftArm, Part::RightArm));
        for (l, r) in [
            (J::LEFT_FORE_ARM, J::RIGHT_FORE_ARM),
            (J::LEFT_HAND, J::RIGHT_HAND),
        ] {
            assert!((z[r] - mirrored(&before[l])).norm() < 1e-9, "joint {r}");
            assert!((z[l] - before[l]).norm() < 1e-12, "joint {l}");
        }
        for j in [J::LEFT_FOOT, J::RIGHT_FOOT, J::HEAD] {
            assert!((z[j] - before[j]).norm() < 1e-12, "joint {j}");
        }
    }
}
