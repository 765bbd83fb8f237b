//! The score model: staff columns (body parts), direction signs with levels, holds, turns, jumps, tempo
//! and meter, plus the per-frame track. It is plain data with serde; how a score is made lives in
//! `notate`, how it is drawn in `svg`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Version of the score JSON written by this crate. Readers reject other versions.
pub const SCORE_VERSION: u32 = 1;

/// A body part: a column of the staff, and a part name of the query language.
///
/// Arm segments follow LabanotationSuite: the upper arm is shoulder→elbow (its JSON says "elbow"), the
/// forearm elbow→wrist ("wrist"), the whole arm shoulder→wrist. `Support` exists only in queries (either
/// support column); scores carry `LeftSupport` and `RightSupport`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// Shoulder→wrist, right.
    RightArm,
    /// Shoulder→wrist, left.
    LeftArm,
    /// Shoulder→elbow, right.
    RightUpperArm,
    /// Elbow→wrist, right.
    RightForearm,
    /// Shoulder→elbow, left.
    LeftUpperArm,
    /// Elbow→wrist, left.
    LeftForearm,
    /// Leg gesture (hip→ankle) of the right leg, while it carries no weight.
    RightLeg,
    /// Leg gesture (hip→ankle) of the left leg, while it carries no weight.
    LeftLeg,
    /// Right support column (steps on the right foot).
    RightSupport,
    /// Left support column (steps on the left foot).
    LeftSupport,
    /// Either support column (queries only).
    Support,
    /// Torso: hip centre → shoulder centre.
    Torso,
    /// Head: neck → head.
    Head,
}

impl Part {
    /// Every part, in declaration order.
    pub const ALL: [Part; 13] = [
        Part::RightArm,
        Part::LeftArm,
        Part::RightUpperArm,
        Part::RightForearm,
        Part::LeftUpperArm,
        Part::LeftForearm,
        Part::RightLeg,
        Part::LeftLeg,
        Part::RightSupport,
        Part::LeftSupport,
        Part::Support,
        Part::Torso,
        Part::Head,
    ];

    /// The staff columns from left to right as the score is read (bottom to top): the left side's arm
    /// columns outermost, then left leg gesture and support, the centre line, and the right side mirrored;
    /// the torso sits in the right body column and the head outside the right arm, as in common practice.
    pub const STAFF: [Part; 12] = [
        Part::LeftArm,
        Part::LeftForearm,
        Part::LeftUpperArm,
        Part::LeftLeg,
        Part::LeftSupport,
        Part::RightSupport,
        Part::RightLeg,
        Part::Torso,
        Part::RightUpperArm,
        Part::RightForearm,
        Part::RightArm,
        Part::Head,
    ];

    /// The snake_case name used in JSON and in the query language.
    pub fn name(self) -> &'static str {
        match self {
            Part::RightArm => "right_arm",
            Part::LeftArm => "left_arm",
            Part::RightUpperArm => "right_upper_arm",
            Part::RightForearm => "right_forearm",
            Part::LeftUpperArm => "left_upper_arm",
            Part::LeftForearm => "left_forearm",
            Part::RightLeg => "right_leg",
            Part::LeftLeg => "left_leg",
            Part::RightSupport => "right_support",
            Part::LeftSupport => "left_support",
            Part::Support => "support",
            Part::Torso => "torso",
            Part::Head => "head",
        }
    }

    /// The part of the other side (torso, head and `support` are their own mirror).
    pub fn mirror(self) -> Part {
        match self {
            Part::RightArm => Part::LeftArm,
            Part::LeftArm => Part::RightArm,
            Part::RightUpperArm => Part::LeftUpperArm,
            Part::LeftUpperArm => Part::RightUpperArm,
            Part::RightForearm => Part::LeftForearm,
            Part::LeftForearm => Part::RightForearm,
            Part::RightLeg => Part::LeftLeg,
            Part::LeftLeg => Part::RightLeg,
            Part::RightSupport => Part::LeftSupport,
            Part::LeftSupport => Part::RightSupport,
            p => p,
        }
    }
}

/// One of the nine Labanotation directions: place, or one of eight horizontal directions at 45°.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Direction {
    /// Straight up (high), at the body (middle) or straight down (low).
    Place,
    /// Forward (φ = 0°).
    Forward,
    /// Left forward diagonal (φ = 45°).
    LeftForward,
    /// Side left (φ = 90°).
    Left,
    /// Left back diagonal (φ = 135°).
    LeftBack,
    /// Back (φ = 180°).
    Back,
    /// Right back diagonal (φ = −135°).
    RightBack,
    /// Side right (φ = −90°).
    Right,
    /// Right forward diagonal (φ = −45°).
    RightForward,
}

