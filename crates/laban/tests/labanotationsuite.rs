//! Acceptance against Microsoft's LabanotationSuite (`../shared/data/labanotationsuite/`): each Kinect
//! recording is read with `formats::kinect::read`, notated with the default options, and its per-frame
//! track compared with the LabanEditor's `*.naive.json` for the four arm segments; the keyframes are
//! compared with `*.total.json`. Run with `--nocapture` to see the figures.

use std::path::{Path, PathBuf};

use laban::{
    Direction, Level, LsFlavour, NotateOptions, Part, Pose, Score, notate, read_ls, write_ls,
};
use motion::{Motion, MotionData};
use nalgebra::Vector3;

const RECORDINGS: [&str; 3] = ["Ges01_wavehand", "Ges02_balancinghands", "Ges03_drawlines"];

/// LabanotationSuite's JSON names for the arm segments and our parts.
const SEGMENTS: [(&str, Part); 4] = [
    ("right elbow", Part::RightUpperArm),
    ("right wrist", Part::RightForearm),
    ("left elbow", Part::LeftUpperArm),
    ("left wrist", Part::LeftForearm),
];

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/labanotationsuite")
}

/// The recording as LabanEditor loads it: where the Kinect dropped frames (a timestamp step over
/// 40 ms), `step / 30 ms` − 1 frames are linearly interpolated in, so that its JSON entry k is frame k
/// of this motion. The reader gives the positions; the timestamps are read here from column 0 because
/// the motion model keeps only a frame rate.
fn load_gap_filled(csv: &[u8]) -> Motion {
    let imported = formats::kinect::read(csv).expect("the recording parses");
    let m = imported.motion;
    let ticks: Vec<i64> = std::str::from_utf8(csv)
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').next().unwrap().trim().parse().unwrap())
        .collect();
    assert_eq!(ticks.len(), m.frame_count());
    let MotionData::Positions {
        positions,
        confidence,
    } = &m.data
    else {
        panic!("Kinect data are positions")
    };
    let confidence = confidence.as_ref().unwrap();
    let j = m.skeleton.len();
    let mut p: Vec<Vector3<f64>> = Vec::new();
    let mut c: Vec<f32> = Vec::new();
    for f in 0..ticks.len() {
        if f > 0 {
            // LabanEditor's integer milliseconds and integer frame count.
            let gap_ms = (ticks[f] - ticks[f - 1]) / 10_000;
            if gap_ms > 40 {
                let cnt = gap_ms / 30;
                for k in 1..cnt {
                    let w = k as f64 / cnt as f64;
                    for i in 0..j {
                        let a = positions[(f - 1) * j + i];
                        let b = positions[f * j + i];
                        p.push(a + (b - a) * w);
                        c.push(confidence[(f - 1) * j + i].min(confidence[f * j + i]));
                    }
                }
            }
        }
        p.extend_from_slice(&positions[f * j..(f + 1) * j]);
        c.extend_from_slice(&confidence[f * j..(f + 1) * j]);
    }
    Motion::new(
        m.skeleton.clone(),
        m.fps,
        m.source,
        MotionData::Positions {
            positions: p,
            confidence: Some(c),
        },
    )
    .unwrap()
}

fn direction(s: &str) -> Direction {
    match s {
        "Place" => Direction::Place,
        "Forward" => Direction::Forward,
        "Right Forward" => Direction::RightForward,
        "Right" => Direction::Right,
        "Right Backward" => Direction::RightBack,
        "Backward" => Direction::Back,
        "Left Backward" => Direction::LeftBack,
        "Left" => Direction::Left,
        "Left Forward" => Direction::LeftForward,
        _ => panic!("unknown LabanotationSuite direction {s:?}"),
    }
}

fn level(s: &str) -> Level {
    match s {
        "High" => Level::High,
        "Normal" => Level::Middle,
        "Low" => Level::Low,
        _ => panic!("unknown LabanotationSuite level {s:?}"),
    }
}

/// Entries of a LabanEditor JSON file in `PositionN` order: (start time in ms, arm poses).
fn entries(path: &Path, name: &str) -> Vec<(f64, [Pose; 4])> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let obj = v[name].as_object().unwrap();
    let mut out: Vec<(usize, f64, [Pose; 4])> = obj
        .iter()
        .map(|(k, e)| {
            let idx: usize = k.trim_start_matches("Position").parse().unwrap();
            let t: f64 = e["start time"][0].as_str().unwrap().parse().unwrap();
            let poses = SEGMENTS.map(|(key, _)| Pose {
                dir: direction(e[key][0].as_str().unwrap()),
                level: level(e[key][1].as_str().unwrap()),
            });
            (idx, t, poses)
        })
        .collect();
    out.sort_by_key(|e| e.0);
    out.into_iter().map(|(_, t, p)| (t, p)).collect()
}

