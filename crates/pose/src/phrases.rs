//! Procedural movement phrases that resemble dance, on the body skeleton of [`crate::body_skeleton`]:
//! arm circles, a port de bras, a pirouette, a sauté, travelling steps, a grand plié with cambré, a
//! grand battement and a révérence. They are the built-in motions of synthetic capture.
//!
//! Each phrase is a list of key poses with times; between keys every joint moves on a minimum-jerk
//! profile (`10u³ − 15u⁴ + 6u⁵`, Flash & Hogan 1985), which is how unhurried human reaching is timed,
//! and continuous gestures (circles, the turn, the steps) are driven by the same profile in phase.
//! Every phrase starts and ends in the same neutral stance at the origin facing −Y, so phrases chain
//! into a longer take without a jump. The supporting foot is kept on the floor by lifting or lowering
//! the pelvis after forward kinematics, except while the body is airborne in the jump.
//!
//! A [`Variation`] (amplitude, tempo, a mirror) turns one phrase into many distinct motions, which is
//! how held-out test motions are made.

use std::f64::consts::PI;

use motion::{Motion, MotionData, Skeleton, SourceFrame};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::skeleton::{Proportions, body_skeleton, joint as J};

/// A built-in phrase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phrase {
    /// Both arms draw large circles in the frontal plane, out of phase.
    ArmCircles,
    /// Bras bas, first, second, fifth position and back, the head following the hands.
    PortDeBras,
    /// A preparation in plié, a full pirouette en dehors on the left leg, and the landing.
    Turn,
    /// A sauté: plié, take-off, 0.35 s in the air, landing through plié.
    Jump,
    /// Eight walking steps around a circle of 0.6 m radius, arms in opposition, back to the start.
    TravellingSteps,
    /// A grand plié in second position, then a cambré forward and back.
    DeepBend,
    /// A grand battement devant with the right leg, the arms in second.
    Kick,
    /// A révérence: step back, bend forward from the hips with an arm sweeping down, rise.
    Bow,
}

impl Phrase {
    /// Every built-in phrase.
    pub const ALL: [Phrase; 8] = [
        Phrase::ArmCircles,
        Phrase::PortDeBras,
        Phrase::Turn,
        Phrase::Jump,
        Phrase::TravellingSteps,
        Phrase::DeepBend,
        Phrase::Kick,
        Phrase::Bow,
    ];

    /// The phrase's name on the command line and in files (`arm-circles`, …).
    pub fn name(self) -> &'static str {
        match self {
            Phrase::ArmCircles => "arm-circles",
            Phrase::PortDeBras => "port-de-bras",
            Phrase::Turn => "turn",
            Phrase::Jump => "jump",
            Phrase::TravellingSteps => "travelling-steps",
            Phrase::DeepBend => "deep-bend",
            Phrase::Kick => "kick",
            Phrase::Bow => "bow",
        }
    }

    /// The phrase called `name` (see [`Phrase::name`]).
    pub fn parse(name: &str) -> Option<Phrase> {
        Phrase::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Duration at the natural tempo, seconds.
    pub fn duration_secs(self) -> f64 {
        match self {
            Phrase::ArmCircles => 6.0,
            Phrase::PortDeBras => 6.0,
            Phrase::Turn => 3.0,
            Phrase::Jump => 2.4,
            Phrase::TravellingSteps => 6.0,
            Phrase::DeepBend => 6.0,
            Phrase::Kick => 3.0,
            Phrase::Bow => 4.5,
        }
    }
}

/// How a phrase is varied: amplitudes scaled, tempo changed, left and right swapped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Variation {
    /// Multiplier of gesture amplitudes (1 = as designed; clamped to 0.5–1.3).
    pub amplitude: f64,
    /// Multiplier of the tempo (2 = twice as fast; clamped to 0.5–2).
    pub tempo: f64,
    /// Swap left and right.
    pub mirror: bool,
    /// Turn the whole phrase about the vertical by this angle, degrees.
    pub facing_deg: f64,
}

impl Default for Variation {
    fn default() -> Self {
        Variation {
            amplitude: 1.0,
            tempo: 1.0,
            mirror: false,
            facing_deg: 0.0,
        }
    }
}

