//! Random but plausible scores, for benchmarks and retrieval tests: every staff column moving on the
//! half-beat grid, steps that alternate feet with the free leg gesturing, turns now and then; and
//! [`plant`], which writes a known phrase into a score so that a search has something to find.

use std::collections::BTreeMap;

use crate::score::{
    Direction, Level, Meter, Part, Pose, Rotation, SCORE_VERSION, Score, Symbol, SymbolKind, Tempo,
    TempoSource, Turn,
};

/// SplitMix64: small, fast and good enough for test data (not for anything secret).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// One element of a non-empty slice.
    pub fn pick<T: Copy>(&mut self, xs: &[T]) -> T {
        xs[self.below(xs.len())]
    }
}

/// The gesture columns a random score fills.
const GESTURES: [Part; 8] = [
    Part::RightUpperArm,
    Part::RightForearm,
    Part::RightArm,
    Part::LeftUpperArm,
    Part::LeftForearm,
    Part::LeftArm,
    Part::Torso,
    Part::Head,
];

/// A random direction sign.
pub fn random_pose(rng: &mut Rng) -> Pose {
    Pose {
        dir: rng.pick(&Direction::ALL),
        level: rng.pick(&Level::ALL),
    }
}

fn symbol(part: Part, kind: SymbolKind, pose: Pose, start: f64, dur: f64, beat_ms: f64) -> Symbol {
    Symbol {
        part,
        kind,
        dir: pose.dir,
        level: pose.level,
        start_beat: start,
        dur_beats: dur,
        t_start_ms: start * beat_ms,
        t_end_ms: (start + dur) * beat_ms,
        confidence: 1.0,
    }
}

/// A random score of about `seconds`, at a random tempo of 90–130 beats per minute.
pub fn random_score(rng: &mut Rng, seconds: f64) -> Score {
    let bpm = 90.0 + 40.0 * rng.unit();
    let beat_ms = 60_000.0 / bpm;
    let beats = (seconds * 1000.0 / beat_ms * 2.0).floor() / 2.0;
    let mut symbols = Vec::new();
    let mut start_position = BTreeMap::new();
    for part in GESTURES {
        let mut prev = if part == Part::Torso || part == Part::Head {
            Pose {
                dir: Direction::Place,
                level: Level::High,
            }
        } else {
            Pose {
                dir: Direction::Place,
                level: Level::Low,
            }
        };
        start_position.insert(part, prev);
        let mut t = 0.0;
        while t < beats {
            let dur = rng.pick(&[1.0f64, 1.0, 1.5, 2.0]).min(beats - t);
            let upright = matches!(part, Part::Torso | Part::Head) && rng.unit() < 0.6;
            let (kind, pose) = if rng.unit() < 0.15 {
                (SymbolKind::Hold, prev)
            } else if upright {
                (
                    SymbolKind::Direction,
                    Pose {
                        dir: Direction::Place,
                        level: Level::High,
                    },
                )
            } else {
                // A dancer's next sign is seldom across the sphere: at most 90° from the last.
                let mut pose = random_pose(rng);
                while crate::index::sign_cost(prev, pose) > 0.5 {
                    pose = random_pose(rng);
                }
                (SymbolKind::Direction, pose)
            };
            let kind = if pose == prev { SymbolKind::Hold } else { kind };
            symbols.push(symbol(part, kind, pose, t, dur, beat_ms));
            prev = pose;
            t += dur;
        }
    }
    // Steps of one beat, mostly alternating feet; the free leg gestures (or hangs, unwritten).
    let mut t = 0.0;
    let mut right = rng.unit() < 0.5;
    let mut turns = Vec::new();
    while t < beats {
        let dur = rng.pick(&[0.5f64, 1.0, 1.0, 2.0]).min(beats - t);
        if rng.unit() < 0.8 {
            right = !right;
        }
        let (support, free) = if right {
            (Part::RightSupport, Part::LeftLeg)
        } else {
            (Part::LeftSupport, Part::RightLeg)
        };
        let step = Pose {
            dir: if rng.unit() < 0.5 {
                Direction::Place
            } else {
                rng.pick(&Direction::ALL[1..])
            },
            level: if rng.unit() < 0.7 {
                Level::Middle
            } else {
                Level::Low
            },
        };
        symbols.push(symbol(
            support,
            SymbolKind::Direction,
            step,
            t,
            dur,
            beat_ms,
        ));
        if rng.unit() < 0.6 {
            let gesture = Pose {
                dir: rng.pick(&Direction::ALL[1..]),
                level: rng.pick(&[Level::Middle, Level::Low]),
            };
            symbols.push(symbol(
                free,
                SymbolKind::Direction,
                gesture,
                t,
                dur,
                beat_ms,
            ));
        }
        if rng.unit() < 0.08 {
            let eighths = rng.pick(&[1, 2, 2, 4, 8]);
            turns.push(Turn {
                rotation: if rng.unit() < 0.5 {
                    Rotation::Right
                } else {
                    Rotation::Left
                },
                eighths,
                start_beat: t,
                dur_beats: dur,
                t_start_ms: t * beat_ms,
                t_end_ms: (t + dur) * beat_ms,
                confidence: 1.0,
            });
        }
        t += dur;
    }
    symbols.sort_by(|a, b| a.start_beat.total_cmp(&b.start_beat));
    let mut columns: Vec<Part> = GESTURES.to_vec();
    columns.extend([
        Part::RightLeg,
        Part::LeftLeg,
        Part::RightSupport,
        Part::LeftSupport,
    ]);
    Score {
        version: SCORE_VERSION,
        fps: 30.0,
        duration_ms: beats * beat_ms,
        tempo: Tempo {
            bpm,
            source: TempoSource::Given,
        },
        meter: Meter {
            beats_per_bar: 4,
            beat_unit: 4,
        },
        columns,
        start_position,
        keyframes: Vec::new(),
        symbols,
        turns,
        jumps: Vec::new(),
        frames: Vec::new(),
    }
}

