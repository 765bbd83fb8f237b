//! The animator: a score played back as a motion (joint positions of a Kinect v2 skeleton, Z up, metres,
//! facing +X at the start). It is the inverse of `notate` for the round-trip test and gives searchers
//! and players a body for a typed score; it owns no notation rules of its own beyond reading the
//! symbols as Labanotation defines them. Pure compute.
//!
//! What is animated: the arm columns (upper arm and forearm, or the whole arm where only that column
//! is written), the leg gesture columns, the support columns (steps that move the body, levels by
//! knee bend), turns and jumps. The torso and head stay upright; holds keep the part still.

use motion::{Joint, KINECT_V2_NAMES, Motion, MotionData, Skeleton, SourceFrame};
use nalgebra::{Rotation3, Vector3};

use crate::score::{Direction, Level, Part, Pose, Rotation, Score, SymbolKind};

/// How to play a score.
#[derive(Debug, Clone, PartialEq)]
pub struct AnimateOptions {
    /// Frames per second of the motion made.
    pub fps: f64,
    /// Playback speed: 1 plays the score's milliseconds as written, 1.4 plays 1.4 × faster (every time
    /// divided by 1.4), 0.7 slower.
    pub tempo_factor: f64,
}

impl Default for AnimateOptions {
    fn default() -> Self {
        AnimateOptions {
            fps: 30.0,
            tempo_factor: 1.0,
        }
    }
}