/// One pose of the body skeleton: pelvis position on the floor plane, an extra lift of the pelvis
/// (only the jump uses it), and each joint's rotation relative to its parent.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// Pelvis position in the floor plane (x, y), metres; its height comes from the supporting foot.
    pub root_xy: [f64; 2],
    /// Height of the pelvis above where foot contact would put it (airborne), metres.
    pub lift_m: f64,
    /// Rotation of each joint relative to its parent (the root's relative to the world).
    pub local: Vec<UnitQuaternion<f64>>,
}

impl Pose {
    /// The neutral stance: standing, arms hanging slightly away from the body.
    pub fn neutral() -> Pose {
        let mut p = Pose {
            root_xy: [0.0, 0.0],
            lift_m: 0.0,
            local: vec![UnitQuaternion::identity(); J::COUNT],
        };
        p.arm(Side::Left, dir(0.25, 0.0, -1.0), 8.0);
        p.arm(Side::Right, dir(0.25, 0.0, -1.0), 8.0);
        p
    }

    /// Points an arm (shoulder joint) along `dir_body`, given in the body's own terms (x outwards
    /// from the side of that arm, y forward, z up), and bends the elbow forward by `elbow_deg`.
    fn arm(&mut self, side: Side, dir_body: Vector3<f64>, elbow_deg: f64) {
        let s = side.sign();
        let rest = Vector3::new(s, 0.0, 0.0);
        // Body terms to skeleton axes: outwards is ±X, forward is −Y.
        let target = Vector3::new(s * dir_body.x, -dir_body.y, dir_body.z);
        self.local[side.pick(J::LEFT_ARM, J::RIGHT_ARM)] = rotation_between(&rest, &target);
        // Flexion turns the forearm towards the front of the upper arm: about the local Z axis.
        self.local[side.pick(J::LEFT_FORE_ARM, J::RIGHT_FORE_ARM)] =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -s * elbow_deg.to_radians());
    }

    /// Swings a leg: hip flexion forward (`flex_deg`, negative extends backward), abduction out to
    /// the side (`abduct_deg`), knee flexion (`knee_deg`, bending the shank back) and ankle
    /// plantar-flexion (`point_deg`).
    fn leg(&mut self, side: Side, flex_deg: f64, abduct_deg: f64, knee_deg: f64, point_deg: f64) {
        let s = side.sign();
        let flex = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -flex_deg.to_radians());
        let abduct =
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -s * abduct_deg.to_radians());
        self.local[side.pick(J::LEFT_UP_LEG, J::RIGHT_UP_LEG)] = abduct * flex;
        self.local[side.pick(J::LEFT_LEG, J::RIGHT_LEG)] =
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), knee_deg.to_radians());
        self.local[side.pick(J::LEFT_FOOT, J::RIGHT_FOOT)] =
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), point_deg.to_radians());
    }

    /// Bends the trunk: forward flexion (negative arches back) and a side bend towards the left,
    /// shared over the three spine joints; the head adds `nod_deg` forward.
    fn trunk(&mut self, flex_deg: f64, side_deg: f64, nod_deg: f64) {
        let per = |deg: f64| deg.to_radians() / 3.0;
        let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), per(flex_deg))
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -per(side_deg));
        for j in [J::SPINE, J::SPINE1, J::SPINE2] {
            self.local[j] = q;
        }
        self.local[J::HEAD] =
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), nod_deg.to_radians());
    }

    /// Turns the whole body about the vertical, degrees (positive turns the front towards +X, to
    /// the dancer's left).
    fn yaw(&mut self, deg: f64) {
        self.local[J::HIPS] = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians());
    }

    /// Turns the head to the left, degrees.
    fn head_turn(&mut self, deg: f64) {
        self.local[J::NECK] = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians());
    }

    /// The pose between `self` (u = 0) and `other` (u = 1), every rotation slerped.
    pub fn interpolate(&self, other: &Pose, u: f64) -> Pose {
        let lerp = |a: f64, b: f64| a + (b - a) * u;
        Pose {
            root_xy: [
                lerp(self.root_xy[0], other.root_xy[0]),
                lerp(self.root_xy[1], other.root_xy[1]),
            ],
            lift_m: lerp(self.lift_m, other.lift_m),
            local: self
                .local
                .iter()
                .zip(&other.local)
                .map(|(a, b)| a.slerp(b, u))
                .collect(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

impl Side {
    fn sign(self) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }
    fn pick(self, left: usize, right: usize) -> usize {
        match self {
            Side::Left => left,
            Side::Right => right,
        }
    }
}

fn dir(x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z).normalize()
}

/// The shortest rotation taking unit vector `a` to `b` (antiparallel vectors turn about Y, which
/// for the arms is the frontal plane).
fn rotation_between(a: &Vector3<f64>, b: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(a, b)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI))
}

