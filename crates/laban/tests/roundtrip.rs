//! Round trip: random scores are played with `animate`, notated again with `notate`, and every
//! generated sign is looked for in the notated score (same column, direction and level; arrival within
//! half a beat). Run with `--nocapture` for the per-kind figures.
//!
//! The generator writes what a notator would: each arm moves on its own time line (the upper arm and
//! the forearm together or alone, with holds of varying length between), the lower body has its own
//! time line of steps in the eight directions and in place, changes of level, standing on one foot with
//! the other leg gesturing, weight transfers, jumps and turns; durations are one to two beats mostly,
//! with some half beats. Tempo (72–120 beats per minute) and the playback factor (×0.8–×1.25) vary
//! per score, and `notate` is told the played tempo, as metadata would.

use std::collections::BTreeMap;

use laban::{
    AnimateOptions, Direction, Jump, Level, Meter, NotateOptions, Part, Pose, Rotation,
    SCORE_VERSION, Score, Symbol, SymbolKind, Tempo, TempoSource, Turn, animate, notate,
};

/// xorshift64*: a small seeded generator, so every run tests the same scores.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
    fn pick<T: Copy>(&mut self, xs: &[T]) -> T {
        xs[self.below(xs.len())]
    }
}

const HORIZONTAL: [Direction; 8] = [
    Direction::Forward,
    Direction::LeftForward,
    Direction::Left,
    Direction::LeftBack,
    Direction::Back,
    Direction::RightBack,
    Direction::Right,
    Direction::RightForward,
];

/// Unit vector of a pose (forward, left, up), as `animate` plays it.
fn vector(p: Pose) -> [f64; 3] {
    let theta: f64 = match (p.dir, p.level) {
        (Direction::Place, Level::High) => 0.0,
        (Direction::Place, _) => 180.0,
        (_, Level::High) => 45.0,
        (_, Level::Middle) => 90.0,
        (_, Level::Low) => 135.0,
    };
    let phi = p.dir.phi_deg().unwrap_or(0.0).to_radians();
    let theta = theta.to_radians();
    [
        theta.sin() * phi.cos(),
        theta.sin() * phi.sin(),
        theta.cos(),
    ]
}

