//! Generation of a score from a motion: the per-frame track (segment directions quantised into
//! 9 directions × 3 levels with hysteresis), keyframes, tempo, symbols on the half-beat grid, supports,
//! jumps and turns. It reads only the motion given; it never touches files or the clock.
//!
//! The arm rules are LabanotationSuite's, as `../shared/SCIENCE.md` §4 states them: a body frame per
//! frame from the shoulders and the mid spine, segment angles θ (from up) and φ (from forward, +90° left),
//! 45° direction sectors centred on the axes and level bands at 22.5°/67.5°/112.5°/157.5°; keyframes are
//! the maxima of its "total" energy of both wrists. Legs, supports, jumps and turns have no oracle and
//! follow Labanotation practice (see [`notate`]).

use std::collections::BTreeMap;

use motion::{CanonicalJoint as C, JointNaming, Motion, MotionData};
use nalgebra::Vector3;

use crate::score::{
    Direction, FrameSample, Jump, Keyframe, Level, Meter, Part, Pose, Rotation, SCORE_VERSION,
    Score, Symbol, SymbolKind, Tempo, TempoSource, Turn,
};

/// How to notate a motion.
#[derive(Debug, Clone, PartialEq)]
pub struct NotateOptions {
    /// Tempo in beats per minute from the take's metadata; `None` estimates it from the movement.
    pub tempo_bpm: Option<f64>,
    /// Meter for bar lines.
    pub meter: Meter,
    /// Hysteresis at sector borders for the symbols, degrees: a segment keeps its previous direction or
    /// level until it is this far past the border. The per-frame track `frames[]` always follows the
    /// rule alone (LabanotationSuite's, which has no hysteresis).
    pub hysteresis_deg: f64,
    /// Joint naming of the skeleton; `None` guesses it from the joint names.
    pub naming: Option<JointNaming>,
    /// Gaussian smoothing of the wrist trajectories before keyframe detection: window in frames
    /// (odd) and σ in frames. LabanotationSuite's defaults are 31 and 5.
    pub keyframe_window: usize,
    /// See `keyframe_window`.
    pub keyframe_sigma: f64,
}

impl Default for NotateOptions {
    fn default() -> Self {
        NotateOptions {
            tempo_bpm: None,
            meter: Meter {
                beats_per_bar: 4,
                beat_unit: 4,
            },
            hysteresis_deg: DEFAULT_HYSTERESIS_DEG,
            naming: None,
            keyframe_window: 31,
            keyframe_sigma: 5.0,
        }
    }
}

/// Default hysteresis at sector borders, in degrees.
pub const DEFAULT_HYSTERESIS_DEG: f64 = 2.0;

/// Why a motion could not be notated.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NotateError {
    /// The skeleton's naming convention could not be recognised.
    #[error("the skeleton's joint names follow no known convention; give NotateOptions::naming")]
    UnknownNaming,
    /// Joints the body frame needs are absent.
    #[error("the skeleton lacks joints the notation needs: {0}")]
    MissingJoints(String),
    /// An option is out of range.
    #[error("bad option {name}: {reason}")]
    BadOption {
        /// Which option.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// The motion could not be evaluated.
    #[error("motion: {0}")]
    Motion(#[from] motion::MotionError),
}

/// The joints the notation reads, by slot.
const JOINTS: [C; 17] = [
    C::RightShoulder, // 0
    C::LeftShoulder,  // 1
    C::RightElbow,    // 2
    C::LeftElbow,     // 3
    C::RightWrist,    // 4
    C::LeftWrist,     // 5
    C::SpineMid,      // 6
    C::SpineLower,    // 7
    C::Pelvis,        // 8
    C::RightHip,      // 9
    C::LeftHip,       // 10
    C::RightKnee,     // 11
    C::LeftKnee,      // 12
    C::RightAnkle,    // 13
    C::LeftAnkle,     // 14
    C::Neck,          // 15
    C::Head,          // 16
];
const RS: usize = 0;
const LS: usize = 1;
const RE: usize = 2;
const LE: usize = 3;
const RW: usize = 4;
const LW: usize = 5;
const SPINE_MID: usize = 6;
const SPINE_LOWER: usize = 7;
const PELVIS: usize = 8;
const RH: usize = 9;
const LH: usize = 10;
const RK: usize = 11;
const LK: usize = 12;
const RA: usize = 13;
const LA: usize = 14;
const NECK: usize = 15;
const HEAD: usize = 16;

/// Which reference frame a segment is measured in.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Cross {
    /// The body cross of LabanotationSuite: built from shoulders and mid spine each frame (arms).
    Body,
    /// The standard cross: world vertical and the facing of the hips (legs, torso, head).
    Standard,
}

/// A notated segment: its column, the joints it runs between and its reference frame.
const SEGMENTS: [(Part, usize, usize, Cross); 10] = [
    (Part::RightUpperArm, RS, RE, Cross::Body),
    (Part::RightForearm, RE, RW, Cross::Body),
    (Part::RightArm, RS, RW, Cross::Body),
    (Part::LeftUpperArm, LS, LE, Cross::Body),
    (Part::LeftForearm, LE, LW, Cross::Body),
    (Part::LeftArm, LS, LW, Cross::Body),
    (Part::RightLeg, RH, RA, Cross::Standard),
    (Part::LeftLeg, LH, LA, Cross::Standard),
    (Part::Torso, PELVIS, NECK, Cross::Standard),
    (Part::Head, NECK, HEAD, Cross::Standard),
];

/// The five θ bands: place high, high, middle, low, place low.
/// Inside a movement, a dip in speed under this share of the smaller peak on either side is a stop:
/// one movement arriving where the next sets off. A half: a smoothstep arrival and departure of
/// about 450 ms each (one beat at 130 bpm), seen through the 60 ms smoothing of the stop detector,
/// dips to about 0.44 of its peaks, which a third missed (the sign between was lost).
const DIP: f64 = 0.5;

/// A hands' keyframe does not cut a segment's column where the segment moves faster than this share
/// of its movement's peak speed on a straight way (see [`mid_swing`]). LabanEditor cuts every column at every
/// keyframe; a direction sign names where a movement goes, not what it passes through, so a cut in
/// mid-swing wrote a sign for a cell on the way (a move from right-forward to left-forward came
/// out as forward, then left-forward).
const MID_SWING: f64 = 0.5;

/// How far (degrees, as the detour over the great circle) a direction in mid-swing may lie off the
/// straight way from the movement's start to its end and still count as passing by.
const STRAIGHT_DEG: f64 = 20.0;

const BAND_EDGES_DEG: [f64; 6] = [0.0, 22.5, 67.5, 112.5, 157.5, 180.0];

/// A quantised segment: θ band (0..5) and horizontal sector (0..8, 0 = forward, counter-clockwise),
/// the sector being meaningless in the two place bands.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cell {
    band: usize,
    sector: usize,
}