/// The minimum-jerk profile over u ∈ [0, 1].
pub fn minimum_jerk(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
}

/// Key poses of a phrase at times in [0, 1] of its duration; the first and last are neutral.
fn keys(phrase: Phrase, amp: f64) -> Vec<(f64, Pose)> {
    let n = Pose::neutral;
    let mut out = vec![(0.0, n())];
    let mut key = |t: f64, f: &dyn Fn(&mut Pose)| {
        let mut p = n();
        f(&mut p);
        out.push((t, p));
    };
    match phrase {
        Phrase::ArmCircles => {
            // Driven continuously in `pose_at`; the keys only open and close the gesture.
            key(1.0, &|_| {});
        }
        Phrase::PortDeBras => {
            let low = dir(0.35, 0.25, -1.0);
            let first = dir(0.25, 1.0, -0.15 * amp);
            let second = dir(1.0, 0.15, -0.2);
            let fifth = dir(0.2, 0.15 + 0.1 * amp, 1.0);
            for (t, d, e, head, flex) in [
                (0.12, low, 25.0, 0.0, 0.0),
                (0.30, first, 30.0, 10.0, 4.0),
                (0.48, second, 15.0, 25.0, 0.0),
                (0.68, fifth, 30.0, -10.0, -8.0 * amp),
                (0.86, second, 15.0, -20.0, 0.0),
            ] {
                key(t, &|p| {
                    p.arm(Side::Left, d, e);
                    p.arm(Side::Right, d, e);
                    p.head_turn(head);
                    p.trunk(flex, 0.0, -flex * 0.5);
                });
            }
            out.push((1.0, n()));
        }
        Phrase::Turn => {
            let prep = |p: &mut Pose| {
                p.leg(Side::Left, 10.0, 0.0, 25.0, 0.0);
                p.leg(Side::Right, -15.0, 0.0, 20.0, 10.0);
                p.arm(Side::Left, dir(0.3, 1.0, -0.1), 35.0);
                p.arm(Side::Right, dir(1.0, 0.2, -0.1), 15.0);
            };
            let passe = |p: &mut Pose| {
                p.leg(Side::Left, 0.0, 0.0, 0.0, 0.0);
                p.leg(Side::Right, 70.0 * amp, 45.0, 110.0 * amp, 30.0);
                p.arm(Side::Left, dir(0.4, 1.0, -0.1), 40.0);
                p.arm(Side::Right, dir(0.4, 1.0, -0.1), 40.0);
            };
            key(0.18, &prep);
            key(0.3, &|p| {
                passe(p);
                p.yaw(0.0);
            });
            // The turn itself (yaw 0 → 360°) is driven in `pose_at`; these hold the shape.
            key(0.75, &passe);
            key(0.88, &prep);
            out.push((1.0, n()));
        }
        Phrase::Jump => {
            let plie = |p: &mut Pose| {
                for s in [Side::Left, Side::Right] {
                    p.leg(s, 35.0, 0.0, 70.0 * amp, -25.0);
                    p.arm(s, dir(0.5, 0.3, -1.0), 30.0);
                }
                p.trunk(12.0, 0.0, 0.0);
            };
            let air = |p: &mut Pose| {
                for s in [Side::Left, Side::Right] {
                    p.leg(s, 0.0, 0.0, 0.0, 35.0);
                    p.arm(s, dir(0.7, 0.4, 0.45 * amp), 20.0);
                }
                p.lift_m = 0.25 * amp;
            };
            key(0.25, &plie);
            key(0.4, &|p| {
                for s in [Side::Left, Side::Right] {
                    p.leg(s, 0.0, 0.0, 0.0, 30.0);
                    p.arm(s, dir(0.7, 0.4, 0.1), 20.0);
                }
                p.lift_m = 0.02;
            });
            key(0.5, &air);
            key(0.6, &|p| {
                for s in [Side::Left, Side::Right] {
                    p.leg(s, 5.0, 0.0, 5.0, 25.0);
                    p.arm(s, dir(0.7, 0.4, 0.0), 20.0);
                }
                p.lift_m = 0.02;
            });
            key(0.75, &plie);
            out.push((1.0, n()));
        }
        Phrase::TravellingSteps => {
            // Driven continuously in `pose_at`.
            key(1.0, &|_| {});
        }
        Phrase::DeepBend => {
            let second = |p: &mut Pose, knee: f64| {
                for s in [Side::Left, Side::Right] {
                    p.leg(s, knee * 0.45, 18.0, knee, -knee * 0.3);
                    p.arm(s, dir(1.0, 0.2, -0.25), 15.0);
                }
            };
            key(0.12, &|p| second(p, 0.0));
            key(0.35, &|p| second(p, 105.0 * amp));
            key(0.5, &|p| second(p, 0.0));
            key(0.68, &|p| {
                second(p, 0.0);
                p.trunk(75.0 * amp, 0.0, 20.0);
                p.arm(Side::Left, dir(0.3, 0.8, -1.0), 20.0);
                p.arm(Side::Right, dir(0.3, 0.8, -1.0), 20.0);
            });
            key(0.86, &|p| {
                second(p, 0.0);
                p.trunk(-25.0 * amp, 0.0, -20.0);
                p.arm(Side::Left, dir(0.3, 0.1, 1.0), 25.0);
                p.arm(Side::Right, dir(0.3, 0.1, 1.0), 25.0);
            });
            out.push((1.0, n()));
        }
        Phrase::Kick => {
            let arms = |p: &mut Pose| {
                p.arm(Side::Left, dir(1.0, 0.15, -0.1), 12.0);
                p.arm(Side::Right, dir(1.0, 0.15, -0.1), 12.0);
            };
            key(0.25, &|p| {
                arms(p);
                p.leg(Side::Right, -10.0, 0.0, 0.0, 40.0);
            });
            key(0.45, &|p| {
                arms(p);
                p.leg(Side::Right, 95.0 * amp, 0.0, 0.0, 45.0);
                p.trunk(-8.0, 0.0, 0.0);
            });
            key(0.7, &|p| {
                arms(p);
                p.leg(Side::Right, 0.0, 0.0, 0.0, 30.0);
            });
            out.push((1.0, n()));
        }
        Phrase::Bow => {
            key(0.2, &|p| {
                p.leg(Side::Right, -20.0, 0.0, 10.0, 20.0);
                p.arm(Side::Right, dir(1.0, 0.3, 0.1), 15.0);
                p.arm(Side::Left, dir(0.8, 0.2, -0.4), 15.0);
            });
            key(0.55, &|p| {
                p.leg(Side::Right, -20.0, 0.0, 25.0, 20.0);
                p.leg(Side::Left, 45.0 * amp, 0.0, 15.0, -10.0);
                p.trunk(50.0 * amp, 0.0, 20.0);
                p.arm(Side::Right, dir(0.2, 0.9, -0.8), 30.0);
                p.arm(Side::Left, dir(0.5, -0.3, -1.0), 10.0);
            });
            key(0.8, &|p| {
                p.leg(Side::Right, -10.0, 0.0, 5.0, 10.0);
                p.arm(Side::Right, dir(0.8, 0.4, -0.4), 20.0);
            });
            out.push((1.0, n()));
        }
    }
    out
}

