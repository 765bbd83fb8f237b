//! LabanotationSuite's JSON (what its LabanEditor writes as `*.naive.json`, `*.total.json` and
//! `*.parallel.json`), read into a [`Score`] and written from one. It owns the mapping of names only;
//! the notation rules live in `notate`.
//!
//! The format holds the four arm columns and nothing else: one object named after the recording, with
//! entries `PositionN`, each a `start time` in milliseconds (a string), a `duration`, the `head`
//! (LabanEditor always writes `Forward`/`Normal`), `right elbow` and `left elbow` (our upper arms),
//! `right wrist` and `left wrist` (our forearms) as `[direction, level]` (`Place`, `Forward`,
//! `Right Forward`, … `Left Backward`; `High`, `Normal` = middle, `Low`) and a `rotation`
//! (`ToLeft`, `0`). Supports, leg gestures, torso, head, turns and jumps are not in the format: the
//! writer leaves them out and the reader makes none. The reader ignores `duration` (1, and −1 on the
//! last entry), `head` and `rotation`, and the writer writes LabanEditor's values for them.
//!
//! A file read becomes a score whose keyframes and per-frame track are its entries (frame = start
//! time / 33 ms, LabanEditor's frame period), with a direction sign or hold per arm column between
//! consecutive entries, confidence 1 and the default tempo of 120 beats per minute. Times are
//! LabanEditor's as written (it labels each frame with the previous frame's time, see SCIENCE.md §4).

use std::collections::BTreeMap;

use serde_json::Value;

use crate::score::{
    Direction, FrameSample, Keyframe, Level, Meter, Part, Pose, SCORE_VERSION, Score, Symbol,
    SymbolKind, Tempo, TempoSource,
};

/// LabanEditor's frame period in milliseconds.
pub const LS_FRAME_MS: f64 = 33.0;

/// The four columns of the format: its key and our part, in its order.
const COLUMNS: [(&str, Part); 4] = [
    ("right elbow", Part::RightUpperArm),
    ("right wrist", Part::RightForearm),
    ("left elbow", Part::LeftUpperArm),
    ("left wrist", Part::LeftForearm),
];

/// Which of a score's timelines to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LsFlavour {
    /// Every frame of the per-frame track `frames[]`, as LabanEditor's "naive" files.
    Frames,
    /// The pose at every keyframe, as its "total" and "parallel" files.
    Keyframes,
}

/// Why LabanotationSuite JSON could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum LsJsonError {
    /// Not JSON.
    #[error("invalid JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// JSON of another shape.
    #[error("not LabanotationSuite JSON: {0}")]
    Shape(String),
    /// A score lacks an arm column the format needs.
    #[error("the score has no {0} at {1} ms; LabanotationSuite JSON needs all four arm columns")]
    MissingColumn(&'static str, f64),
}

fn shape(what: impl Into<String>) -> LsJsonError {
    LsJsonError::Shape(what.into())
}

fn direction(s: &str) -> Option<Direction> {
    Some(match s {
        "Place" => Direction::Place,
        "Forward" => Direction::Forward,
        "Right Forward" => Direction::RightForward,
        "Right" => Direction::Right,
        "Right Backward" => Direction::RightBack,
        "Backward" => Direction::Back,
        "Left Backward" => Direction::LeftBack,
        "Left" => Direction::Left,
        "Left Forward" => Direction::LeftForward,
        _ => return None,
    })
}

fn direction_name(d: Direction) -> &'static str {
    match d {
        Direction::Place => "Place",
        Direction::Forward => "Forward",
        Direction::RightForward => "Right Forward",
        Direction::Right => "Right",
        Direction::RightBack => "Right Backward",
        Direction::Back => "Backward",
        Direction::LeftBack => "Left Backward",
        Direction::Left => "Left",
        Direction::LeftForward => "Left Forward",
    }
}

fn level(s: &str) -> Option<Level> {
    Some(match s {
        "High" => Level::High,
        "Normal" => Level::Middle,
        "Low" => Level::Low,
        _ => return None,
    })
}

fn level_name(l: Level) -> &'static str {
    match l {
        Level::High => "High",
        Level::Middle => "Normal",
        Level::Low => "Low",
    }
}

/// Half-beat grid at the default tempo.
fn place(s: &mut Symbol, beat_ms: f64) {
    let half = |t: f64| (t / beat_ms * 2.0).round() / 2.0;
    s.start_beat = half(s.t_start_ms);
    s.dur_beats = (half(s.t_end_ms) - s.start_beat).max(0.5);
}