impl Direction {
    /// Every direction, place first, then counter-clockwise from forward (seen from above).
    pub const ALL: [Direction; 9] = [
        Direction::Place,
        Direction::Forward,
        Direction::LeftForward,
        Direction::Left,
        Direction::LeftBack,
        Direction::Back,
        Direction::RightBack,
        Direction::Right,
        Direction::RightForward,
    ];

    /// The horizontal angle φ in degrees (0 forward, +90 left), `None` for place.
    pub fn phi_deg(self) -> Option<f64> {
        Some(match self {
            Direction::Place => return None,
            Direction::Forward => 0.0,
            Direction::LeftForward => 45.0,
            Direction::Left => 90.0,
            Direction::LeftBack => 135.0,
            Direction::Back => 180.0,
            Direction::RightBack => -135.0,
            Direction::Right => -90.0,
            Direction::RightForward => -45.0,
        })
    }

    /// The long kebab-case name (`left-forward`), as JSON and the query printer write it.
    pub fn name(self) -> &'static str {
        match self {
            Direction::Place => "place",
            Direction::Forward => "forward",
            Direction::LeftForward => "left-forward",
            Direction::Left => "left",
            Direction::LeftBack => "left-back",
            Direction::Back => "back",
            Direction::RightBack => "right-back",
            Direction::Right => "right",
            Direction::RightForward => "right-forward",
        }
    }

    /// The direction mirrored left↔right (φ → −φ).
    pub fn mirror(self) -> Direction {
        match self {
            Direction::LeftForward => Direction::RightForward,
            Direction::RightForward => Direction::LeftForward,
            Direction::Left => Direction::Right,
            Direction::Right => Direction::Left,
            Direction::LeftBack => Direction::RightBack,
            Direction::RightBack => Direction::LeftBack,
            d => d,
        }
    }
}

/// Level of a direction sign: striped (high), dot (middle), black (low).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    /// Above the horizontal (θ < 67.5°).
    High,
    /// About horizontal (67.5° ≤ θ < 112.5°); LabanotationSuite's "Normal".
    Middle,
    /// Below the horizontal (θ ≥ 112.5°).
    Low,
}

impl Level {
    /// Every level, high first.
    pub const ALL: [Level; 3] = [Level::High, Level::Middle, Level::Low];

    /// The name JSON and the query printer use.
    pub fn name(self) -> &'static str {
        match self {
            Level::High => "high",
            Level::Middle => "middle",
            Level::Low => "low",
        }
    }
}

/// A direction with its level: one cell of the 9 × 3 vocabulary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Pose {
    /// Direction.
    pub dir: Direction,
    /// Level.
    pub level: Level,
}

/// Which way a turn goes, seen from above: right = clockwise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rotation {
    /// Clockwise seen from above.
    Right,
    /// Counter-clockwise seen from above.
    Left,
}

/// What a symbol in a column means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SymbolKind {
    /// A movement into `dir`/`level`, arriving at the end of the symbol.
    Direction,
    /// The part stays where the previous symbol left it (`dir`/`level` repeat that position).
    Hold,
}

/// One sign in a staff column.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Symbol {
    /// The column.
    pub part: Part,
    /// Direction sign or hold.
    pub kind: SymbolKind,
    /// Direction reached (for a hold: kept).
    pub dir: Direction,
    /// Level reached (for a hold: kept).
    pub level: Level,
    /// Start on the half-beat grid, in beats from the start of the motion.
    pub start_beat: f64,
    /// Length on the half-beat grid (≥ 0.5).
    pub dur_beats: f64,
    /// Start in milliseconds from the first frame (not rounded to the grid).
    pub t_start_ms: f64,
    /// End in milliseconds.
    pub t_end_ms: f64,
    /// How sure the notation is, in [0, 1]: distance of the segment from its sector border, times the
    /// tracker's confidence in the joints where it reports one.
    pub confidence: f64,
}

/// A whole-body turn (pivot), from the change of pelvis yaw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Turn {
    /// Clockwise (right) or counter-clockwise (left) seen from above.
    pub rotation: Rotation,
    /// Amount in eighths of a full turn (1 = 45°).
    pub eighths: u32,
    /// Start on the half-beat grid.
    pub start_beat: f64,
    /// Length on the half-beat grid.
    pub dur_beats: f64,
    /// Start in milliseconds.
    pub t_start_ms: f64,
    /// End in milliseconds.
    pub t_end_ms: f64,
    /// In [0, 1]: how far the measured angle is from the rounding border between two amounts.
    pub confidence: f64,
}

/// A jump: a gap in both support columns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Jump {
    /// Take-off on the half-beat grid.
    pub start_beat: f64,
    /// Time in the air on the half-beat grid.
    pub dur_beats: f64,
    /// Take-off in milliseconds.
    pub t_start_ms: f64,
    /// Landing in milliseconds.
    pub t_end_ms: f64,
    /// In [0, 1]: how clearly both feet were off the floor.
    pub confidence: f64,
}