/// The pose of `phrase` at `u` ∈ [0, 1] of its duration (before foot contact and variation).
fn pose_at(phrase: Phrase, keys: &[(f64, Pose)], u: f64, amp: f64) -> Pose {
    let i = keys
        .iter()
        .rposition(|(t, _)| *t <= u)
        .unwrap_or(0)
        .min(keys.len() - 2);
    let (t0, p0) = &keys[i];
    let (t1, p1) = &keys[i + 1];
    let mut pose = p0.interpolate(p1, minimum_jerk((u - t0) / (t1 - t0)));
    match phrase {
        Phrase::ArmCircles => {
            // Two full circles per arm, the right half a turn behind, radius growing in and
            // out with the phrase so it starts and ends at rest.
            let env = (PI * u).sin().powi(2);
            let phase = 2.0 * 2.0 * PI * minimum_jerk(u);
            for (side, lag) in [(Side::Left, 0.0), (Side::Right, PI)] {
                let a = phase + lag;
                // A circle on the sphere of directions: a cone of half-angle 55° around the
                // horizontal, a little forward of the side, so the hand moves at an even pace.
                let axis = dir(1.0, 0.3, 0.0);
                let up = Vector3::z();
                let across = axis.cross(&up);
                let half = (55.0 * amp).to_radians();
                let circle = axis * half.cos() + (up * a.sin() + across * a.cos()) * half.sin();
                let rest = dir(0.25, 0.0, -1.0);
                let d = (rest * (1.0 - env) + circle * env).normalize();
                pose.arm(side, d, 10.0 + 10.0 * env);
            }
            pose.trunk(0.0, 6.0 * env * phase.sin(), 0.0);
        }
        Phrase::Turn => {
            let spin = ((u - 0.3) / 0.45).clamp(0.0, 1.0);
            pose.yaw(360.0 * minimum_jerk(spin));
        }
        Phrase::TravellingSteps => {
            // Eight steps around a circle of radius 0.6 m, starting and ending at the origin.
            let steps = 8.0;
            let s = minimum_jerk(u);
            let radius = 0.6 * amp;
            let theta = 2.0 * PI * s;
            // The circle passes through the origin, centred at (radius, 0).
            pose.root_xy = [radius - radius * theta.cos(), -radius * theta.sin()];
            // Face along the path: the tangent at angle theta, facing −Y at the start.
            pose.yaw(theta.to_degrees());
            let env = (PI * u).sin().powi(2).sqrt();
            let gait = steps * PI * s;
            let swing = gait.sin();
            for (side, sign) in [(Side::Left, 1.0), (Side::Right, -1.0)] {
                let g = sign * swing;
                pose.leg(
                    side,
                    25.0 * g * env,
                    0.0,
                    (35.0 * g.max(0.0) + 5.0) * env,
                    10.0 * env,
                );
                // Arms swing in opposition to the legs.
                pose.arm(side, dir(0.25, -0.45 * g * env, -1.0), 15.0);
            }
        }
        _ => {}
    }
    pose
}