/// Reads LabanotationSuite JSON: the recording's name and its score.
pub fn read_ls(json: &str) -> Result<(String, Score), LsJsonError> {
    let v: Value = serde_json::from_str(json)?;
    let top = v
        .as_object()
        .ok_or_else(|| shape("the top level is no object"))?;
    let mut it = top.iter();
    let (Some((name, body)), None) = (it.next(), it.next()) else {
        return Err(shape("the top level must hold exactly one recording"));
    };
    let body = body
        .as_object()
        .ok_or_else(|| shape(format!("{name:?} is no object")))?;
    let mut entries: Vec<(u64, f64, [Pose; 4])> = Vec::with_capacity(body.len());
    for (key, e) in body {
        let idx: u64 = key
            .strip_prefix("Position")
            .and_then(|n| n.parse().ok())
            .ok_or_else(|| shape(format!("entry {key:?} is not PositionN")))?;
        let t: f64 = e["start time"][0]
            .as_str()
            .and_then(|s| s.trim().parse().ok())
            .filter(|t: &f64| t.is_finite() && *t >= 0.0)
            .ok_or_else(|| shape(format!("{key}: no start time")))?;
        let mut poses = [Pose {
            dir: Direction::Place,
            level: Level::Low,
        }; 4];
        for (slot, (col, _)) in poses.iter_mut().zip(COLUMNS) {
            let d = e[col][0].as_str().and_then(direction);
            let l = e[col][1].as_str().and_then(level);
            let (Some(dir), Some(level)) = (d, l) else {
                return Err(shape(format!(
                    "{key}: {col} is {}, not [direction, level]",
                    e[col]
                )));
            };
            *slot = Pose { dir, level };
        }
        entries.push((idx, t, poses));
    }
    if entries.is_empty() {
        return Err(shape(format!("{name:?} has no entries")));
    }
    entries.sort_by_key(|e| e.0);

    let tempo = Tempo {
        bpm: 120.0,
        source: TempoSource::Default,
    };
    let beat_ms = tempo.beat_ms();
    let mut symbols = Vec::new();
    for (s, (_, part)) in COLUMNS.iter().enumerate() {
        let mut out: Vec<Symbol> = Vec::new();
        for w in entries.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let pose = b.2[s];
            let kind = if pose == a.2[s] {
                SymbolKind::Hold
            } else {
                SymbolKind::Direction
            };
            if let Some(last) = out.last_mut()
                && kind == SymbolKind::Hold
                && last.kind == SymbolKind::Hold
                && last.dir == pose.dir
                && last.level == pose.level
            {
                last.t_end_ms = b.1;
                place(last, beat_ms);
                continue;
            }
            let mut sym = Symbol {
                part: *part,
                kind,
                dir: pose.dir,
                level: pose.level,
                start_beat: 0.0,
                dur_beats: 0.0,
                t_start_ms: a.1,
                t_end_ms: b.1,
                confidence: 1.0,
            };
            place(&mut sym, beat_ms);
            out.push(sym);
        }
        symbols.extend(out);
    }
    // Time order, then the staff's column order, as `notate` writes them.
    let rank = |p: Part| Part::STAFF.iter().position(|&q| q == p);
    symbols.sort_by(|a, b| {
        a.t_start_ms
            .total_cmp(&b.t_start_ms)
            .then_with(|| rank(a.part).cmp(&rank(b.part)))
    });
    let mut columns: Vec<Part> = COLUMNS.iter().map(|c| c.1).collect();
    columns.sort_by_key(|&p| rank(p));
    let parts = |poses: &[Pose; 4]| -> BTreeMap<Part, Pose> {
        COLUMNS
            .iter()
            .zip(poses)
            .map(|((_, p), q)| (*p, *q))
            .collect()
    };
    let score = Score {
        version: SCORE_VERSION,
        fps: 1000.0 / LS_FRAME_MS,
        duration_ms: entries.last().map_or(0.0, |e| e.1),
        tempo,
        meter: Meter {
            beats_per_bar: 4,
            beat_unit: 4,
        },
        columns,
        start_position: parts(&entries[0].2),
        keyframes: entries
            .iter()
            .map(|e| Keyframe {
                frame: (e.1 / LS_FRAME_MS).round() as usize,
                t_ms: e.1,
            })
            .collect(),
        symbols,
        turns: Vec::new(),
        jumps: Vec::new(),
        frames: entries
            .iter()
            .map(|e| FrameSample {
                t_ms: e.1,
                parts: parts(&e.2),
            })
            .collect(),
    };
    Ok((name.clone(), score))
}