/// Per-segment agreement of the score's per-frame track with the naive entries: entry k against
/// frame k of the gap-filled motion (LabanEditor labels entry k with 1 + 33·k ms).
fn agreement(score: &Score, naive: &[(f64, [Pose; 4])]) -> [f64; 4] {
    let mut hits = [0usize; 4];
    for (k, (_, poses)) in naive.iter().enumerate() {
        for (s, (_, part)) in SEGMENTS.iter().enumerate() {
            if score.frames[k].parts.get(part) == Some(&poses[s]) {
                hits[s] += 1;
            }
        }
    }
    hits.map(|h| h as f64 / naive.len() as f64)
}

/// The pose a part holds at keyframe `frame` by the score's symbols: the start position at the first
/// keyframe, else the symbol (direction or hold) that ends there.
fn symbol_pose(score: &Score, part: Part, frame: usize) -> Option<Pose> {
    if score.keyframes.first().map(|k| k.frame) == Some(frame) {
        return score.start_position.get(&part).copied();
    }
    let t = score.keyframes.iter().find(|k| k.frame == frame)?.t_ms;
    score
        .column(part)
        .find(|s| s.t_start_ms < t && s.t_end_ms >= t)
        .map(|s| Pose {
            dir: s.dir,
            level: s.level,
        })
}

#[test]
fn agrees_with_labanotationsuite() {
    let dir = data_dir();
    if !dir.is_dir() {
        println!(
            "skipped: {} is missing (the LabanotationSuite reference data)",
            dir.display()
        );
        return;
    }
    let opts = NotateOptions::default();
    let mut all = Vec::new();
    let (mut kf_hits, mut kf_total) = (0usize, 0usize);
    let (mut label_hits, mut label_total, mut exact_label_hits) = (0usize, 0usize, 0usize);
    println!(
        "per-frame track (rule alone) against naive.json; symbols with {}° hysteresis against total.json",
        opts.hysteresis_deg
    );
    for name in RECORDINGS {
        let csv = std::fs::read(dir.join(format!("{name}.csv"))).unwrap();
        let motion = load_gap_filled(&csv);
        let score = notate(&motion, &opts).unwrap();
        // The same without hysteresis, to tell its effect on the symbols apart.
        let exact = NotateOptions {
            hysteresis_deg: 0.0,
            ..opts.clone()
        };
        let score_exact = notate(&motion, &exact).unwrap();
        let naive = entries(&dir.join(format!("{name}.naive.json")), name);
        assert_eq!(
            naive.len(),
            motion.frame_count(),
            "{name}: one naive entry per gap-filled frame"
        );
        let a = agreement(&score, &naive);
        println!(
            "{name}: right upper arm {:.1} %, right forearm {:.1} %, left upper arm {:.1} %, left forearm {:.1} %, mean {:.1} % of {} frames",
            100.0 * a[0],
            100.0 * a[1],
            100.0 * a[2],
            100.0 * a[3],
            25.0 * a.iter().sum::<f64>(),
            naive.len()
        );
        all.push(a);

        // Keyframes: LabanEditor labels entry k with 1 + 33·k ms; compare in frames, then in our ms.
        let total = entries(&dir.join(format!("{name}.total.json")), name);
        let frame_ms = 1000.0 / motion.fps;
        let ours: Vec<usize> = score.keyframes.iter().map(|k| k.frame).collect();
        let mut hits = 0;
        let mut exact = 0;
        let mut misses = Vec::new();
        for (t, poses) in &total {
            let k = ((t - 1.0) / 33.0).round() as i64;
            // Where a keyframe is shared, do the symbols there say what LabanEditor's keyframe says?
            if ours.contains(&(k as usize)) {
                for (s, (_, part)) in SEGMENTS.iter().enumerate() {
                    label_total += 1;
                    if symbol_pose(&score, *part, k as usize) == Some(poses[s]) {
                        label_hits += 1;
                    }
                    if symbol_pose(&score_exact, *part, k as usize) == Some(poses[s]) {
                        exact_label_hits += 1;
                    }
                }
            }
            let nearest = ours
                .iter()
                .map(|&f| (f as i64 - k).abs())
                .min()
                .unwrap_or(i64::MAX);
            if nearest == 0 {
                exact += 1;
            }
            if nearest as f64 * frame_ms <= 100.0 {
                hits += 1;
            } else {
                misses.push((k, nearest));
            }
        }
        println!(
            "{name}: keyframes within 100 ms of total.json: {hits}/{} ({exact} on the same frame; ours {}, theirs {}; misses (frame, distance in frames): {misses:?})",
            total.len(),
            ours.len(),
            total.len()
        );
        kf_hits += hits;
        kf_total += total.len();
    }
    let per_segment = |s: usize| all.iter().map(|a| a[s]).sum::<f64>() / all.len() as f64;
    let mean = all.iter().flatten().sum::<f64>() / (4 * all.len()) as f64;
    println!(
        "all: right upper arm {:.1} %, right forearm {:.1} %, left upper arm {:.1} %, left forearm {:.1} %, mean {:.2} %",
        100.0 * per_segment(0),
        100.0 * per_segment(1),
        100.0 * per_segment(2),
        100.0 * per_segment(3),
        100.0 * mean
    );
    let kf = kf_hits as f64 / kf_total as f64;
    println!(
        "keyframes within 100 ms: {kf_hits}/{kf_total} = {:.1} %",
        100.0 * kf
    );
    let labels = label_hits as f64 / label_total as f64;
    println!(
        "symbols at shared keyframes equal to total.json: {label_hits}/{label_total} = {:.1} %",
        100.0 * labels
    );
    println!(
        "the same without hysteresis: {exact_label_hits}/{label_total} = {:.1} %",
        100.0 * exact_label_hits as f64 / label_total as f64
    );
    // The track applies LabanotationSuite's rule to the same interpolated samples, so it must agree on
    // every frame; a single differing frame means the rule or the loader drifted.
    assert!(mean >= 0.999, "agreement {:.2} %", 100.0 * mean);
    assert!(kf >= 0.95, "keyframes {:.1} %", 100.0 * kf);
    // Not every keyframe symbol can equal LabanEditor's: the 2° hysteresis keeps the previous cell
    // near a border, and where a segment is in mid-swing at a keyframe we do not cut its column
    // (LabanEditor writes the cell it passes through; we write the one it is heading to). 112 of
    // 128 when this was written; 118 before the mid-swing rule.
    assert!(labels >= 0.85, "keyframe symbols {:.1} %", 100.0 * labels);
}