/// The motion of a phrase (optionally chained: `phrases` are danced one after another) on the body
/// skeleton of `proportions`, sampled at `fps`. Root yaw channels are unwrapped so they stay
/// continuous through full turns.
pub fn phrase_motion(
    phrases: &[Phrase],
    variation: &Variation,
    proportions: &Proportions,
    fps: f64,
    frames: Option<usize>,
) -> Motion {
    let skeleton = body_skeleton(proportions);
    let amp = variation.amplitude.clamp(0.5, 1.3);
    let tempo = variation.tempo.clamp(0.5, 2.0);
    let durations: Vec<f64> = phrases.iter().map(|p| p.duration_secs() / tempo).collect();
    let total: f64 = durations.iter().sum();
    let frames = frames.unwrap_or((total * fps).round().max(1.0) as usize);
    let keyed: Vec<Vec<(f64, Pose)>> = phrases.iter().map(|p| keys(*p, amp)).collect();
    let mut values = Vec::with_capacity(frames * skeleton.channel_count());
    let mut previous: Option<Vec<f64>> = None;
    for f in 0..frames {
        // Past the end, the phrases repeat; each starts and ends neutral, so that is seamless.
        let mut t = (f as f64 / fps) % total.max(1e-9);
        let mut k = 0;
        while k + 1 < phrases.len() && t >= durations[k] {
            t -= durations[k];
            k += 1;
        }
        let u = (t / durations[k]).clamp(0.0, 1.0);
        let mut pose = pose_at(phrases[k], &keyed[k], u, amp);
        if variation.mirror {
            pose = mirrored(&pose);
        }
        let facing =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), variation.facing_deg.to_radians());
        let mut frame = to_channels(&skeleton, &pose, &facing);
        if let Some(prev) = &previous {
            unwrap_angles(&skeleton, prev, &mut frame);
        }
        values.extend_from_slice(&frame);
        previous = Some(frame);
    }
    Motion::new(
        skeleton,
        fps,
        SourceFrame::WORLD,
        MotionData::Channels { values },
    )
    .expect("a phrase fills every channel of every frame")
}