/// Where the tempo came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TempoSource {
    /// Given by the caller (metadata).
    Given,
    /// Estimated from the periodicity of the movement.
    Estimated,
    /// No clear period: the default of 120 beats per minute.
    Default,
}

/// Tempo of the score.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tempo {
    /// Beats per minute.
    pub bpm: f64,
    /// Where the figure came from.
    pub source: TempoSource,
}

impl Tempo {
    /// Milliseconds per beat.
    pub fn beat_ms(&self) -> f64 {
        60_000.0 / self.bpm
    }
}

/// Meter: beats per bar over the beat unit (4/4, 3/4, …).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Meter {
    /// Beats per bar.
    pub beats_per_bar: u32,
    /// Note value of one beat (4 = quarter).
    pub beat_unit: u32,
}

/// A keyframe: a frame where the movement comes to a stop (a speed minimum of the end effectors).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// Frame index in the motion.
    pub frame: usize,
    /// Its time in milliseconds from the first frame.
    pub t_ms: f64,
}

/// One frame of the per-frame track, before segmentation into symbols.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameSample {
    /// Time of the frame in milliseconds from the first frame.
    pub t_ms: f64,
    /// Direction and level of every notated part in this frame.
    pub parts: BTreeMap<Part, Pose>,
}

/// A Labanotation score of one motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Always [`SCORE_VERSION`] for scores this crate writes.
    pub version: u32,
    /// Frame rate of the motion the score was made from.
    pub fps: f64,
    /// Length of the motion in milliseconds.
    pub duration_ms: f64,
    /// Tempo: the length of one beat.
    pub tempo: Tempo,
    /// Meter, for bar lines.
    pub meter: Meter,
    /// The staff columns present, left to right.
    pub columns: Vec<Part>,
    /// The starting position of every notated part (written before the double bar line).
    pub start_position: BTreeMap<Part, Pose>,
    /// Keyframes in time order (the first and last frame included).
    pub keyframes: Vec<Keyframe>,
    /// Direction signs and holds, ordered by start time, then by column.
    pub symbols: Vec<Symbol>,
    /// Whole-body turns in time order.
    pub turns: Vec<Turn>,
    /// Jumps in time order.
    pub jumps: Vec<Jump>,
    /// The per-frame track.
    pub frames: Vec<FrameSample>,
}

/// Errors reading a score from JSON.
#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    /// Not valid score JSON.
    #[error("invalid score JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// A version this crate does not read.
    #[error("score version {0} is not supported (this build reads version {SCORE_VERSION})")]
    Version(u32),
}

impl Score {
    /// Serialises the score as JSON.
    pub fn to_json(&self) -> String {
        // Every field is plain data with string map keys, so serialisation cannot fail.
        serde_json::to_string(self).unwrap_or_else(|e| unreachable!("score JSON: {e}"))
    }

    /// Reads a score from JSON, checking its version.
    pub fn from_json(s: &str) -> Result<Score, ScoreError> {
        let score: Score = serde_json::from_str(s)?;
        if score.version != SCORE_VERSION {
            return Err(ScoreError::Version(score.version));
        }
        Ok(score)
    }

    /// The symbols of one column, in time order.
    pub fn column(&self, part: Part) -> impl Iterator<Item = &Symbol> {
        self.symbols.iter().filter(move |s| s.part == part)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_match_serde() {
        for p in Part::ALL {
            assert_eq!(
                serde_json::to_string(&p).unwrap(),
                format!("\"{}\"", p.name())
            );
            assert_eq!(p.mirror().mirror(), p);
        }
        for d in Direction::ALL {
            assert_eq!(
                serde_json::to_string(&d).unwrap(),
                format!("\"{}\"", d.name())
            );
            assert_eq!(d.mirror().mirror(), d);
            if let Some(phi) = d.phi_deg() {
                let m = d.mirror().phi_deg().unwrap();
                assert!((phi + m).abs() < 1e-12 || (phi.abs() - 180.0).abs() < 1e-12);
            }
        }
        for l in Level::ALL {
            assert_eq!(
                serde_json::to_string(&l).unwrap(),
                format!("\"{}\"", l.name())
            );
        }
    }

    #[test]
    fn wrong_version_is_refused() {
        let s = Score {
            version: 7,
            fps: 30.0,
            duration_ms: 0.0,
            tempo: Tempo {
                bpm: 120.0,
                source: TempoSource::Default,
            },
            meter: Meter {
                beats_per_bar: 4,
                beat_unit: 4,
            },
            columns: vec![],
            start_position: BTreeMap::new(),
            keyframes: vec![],
            symbols: vec![],
            turns: vec![],
            jumps: vec![],
            frames: vec![],
        };
        let e = Score::from_json(&s.to_json()).unwrap_err();
        assert!(matches!(e, ScoreError::Version(7)), "{e}");
        assert!(Score::from_json("{\"version\": 1}").is_err());
    }
}