impl Cell {
    fn pose(self) -> Pose {
        const SECTORS: [Direction; 8] = [
            Direction::Forward,
            Direction::LeftForward,
            Direction::Left,
            Direction::LeftBack,
            Direction::Back,
            Direction::RightBack,
            Direction::Right,
            Direction::RightForward,
        ];
        match self.band {
            0 => Pose {
                dir: Direction::Place,
                level: Level::High,
            },
            4 => Pose {
                dir: Direction::Place,
                level: Level::Low,
            },
            b => Pose {
                dir: SECTORS[self.sector],
                level: [Level::High, Level::Middle, Level::Low][b - 1],
            },
        }
    }
}

/// θ band by SCIENCE.md §4: each band closed below, open above (the last includes 180°).
fn band_of(theta_deg: f64) -> usize {
    BAND_EDGES_DEG[1..5]
        .iter()
        .position(|&e| theta_deg < e)
        .unwrap_or(4)
}

/// Sector by SCIENCE.md §4: 45° sectors centred on the axes, each open below and closed above
/// ((−22.5, 22.5] is forward), counted counter-clockwise from forward.
fn sector_of(phi_deg: f64) -> usize {
    // Shift so that forward's sector is (0, 45], then count sectors; the ceiling keeps the upper border
    // inside the sector as the rule says.
    let s = ((phi_deg + 22.5) / 45.0).ceil() as i64 - 1;
    s.rem_euclid(8) as usize
}

/// Smallest absolute difference of two angles in degrees.
fn ang_dist(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

/// Quantises (θ, φ) with hysteresis against the previous cell; returns the cell and its margin to the
/// nearest border in degrees (0 when hysteresis kept a cell the angle has already left).
fn quantise(theta: f64, phi: f64, prev: Option<Cell>, h: f64) -> (Cell, f64) {
    let mut band = band_of(theta);
    if let Some(p) = prev
        && p.band != band
        && theta >= BAND_EDGES_DEG[p.band] - h
        && theta <= BAND_EDGES_DEG[p.band + 1] + h
    {
        band = p.band;
    }
    let lo = BAND_EDGES_DEG[band];
    let hi = BAND_EDGES_DEG[band + 1];
    // The poles are no border: place high has only its upper edge, place low only its lower one.
    let level_margin = match band {
        0 => hi - theta,
        4 => theta - lo,
        _ => (theta - lo).min(hi - theta),
    };
    if band == 0 || band == 4 {
        return (Cell { band, sector: 0 }, level_margin.max(0.0));
    }
    let mut sector = sector_of(phi);
    if let Some(p) = prev
        && p.band != 0
        && p.band != 4
        && p.sector != sector
        && ang_dist(phi, p.sector as f64 * 45.0) <= 22.5 + h
    {
        sector = p.sector;
    }
    let dir_margin = 22.5 - ang_dist(phi, sector as f64 * 45.0);
    (Cell { band, sector }, level_margin.min(dir_margin).max(0.0))
}

/// An orthonormal frame: forward, left, up, as world vectors.
#[derive(Debug, Clone, Copy)]
struct Cross3 {
    x: Vector3<f64>,
    y: Vector3<f64>,
    z: Vector3<f64>,
}

impl Cross3 {
    /// `v` in this frame's coordinates, normalised; `None` for a zero-length or non-finite vector.
    fn local(&self, v: Vector3<f64>) -> Option<Vector3<f64>> {
        Vector3::new(v.dot(&self.x), v.dot(&self.y), v.dot(&self.z))
            .try_normalize(1e-9)
            .filter(finite)
    }

    /// θ (from up) and φ (from forward, +90° left) of `v` in this frame, degrees; `None` for a
    /// zero-length or non-finite vector.
    fn angles(&self, v: Vector3<f64>) -> Option<(f64, f64)> {
        let (x, y, z) = (v.dot(&self.x), v.dot(&self.y), v.dot(&self.z));
        let r = (x * x + y * y + z * z).sqrt();
        if !(r.is_finite() && r > 1e-9) {
            return None;
        }
        let theta = (z / r).clamp(-1.0, 1.0).acos().to_degrees();
        let phi = y.atan2(x).to_degrees();
        Some((theta, phi))
    }
}

/// LabanotationSuite's body frame: v1 = shoulderLeft − shoulderRight, v2 = spine − shoulderRight,
/// x = v2 × v1 (forward), y = v1 (left), z = x × y (up).
fn body_cross(ls: Vector3<f64>, rs: Vector3<f64>, spine: Vector3<f64>) -> Option<Cross3> {
    let v1 = ls - rs;
    let v2 = spine - rs;
    let y = v1.try_normalize(1e-9)?;
    let x = v2.cross(&v1).try_normalize(1e-9)?;
    let z = x.cross(&y);
    Some(Cross3 { x, y, z })
}

/// The standard cross: world up, and forward from the facing of `left − right` (hips or shoulders)
/// in the horizontal plane. Also returns the yaw of forward in degrees (0 = world +X, counter-clockwise).
fn standard_cross(left: Vector3<f64>, right: Vector3<f64>) -> Option<(Cross3, f64)> {
    let z = Vector3::z();
    let side = left - right;
    let y = Vector3::new(side.x, side.y, 0.0).try_normalize(1e-9)?;
    let x = y.cross(&z);
    Some((Cross3 { x, y, z }, x.y.atan2(x.x).to_degrees()))
}

/// Joint slots resolved against the skeleton.
#[derive(Debug)]
struct Layout {
    index: [Option<usize>; JOINTS.len()],
}

impl Layout {
    fn resolve(motion: &Motion, naming: Option<JointNaming>) -> Result<Layout, NotateError> {
        let sk = &motion.skeleton;
        let naming = match naming {
            Some(n) => n,
            None => JointNaming::guess(sk.joints().iter().map(|j| j.name.as_str()))
                .ok_or(NotateError::UnknownNaming)?,
        };
        let canon = motion::canonical_joints(sk, naming);
        let mut index = [None; JOINTS.len()];
        for (slot, c) in index.iter_mut().zip(JOINTS) {
            *slot = canon.iter().position(|x| *x == Some(c));
        }
        let missing: Vec<&str> = [RS, LS, RE, LE, RW, LW]
            .iter()
            .filter(|&&s| index[s].is_none())
            .map(|&s| JOINTS[s].name())
            .collect();
        if !missing.is_empty() {
            return Err(NotateError::MissingJoints(missing.join(", ")));
        }
        Ok(Layout { index })
    }
}

/// Positions (world, metres; NaN where absent) and tracker confidences of the joint slots, per frame.
struct Samples {
    p: Vec<[Vector3<f64>; JOINTS.len()]>,
    conf: Vec<[f64; JOINTS.len()]>,
}

fn sample(motion: &Motion, layout: &Layout) -> Result<Samples, NotateError> {
    let n = motion.frame_count();
    let joints = motion.skeleton.len();
    let confidence = match &motion.data {
        MotionData::Positions { confidence, .. } => confidence.as_deref(),
        MotionData::Channels { .. } => None,
    };
    let mut p = Vec::with_capacity(n);
    let mut conf = Vec::with_capacity(n);
    let (mut fk, mut w) = (Vec::new(), Vec::new());
    for f in 0..n {
        motion.world_positions_into(f, &mut fk, &mut w)?;
        let mut row = [Vector3::repeat(f64::NAN); JOINTS.len()];
        let mut crow = [1.0; JOINTS.len()];
        for (s, idx) in layout.index.iter().enumerate() {
            if let Some(i) = *idx {
                row[s] = w[i];
                if let Some(c) = confidence {
                    crow[s] = f64::from(c[f * joints + i]);
                }
            }
        }
        p.push(row);
        conf.push(crow);
    }
    Ok(Samples { p, conf })
}

fn finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite())
}