/// Left and right swapped: joints exchanged with their mirror joint, rotations reflected in the
/// sagittal (YZ) plane, the path reflected in x.
fn mirrored(p: &Pose) -> Pose {
    let pairs = [
        (J::LEFT_UP_LEG, J::RIGHT_UP_LEG),
        (J::LEFT_LEG, J::RIGHT_LEG),
        (J::LEFT_FOOT, J::RIGHT_FOOT),
        (J::LEFT_TOE, J::RIGHT_TOE),
        (J::LEFT_SHOULDER, J::RIGHT_SHOULDER),
        (J::LEFT_ARM, J::RIGHT_ARM),
        (J::LEFT_FORE_ARM, J::RIGHT_FORE_ARM),
        (J::LEFT_HAND, J::RIGHT_HAND),
    ];
    // Reflecting x: a rotation (w, x, y, z) becomes (w, x, −y, −z).
    let reflect = |q: &UnitQuaternion<f64>| {
        let q = q.quaternion();
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(q.w, q.i, -q.j, -q.k))
    };
    let mut local: Vec<_> = p.local.iter().map(reflect).collect();
    for (l, r) in pairs {
        local.swap(l, r);
    }
    Pose {
        root_xy: [-p.root_xy[0], p.root_xy[1]],
        lift_m: p.lift_m,
        local,
    }
}

/// Channel values of `pose`: rotations as `Zrotation Xrotation Yrotation` degrees, and the pelvis
/// height set so the lower ankle is at its rest height (plus the pose's lift).
fn to_channels(skeleton: &Skeleton, pose: &Pose, facing: &UnitQuaternion<f64>) -> Vec<f64> {
    let joints = skeleton.joints();
    let root_offset = joints[J::HIPS].offset;
    let xy = facing * Vector3::new(pose.root_xy[0], pose.root_xy[1], 0.0);
    let mut local = pose.local.clone();
    local[J::HIPS] = facing * local[J::HIPS];
    // Forward kinematics with the pelvis at its rest height, to find where the feet end up.
    let mut world: Vec<Isometry3<f64>> = Vec::with_capacity(joints.len());
    for (j, joint) in joints.iter().enumerate() {
        let t = if j == J::HIPS {
            Vector3::new(xy.x, xy.y, root_offset.z)
        } else {
            joint.offset
        };
        let l = Isometry3::from_parts(Translation3::from(t), local[j]);
        world.push(match joint.parent {
            Some(p) => world[p] * l,
            None => l,
        });
    }
    let ankle_rest = skeleton.rest_positions()[J::LEFT_FOOT].z;
    let lowest = world[J::LEFT_FOOT]
        .translation
        .z
        .min(world[J::RIGHT_FOOT].translation.z);
    let root_z = root_offset.z + (ankle_rest - lowest) + pose.lift_m;
    let mut out = Vec::with_capacity(skeleton.channel_count());
    for (j, joint) in joints.iter().enumerate() {
        if joint.channels.is_empty() {
            continue;
        }
        if j == J::HIPS {
            out.extend([xy.x, xy.y, root_z]);
        }
        out.extend(euler_zxy_deg(&local[j]));
    }
    out
}

/// Decomposes a rotation as `Rz(a) · Rx(b) · Ry(c)`, returning `[a, b, c]` in degrees.
pub fn euler_zxy_deg(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let r = q.to_rotation_matrix();
    let m = r.matrix();
    let b = m[(2, 1)].clamp(-1.0, 1.0).asin();
    let a = (-m[(0, 1)]).atan2(m[(1, 1)]);
    let c = (-m[(2, 0)]).atan2(m[(2, 2)]);
    [a.to_degrees(), b.to_degrees(), c.to_degrees()]
}