fn angle_deg(a: Pose, b: Pose) -> f64 {
    let (u, v) = (vector(a), vector(b));
    (u[0] * v[0] + u[1] * v[1] + u[2] * v[2])
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// Arm poses a dancer reaches on that side: every cell but place middle (no direction for a limb)
/// and the back diagonal across the body (right arm left-back), which the torso blocks.
fn arm_poses(right: bool) -> Vec<Pose> {
    let across = if right {
        Direction::LeftBack
    } else {
        Direction::RightBack
    };
    let mut out = vec![
        Pose {
            dir: Direction::Place,
            level: Level::High,
        },
        Pose {
            dir: Direction::Place,
            level: Level::Low,
        },
    ];
    for d in HORIZONTAL {
        if d == across {
            continue;
        }
        for l in Level::ALL {
            out.push(Pose { dir: d, level: l });
        }
    }
    out
}

/// Leg gestures: a leg off the floor, low or at hip height, not crossing behind the other leg.
fn leg_poses(right: bool) -> Vec<Pose> {
    let across = if right {
        Direction::LeftBack
    } else {
        Direction::RightBack
    };
    HORIZONTAL
        .iter()
        .filter(|&&d| d != across)
        .flat_map(|&d| {
            [Level::Low, Level::Middle]
                .into_iter()
                .map(move |l| Pose { dir: d, level: l })
        })
        .collect()
}

struct Gen {
    beat_ms: f64,
    symbols: Vec<Symbol>,
    turns: Vec<Turn>,
    jumps: Vec<Jump>,
}

impl Gen {
    fn sign(&mut self, part: Part, pose: Pose, start: f64, dur: f64) {
        self.symbols.push(Symbol {
            part,
            kind: SymbolKind::Direction,
            dir: pose.dir,
            level: pose.level,
            start_beat: start,
            dur_beats: dur,
            t_start_ms: start * self.beat_ms,
            t_end_ms: (start + dur) * self.beat_ms,
            confidence: 1.0,
        });
    }
}

/// One arm's time line: movements of the upper arm, the forearm or both, with holds between.
fn arm_line(g: &mut Gen, rng: &mut Rng, right: bool, beats: f64) {
    let (upper_part, fore_part) = if right {
        (Part::RightUpperArm, Part::RightForearm)
    } else {
        (Part::LeftUpperArm, Part::LeftForearm)
    };
    let poses = arm_poses(right);
    let hang = Pose {
        dir: Direction::Place,
        level: Level::Low,
    };
    let (mut upper, mut fore) = (hang, hang);
    let mut t = rng.pick(&[0.0, 0.5, 1.0, 2.0]);
    loop {
        let dur = rng.pick(&[1.0, 1.0, 1.0, 1.5, 2.0, 2.0, 0.5]);
        if t + dur > beats {
            break;
        }
        let which = rng.pick(&[0, 0, 1, 2]); // both, upper only, forearm only
        let new_upper = if which == 2 {
            upper
        } else {
            loop {
                let p = rng.pick(&poses);
                if p != upper {
                    break p;
                }
            }
        };
        // The forearm bends at most 100° away from the upper arm (an elbow's range, roughly).
        let reachable: Vec<Pose> = poses
            .iter()
            .copied()
            .filter(|&p| angle_deg(p, new_upper) <= 100.0)
            .collect();
        let new_fore = if which == 1 {
            if angle_deg(fore, new_upper) <= 100.0 {
                fore
            } else {
                // The forearm cannot stay where it is: it moves along.
                rng.pick(&reachable)
            }
        } else {
            rng.pick(&reachable)
        };
        if new_upper != upper {
            g.sign(upper_part, new_upper, t, dur);
        }
        if new_fore != fore {
            g.sign(fore_part, new_fore, t, dur);
        }
        upper = new_upper;
        fore = new_fore;
        t += dur + rng.pick(&[0.0, 0.0, 0.5, 1.0, 1.0, 2.0]);
    }
}

#[derive(Clone, Copy)]
enum Lower {
    /// Weight on both feet at this level.
    Both(Level),
    /// Weight on one foot (right when true); the other leg in a gesture.
    Single(bool, Level, Pose),
}

fn support_parts(right: bool) -> (Part, Part) {
    if right {
        (Part::RightSupport, Part::LeftLeg)
    } else {
        (Part::LeftSupport, Part::RightLeg)
    }
}

/// The lower body's time line: steps, levels, one-foot balances with gestures, jumps and turns.
fn lower_line(g: &mut Gen, rng: &mut Rng, beats: f64) {
    let mut state = Lower::Both(Level::Middle);
    let mut t = rng.pick(&[0.0, 1.0, 2.0]);
    let levels = [Level::Middle, Level::Middle, Level::Low];
    loop {
        let gap: f64 = rng.pick(&[0.0, 0.5, 1.0, 1.0, 2.0]);
        let dur = rng.pick(&[1.0, 1.0, 2.0]);
        if t + dur + 1.0 > beats {
            break;
        }
        let u = rng.unit();
        state = match state {
            Lower::Both(level) => {
                if u < 0.25 {
                    // A step on both feet (the second closes beside the first) in a direction.
                    let pose = Pose {
                        dir: rng.pick(&HORIZONTAL),
                        level: rng.pick(&levels),
                    };
                    g.sign(Part::RightSupport, pose, t, dur);
                    g.sign(Part::LeftSupport, pose, t, dur);
                    Lower::Both(pose.level)
                } else if u < 0.4 {
                    // Sinking into plié or rising out of it, in place.
                    let to = if level == Level::Low {
                        Level::Middle
                    } else {
                        Level::Low
                    };
                    let pose = Pose {
                        dir: Direction::Place,
                        level: to,
                    };
                    g.sign(Part::RightSupport, pose, t, dur);
                    g.sign(Part::LeftSupport, pose, t, dur);
                    Lower::Both(to)
                } else if u < 0.65 {
                    // Onto one foot, in place or stepping, the other leg gesturing.
                    let right = rng.chance(0.5);
                    let pose = Pose {
                        dir: if rng.chance(0.5) {
                            Direction::Place
                        } else {
                            rng.pick(&HORIZONTAL)
                        },
                        level: rng.pick(&levels),
                    };
                    let (support, leg) = support_parts(right);
                    let gesture = rng.pick(&leg_poses(!right));
                    g.sign(support, pose, t, dur);
                    g.sign(leg, gesture, t, dur);
                    Lower::Single(right, pose.level, gesture)
                } else if u < 0.8 && level == Level::Middle {
                    let d = rng.pick(&[0.5, 1.0]);
                    g.jumps.push(Jump {
                        start_beat: t,
                        dur_beats: d,
                        t_start_ms: t * g.beat_ms,
                        t_end_ms: (t + d) * g.beat_ms,
                        confidence: 1.0,
                    });
                    t += d + gap.max(0.5);
                    continue;
                } else {
                    let eighths = rng.pick(&[1, 2, 2, 3, 4]);
                    let d = if eighths == 1 { 1.0 } else { dur };
                    g.turns.push(Turn {
                        rotation: if rng.chance(0.5) {
                            Rotation::Left
                        } else {
                            Rotation::Right
                        },
                        eighths,
                        start_beat: t,
                        dur_beats: d,
                        t_start_ms: t * g.beat_ms,
                        t_end_ms: (t + d) * g.beat_ms,
                        confidence: 1.0,
                    });
                    t += d + gap;
                    continue;
                }
            }
            Lower::Single(right, level, gesture) => {
                let (support, leg) = support_parts(right);
                if u < 0.3 {
                    // The free leg moves to another gesture.
                    let to = loop {
                        let p = rng.pick(&leg_poses(!right));
                        if p != gesture {
                            break p;
                        }
                    };
                    g.sign(leg, to, t, dur);
                    Lower::Single(right, level, to)
                } else if u < 0.7 {
                    // Back onto both feet, closing in place or stepping.
                    let pose = Pose {
                        dir: if rng.chance(0.6) {
                            Direction::Place
                        } else {
                            rng.pick(&HORIZONTAL)
                        },
                        level: rng.pick(&levels),
                    };
                    g.sign(Part::RightSupport, pose, t, dur);
                    g.sign(Part::LeftSupport, pose, t, dur);
                    let _ = support;
                    Lower::Both(pose.level)
                } else {
                    // Weight transfer: the gesturing leg steps, the other one lifts.
                    let (new_support, new_leg) = support_parts(!right);
                    let pose = Pose {
                        dir: rng.pick(&HORIZONTAL),
                        level: rng.pick(&levels),
                    };
                    let lifted = rng.pick(&leg_poses(right));
                    g.sign(new_support, pose, t, dur);
                    g.sign(new_leg, lifted, t, dur);
                    Lower::Single(!right, pose.level, lifted)
                }
            }
        };
        t += dur + gap;
    }
    // End standing on both feet, so the last balance is not left hanging.
    if let Lower::Single(..) = state {
        let pose = Pose {
            dir: Direction::Place,
            level: Level::Middle,
        };
        let t = t.min(beats - 1.0);
        g.sign(Part::RightSupport, pose, t, 1.0);
        g.sign(Part::LeftSupport, pose, t, 1.0);
    }
}

fn random_score(rng: &mut Rng) -> Score {
    let bpm = 72.0 + 48.0 * rng.unit();
    let beats = 32.0;
    let mut g = Gen {
        beat_ms: 60_000.0 / bpm,
        symbols: Vec::new(),
        turns: Vec::new(),
        jumps: Vec::new(),
    };
    arm_line(&mut g, rng, true, beats);
    arm_line(&mut g, rng, false, beats);
    lower_line(&mut g, rng, beats);
    g.symbols
        .sort_by(|a, b| a.t_start_ms.total_cmp(&b.t_start_ms));
    let hang = Pose {
        dir: Direction::Place,
        level: Level::Low,
    };
    let start_position: BTreeMap<Part, Pose> = [
        Part::RightUpperArm,
        Part::RightForearm,
        Part::LeftUpperArm,
        Part::LeftForearm,
    ]
    .into_iter()
    .map(|p| (p, hang))
    .collect();
    Score {
        version: SCORE_VERSION,
        fps: 30.0,
        duration_ms: (beats + 1.0) * g.beat_ms,
        tempo: Tempo {
            bpm,
            source: TempoSource::Given,
        },
        meter: Meter {
            beats_per_bar: 4,
            beat_unit: 4,
        },
        columns: Part::STAFF.to_vec(),
        start_position,
        keyframes: Vec::new(),
        symbols: g.symbols,
        turns: g.turns,
        jumps: g.jumps,
        frames: Vec::new(),
    }
}

#[derive(Default, Clone, Copy)]
struct Tally {
    found: usize,
    total: usize,
    start_within: usize,
}

impl Tally {
    fn add(&mut self, found: bool, start_ok: bool) {
        self.total += 1;
        if found {
            self.found += 1;
            if start_ok {
                self.start_within += 1;
            }
        }
    }
    fn pct(&self) -> f64 {
        100.0 * self.found as f64 / self.total.max(1) as f64
    }
}

fn kind_of(p: Part) -> usize {
    match p {
        Part::RightLeg | Part::LeftLeg => 1,
        Part::RightSupport | Part::LeftSupport => 2,
        _ => 0,
    }
}

/// Plays `count` random scores and tallies what comes back: arms, legs, supports, turns, jumps.
fn round_trip(count: usize, seed: u64) -> [Tally; 5] {
    let mut rng = Rng(seed);
    let mut tally = [Tally::default(); 5];
    let mut misses: Vec<String> = Vec::new();
    for n in 0..count {
        let score = random_score(&mut rng);
        let factor = 0.8 + 0.45 * rng.unit();
        let motion = animate(
            &score,
            &AnimateOptions {
                fps: 30.0,
                tempo_factor: factor,
            },
        )
        .expect("a generated score plays");
        let opts = NotateOptions {
            tempo_bpm: Some(score.tempo.bpm * factor),
            ..NotateOptions::default()
        };
        let back = notate(&motion, &opts).expect("the played score is notated");
        // Half a beat of the played tempo.
        let tol = score.tempo.beat_ms() / factor / 2.0;
        for g in &score.symbols {
            let (t0, t1) = (g.t_start_ms / factor, g.t_end_ms / factor);
            let hit = back.column(g.part).find(|s| {
                s.kind == SymbolKind::Direction
                    && s.dir == g.dir
                    && s.level == g.level
                    && (s.t_end_ms - t1).abs() <= tol
            });
            tally[kind_of(g.part)].add(
                hit.is_some(),
                hit.is_some_and(|s| (s.t_start_ms - t0).abs() <= tol),
            );
            if hit.is_none() && misses.len() < 12 {
                let near: Vec<String> = back
                    .column(g.part)
                    .filter(|s| (s.t_end_ms - t1).abs() <= 3.0 * tol)
                    .map(|s| {
                        format!(
                            "{:?} {} {} {:.0}–{:.0}",
                            s.kind,
                            s.dir.name(),
                            s.level.name(),
                            s.t_start_ms,
                            s.t_end_ms
                        )
                    })
                    .collect();
                misses.push(format!(
                    "score {n}: {} {} {} {:.0}–{:.0} ms; notated nearby: {near:?}",
                    g.part.name(),
                    g.dir.name(),
                    g.level.name(),
                    t0,
                    t1
                ));
            }
        }
        for g in &score.turns {
            let (t0, t1) = (g.t_start_ms / factor, g.t_end_ms / factor);
            let hit = back.turns.iter().any(|s| {
                s.rotation == g.rotation
                    && s.eighths == g.eighths
                    && (s.t_start_ms - t0).abs() <= tol
                    && (s.t_end_ms - t1).abs() <= tol
            });
            tally[3].add(hit, true);
            if !hit && misses.len() < 12 {
                misses.push(format!(
                    "score {n}: turn {:?} {} {t0:.0}–{t1:.0} ms; notated {:?}",
                    g.rotation,
                    g.eighths,
                    back.turns
                        .iter()
                        .map(|s| (
                            s.rotation,
                            s.eighths,
                            s.t_start_ms as i64,
                            s.t_end_ms as i64
                        ))
                        .collect::<Vec<_>>()
                ));
            }
        }
        for g in &score.jumps {
            let (t0, t1) = (g.t_start_ms / factor, g.t_end_ms / factor);
            let hit = back
                .jumps
                .iter()
                .any(|s| (s.t_start_ms - t0).abs() <= tol && (s.t_end_ms - t1).abs() <= tol);
            tally[4].add(hit, true);
            if !hit && misses.len() < 12 {
                misses.push(format!(
                    "score {n}: jump {t0:.0}–{t1:.0} ms; notated {:?}",
                    back.jumps
                        .iter()
                        .map(|s| (s.t_start_ms as i64, s.t_end_ms as i64))
                        .collect::<Vec<_>>()
                ));
            }
        }
    }
    for m in &misses {
        println!("miss: {m}");
    }
    tally
}

fn report_and_check(count: usize, tally: &[Tally; 5], floor_pct: f64) {
    let names = ["arms", "legs", "supports", "turns", "jumps"];
    for (name, t) in names.iter().zip(tally) {
        println!(
            "{name}: {}/{} = {:.1} % recovered{}",
            t.found,
            t.total,
            t.pct(),
            if *name == "turns" || *name == "jumps" {
                " (start and end within half a beat)".to_string()
            } else {
                format!(
                    " (arrival within half a beat; start also within half a beat for {})",
                    t.start_within
                )
            }
        );
    }
    let found: usize = tally.iter().map(|t| t.found).sum();
    let total: usize = tally.iter().map(|t| t.total).sum();
    let all = 100.0 * found as f64 / total as f64;
    println!("all {count} scores: {found}/{total} = {all:.2} % of the generated signs recovered");
    for (name, t) in names.iter().zip(tally) {
        assert!(t.total > 0, "the generator made no {name}");
    }
    assert!(
        all >= floor_pct,
        "round trip recovers {all:.2} %, under {floor_pct} %"
    );
}

/// The acceptance: ≥ 98 % of the signs of 200 random scores recovered (0.7 s here: `laban`
/// is optimised in the test profile).
#[test]
fn scores_survive_animate_then_notate() {
    let count = 200;
    let tally = round_trip(count, 0x5eed_1a8a);
    report_and_check(count, &tally, 98.0);
}