/// Writes `phrase` (signs and their lengths in beats) into `part`'s column from `at_beat` on,
/// replacing what was there; symbols cut by the phrase are shortened. Returns the phrase's end beat.
pub fn plant(score: &mut Score, part: Part, phrase: &[(Pose, f64)], at_beat: f64) -> f64 {
    let beat_ms = score.tempo.beat_ms();
    let end = at_beat + phrase.iter().map(|p| p.1).sum::<f64>();
    let mut kept = Vec::with_capacity(score.symbols.len() + phrase.len());
    for s in score.symbols.drain(..) {
        let s_end = s.start_beat + s.dur_beats;
        if s.part != part || s_end <= at_beat || s.start_beat >= end {
            kept.push(s);
            continue;
        }
        // Keep the parts outside the phrase.
        if s.start_beat < at_beat {
            let dur = at_beat - s.start_beat;
            kept.push(symbol(
                part,
                s.kind,
                Pose {
                    dir: s.dir,
                    level: s.level,
                },
                s.start_beat,
                dur,
                beat_ms,
            ));
        }
        if s_end > end {
            let pose = Pose {
                dir: s.dir,
                level: s.level,
            };
            kept.push(symbol(
                part,
                SymbolKind::Hold,
                pose,
                end,
                s_end - end,
                beat_ms,
            ));
        }
    }
    let mut t = at_beat;
    for &(pose, dur) in phrase {
        kept.push(symbol(part, SymbolKind::Direction, pose, t, dur, beat_ms));
        t += dur;
    }
    kept.sort_by(|a, b| a.start_beat.total_cmp(&b.start_beat));
    score.symbols = kept;
    let needed = end * beat_ms;
    if score.duration_ms < needed {
        score.duration_ms = needed;
    }
    end
}