/// Per-frame result for one part: the cell, its border margin and the tracker confidence.
#[derive(Debug, Clone, Copy)]
struct Mark {
    /// The cell by the rule alone, as the per-frame track reports it.
    raw: Cell,
    /// The cell with hysteresis, from which symbols are made.
    cell: Cell,
    margin_deg: f64,
    tracker: f64,
}

/// Notates a motion.
///
/// Per frame, every segment is measured in its reference frame — the arms in LabanotationSuite's body
/// frame, legs, torso and head in the standard cross (world vertical, facing of the hips) — and
/// quantised twice: by the rule alone for the per-frame track `frames[]` (so that it compares frame by
/// frame with other notation tools), and with hysteresis at the sector borders for the symbols (so
/// that a limb resting on a border does not flicker between two signs). A frame where a joint is
/// missing repeats the previous frame's cell.
/// Keyframes are the maxima of LabanotationSuite's "total" energy of both wrists (Gaussian-smoothed
/// trajectories; normalised acceleration minus normalised speed, so: where the hands stop), plus the
/// first and last frame, plus where each column and the lower body stop. The arm columns are cut at
/// the first kind and their own stops, legs, torso and head at their own and the lower body's stops,
/// supports at the lower body's only. Between consecutive cuts each part gets a direction sign for the
/// cell it reaches, or a hold when it stays. A foot carries weight when its ankle is within 6 cm of the
/// lowest ankle height of the take; at a cut the legs with weight go in the support columns (direction
/// from the travel of the hips since they last rested, level from knee bend; a hold when the same feet
/// kept the weight without travel or change of level), the others in the leg gesture columns. A run of at least 3 frames where neither foot carries weight is a
/// jump; a run of frames in which the hips' facing turns by 22.5° or more is a turn.
pub fn notate(motion: &Motion, options: &NotateOptions) -> Result<Score, NotateError> {
    check_options(options)?;
    let layout = Layout::resolve(motion, options.naming)?;
    let samples = sample(motion, &layout)?;
    let n = samples.p.len();
    let frame_ms = 1000.0 / motion.fps;
    let t_ms = |f: usize| f as f64 * frame_ms;

    // Which parts this skeleton can notate.
    let parts: Vec<(Part, usize, usize, Cross)> = SEGMENTS
        .iter()
        .copied()
        .filter(|&(_, a, b, _)| layout.index[a].is_some() && layout.index[b].is_some())
        .collect();
    let spine_slot = [SPINE_MID, SPINE_LOWER, PELVIS]
        .into_iter()
        .find(|&s| layout.index[s].is_some());
    let has_hips = layout.index[RH].is_some() && layout.index[LH].is_some();

    // Per-frame crosses, facing and per-part marks.
    let mut marks: Vec<Vec<Option<Mark>>> = vec![Vec::with_capacity(n); parts.len()];
    let mut yaw_deg: Vec<f64> = Vec::with_capacity(n);
    let mut prev_cells: Vec<Option<Cell>> = vec![None; parts.len()];
    // Each segment's direction in its cross, for the stops of single columns.
    let mut local: Vec<Vec<Option<Vector3<f64>>>> = vec![Vec::with_capacity(n); parts.len()];
    for f in 0..n {
        let p = &samples.p[f];
        let spine = match spine_slot {
            Some(s) => p[s],
            // No spine joint: the hip centre plays the mid spine.
            None => (p[RH] + p[LH]) / 2.0,
        };
        let body = if finite(&p[LS]) && finite(&p[RS]) && finite(&spine) {
            body_cross(p[LS], p[RS], spine)
        } else {
            None
        };
        let (l, r) = if has_hips && finite(&p[LH]) && finite(&p[RH]) {
            (p[LH], p[RH])
        } else {
            (p[LS], p[RS])
        };
        let standard = if finite(&l) && finite(&r) {
            standard_cross(l, r)
        } else {
            None
        };
        yaw_deg.push(match standard {
            Some((_, y)) => y,
            None => yaw_deg.last().copied().unwrap_or(f64::NAN),
        });
        for (k, &(_, a, b, cross)) in parts.iter().enumerate() {
            let frame = match cross {
                Cross::Body => body,
                Cross::Standard => standard.map(|(c, _)| c),
            };
            let v = p[b] - p[a];
            local[k].push(frame.and_then(|c| c.local(v)));
            let mark = frame.and_then(|c| c.angles(v)).map(|(theta, phi)| {
                let (cell, margin_deg) =
                    quantise(theta, phi, prev_cells[k], options.hysteresis_deg);
                let (raw, _) = quantise(theta, phi, None, 0.0);
                Mark {
                    raw,
                    cell,
                    margin_deg,
                    tracker: samples.conf[f][a].min(samples.conf[f][b]),
                }
            });
            if let Some(m) = mark {
                prev_cells[k] = Some(m.cell);
            }
            marks[k].push(mark);
        }
    }
    // A frame without a measurement repeats the last one; leading gaps take the first measurement.
    for track in marks.iter_mut() {
        let first = track.iter().flatten().next().copied();
        let mut last = first;
        for m in track.iter_mut() {
            match m {
                Some(x) => last = Some(*x),
                None => *m = last.map(|x| Mark { tracker: 0.0, ..x }),
            }
        }
    }
    let notated: Vec<usize> = (0..parts.len())
        .filter(|&k| marks[k].iter().all(Option::is_some))
        .collect();

    let frames: Vec<FrameSample> = (0..n)
        .map(|f| FrameSample {
            t_ms: t_ms(f),
            parts: notated
                .iter()
                .filter_map(|&k| marks[k][f].map(|m| (parts[k].0, m.raw.pose())))
                .collect(),
        })
        .collect();

    // Where each column's signs are cut. The arms: at LabanotationSuite's keyframes (where the hands
    // stop) and where the segment itself stops; legs, torso and head: where they stop and where the
    // lower body stops; supports: where the lower body stops. A column is not cut where only another
    // one stops, so a sign runs from where its own movement sets off to where it arrives.
    let ls_keyframes = keyframes(&samples, options.keyframe_window, options.keyframe_sigma);
    let (lower_keyframes, pelvis_stops) = lower_body_stops(&samples, &layout, has_hips, motion.fps);
    let speeds: Vec<Vec<f64>> = (0..parts.len())
        .map(|k| segment_speed(&local[k], motion.fps))
        .collect();
    let own: Vec<Vec<usize>> = speeds.iter().map(|s| segment_stops(s)).collect();
    let cuts: Vec<Vec<usize>> = (0..parts.len())
        .map(|k| {
            let mut c = match parts[k].3 {
                // Not where this segment is in mid-swing: the cut would write the cell it is
                // passing through as a sign of its own.
                Cross::Body => ls_keyframes
                    .iter()
                    .copied()
                    .filter(|&f| !mid_swing(&speeds[k], &local[k], &own[k], f))
                    .collect(),
                Cross::Standard => lower_keyframes.clone(),
            };
            c.extend(own[k].iter().copied());
            if n > 0 {
                c.extend([0, n - 1]);
            }
            c.sort_unstable();
            c.dedup();
            c
        })
        .collect();
    let mut keyframes: Vec<usize> = notated
        .iter()
        .flat_map(|&k| cuts[k].iter().copied())
        .chain(ls_keyframes.iter().copied())
        .chain(lower_keyframes.iter().copied())
        .collect();
    keyframes.sort_unstable();
    keyframes.dedup();
    let tempo = match options.tempo_bpm {
        Some(bpm) => Tempo {
            bpm,
            source: TempoSource::Given,
        },
        None => estimate_tempo(&samples, motion.fps),
    };
    let grid = Grid {
        beat_ms: tempo.beat_ms(),
    };

    // Supports: which feet carry weight in each frame.
    let contact = contacts(
        &samples,
        layout.index[RA].is_some() && layout.index[LA].is_some(),
    );

    let mut symbols = Vec::new();
    let mut start_position = BTreeMap::new();
    for &k in &notated {
        let part = parts[k].0;
        let track = &marks[k];
        let Some(&first) = cuts[k].first() else {
            continue;
        };
        let Some(m0) = track[first] else { continue };
        start_position.insert(part, m0.cell.pose());
        let mut prev = m0.cell.pose();
        let mut out: Vec<Symbol> = Vec::new();
        for w in cuts[k].windows(2) {
            let (a, b) = (w[0], w[1]);
            let Some(mb) = track[b] else { continue };
            // A leg carrying weight at the keyframe is written in the support column, not here.
            let support_leg = match part {
                Part::RightLeg => contact.as_ref().map(|c| c[b].0),
                Part::LeftLeg => contact.as_ref().map(|c| c[b].1),
                _ => None,
            };
            if support_leg == Some(true) {
                prev = mb.cell.pose();
                continue;
            }
            let pose = mb.cell.pose();
            let kind = if pose == prev {
                SymbolKind::Hold
            } else {
                SymbolKind::Direction
            };
            let confidence = match kind {
                SymbolKind::Direction => (mb.margin_deg / 22.5).clamp(0.0, 1.0) * mb.tracker,
                // A hold is as sure as the share of its frames that really stay in the cell.
                SymbolKind::Hold => {
                    let same = (a + 1..=b)
                        .filter(|&f| track[f].is_some_and(|m| m.cell.pose() == pose))
                        .count();
                    same as f64 / (b - a).max(1) as f64
                }
            };
            match out.last_mut() {
                Some(last)
                    if kind == SymbolKind::Hold
                        && last.kind == SymbolKind::Hold
                        && last.dir == pose.dir
                        && last.level == pose.level
                        && last.t_end_ms == t_ms(a) =>
                {
                    let frames_before = (last.t_end_ms - last.t_start_ms) / frame_ms;
                    let frames_now = (b - a) as f64;
                    last.confidence = (last.confidence * frames_before + confidence * frames_now)
                        / (frames_before + frames_now).max(1.0);
                    last.t_end_ms = t_ms(b);
                    grid.place(last);
                }
                // The column reached its cell before a cut that is not its own stop (the hands
                // stopped while it was still moving): the sign runs on to where it arrives.
                Some(last)
                    if kind == SymbolKind::Hold
                        && last.kind == SymbolKind::Direction
                        && last.dir == pose.dir
                        && last.level == pose.level
                        && last.t_end_ms == t_ms(a)
                        && own[k].binary_search(&a).is_err() =>
                {
                    last.t_end_ms = t_ms(b);
                    grid.place(last);
                }
                _ => {
                    let mut s = Symbol {
                        part,
                        kind,
                        dir: pose.dir,
                        level: pose.level,
                        start_beat: 0.0,
                        dur_beats: 0.0,
                        t_start_ms: t_ms(a),
                        t_end_ms: t_ms(b),
                        confidence,
                    };
                    grid.place(&mut s);
                    out.push(s);
                }
            }
            prev = pose;
        }
        symbols.extend(out);
    }
    if let Some(contact) = &contact {
        symbols.extend(support_symbols(
            &samples,
            contact,
            &lower_keyframes,
            &pelvis_stops,
            &yaw_deg,
            &grid,
            &t_ms,
        ));
    }
    symbols.sort_by(|a, b| {
        a.t_start_ms
            .total_cmp(&b.t_start_ms)
            .then_with(|| column_rank(a.part).cmp(&column_rank(b.part)))
    });

    let turns = turns(&yaw_deg, motion.fps, &grid, &t_ms);
    let jumps = match &contact {
        Some(c) => jumps(c, &grid, &t_ms),
        None => Vec::new(),
    };

    let mut columns: Vec<Part> = notated.iter().map(|&k| parts[k].0).collect();
    if contact.is_some() {
        columns.extend([Part::LeftSupport, Part::RightSupport]);
    }
    columns.sort_by_key(|&p| column_rank(p));

    Ok(Score {
        version: SCORE_VERSION,
        fps: motion.fps,
        duration_ms: n as f64 * frame_ms,
        tempo,
        meter: options.meter,
        columns,
        start_position,
        keyframes: keyframes
            .iter()
            .map(|&frame| Keyframe {
                frame,
                t_ms: t_ms(frame),
            })
            .collect(),
        symbols,
        turns,
        jumps,
        frames,
    })
}