/// Why a score could not be animated.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum AnimateError {
    /// An option is out of range.
    #[error("bad option {name}: {reason}")]
    BadOption {
        /// Which option.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// The score has times that cannot be played (negative, not finite, or far too long).
    #[error("the score cannot be played: {0}")]
    BadScore(String),
    /// The motion could not be built.
    #[error("motion: {0}")]
    Motion(#[from] motion::MotionError),
}

// Body measurements in metres, those of the synthetic Kinect body in the tests.
/// Ankle height above the floor while the foot stands.
const ANKLE_Z: f64 = 0.08;
const THIGH: f64 = 0.43;
const SHANK: f64 = 0.44;
/// Hip-to-ankle distance of a support at middle level (knee bent about 7°, "straight").
const LEG_MIDDLE: f64 = 0.868;
/// Hip-to-ankle distance of a support at low level (knee bent 60°).
const LEG_LOW: f64 = 0.753;
/// Half the distance between the hip joints.
const HIP_HALF: f64 = 0.1;
/// Spine base above the hip centre.
const SPINE_BASE_UP: f64 = 0.05;
const SHOULDER_HALF: f64 = 0.2;
const UPPER_ARM: f64 = 0.28;
const FOREARM: f64 = 0.25;
/// Length of a step: how far the weight travels in the step's direction.
const STEP_M: f64 = 0.4;
/// How high a stepping foot is lifted at mid-step.
const FOOT_LIFT_M: f64 = 0.08;
/// A free leg without a gesture sign: its ankle this far above the standing height.
const FREE_FOOT_M: f64 = 0.15;
/// Motions longer than this many frames are refused (a day at 120 fps).
const MAX_FRAMES: usize = 10_368_000;

/// Smooth start and stop: 0 → 1 with zero speed at both ends.
fn ease(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// Progress of a movement over `[t0, t1]` at time `t`, eased.
fn progress(t: f64, t0: f64, t1: f64) -> f64 {
    if t1 <= t0 {
        if t >= t1 { 1.0 } else { 0.0 }
    } else {
        ease((t - t0) / (t1 - t0))
    }
}

/// The unit vector of a pose in a (forward, left, up) frame: θ 45° high, 90° middle, 135° low, place
/// high straight up and place low straight down. Place middle ("at the body") has no direction for a
/// limb and is taken as hanging down.
pub(crate) fn pose_vector(p: Pose) -> Vector3<f64> {
    let theta_deg = match (p.dir, p.level) {
        (Direction::Place, Level::High) => 0.0,
        (Direction::Place, _) => 180.0,
        (_, Level::High) => 45.0,
        (_, Level::Middle) => 90.0,
        (_, Level::Low) => 135.0,
    };
    let phi = p.dir.phi_deg().unwrap_or(0.0).to_radians();
    let theta = f64::to_radians(theta_deg);
    Vector3::new(
        theta.sin() * phi.cos(),
        theta.sin() * phi.sin(),
        theta.cos(),
    )
}

/// Great-circle interpolation between unit vectors; opposite vectors go by way of a perpendicular
/// (up where possible), so the path is always defined.
fn slerp(a: Vector3<f64>, b: Vector3<f64>, s: f64) -> Vector3<f64> {
    let cos = a.dot(&b).clamp(-1.0, 1.0);
    let angle = cos.acos();
    if angle < 1e-9 {
        return b;
    }
    if angle > std::f64::consts::PI - 1e-3 {
        let up = Vector3::z();
        let mid = (up - a * up.dot(&a))
            .try_normalize(1e-6)
            .unwrap_or_else(Vector3::x);
        return if s < 0.5 {
            slerp(a, mid, 2.0 * s)
        } else {
            slerp(mid, b, 2.0 * s - 1.0)
        };
    }
    let sin = angle.sin();
    (a * ((1.0 - s) * angle).sin() + b * (s * angle).sin()) / sin
}

/// A movement of a segment: from wherever it is at `t0` to `to` at `t1` (local unit vector).
#[derive(Debug, Clone, Copy)]
struct Move {
    t0: f64,
    t1: f64,
    to: Vector3<f64>,
}

/// The direction of one segment over time.
#[derive(Debug, Clone)]
struct Track {
    start: Vector3<f64>,
    moves: Vec<Move>,
}

impl Track {
    fn at(&self, t: f64) -> Vector3<f64> {
        let mut cur = self.start;
        for m in &self.moves {
            if t >= m.t1 {
                cur = m.to;
            } else if t > m.t0 {
                return slerp(cur, m.to, progress(t, m.t0, m.t1));
            } else {
                break;
            }
        }
        cur
    }
}

/// The track of a column: its start position (or `default`) and its direction signs, times scaled.
fn track(score: &Score, part: Part, default: Pose, scale: f64) -> Track {
    let start = score.start_position.get(&part).copied().unwrap_or(default);
    let mut moves: Vec<Move> = score
        .column(part)
        .filter(|s| s.kind == SymbolKind::Direction)
        .map(|s| Move {
            t0: s.t_start_ms * scale,
            t1: s.t_end_ms * scale,
            to: pose_vector(Pose {
                dir: s.dir,
                level: s.level,
            }),
        })
        .collect();
    moves.sort_by(|a, b| a.t0.total_cmp(&b.t0));
    Track {
        start: pose_vector(start),
        moves,
    }
}

/// Whether the score writes anything for `part` (a sign or a start position).
fn written(score: &Score, part: Part) -> bool {
    score.start_position.contains_key(&part)
        || score.column(part).any(|s| s.kind == SymbolKind::Direction)
}

/// A change of support: the feet that take the weight, where the weight travels, the level.
#[derive(Debug, Clone, Copy)]
struct SupportEvent {
    t0: f64,
    t1: f64,
    right: bool,
    left: bool,
    dir: Direction,
    level: Level,
}

/// What a leg is asked to do from `t0`, arriving at `t1`.
#[derive(Debug, Clone, Copy)]
enum LegAction {
    /// Take weight: the foot is put on the floor under its hip as the body stands at `t1`.
    Plant,
    /// A gesture into a direction (local unit vector of hip → ankle).
    Gesture(Vector3<f64>),
    /// Release the weight: the foot lifts a little under the hip.
    Release,
}

#[derive(Debug, Clone, Copy)]
struct LegEvent {
    t0: f64,
    t1: f64,
    /// When the body stands where a planted foot belongs (the end of its support sign).
    t_body: f64,
    action: LegAction,
}

/// Groups the support columns' direction signs into support events: signs in both columns that start
/// and end together (within 50 ms) are one event on both feet.
fn support_events(score: &Score, scale: f64) -> Vec<SupportEvent> {
    let mut signs: Vec<(Part, f64, f64, Direction, Level)> = score
        .symbols
        .iter()
        .filter(|s| {
            s.kind == SymbolKind::Direction
                && matches!(s.part, Part::RightSupport | Part::LeftSupport)
        })
        .map(|s| {
            (
                s.part,
                s.t_start_ms * scale,
                s.t_end_ms * scale,
                s.dir,
                s.level,
            )
        })
        .collect();
    signs.sort_by(|a, b| a.1.total_cmp(&b.1));
    const TOGETHER_MS: f64 = 50.0;
    let mut out: Vec<SupportEvent> = Vec::new();
    for (part, t0, t1, dir, level) in signs {
        let right = part == Part::RightSupport;
        if let Some(last) = out.last_mut()
            && (last.t0 - t0).abs() <= TOGETHER_MS
            && (last.t1 - t1).abs() <= TOGETHER_MS
            && (if right { !last.right } else { !last.left })
        {
            if right {
                last.right = true;
            } else {
                last.left = true;
            }
            continue;
        }
        out.push(SupportEvent {
            t0,
            t1,
            right,
            left: !right,
            dir,
            level,
        });
    }
    out
}

/// Yaw in radians (counter-clockwise from +X) at time `t`.
fn yaw_at(turns: &[(f64, f64, f64)], t: f64) -> f64 {
    turns
        .iter()
        .map(|&(t0, t1, amount)| amount * progress(t, t0, t1))
        .sum()
}

/// Rotation about the vertical.
fn yaw_rot(yaw: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
}

/// The knee between hip and ankle, bent towards `forward` (the thigh and shank keep their lengths
/// where the ankle is in reach).
fn knee(hip: Vector3<f64>, ankle: Vector3<f64>, forward: Vector3<f64>) -> Vector3<f64> {
    let d_vec = ankle - hip;
    let d = d_vec.norm().clamp(0.05, THIGH + SHANK - 1e-6);
    let u = d_vec.try_normalize(1e-9).unwrap_or(-Vector3::z());
    let along = (THIGH * THIGH - SHANK * SHANK + d * d) / (2.0 * d);
    let perp = (THIGH * THIGH - along * along).max(0.0).sqrt();
    let n = (forward - u * forward.dot(&u))
        .try_normalize(1e-6)
        .or_else(|| (Vector3::z() - u * u.z).try_normalize(1e-6))
        .unwrap_or_else(Vector3::x);
    hip + u * along + n * perp
}

fn check(score: &Score, o: &AnimateOptions) -> Result<(), AnimateError> {
    let bad = |name, reason: String| Err(AnimateError::BadOption { name, reason });
    if !(o.fps.is_finite() && o.fps > 0.0 && o.fps <= 1000.0) {
        return bad("fps", format!("{} is not within (0, 1000]", o.fps));
    }
    if !(o.tempo_factor.is_finite() && (0.1..=10.0).contains(&o.tempo_factor)) {
        return bad(
            "tempo_factor",
            format!("{} is not within 0.1..=10", o.tempo_factor),
        );
    }
    let times = score
        .symbols
        .iter()
        .map(|s| (s.t_start_ms, s.t_end_ms))
        .chain(score.turns.iter().map(|s| (s.t_start_ms, s.t_end_ms)))
        .chain(score.jumps.iter().map(|s| (s.t_start_ms, s.t_end_ms)));
    for (a, b) in times {
        if !(a.is_finite() && b.is_finite() && a >= 0.0 && b >= a) {
            return Err(AnimateError::BadScore(format!(
                "a sign runs from {a} ms to {b} ms"
            )));
        }
    }
    if !(score.duration_ms.is_finite() && score.duration_ms >= 0.0) {
        return Err(AnimateError::BadScore(format!(
            "duration {} ms",
            score.duration_ms
        )));
    }
    Ok(())
}

/// Plays a score as a motion of a Kinect v2 skeleton (the joint names `notate` resolves), Z up,
/// metres, the dancer facing +X at the start, standing on both feet at the origin.
///
/// Every direction sign is a movement that starts at `t_start_ms` and arrives at its direction and
/// level at `t_end_ms` (divided by the tempo factor), easing in and out; holds and gaps keep the
/// part still. The arm segments are measured in the body frame as LabanotationSuite does (so an arm
/// sign means the same thing to `notate`); where a score writes only the whole-arm column, it sets
/// both segments. Leg gestures and supports are relative to the facing: a support sign puts the weight
/// on its foot (on both when both columns start and end together), moves the body [`STEP_M`] in the
/// sign's direction (none for place) and sets the level (middle: straight knees, low: knees bent 60°;
/// high is played as middle, the body has no half-toe); a support in one column only lifts the other
/// foot, into its leg gesture if one is written. Feet move one after the other, so only a jump leaves
/// the floor: the body rises on a parabola from take-off to landing. A turn rotates the body and the
/// standing feet about the vertical by its eighths.
pub fn animate(score: &Score, options: &AnimateOptions) -> Result<Motion, AnimateError> {
    check(score, options)?;
    let scale = 1.0 / options.tempo_factor;
    let hang = Pose {
        dir: Direction::Place,
        level: Level::Low,
    };

    // Arm segment tracks: per side, the upper arm and the forearm.
    let arm_track = |segment: Part, whole: Part| {
        if written(score, segment) || !written(score, whole) {
            track(score, segment, hang, scale)
        } else {
            track(score, whole, hang, scale)
        }
    };
    let arms = [
        (
            -1.0,
            arm_track(Part::RightUpperArm, Part::RightArm),
            arm_track(Part::RightForearm, Part::RightArm),
        ),
        (
            1.0,
            arm_track(Part::LeftUpperArm, Part::LeftArm),
            arm_track(Part::LeftForearm, Part::LeftArm),
        ),
    ];

    // Facing: turns as (start, end, signed amount in radians); left is counter-clockwise.
    let mut turns: Vec<(f64, f64, f64)> = score
        .turns
        .iter()
        .map(|t| {
            let sign = match t.rotation {
                Rotation::Left => 1.0,
                Rotation::Right => -1.0,
            };
            (
                t.t_start_ms * scale,
                t.t_end_ms * scale,
                sign * f64::from(t.eighths) * std::f64::consts::FRAC_PI_4,
            )
        })
        .collect();
    turns.sort_by(|a, b| a.0.total_cmp(&b.0));

    // Supports: travel of the body and its level.
    let events = support_events(score, scale);
    let travel: Vec<(f64, f64, Vector3<f64>)> = events
        .iter()
        .filter_map(|e| {
            let phi = e.dir.phi_deg()?.to_radians() + yaw_at(&turns, e.t0);
            Some((e.t0, e.t1, Vector3::new(phi.cos(), phi.sin(), 0.0) * STEP_M))
        })
        .collect();
    let body_xy = |t: f64| -> Vector3<f64> {
        travel
            .iter()
            .map(|&(t0, t1, v)| v * progress(t, t0, t1))
            .sum()
    };
    let leg_length = |t: f64| -> f64 {
        let mut cur = LEG_MIDDLE;
        for e in &events {
            let to = if e.level == Level::Low {
                LEG_LOW
            } else {
                LEG_MIDDLE
            };
            if t >= e.t1 {
                cur = to;
            } else if t > e.t0 {
                return cur + (to - cur) * progress(t, e.t0, e.t1);
            } else {
                break;
            }
        }
        cur
    };
    let jumps: Vec<(f64, f64, f64)> = score
        .jumps
        .iter()
        .map(|j| {
            let (t0, t1) = (j.t_start_ms * scale, j.t_end_ms * scale);
            // Height of a ballistic flight of that length (g T² / 8), within what a dancer does.
            let secs = (t1 - t0) / 1000.0;
            (t0, t1, (9.81 * secs * secs / 8.0).clamp(0.12, 0.45))
        })
        .collect();
    let lift = |t: f64| -> f64 {
        jumps
            .iter()
            .filter(|&&(t0, t1, _)| t > t0 && t < t1)
            .map(|&(t0, t1, h)| {
                let u = (t - t0) / (t1 - t0);
                4.0 * h * u * (1.0 - u)
            })
            .sum()
    };

    // Leg events: plants from the supports (feet one after the other), releases of the other foot,
    // gestures from the leg columns.
    let mut legs: [Vec<LegEvent>; 2] = [Vec::new(), Vec::new()]; // right, left
    for e in &events {
        let mid = e.t0 + 0.5 * (e.t1 - e.t0);
        if e.right && e.left {
            // The foot on the side of travel leads; forward and back lead with the right.
            let left_leads = matches!(
                e.dir,
                Direction::Left | Direction::LeftForward | Direction::LeftBack
            );
            let (first, second) = if left_leads { (1, 0) } else { (0, 1) };
            legs[first].push(LegEvent {
                t0: e.t0,
                t1: mid,
                t_body: e.t1,
                action: LegAction::Plant,
            });
            legs[second].push(LegEvent {
                t0: mid,
                t1: e.t1,
                t_body: e.t1,
                action: LegAction::Plant,
            });
        } else {
            let (on, off) = if e.right { (0, 1) } else { (1, 0) };
            let land = e.t0 + 0.6 * (e.t1 - e.t0);
            legs[on].push(LegEvent {
                t0: e.t0,
                t1: land,
                t_body: e.t1,
                action: LegAction::Plant,
            });
            legs[off].push(LegEvent {
                t0: land,
                t1: e.t1,
                t_body: e.t1,
                action: LegAction::Release,
            });
        }
    }
    for (k, part) in [Part::RightLeg, Part::LeftLeg].into_iter().enumerate() {
        for s in score
            .column(part)
            .filter(|s| s.kind == SymbolKind::Direction)
        {
            let (t0, t1) = (s.t_start_ms * scale, s.t_end_ms * scale);
            // The gesture replaces the plain release that its support sign implied.
            legs[k].retain(|e| !(matches!(e.action, LegAction::Release) && e.t0 < t1 && e.t1 > t0));
            legs[k].push(LegEvent {
                t0,
                t1,
                t_body: t1,
                action: LegAction::Gesture(pose_vector(Pose {
                    dir: s.dir,
                    level: s.level,
                })),
            });
        }
    }
    for l in legs.iter_mut() {
        l.sort_by(|a, b| a.t0.total_cmp(&b.t0));
    }
    // A leg does not leave the floor while the other foot is in the air (that would be a jump): its
    // gesture or release waits until the other foot has landed.
    let plants: [Vec<(f64, f64)>; 2] = [0, 1].map(|k| {
        legs[k]
            .iter()
            .filter(|e| matches!(e.action, LegAction::Plant))
            .map(|e| (e.t0, e.t1))
            .collect()
    });
    for k in 0..2 {
        for e in legs[k].iter_mut() {
            if matches!(e.action, LegAction::Plant) {
                continue;
            }
            for &(p0, p1) in &plants[1 - k] {
                if e.t0 >= p0 && e.t0 < p1 {
                    e.t0 = p1.min(e.t1);
                }
            }
        }
        legs[k].sort_by(|a, b| a.t0.total_cmp(&b.t0));
    }

    // Length of the motion: the score's, or the last sign's end.
    let end_ms = score
        .symbols
        .iter()
        .map(|s| s.t_end_ms)
        .chain(score.turns.iter().map(|s| s.t_end_ms))
        .chain(score.jumps.iter().map(|s| s.t_end_ms))
        .fold(score.duration_ms, f64::max)
        * scale;
    let frame_ms = 1000.0 / options.fps;
    let frames_f = (end_ms / frame_ms).ceil() + 1.0;
    if frames_f > MAX_FRAMES as f64 {
        return Err(AnimateError::BadScore(format!(
            "{end_ms} ms at {} fps is more than {MAX_FRAMES} frames",
            options.fps
        )));
    }
    let n = (frames_f as usize).max(2);

    let name_index = |name: &str| KINECT_V2_NAMES.iter().position(|n| *n == name);
    let idx = |name: &str| name_index(name).unwrap_or_else(|| unreachable!("Kinect joint {name}"));
    let [spine_base, spine_mid, spine_shoulder, neck, head] =
        ["SpineBase", "SpineMid", "SpineShoulder", "Neck", "Head"].map(idx);
    let sides = [("Right", -1.0), ("Left", 1.0)];

    // Per-leg state: the ankle's world position, whether it stands, and the event in progress with the
    // position and local direction it started from.
    #[derive(Clone, Copy)]
    struct LegState {
        ankle: Vector3<f64>,
        standing: bool,
        active: Option<usize>,
        from: Vector3<f64>,
        from_local: Vector3<f64>,
        target: Vector3<f64>,
    }
    let mut state = [-1.0, 1.0].map(|side| {
        let a = Vector3::new(0.0, side * HIP_HALF, ANKLE_Z);
        LegState {
            ankle: a,
            standing: true,
            active: None,
            from: a,
            from_local: -Vector3::z(),
            target: a,
        }
    });

    let mut positions: Vec<Vector3<f64>> = Vec::with_capacity(n * KINECT_V2_NAMES.len());
    let mut prev_yaw = 0.0;
    for f in 0..n {
        let t = f as f64 * frame_ms;
        let yaw = yaw_at(&turns, t);
        let rot = yaw_rot(yaw);
        let forward = rot * Vector3::x();
        let xy = body_xy(t);
        let up = lift(t);
        let hip_of = |side: f64, z: f64| {
            xy + rot * Vector3::new(0.0, side * HIP_HALF, 0.0) + Vector3::new(0.0, 0.0, z)
        };

        // Standing feet turn with the body (a swivel about the body's vertical axis).
        let d_yaw = yaw - prev_yaw;
        prev_yaw = yaw;
        for s in state.iter_mut() {
            if s.standing && d_yaw != 0.0 {
                let r = yaw_rot(d_yaw);
                let rel = s.ankle - xy;
                s.ankle =
                    xy + r * Vector3::new(rel.x, rel.y, 0.0) + Vector3::new(0.0, 0.0, ANKLE_Z);
            }
        }

        // Feet on the floor first: they set how high the hips can be.
        for (k, &(_, side)) in sides.iter().enumerate() {
            let current = legs[k].iter().rposition(|e| e.t0 <= t);
            let s = &mut state[k];
            if current != s.active
                && let Some(i) = current
            {
                s.active = Some(i);
                s.from = s.ankle;
                let hip = hip_of(side, s.ankle.z.max(ANKLE_Z) + LEG_MIDDLE);
                s.from_local =
                    rot.inverse() * (s.ankle - hip).try_normalize(1e-9).unwrap_or(-Vector3::z());
                let e = legs[k][i];
                if let LegAction::Plant = e.action {
                    let yaw1 = yaw_at(&turns, e.t_body);
                    s.target = body_xy(e.t_body)
                        + yaw_rot(yaw1) * Vector3::new(0.0, side * HIP_HALF, 0.0)
                        + Vector3::new(0.0, 0.0, ANKLE_Z);
                }
                s.standing = false;
            }
            if let Some(i) = s.active
                && let LegAction::Plant = legs[k][i].action
            {
                let e = legs[k][i];
                let u = progress(t, e.t0, e.t1);
                let mut a = s.from + (s.target - s.from) * u;
                let far = (s.target - s.from).xy().norm() > 0.03;
                if far && u < 1.0 {
                    a.z += FOOT_LIFT_M
                        * (std::f64::consts::PI
                            * ((t - e.t0) / (e.t1 - e.t0).max(1e-9)).clamp(0.0, 1.0))
                        .sin();
                }
                s.ankle = a;
                s.standing = t >= e.t1;
            } else if s.active.is_none() {
                s.standing = true;
            }
        }
        let length = leg_length(t);
        let mut hip_z = ANKLE_Z + length;
        for (k, &(_, side)) in sides.iter().enumerate() {
            if state[k].standing {
                let h = hip_of(side, 0.0);
                let d = (state[k].ankle - h).xy().norm();
                // A standing leg reaches at most its full length: the hips dip between wide feet.
                let reach = THIGH + SHANK - 1e-4;
                hip_z = hip_z.min(ANKLE_Z + (reach * reach - d * d).max(0.09).sqrt());
            }
        }
        // Free legs: gestures and releases follow the hips.
        let mut ankles = [Vector3::zeros(); 2];
        for (k, &(_, side)) in sides.iter().enumerate() {
            let hip = hip_of(side, hip_z);
            let s = &mut state[k];
            if let Some(i) = s.active {
                let e = legs[k][i];
                match e.action {
                    LegAction::Plant => {}
                    LegAction::Gesture(v) => {
                        let u = progress(t, e.t0, e.t1);
                        s.ankle = hip + rot * slerp(s.from_local, v, u) * LEG_MIDDLE;
                    }
                    LegAction::Release => {
                        let u = progress(t, e.t0, e.t1);
                        let free =
                            Vector3::new(hip.x, hip.y, ANKLE_Z + FREE_FOOT_M) - forward * 0.08;
                        // The release starts from the stance position, which stays put on the floor.
                        s.ankle = s.from + (free - s.from) * u;
                    }
                }
            }
            // Everything standing rises with a jump.
            ankles[k] = s.ankle + Vector3::new(0.0, 0.0, up);
        }
        let hip_z = hip_z + up;

        let mut row = vec![Vector3::zeros(); KINECT_V2_NAMES.len()];
        let base = xy + Vector3::new(0.0, 0.0, hip_z + SPINE_BASE_UP);
        let local = |x: f64, y: f64, z: f64| base + rot * Vector3::new(x, y, z);
        row[spine_base] = base;
        row[spine_mid] = local(0.0, 0.0, 0.25);
        row[spine_shoulder] = local(0.0, 0.0, 0.45);
        row[neck] = local(0.0, 0.0, 0.52);
        row[head] = local(0.0, 0.0, 0.68);
        for (k, &(name, side)) in sides.iter().enumerate() {
            let (_, upper, fore) = &arms[k];
            let shoulder = local(0.0, side * SHOULDER_HALF, 0.45);
            let u = rot * upper.at(t);
            let fa = rot * fore.at(t);
            let elbow = shoulder + u * UPPER_ARM;
            let wrist = elbow + fa * FOREARM;
            row[idx(&format!("Shoulder{name}"))] = shoulder;
            row[idx(&format!("Elbow{name}"))] = elbow;
            row[idx(&format!("Wrist{name}"))] = wrist;
            row[idx(&format!("Hand{name}"))] = wrist + fa * 0.07;
            row[idx(&format!("HandTip{name}"))] = wrist + fa * 0.15;
            row[idx(&format!("Thumb{name}"))] = wrist + fa * 0.09 + forward * 0.02;
            let hip = hip_of(side, hip_z);
            let ankle = ankles[k];
            row[idx(&format!("Hip{name}"))] = hip;
            row[idx(&format!("Knee{name}"))] = knee(hip, ankle, forward);
            row[idx(&format!("Ankle{name}"))] = ankle;
            row[idx(&format!("Foot{name}"))] = ankle + forward * 0.1 - Vector3::new(0.0, 0.0, 0.06);
        }
        positions.extend(row);
    }

    let skeleton = Skeleton::new(
        KINECT_V2_NAMES
            .iter()
            .map(|n| Joint {
                name: (*n).into(),
                parent: None,
                offset: Vector3::zeros(),
                channels: vec![],
                end_site: false,
            })
            .collect(),
    )?;
    Ok(Motion::new(
        skeleton,
        options.fps,
        SourceFrame::WORLD,
        MotionData::Positions {
            positions,
            confidence: None,
        },
    )?)
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::score::{Jump, Meter, SCORE_VERSION, Symbol, Tempo, TempoSource, Turn};
    use crate::{NotateOptions, notate};

    fn sign(part: Part, dir: Direction, level: Level, t0: f64, t1: f64) -> Symbol {
        Symbol {
            part,
            kind: SymbolKind::Direction,
            dir,
            level,
            start_beat: t0 / 500.0,
            dur_beats: (t1 - t0) / 500.0,
            t_start_ms: t0,
            t_end_ms: t1,
            confidence: 1.0,
        }
    }

    fn score() -> Score {
        Score {
            version: SCORE_VERSION,
            fps: 30.0,
            duration_ms: 6000.0,
            tempo: Tempo {
                bpm: 120.0,
                source: TempoSource::Given,
            },
            meter: Meter {
                beats_per_bar: 4,
                beat_unit: 4,
            },
            columns: vec![],
            start_position: BTreeMap::new(),
            keyframes: vec![],
            symbols: vec![
                sign(
                    Part::RightUpperArm,
                    Direction::Forward,
                    Level::Middle,
                    0.0,
                    1000.0,
                ),
                sign(
                    Part::RightForearm,
                    Direction::Forward,
                    Level::Middle,
                    0.0,
                    1000.0,
                ),
                sign(
                    Part::RightSupport,
                    Direction::Forward,
                    Level::Middle,
                    1500.0,
                    2500.0,
                ),
                sign(
                    Part::LeftSupport,
                    Direction::Forward,
                    Level::Middle,
                    1500.0,
                    2500.0,
                ),
            ],
            turns: vec![Turn {
                rotation: Rotation::Left,
                eighths: 2,
                start_beat: 8.0,
                dur_beats: 2.0,
                t_start_ms: 4000.0,
                t_end_ms: 5000.0,
                confidence: 1.0,
            }],
            jumps: vec![Jump {
                start_beat: 6.0,
                dur_beats: 1.0,
                t_start_ms: 3000.0,
                t_end_ms: 3500.0,
                confidence: 1.0,
            }],
            frames: vec![],
        }
    }

    #[test]
    fn a_played_score_is_notated_back() {
        let m = animate(&score(), &AnimateOptions::default()).unwrap();
        assert_eq!(m.frame_count(), 181);
        // Bones keep their lengths.
        let i = |n: &str| KINECT_V2_NAMES.iter().position(|x| *x == n).unwrap();
        for f in [0, 15, 45, 100, 160] {
            let p = m.world_positions(f).unwrap();
            let upper = (p[i("ElbowRight")] - p[i("ShoulderRight")]).norm();
            assert!((upper - UPPER_ARM).abs() < 1e-9, "frame {f}: {upper}");
            let thigh = (p[i("KneeLeft")] - p[i("HipLeft")]).norm();
            assert!((thigh - THIGH).abs() < 1e-6, "frame {f}: {thigh}");
        }
        // The step moved the body forward by a step length.
        let x0 = m.world_positions(0).unwrap()[i("SpineBase")].x;
        let x1 = m.world_positions(85).unwrap()[i("SpineBase")].x;
        assert!((x1 - x0 - STEP_M).abs() < 1e-9, "{x0} → {x1}");

        let opts = NotateOptions {
            tempo_bpm: Some(120.0),
            ..NotateOptions::default()
        };
        let s = notate(&m, &opts).unwrap();
        assert!(
            s.column(Part::RightUpperArm)
                .any(|x| x.kind == SymbolKind::Direction
                    && x.dir == Direction::Forward
                    && x.level == Level::Middle
                    && (x.t_end_ms - 1000.0).abs() <= 250.0),
            "{:?}",
            s.column(Part::RightUpperArm).collect::<Vec<_>>()
        );
        assert_eq!(s.jumps.len(), 1, "{:?}", s.jumps);
        assert!(
            (s.jumps[0].t_start_ms - 3000.0).abs() <= 100.0,
            "{:?}",
            s.jumps
        );
        assert_eq!(s.turns.len(), 1, "{:?}", s.turns);
        assert_eq!(
            (s.turns[0].rotation, s.turns[0].eighths),
            (Rotation::Left, 2)
        );
    }

    #[test]
    fn a_faster_tempo_shortens_the_motion_and_bad_options_are_errors() {
        let fast = AnimateOptions {
            tempo_factor: 2.0,
            ..AnimateOptions::default()
        };
        assert_eq!(animate(&score(), &fast).unwrap().frame_count(), 91);
        for o in [
            AnimateOptions {
                fps: 0.0,
                ..AnimateOptions::default()
            },
            AnimateOptions {
                tempo_factor: f64::NAN,
                ..AnimateOptions::default()
            },
        ] {
            assert!(matches!(
                animate(&score(), &o),
                Err(AnimateError::BadOption { .. })
            ));
        }
        let mut s = score();
        s.symbols[0].t_end_ms = -1.0;
        assert!(matches!(
            animate(&s, &AnimateOptions::default()),
            Err(AnimateError::BadScore(_))
        ));
    }
}