/// The pose of `part` at keyframe time `t`: the start position at the first keyframe, else the sign
/// that ends there (or runs across it), else what the column last reached.
fn pose_at(score: &Score, part: Part, t: f64, first: bool, last: Option<Pose>) -> Option<Pose> {
    if first {
        return score.start_position.get(&part).copied().or(last);
    }
    score
        .column(part)
        .find(|s| s.t_start_ms < t && s.t_end_ms >= t)
        .map(|s| Pose {
            dir: s.dir,
            level: s.level,
        })
        .or(last)
}

/// LabanEditor writes whole milliseconds for keyframes ("67") and tenths for frames ("1.0"); other
/// times are written exactly.
fn time_text(t: f64, flavour: LsFlavour) -> String {
    if t.fract() == 0.0 {
        match flavour {
            LsFlavour::Frames => format!("{t:.1}"),
            LsFlavour::Keyframes => format!("{t:.0}"),
        }
    } else {
        format!("{t}")
    }
}

/// Writes the arm columns of a score as LabanotationSuite JSON under the recording name `name`, laid
/// out as LabanEditor lays it out (entries in order, two-space indent). Only the four arm columns
/// are written; the format has no others.
pub fn write_ls(score: &Score, name: &str, flavour: LsFlavour) -> Result<String, LsJsonError> {
    // (key, time, poses)
    let mut entries: Vec<(String, f64, [Pose; 4])> = Vec::new();
    match flavour {
        LsFlavour::Frames => {
            for (i, f) in score.frames.iter().enumerate() {
                let mut poses = [Pose {
                    dir: Direction::Place,
                    level: Level::Low,
                }; 4];
                for (slot, (col, part)) in poses.iter_mut().zip(COLUMNS) {
                    *slot = *f
                        .parts
                        .get(&part)
                        .ok_or(LsJsonError::MissingColumn(col, f.t_ms))?;
                }
                entries.push((format!("Position{i}"), f.t_ms, poses));
            }
        }
        LsFlavour::Keyframes => {
            let mut last: [Option<Pose>; 4] = [None; 4];
            let n = score.keyframes.len();
            for (i, k) in score.keyframes.iter().enumerate() {
                let mut poses = [Pose {
                    dir: Direction::Place,
                    level: Level::Low,
                }; 4];
                for (s, (col, part)) in COLUMNS.iter().enumerate() {
                    let p = pose_at(score, *part, k.t_ms, i == 0, last[s])
                        .ok_or(LsJsonError::MissingColumn(col, k.t_ms))?;
                    last[s] = Some(p);
                    poses[s] = p;
                }
                // LabanEditor names its last keyframe after its frame, the others by their order.
                let key = if i + 1 == n && n > 1 {
                    format!("Position{}", k.frame)
                } else {
                    format!("Position{i}")
                };
                entries.push((key, k.t_ms, poses));
            }
        }
    }
    let pair = |a: &str, b: &str| format!("[\n        \"{a}\", \n        \"{b}\"\n      ]");
    let mut out = String::new();
    out.push_str("{\n  ");
    out.push_str(&serde_json::to_string(name)?);
    out.push_str(": {");
    let n = entries.len();
    for (i, (key, t, poses)) in entries.iter().enumerate() {
        out.push_str(&format!("\n    \"{key}\": {{\n"));
        out.push_str(&format!(
            "      \"start time\": [\n        \"{}\"\n      ], \n",
            time_text(*t, flavour)
        ));
        let duration = if i + 1 == n { "-1" } else { "1" };
        out.push_str(&format!(
            "      \"duration\": [\n        \"{duration}\"\n      ], \n"
        ));
        out.push_str(&format!(
            "      \"head\": {}, \n",
            pair("Forward", "Normal")
        ));
        for ((col, _), p) in COLUMNS.iter().zip(poses) {
            out.push_str(&format!(
                "      \"{col}\": {}, \n",
                pair(direction_name(p.dir), level_name(p.level))
            ));
        }
        out.push_str(&format!(
            "      \"rotation\": {}\n    }}",
            pair("ToLeft", "0")
        ));
        if i + 1 < n {
            out.push(',');
            out.push(' ');
        }
    }
    out.push_str("\n  }\n}");
    Ok(out)
}