fn column_rank(p: Part) -> usize {
    Part::STAFF
        .iter()
        .position(|&q| q == p)
        .unwrap_or(Part::STAFF.len())
}

fn check_options(o: &NotateOptions) -> Result<(), NotateError> {
    let bad = |name, reason: String| Err(NotateError::BadOption { name, reason });
    if let Some(bpm) = o.tempo_bpm
        && !(bpm.is_finite() && (10.0..=400.0).contains(&bpm))
    {
        return bad("tempo_bpm", format!("{bpm} is not within 10..=400"));
    }
    if !(o.hysteresis_deg.is_finite() && (0.0..22.5).contains(&o.hysteresis_deg)) {
        return bad(
            "hysteresis_deg",
            format!("{} is not within 0..22.5", o.hysteresis_deg),
        );
    }
    if o.meter.beats_per_bar == 0 || o.meter.beats_per_bar > 32 || o.meter.beat_unit == 0 {
        return bad(
            "meter",
            format!("{}/{}", o.meter.beats_per_bar, o.meter.beat_unit),
        );
    }
    if o.keyframe_window == 0 || o.keyframe_window > 1001 {
        return bad(
            "keyframe_window",
            format!("{} is not within 1..=1001", o.keyframe_window),
        );
    }
    if !(o.keyframe_sigma.is_finite() && o.keyframe_sigma > 0.0) {
        return bad(
            "keyframe_sigma",
            format!("{} is not positive", o.keyframe_sigma),
        );
    }
    Ok(())
}

/// The half-beat grid.
#[derive(Debug, Clone, Copy)]
struct Grid {
    beat_ms: f64,
}

impl Grid {
    fn half_beats(&self, t_ms: f64) -> f64 {
        (t_ms / self.beat_ms * 2.0).round() / 2.0
    }