/// Shifts each rotation channel of `frame` by whole turns to the value nearest the previous frame's.
fn unwrap_angles(skeleton: &Skeleton, previous: &[f64], frame: &mut [f64]) {
    for (j, joint) in skeleton.joints().iter().enumerate() {
        let start = skeleton.channel_start(j);
        for (k, c) in joint.channels.iter().enumerate() {
            if c.is_rotation() {
                let i = start + k;
                let turns = ((frame[i] - previous[i]) / 360.0).round();
                frame[i] -= 360.0 * turns;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world(m: &Motion, f: usize) -> Vec<Vector3<f64>> {
        m.world_positions(f).unwrap()
    }

    #[test]
    fn euler_decomposition_inverts_the_skeletons_channel_order() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1);
        let [a, b, c] = euler_zxy_deg(&q);
        let back = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a.to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), b.to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), c.to_radians());
        assert!(q.angle_to(&back) < 1e-12);
    }

    #[test]
    fn every_phrase_starts_and_ends_neutral_keeps_a_foot_down_and_moves_smoothly() {
        let p = Proportions::default();
        let rest_ankle = body_skeleton(&p).rest_positions()[J::LEFT_FOOT].z;
        for phrase in Phrase::ALL {
            let m = phrase_motion(&[phrase], &Variation::default(), &p, 60.0, None);
            let n = m.frame_count();
            assert_eq!(n, (phrase.duration_secs() * 60.0).round() as usize);
            let first = world(&m, 0);
            let last = world(&m, n - 1);
            let drift = first
                .iter()
                .zip(&last)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
            assert!(drift < 0.02, "{phrase:?} ends {drift} m from its start");
            let mut moved = 0.0f64;
            for f in 0..n {
                let w = world(&m, f);
                let low = w[J::LEFT_FOOT].z.min(w[J::RIGHT_FOOT].z);
                if phrase != Phrase::Jump {
                    assert!((low - rest_ankle).abs() < 1e-9, "{phrase:?} frame {f}");
                }
                // Whole-body speed stays human: no joint jumps more than 12 cm in 1/60 s.
                if f > 0 {
                    let prev = world(&m, f - 1);
                    for (a, b) in w.iter().zip(&prev) {
                        let step = (a - b).norm();
                        assert!(step < 0.12, "{phrase:?} frame {f} jumps {step} m");
                    }
                }
                moved = moved.max(
                    w.iter()
                        .zip(&first)
                        .map(|(a, b)| (a - b).norm())
                        .fold(0.0, f64::max),
                );
            }
            assert!(moved > 0.3, "{phrase:?} hardly moves ({moved} m)");
        }
    }

    #[test]
    fn the_jump_leaves_the_floor_and_the_turn_turns_a_full_circle() {
        let p = Proportions::default();
        let rest_ankle = body_skeleton(&p).rest_positions()[J::LEFT_FOOT].z;
        let m = phrase_motion(&[Phrase::Jump], &Variation::default(), &p, 60.0, None);
        let top = (0..m.frame_count())
            .map(|f| {
                let w = world(&m, f);
                w[J::LEFT_FOOT].z.min(w[J::RIGHT_FOOT].z) - rest_ankle
            })
            .fold(0.0, f64::max);
        assert!(top > 0.15, "the jump reaches only {top} m");
        let m = phrase_motion(&[Phrase::Turn], &Variation::default(), &p, 60.0, None);
        let yaw: Vec<f64> = (0..m.frame_count())
            .map(|f| m.channels(f).unwrap()[3])
            .collect();
        let span = yaw.iter().cloned().fold(f64::MIN, f64::max)
            - yaw.iter().cloned().fold(f64::MAX, f64::min);
        assert!((span - 360.0).abs() < 1.0, "turn spans {span}°");
    }

    #[test]
    fn a_mirrored_phrase_is_the_reflection_of_the_original() {
        let p = Proportions::default();
        let a = phrase_motion(&[Phrase::Kick], &Variation::default(), &p, 30.0, None);
        let v = Variation {
            mirror: true,
            ..Variation::default()
        };
        let b = phrase_motion(&[Phrase::Kick], &v, &p, 30.0, None);
        let pairs = |j: usize| match j {
            J::LEFT_UP_LEG..=J::LEFT_TOE_END => j + 5,
            J::RIGHT_UP_LEG..=J::RIGHT_TOE_END => j - 5,
            J::LEFT_SHOULDER..=J::LEFT_HAND_END => j + 5,
            J::RIGHT_SHOULDER..=J::RIGHT_HAND_END => j - 5,
            _ => j,
        };
        for f in [0, 20, 45, 70] {
            let (wa, wb) = (world(&a, f), world(&b, f));
            for j in 0..J::COUNT {
                let r = wb[pairs(j)];
                let expect = Vector3::new(-wa[j].x, wa[j].y, wa[j].z);
                assert!((r - expect).norm() < 1e-9, "frame {f} joint {j}");
            }
        }
    }

    #[test]
    fn chained_phrases_run_back_to_back_and_repeat() {
        let p = Proportions::default();
        let m = phrase_motion(
            &[Phrase::Bow, Phrase::Jump],
            &Variation::default(),
            &p,
            30.0,
            Some(400),
        );
        assert_eq!(m.frame_count(), 400);
        for f in 1..400 {
            let (a, b) = (world(&m, f - 1), world(&m, f));
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).norm() < 0.2, "frame {f}");
            }
        }
    }
}