/// LabanotationSuite JSON both ways: every shared file read, written back and read again gives the
/// same score, and the written file equals the original in every field but `duration` (LabanEditor
/// writes −1 on the last entry and, in one file, on the first; the reader ignores it). Our notation of
/// each recording written as a naive file agrees with LabanEditor's exactly as the track itself does.
#[test]
fn labanotationsuite_json_both_ways() {
    let dir = data_dir();
    if !dir.is_dir() {
        println!("skipped: {} is missing", dir.display());
        return;
    }
    let strip = |mut v: serde_json::Value| {
        for rec in v.as_object_mut().unwrap().values_mut() {
            for e in rec.as_object_mut().unwrap().values_mut() {
                e.as_object_mut().unwrap().remove("duration");
            }
        }
        v
    };
    for name in RECORDINGS {
        for kind in ["naive", "total", "parallel"] {
            let path = dir.join(format!("{name}.{kind}.json"));
            let text = std::fs::read_to_string(&path).unwrap();
            let (read_name, score) = read_ls(&text).unwrap();
            assert_eq!(read_name, name);
            let flavour = if kind == "naive" {
                LsFlavour::Frames
            } else {
                LsFlavour::Keyframes
            };
            let written = write_ls(&score, name, flavour).unwrap();
            let (_, again) = read_ls(&written).unwrap();
            assert_eq!(again, score, "{name}.{kind}: read, write, read");
            let original: serde_json::Value = serde_json::from_str(&text).unwrap();
            let ours: serde_json::Value = serde_json::from_str(&written).unwrap();
            assert_eq!(strip(ours), strip(original), "{name}.{kind}: written file");
            // Our score JSON carries it too.
            assert_eq!(Score::from_json(&score.to_json()).unwrap(), score);
        }

        // Our notation, written as a naive file and compared entry by entry with LabanEditor's.
        let csv = std::fs::read(dir.join(format!("{name}.csv"))).unwrap();
        let score = notate(&load_gap_filled(&csv), &NotateOptions::default()).unwrap();
        let naive = entries(&dir.join(format!("{name}.naive.json")), name);
        let (_, ours) = read_ls(&write_ls(&score, name, LsFlavour::Frames).unwrap()).unwrap();
        let mut hits = [0usize; 4];
        for (k, (_, poses)) in naive.iter().enumerate() {
            for (s, (_, part)) in SEGMENTS.iter().enumerate() {
                if ours.frames[k].parts.get(part) == Some(&poses[s]) {
                    hits[s] += 1;
                }
            }
        }
        let via_file = hits.iter().sum::<usize>() as f64 / (4 * naive.len()) as f64;
        let direct = agreement(&score, &naive).iter().sum::<f64>() / 4.0;
        println!(
            "{name}: our notation written as LabanotationSuite JSON agrees with naive.json on {:.1} % (the track itself: {:.1} %)",
            100.0 * via_file,
            100.0 * direct
        );
        assert_eq!(
            via_file, direct,
            "{name}: the file must carry the track as it is"
        );
        assert!(via_file >= 0.999, "{name}: {via_file}");
    }
}