    /// (start_beat, dur_beats) for a time span: both ends snapped to half beats, at least half a beat long.
    fn span(&self, t_start_ms: f64, t_end_ms: f64) -> (f64, f64) {
        let s = self.half_beats(t_start_ms);
        let e = self.half_beats(t_end_ms);
        (s, (e - s).max(0.5))
    }

    fn place(&self, s: &mut Symbol) {
        (s.start_beat, s.dur_beats) = self.span(s.t_start_ms, s.t_end_ms);
    }
}

/// Gaussian kernel of `window` taps (odd; an even window is made odd), σ in taps, normalised.
fn gaussian(window: usize, sigma: f64) -> Vec<f64> {
    let half = (window / 2) as i64;
    let k: Vec<f64> = (-half..=half)
        .map(|i| (-(i as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.into_iter().map(|x| x / s).collect()
}

/// Convolves a trajectory with `kernel`, repeating the first and last sample beyond the ends (as
/// LabanotationSuite pads).
fn smooth(xs: &[Vector3<f64>], kernel: &[f64]) -> Vec<Vector3<f64>> {
    let n = xs.len();
    let half = kernel.len() / 2;
    // Away from the ends the window is a plain slice; the ends repeat the first and last sample.
    // Both sum the taps in the same order, so the result does not depend on which path a frame took
    // (the clamped index per tap was a tenth of notation time at 120 fps).
    let edge = |i: usize| -> Vector3<f64> {
        kernel
            .iter()
            .enumerate()
            .map(|(j, w)| xs[(i + j).saturating_sub(half).min(n - 1)] * *w)
            .sum()
    };
    (0..n)
        .map(
            |i| match (i.checked_sub(half), i + kernel.len() - half <= n) {
                (Some(start), true) => xs[start..start + kernel.len()]
                    .iter()
                    .zip(kernel)
                    .map(|(x, w)| x * *w)
                    .sum(),
                _ => edge(i),
            },
        )
        .collect()
}

/// Min–max normalisation to [0, 1]; a constant series becomes all zeros.
fn normalise(xs: &mut [f64]) {
    let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = hi - lo;
    for x in xs.iter_mut() {
        *x = if span > 1e-12 { (*x - lo) / span } else { 0.0 };
    }
}

/// A trajectory with missing samples filled from the nearest earlier (else later) valid one.
fn filled(samples: &Samples, slot: usize) -> Vec<Vector3<f64>> {
    let first = samples
        .p
        .iter()
        .map(|r| r[slot])
        .find(finite)
        .unwrap_or_else(Vector3::zeros);
    let mut last = first;
    samples
        .p
        .iter()
        .map(|r| {
            if finite(&r[slot]) {
                last = r[slot];
            }
            last
        })
        .collect()
}

/// LabanotationSuite's "total" energy of both wrists, per frame.
fn total_energy(samples: &Samples, window: usize, sigma: f64) -> Vec<f64> {
    let kernel = gaussian(window, sigma);
    let n = samples.p.len();
    let mut series: Vec<Vec<f64>> = Vec::with_capacity(4);
    for slot in [LW, RW] {
        let x = smooth(&filled(samples, slot), &kernel);
        // Backward differences; the first sample has none and takes the next one's.
        let mut v: Vec<Vector3<f64>> = (0..n)
            .map(|i| {
                if i == 0 {
                    Vector3::zeros()
                } else {
                    x[i] - x[i - 1]
                }
            })
            .collect();
        if n > 1 {
            v[0] = v[1];
        }
        let mut a: Vec<Vector3<f64>> = (0..n)
            .map(|i| {
                if i == 0 {
                    Vector3::zeros()
                } else {
                    v[i] - v[i - 1]
                }
            })
            .collect();
        if n > 1 {
            a[0] = a[1];
        }
        let rms = |u: &Vector3<f64>| (u.norm_squared() / 3.0).sqrt();
        series.push(a.iter().map(rms).collect());
        series.push(v.iter().map(rms).collect());
    }
    for s in series.iter_mut() {
        normalise(s);
    }
    (0..n)
        .map(|i| series[0][i] + series[2][i] - series[1][i] - series[3][i])
        .collect()
}

/// Keyframes: the frame indices of the maxima of the total energy, plus the first and last frame,
/// ascending. Maxima are found by alternating peak detection (a maximum counts once the series has
/// fallen a tiny δ below it, a minimum once it has risen δ above), as LabanotationSuite does; the search
/// starts by looking for a minimum, so a series that falls from its first frame gives no peak there.
fn keyframes(samples: &Samples, window: usize, sigma: f64) -> Vec<usize> {
    let n = samples.p.len();
    if n == 0 {
        return Vec::new();
    }
    let e = total_energy(samples, window, sigma);
    const DELTA: f64 = 1e-6;
    let mut out = vec![0];
    let mut looking_for_max = false;
    let (mut mx, mut mx_pos, mut mn) = (e[0], 0, e[0]);
    for (i, &x) in e.iter().enumerate() {
        if x > mx {
            (mx, mx_pos) = (x, i);
        }
        mn = mn.min(x);
        if looking_for_max && x < mx - DELTA {
            out.push(mx_pos);
            looking_for_max = false;
            mn = x;
        } else if !looking_for_max && x > mn + DELTA {
            looking_for_max = true;
            (mx, mx_pos) = (x, i);
        }
    }
    if out.last() != Some(&(n - 1)) {
        out.push(n - 1);
    }
    out.dedup();
    out
}

/// Tempo from the periodicity of the wrists' speed: the autocorrelation peak between 40 and 200 beats
/// per minute. Without a clear peak (normalised autocorrelation under 0.3, or too short a take) the
/// default of 120 beats per minute.
fn estimate_tempo(samples: &Samples, fps: f64) -> Tempo {
    const DEFAULT: Tempo = Tempo {
        bpm: 120.0,
        source: TempoSource::Default,
    };
    let n = samples.p.len();
    let r = filled(samples, RW);
    let l = filled(samples, LW);
    let speed: Vec<f64> = (1..n)
        .map(|i| (r[i] - r[i - 1]).norm() + (l[i] - l[i - 1]).norm())
        .collect();
    let m = speed.len();
    let mean = speed.iter().sum::<f64>() / m.max(1) as f64;
    let d: Vec<f64> = speed.iter().map(|s| s - mean).collect();
    let var: f64 = d.iter().map(|x| x * x).sum();
    let min_lag = (fps * 60.0 / 200.0).floor().max(1.0) as usize;
    let max_lag = ((fps * 60.0 / 40.0).ceil() as usize).min(m / 2);
    if var <= 1e-12 || min_lag >= max_lag {
        return DEFAULT;
    }
    let ac = |lag: usize| -> f64 {
        let s: f64 = (0..m - lag).map(|i| d[i] * d[i + lag]).sum();
        // Unbiased: scale for the shorter overlap.
        s / var * m as f64 / (m - lag) as f64
    };
    let vals: Vec<f64> = (min_lag - 1..=max_lag + 1).map(ac).collect();
    let mut best: Option<(usize, f64)> = None;
    for (i, w) in vals.windows(3).enumerate() {
        let lag = min_lag + i;
        if w[1] > w[0] && w[1] >= w[2] && best.is_none_or(|(_, b)| w[1] > b) {
            best = Some((lag, w[1]));
        }
    }
    match best {
        Some((lag, r)) if r >= 0.3 => Tempo {
            bpm: 60.0 * fps / lag as f64,
            source: TempoSource::Estimated,
        },
        _ => DEFAULT,
    }
}

/// Per frame, whether the (right, left) foot carries weight: its ankle within 6 cm of the lowest ankle
/// height of the take. `None` when the skeleton has no ankles.
fn contacts(samples: &Samples, has_ankles: bool) -> Option<Vec<(bool, bool)>> {
    if !has_ankles {
        return None;
    }
    let mut heights: Vec<f64> = samples
        .p
        .iter()
        .flat_map(|r| [r[RA].z, r[LA].z])
        .filter(|z| z.is_finite())
        .collect();
    if heights.is_empty() {
        return None;
    }
    heights.sort_by(f64::total_cmp);
    // The 2nd percentile rather than the minimum, so one glitched sample does not sink the floor.
    let floor = heights[heights.len() / 50];
    const CONTACT_M: f64 = 0.06;
    Some(
        samples
            .p
            .iter()
            .map(|r| {
                let on = |z: f64| z.is_finite() && z - floor <= CONTACT_M;
                (on(r[RA].z), on(r[LA].z))
            })
            .collect(),
    )
}

/// Frames where a movement stops (or starts) in a speed series: the series rises above `hi` and falls
/// back under `lo` (hysteresis, so tracker noise does not count), the keyframes being the speed minima
/// at both ends of each run; inside a run, a dip under [`DIP`] of the smaller of the peaks on either
/// side is a stop too (one movement joining the next without a rest).
fn stops(speed: &[f64], hi: f64, lo: f64) -> Vec<usize> {
    let n = speed.len();
    let mut out = Vec::new();
    let mut f = 0;
    while f < n {
        if speed[f] <= hi {
            f += 1;
            continue;
        }
        // Start: walk back down to the minimum before the rise.
        // The smoothing spreads a stop over a few frames of near-zero speed; the movement counts as
        // still once under a quarter of `lo`.
        let still = lo / 4.0;
        let mut start = f;
        while start > 0 && speed[start - 1] < speed[start] && speed[start - 1] > still {
            start -= 1;
        }
        while f < n && speed[f] >= lo {
            f += 1;
        }
        // Stop: walk on down to the minimum after the fall.
        let mut end = f.min(n - 1);
        while end + 1 < n && speed[end + 1] < speed[end] && speed[end] > still {
            end += 1;
        }
        out.push(start);
        // Dips inside the run.
        let mut cut = start;
        for m in start + 1..end {
            if !(speed[m] < speed[m - 1] && speed[m] <= speed[m + 1]) {
                continue;
            }
            let before = speed[cut..m].iter().copied().fold(0.0, f64::max);
            let after = speed[m..=end].iter().copied().fold(0.0, f64::max);
            if speed[m] < before.min(after) * DIP {
                out.push(m);
                cut = m;
            }
        }
        out.push(end);
        f = end + 1;
    }
    out
}

/// Gaussian smoothing of 60 ms (σ), whatever the frame rate, for the stop detectors.
fn stop_kernel(fps: f64) -> Vec<f64> {
    let sigma = (0.06 * fps).max(0.5);
    gaussian(2 * (3.0 * sigma).ceil() as usize + 1, sigma)
}

/// A segment is moving once it turns faster than this (degrees per second)…
const SEGMENT_HI: f64 = 25.0;
/// …and still moving until it turns slower than this.
const SEGMENT_LO: f64 = 10.0;

/// Stops of one segment, from its turning speed ([`segment_speed`]): its direction (in its cross)
/// comes to rest after turning faster than [`SEGMENT_HI`].
fn segment_stops(speed: &[f64]) -> Vec<usize> {
    stops(speed, SEGMENT_HI, SEGMENT_LO)
}

/// Whether a segment is in the middle of a straight swing at frame `f`: moving at more than
/// [`MID_SWING`] of the peak speed of the movement `f` lies in (from the segment's own stop before
/// `f` to the one after, within the run of frames above [`SEGMENT_LO`]), along the arc
/// from where that movement set off to where it arrives (its direction at `f` within
/// [`STRAIGHT_DEG`] of the great circle between them). A curved path (an arm circle) passes
/// through its directions on purpose, and is cut as LabanEditor cuts it.
fn mid_swing(speed: &[f64], dirs: &[Option<Vector3<f64>>], own_stops: &[usize], f: usize) -> bool {
    if speed[f] < SEGMENT_LO {
        return false;
    }
    let mut a = f;
    while a > 0 && speed[a - 1] >= SEGMENT_LO {
        a -= 1;
    }
    let mut b = f;
    while b + 1 < speed.len() && speed[b + 1] >= SEGMENT_LO {
        b += 1;
    }
    let i = own_stops.partition_point(|&s| s < f);
    if i > 0 {
        a = a.max(own_stops[i - 1]);
    }
    if let Some(&next) = own_stops.get(i)
        && next > f
    {
        b = b.min(next);
    }
    let peak = speed[a..=b].iter().copied().fold(0.0, f64::max);
    if speed[f] <= MID_SWING * peak {
        return false;
    }
    let (Some(da), Some(df), Some(db)) = (dirs[a], dirs[f], dirs[b]) else {
        return false;
    };
    let detour = da.angle(&df) + df.angle(&db) - da.angle(&db);
    detour.to_degrees() < STRAIGHT_DEG
}

/// How fast one segment turns (degrees per second, smoothed) in each frame.
fn segment_speed(dirs: &[Option<Vector3<f64>>], fps: f64) -> Vec<f64> {
    let Some(first) = dirs.iter().flatten().next().copied() else {
        return vec![0.0; dirs.len()];
    };
    let mut last = first;
    let filled: Vec<Vector3<f64>> = dirs
        .iter()
        .map(|d| {
            if let Some(v) = d {
                last = *v;
            }
            last
        })
        .collect();
    let s = smooth(&filled, &stop_kernel(fps));
    let mut speed: Vec<f64> = (0..s.len())
        .map(|i| {
            if i == 0 {
                0.0
            } else {
                s[i].angle(&s[i - 1]).to_degrees() * fps
            }
        })
        .collect();
    if speed.len() > 1 {
        speed[0] = speed[1];
    }
    speed
}

/// Stops of the lower body: the hip centre or either ankle comes to rest after moving faster than
/// 0.15 m/s, or a knee stops bending or stretching; plus the first and last frame. Also returns the
/// stops of the hip centre alone (where the weight is at rest). Supports are cut here only, so that a step is measured
/// from where the weight set off to where it arrived, whatever the arms do meanwhile.
fn lower_body_stops(
    samples: &Samples,
    layout: &Layout,
    has_hips: bool,
    fps: f64,
) -> (Vec<usize>, Vec<usize>) {
    let n = samples.p.len();
    if n == 0 {
        return (Vec::new(), Vec::new());
    }
    let mut pelvis = vec![0, n - 1];
    let mut out = vec![0, n - 1];
    let kernel = stop_kernel(fps);
    let mut tracks = vec![filled(samples, RA), filled(samples, LA)];
    if has_hips {
        let (r, l) = (filled(samples, RH), filled(samples, LH));
        tracks.push(r.iter().zip(&l).map(|(a, b)| (a + b) / 2.0).collect());
    }
    for (i, t) in tracks.into_iter().enumerate() {
        if !t.iter().all(finite) {
            continue;
        }
        let s = smooth(&t, &kernel);
        let mut speed: Vec<f64> = (0..n)
            .map(|i| {
                if i == 0 {
                    0.0
                } else {
                    (s[i] - s[i - 1]).norm() * fps
                }
            })
            .collect();
        if n > 1 {
            speed[0] = speed[1];
        }
        let st = stops(&speed, 0.15, 0.05);
        if i == 2 {
            pelvis.extend(st.iter().copied());
        }
        out.extend(st);
    }
    // Knee bend: sinking and rising move the hips too slowly for the thresholds above when slow.
    for (hip, knee, ankle) in [(RH, RK, RA), (LH, LK, LA)] {
        if [hip, knee, ankle]
            .iter()
            .any(|&j| layout.index[j].is_none())
        {
            continue;
        }
        let (h, k, a) = (
            filled(samples, hip),
            filled(samples, knee),
            filled(samples, ankle),
        );
        let thigh: Vec<Option<Vector3<f64>>> =
            (0..n).map(|i| (k[i] - h[i]).try_normalize(1e-9)).collect();
        let shank: Vec<Option<Vector3<f64>>> =
            (0..n).map(|i| (a[i] - k[i]).try_normalize(1e-9)).collect();
        // The bend as a direction in a plane: (cos, sin) of the angle between thigh and shank.
        let bend: Vec<Option<Vector3<f64>>> = thigh
            .iter()
            .zip(&shank)
            .map(|(t, s)| {
                let (t, s) = ((*t)?, (*s)?);
                let ang = t.angle(&s);
                Some(Vector3::new(ang.cos(), ang.sin(), 0.0))
            })
            .collect();
        out.extend(segment_stops(&segment_speed(&bend, fps)));
    }
    out.sort_unstable();
    out.dedup();
    pelvis.sort_unstable();
    pelvis.dedup();
    (out, pelvis)
}

/// Support symbols at each keyframe for the feet that carry weight.
fn support_symbols(
    samples: &Samples,
    contact: &[(bool, bool)],
    keyframes: &[usize],
    pelvis_stops: &[usize],
    yaw_deg: &[f64],
    grid: &Grid,
    t_ms: &dyn Fn(usize) -> f64,
) -> Vec<Symbol> {
    let hips = |f: usize| {
        let r = &samples.p[f];
        if finite(&r[RH]) && finite(&r[LH]) {
            (r[RH] + r[LH]) / 2.0
        } else {
            r[PELVIS]
        }
    };
    let mut out: Vec<Symbol> = Vec::new();
    for w in keyframes.windows(2) {
        let (a, b) = (w[0], w[1]);
        // Travel of the weight since it was last at rest (a step is measured whole even where a
        // foot's landing cuts it), in the facing at that moment.
        let rest = pelvis_stops
            .iter()
            .rev()
            .find(|&&f| f <= a)
            .copied()
            .unwrap_or(a);
        let travel = hips(b) - hips(rest);
        let here = hips(b) - hips(a);
        let yaw = yaw_deg[rest].to_radians();
        let fwd = travel.x * yaw.cos() + travel.y * yaw.sin();
        let left = -travel.x * yaw.sin() + travel.y * yaw.cos();
        const STEP_M: f64 = 0.15;
        let dir = if fwd.hypot(left) < STEP_M || !fwd.is_finite() || !left.is_finite() {
            Direction::Place
        } else {
            Cell {
                band: 2,
                sector: sector_of(left.atan2(fwd).to_degrees()),
            }
            .pose()
            .dir
        };
        for (part, on, hip, knee, ankle) in [
            (Part::RightSupport, contact[b].0, RH, RK, RA),
            (Part::LeftSupport, contact[b].1, LH, LK, LA),
        ] {
            if !on {
                continue;
            }
            let r = &samples.p[b];
            // Knee bend: the angle between thigh and shank; more than 25° off straight is low.
            let bend_deg = if finite(&r[hip]) && finite(&r[knee]) && finite(&r[ankle]) {
                let thigh = r[knee] - r[hip];
                let shank = r[ankle] - r[knee];
                thigh.angle(&shank).to_degrees()
            } else {
                0.0
            };
            let level = if bend_deg > 25.0 {
                Level::Low
            } else {
                Level::Middle
            };
            // Nothing happened to this support when the weight stayed on the same feet throughout,
            // did not travel and kept its level: a hold, which repeats the previous sign's position.
            let same_feet = (a..=b).all(|f| contact[f] == contact[a]);
            let still = here.x.hypot(here.y) < STEP_M / 3.0;
            // The same step going on across a cut where the weight did not rest: one sign.
            if !still
                && let Some(last) = out.iter_mut().rev().find(|s| s.part == part)
                && last.kind == SymbolKind::Direction
                && last.dir == dir
                && last.level == level
                && last.t_end_ms == t_ms(a)
                && pelvis_stops.binary_search(&a).is_err()
            {
                last.t_end_ms = t_ms(b);
                grid.place(last);
                continue;
            }
            let prev = out.iter().rev().find(|s| s.part == part);
            let (kind, dir) = match prev {
                Some(p) if same_feet && still && p.level == level => (SymbolKind::Hold, p.dir),
                _ => (SymbolKind::Direction, dir),
            };
            if kind == SymbolKind::Hold
                && let Some(last) = out.iter_mut().rev().find(|s| s.part == part)
                && last.kind == SymbolKind::Hold
                && last.t_end_ms == t_ms(a)
            {
                last.t_end_ms = t_ms(b);
                grid.place(last);
                continue;
            }
            let mut s = Symbol {
                part,
                kind,
                dir,
                level,
                start_beat: 0.0,
                dur_beats: 0.0,
                t_start_ms: t_ms(a),
                t_end_ms: t_ms(b),
                confidence: samples.conf[b][ankle],
            };
            grid.place(&mut s);
            out.push(s);
        }
    }
    out
}

/// Turns: runs of frames in which the facing turns faster than 20°/s (rate over ±2 frames), whose
/// total change is 22.5° or more; the amount is rounded to eighths.
fn turns(yaw_deg: &[f64], fps: f64, grid: &Grid, t_ms: &dyn Fn(usize) -> f64) -> Vec<Turn> {
    // Unwrap the facing so that a turn through ±180° is measured in full.
    let mut unwrapped = Vec::with_capacity(yaw_deg.len());
    let mut acc = 0.0;
    for (i, &y) in yaw_deg.iter().enumerate() {
        if i > 0 && y.is_finite() && yaw_deg[i - 1].is_finite() {
            let mut d = y - yaw_deg[i - 1];
            d -= 360.0 * (d / 360.0).round();
            acc += d;
        }
        unwrapped.push(acc);
    }
    let n = unwrapped.len();
    const RATE_DEG_S: f64 = 20.0;
    let turning = |f: usize| {
        let (a, b) = (f.saturating_sub(2), (f + 2).min(n - 1));
        b > a && ((unwrapped[b] - unwrapped[a]) / (b - a) as f64 * fps).abs() > RATE_DEG_S
    };
    let mut out = Vec::new();
    let mut f = 0;
    while f < n {
        if !turning(f) {
            f += 1;
            continue;
        }
        let start = f;
        while f < n && turning(f) {
            f += 1;
        }
        let (a, b) = (start, f - 1);
        let delta = unwrapped[b] - unwrapped[a];
        let eighths = (delta.abs() / 45.0).round();
        if delta.abs() < 22.5 || eighths < 1.0 {
            continue;
        }
        // Distance from the rounding border, relative to half an eighth.
        let frac = delta.abs() / 45.0 - eighths;
        let (start_beat, dur_beats) = grid.span(t_ms(a), t_ms(b));
        out.push(Turn {
            // Counter-clockwise seen from above is positive yaw: a turn to the left.
            rotation: if delta > 0.0 {
                Rotation::Left
            } else {
                Rotation::Right
            },
            eighths: eighths as u32,
            start_beat,
            dur_beats,
            t_start_ms: t_ms(a),
            t_end_ms: t_ms(b),
            confidence: (1.0 - 2.0 * frac.abs()).clamp(0.0, 1.0),
        });
    }
    out
}

/// Jumps: runs of at least 3 frames in which neither foot carries weight.
fn jumps(contact: &[(bool, bool)], grid: &Grid, t_ms: &dyn Fn(usize) -> f64) -> Vec<Jump> {
    const MIN_FRAMES: usize = 3;
    let mut out = Vec::new();
    let mut f = 0;
    while f < contact.len() {
        if contact[f].0 || contact[f].1 {
            f += 1;
            continue;
        }
        let start = f;
        while f < contact.len() && !contact[f].0 && !contact[f].1 {
            f += 1;
        }
        // A flight that runs to the end of the take has no landing: not a jump we can vouch for.
        if f - start >= MIN_FRAMES && f < contact.len() && start > 0 {
            let (start_beat, dur_beats) = grid.span(t_ms(start), t_ms(f));
            out.push(Jump {
                start_beat,
                dur_beats,
                t_start_ms: t_ms(start),
                t_end_ms: t_ms(f),
                confidence: ((f - start) as f64 / (2 * MIN_FRAMES) as f64).min(1.0),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sectors_follow_the_rule_at_their_borders() {
        assert_eq!(sector_of(0.0), 0);
        assert_eq!(sector_of(22.5), 0); // (−22.5, 22.5] is forward
        assert_eq!(sector_of(22.6), 1);
        assert_eq!(sector_of(-22.5), 7); // right forward owns −22.5
        assert_eq!(sector_of(90.0), 2);
        assert_eq!(sector_of(157.5), 3);
        assert_eq!(sector_of(157.6), 4);
        assert_eq!(sector_of(-157.5), 4); // back owns −157.5
        assert_eq!(sector_of(-157.4), 5);
        assert_eq!(sector_of(-90.0), 6);
        assert_eq!(sector_of(180.0), 4);
        assert_eq!(band_of(0.0), 0);
        assert_eq!(band_of(22.49), 0);
        assert_eq!(band_of(22.5), 1);
        assert_eq!(band_of(90.0), 2);
        assert_eq!(band_of(157.5), 4);
        assert_eq!(band_of(180.0), 4);
    }

    #[test]
    fn hysteresis_keeps_a_cell_until_past_the_margin() {
        let (c, _) = quantise(90.0, 20.0, None, 3.0);
        assert_eq!(c.pose().dir, Direction::Forward);
        // 24° is past the border at 22.5° but within the 3° margin.
        let (c2, m) = quantise(90.0, 24.0, Some(c), 3.0);
        assert_eq!(c2.pose().dir, Direction::Forward);
        assert_eq!(m, 0.0);
        let (c3, _) = quantise(90.0, 26.0, Some(c2), 3.0);
        assert_eq!(c3.pose().dir, Direction::LeftForward);
        // Without hysteresis the rule is applied as is.
        let (c4, _) = quantise(90.0, 24.0, Some(c), 0.0);
        assert_eq!(c4.pose().dir, Direction::LeftForward);
        // Levels likewise.
        let (h, _) = quantise(60.0, 0.0, None, 3.0);
        assert_eq!(h.pose().level, Level::High);
        let (h2, _) = quantise(69.0, 0.0, Some(h), 3.0);
        assert_eq!(h2.pose().level, Level::High);
        let (h3, _) = quantise(71.0, 0.0, Some(h2), 3.0);
        assert_eq!(h3.pose().level, Level::Middle);
    }

    #[test]
    fn body_cross_is_forward_left_up() {
        // Dancer facing world +X: left shoulder at +Y, spine below the shoulders.
        let c = body_cross(
            Vector3::new(0.0, 0.2, 1.5),
            Vector3::new(0.0, -0.2, 1.5),
            Vector3::new(0.0, 0.0, 1.2),
        )
        .unwrap();
        assert!((c.x - Vector3::x()).norm() < 1e-12);
        assert!((c.y - Vector3::y()).norm() < 1e-12);
        assert!((c.z - Vector3::z()).norm() < 1e-12);
        let (theta, phi) = c.angles(Vector3::new(0.0, -1.0, 0.0)).unwrap();
        assert!((theta - 90.0).abs() < 1e-9 && (phi + 90.0).abs() < 1e-9);
        assert!(c.angles(Vector3::zeros()).is_none());
    }

    /// A straight swing from right to forward (smoothstep, 30 frames at 30 fps) is in mid-swing
    /// halfway; a steady circle through the same directions is not, nor is either near its ends.
    #[test]
    fn mid_swing_is_a_straight_swing_not_a_circle() {
        let fps = 30.0;
        let n = 60;
        let dir = |phi: f64, theta: f64| {
            Some(Vector3::new(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            ))
        };
        let half_pi = std::f64::consts::FRAC_PI_2;
        // Held, then a 90° swing over frames 15..45, then held.
        let straight: Vec<_> = (0..n)
            .map(|f| {
                let u = ((f as f64 - 15.0) / 30.0).clamp(0.0, 1.0);
                dir(-half_pi + half_pi * u * u * (3.0 - 2.0 * u), half_pi)
            })
            .collect();
        let speed = segment_speed(&straight, fps);
        let own = segment_stops(&speed);
        assert!(mid_swing(&speed, &straight, &own, 30));
        assert!(!mid_swing(&speed, &straight, &own, 16));
        assert!(!mid_swing(&speed, &straight, &own, 5));
        // A circle at 45° from the vertical, one turn in the 60 frames: always moving, never
        // straight.
        let circle: Vec<_> = (0..n)
            .map(|f| {
                dir(
                    f as f64 / n as f64 * 2.0 * std::f64::consts::PI,
                    half_pi / 2.0,
                )
            })
            .collect();
        let speed = segment_speed(&circle, fps);
        let own = segment_stops(&speed);
        for f in [15, 30, 45] {
            assert!(!mid_swing(&speed, &circle, &own, f), "frame {f}");
        }
    }
}
