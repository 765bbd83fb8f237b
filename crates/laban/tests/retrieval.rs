//! Retrieval quality over a synthetic archive: 2,000 motions of random movement (random scores played
//! by `animate`), with known phrases planted in some of them — some played ×0.7–×1.4 faster or slower,
//! some mirrored — notated again by `notate` and indexed. Typed queries of 3–8 symbols must find them:
//! recall@10 ≥ 0.95 and precision of the top hit ≥ 0.9. Run with `--nocapture` for the figures, and
//! with `ORCHESIS_RETRIEVAL_DEBUG=1` for every query that misses something.
//!
//! What counts as a right answer comes from the generated scores, not from the search: a window is
//! relevant when the generated score (after planting) has the query's signs, consecutively and in the
//! query's rhythm (at one tempo within ×0.5…×2), in the queried column there (or, for a query with
//! `@mirror`, the mirror image in the other column). A random score that happens to contain a phrase
//! is as right an answer as a planted one.

use laban::query::{Duration, Item, Query, Sign, Track};
use laban::random::{Rng, plant, random_score};
use laban::{
    AnimateOptions, Direction, Index, Level, NotateOptions, Part, Pose, Score, SymbolKind, Tokens,
    animate, notate,
};

const MOTIONS: usize = 2_000;
const SECONDS: f64 = 20.0;
const PHRASES: usize = 40;
/// Motions each phrase is planted in.
const COPIES: usize = 5;
/// Playback speed of each copy.
const TEMPI: [f64; COPIES] = [1.0, 0.7, 1.4, 0.85, 1.2];
const PARTS: [Part; 4] = [
    Part::RightUpperArm,
    Part::LeftUpperArm,
    Part::RightForearm,
    Part::LeftForearm,
];

struct Phrase {
    part: Part,
    signs: Vec<(Pose, f64)>,
    mirror: bool,
}

fn phrase(rng: &mut Rng) -> Phrase {
    let n = 3 + rng.below(6);
    let mut signs: Vec<(Pose, f64)> = Vec::new();
    while signs.len() < n {
        let pose = Pose {
            dir: rng.pick(&Direction::ALL[1..]),
            level: rng.pick(&Level::ALL),
        };
        // As in the random movement around it: no sign more than 90° from the one before.
        if signs
            .last()
            .is_none_or(|l| l.0 != pose && laban::index::sign_cost(l.0, pose) <= 0.5)
        {
            signs.push((pose, rng.pick(&[1.0, 1.0, 1.5, 2.0])));
        }
    }
    Phrase {
        part: rng.pick(&PARTS),
        signs,
        mirror: rng.unit() < 0.5,
    }
}

fn mirrored(p: &Phrase) -> (Part, Vec<(Pose, f64)>) {
    (
        p.part.mirror(),
        p.signs
            .iter()
            .map(|&(pose, d)| {
                (
                    Pose {
                        dir: pose.dir.mirror(),
                        level: pose.level,
                    },
                    d,
                )
            })
            .collect(),
    )
}

fn query_of(p: &Phrase) -> Query {
    Query {
        tracks: vec![Track {
            part: p.part,
            items: p
                .signs
                .iter()
                .map(|&(pose, beats)| Item {
                    sign: Sign::Direction {
                        dir: pose.dir,
                        level: pose.level,
                    },
                    duration: Duration::Beats(beats),
                })
                .collect(),
        }],
        mirror: p.mirror,
        tempo: None,
        tol: None,
        top: Some(10),
        filters: Vec::new(),
    }
}

/// A generated motion: its score as written (for the oracle) and the played speed.
struct Truth {
    score: Score,
    tempo_factor: f64,
}

/// The column's signs with holds merged: (pose, start ms, end ms) in played time.
fn column(t: &Truth, part: Part) -> Vec<(Pose, f64, f64)> {
    let mut out: Vec<(Pose, f64, f64)> = Vec::new();
    for s in t.score.column(part) {
        let pose = Pose {
            dir: s.dir,
            level: s.level,
        };
        let (a, b) = (s.t_start_ms / t.tempo_factor, s.t_end_ms / t.tempo_factor);
        match out.last_mut() {
            Some(last) if s.kind == SymbolKind::Hold || last.0 == pose => last.2 = b,
            _ => out.push((pose, a, b)),
        }
    }
    out
}

/// Windows (ms, played time) where the generated score has the phrase's signs, consecutively, in the
/// phrase's rhythm: the inner signs' lengths (the outer ones may run on in holds) are the phrase's
/// at one tempo within ×0.5…×2, give or take a quarter (a query says how long each sign lasts).
fn occurrences(t: &Truth, part: Part, signs: &[(Pose, f64)]) -> Vec<(f64, f64)> {
    let col = column(t, part);
    let beat_ms = t.score.tempo.beat_ms();
    let k = signs.len();
    col.windows(k)
        .filter(|w| w.iter().zip(signs).all(|(c, p)| c.0 == p.0))
        .filter(|w| {
            let ratios: Vec<f64> = (1..k - 1)
                .map(|j| (w[j].2 - w[j].1) / (signs[j].1 * beat_ms))
                .collect();
            let (lo, hi) = ratios
                .iter()
                .fold((f64::MAX, 0.0f64), |(a, b), &r| (a.min(r), b.max(r)));
            ratios.is_empty() || (hi <= lo * 1.25 && lo >= 0.5 / 1.1 && hi <= 2.0 * 1.1)
        })
        .map(|w| (w[0].1, w[k - 1].2))
        .collect()
}

/// The archive the notation's stop rules were tuned on, and one generated afresh to check them.
const TUNING_SEED: u64 = 2026;
const HELD_OUT_SEED: u64 = 7;

#[test]
fn typed_queries_find_planted_phrases() {
    archive(TUNING_SEED);
}

#[test]
fn typed_queries_find_planted_phrases_in_a_held_out_archive() {
    archive(HELD_OUT_SEED);
}

/// Builds the archive of `seed`, searches it and checks the figures. Motion k's random movement
/// comes from seed k + 1 for the tuning archive (as when the figures were first measured) and from
/// a disjoint range for any other.
fn archive(seed: u64) {
    let mut rng = Rng::new(seed);
    let phrases: Vec<Phrase> = (0..PHRASES).map(|_| phrase(&mut rng)).collect();
    let motion_seed = |k: usize| {
        let base = if seed == TUNING_SEED {
            0
        } else {
            seed * 1_000_000
        };
        base + k as u64 + 1
    };
    // Scores: random movement; phrase i in motions COPIES·i … COPIES·i + COPIES − 1.
    let truths: Vec<Truth> = (0..MOTIONS)
        .map(|k| {
            let mut r = Rng::new(motion_seed(k));
            let mut score = random_score(&mut r, SECONDS);
            let mut tempo_factor = 1.0;
            if k < PHRASES * COPIES {
                let (p, copy) = (&phrases[k / COPIES], k % COPIES);
                tempo_factor = TEMPI[copy];
                let (part, signs) = if p.mirror && copy >= 3 {
                    mirrored(p)
                } else {
                    (p.part, p.signs.clone())
                };
                let len: f64 = signs.iter().map(|s| s.1).sum();
                let beats = score.duration_ms / score.tempo.beat_ms();
                let room = (beats - len - 4.0).max(0.0);
                let at = 2.0 + (r.unit() * room * 2.0).floor() / 2.0;
                plant(&mut score, part, &signs, at);
            }
            Truth {
                score,
                tempo_factor,
            }
        })
        .collect();

    // Animate, notate with the written tempo (as a take's metadata gives it), index; both cores.
    let notated: Vec<(usize, Tokens)> = std::thread::scope(|s| {
        let chunks: Vec<_> = truths
            .chunks(MOTIONS.div_ceil(2))
            .enumerate()
            .map(|(c, chunk)| {
                s.spawn(move || {
                    chunk
                        .iter()
                        .enumerate()
                        .map(|(i, t)| {
                            let motion = animate(
                                &t.score,
                                &AnimateOptions {
                                    fps: 30.0,
                                    tempo_factor: t.tempo_factor,
                                },
                            )
                            .expect("animate");
                            let options = NotateOptions {
                                tempo_bpm: Some(t.score.tempo.bpm),
                                ..Default::default()
                            };
                            let score = notate(&motion, &options).expect("notate");
                            (c * MOTIONS.div_ceil(2) + i, Tokens::from_score(&score))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        chunks
            .into_iter()
            .flat_map(|h| h.join().expect("worker"))
            .collect()
    });
    let mut index = Index::new();
    for (k, tokens) in notated {
        index.insert(k as u128, tokens);
    }
    let (recall, precision, occurrences) = evaluate(&index, &phrases, &truths);
    println!(
        "archive {seed}: retrieval over {MOTIONS} notated motions ({} planted, {occurrences} true occurrences of {PHRASES} queries): \
         recall@10 {recall:.3}, precision of the top hit {precision:.3}",
        PHRASES * COPIES
    );

    // The search alone, on the scores as written (played tempo applied to their beats): what the
    // index and ranking do when the notation makes no mistakes.
    let mut written = Index::new();
    for (k, t) in truths.iter().enumerate() {
        written.insert(
            k as u128,
            Tokens::from_score(&played(&t.score, t.tempo_factor)),
        );
    }
    let (w_recall, w_precision, _) = evaluate(&written, &phrases, &truths);
    println!(
        "archive {seed}: the same over the written scores: recall@10 {w_recall:.3}, precision of the top hit {w_precision:.3}"
    );
    assert!(
        w_recall >= 0.95,
        "recall@10 over written scores {w_recall:.3}"
    );
    assert!(
        w_precision >= 0.9,
        "precision over written scores {w_precision:.3}"
    );
    assert!(recall >= 0.95, "recall@10 {recall:.3}");
    assert!(precision >= 0.9, "precision of the top hit {precision:.3}");
}

/// A score played `factor` times faster, on the beat grid of its written tempo.
fn played(score: &Score, factor: f64) -> Score {
    let mut s = score.clone();
    for x in &mut s.symbols {
        x.start_beat /= factor;
        x.dur_beats /= factor;
        x.t_start_ms /= factor;
        x.t_end_ms /= factor;
    }
    for t in &mut s.turns {
        t.start_beat /= factor;
        t.dur_beats /= factor;
        t.t_start_ms /= factor;
        t.t_end_ms /= factor;
    }
    s.duration_ms /= factor;
    s
}

/// Runs every phrase's query; returns recall@10 (found / min(10, relevant), averaged over
/// queries), the share of queries whose top hit is relevant, and the number of relevant windows.
fn evaluate(index: &Index, phrases: &[Phrase], truths: &[Truth]) -> (f64, f64, usize) {
    let (mut recall_sum, mut top_right, mut occurrences_total) = (0.0, 0usize, 0usize);
    for (i, p) in phrases.iter().enumerate() {
        let q = query_of(p);
        let hits = index.search(&q, None);
        // The right answers, from the generated scores.
        let (mpart, msigns) = mirrored(p);
        let mut truth: Vec<(usize, f64, f64)> = Vec::new();
        for (k, t) in truths.iter().enumerate() {
            for (a, b) in occurrences(t, p.part, &p.signs) {
                truth.push((k, a, b));
            }
            if p.mirror {
                for (a, b) in occurrences(t, mpart, &msigns) {
                    truth.push((k, a, b));
                }
            }
        }
        let relevant = |h: &laban::Hit, w: &(usize, f64, f64)| {
            h.key == w.0 as u128 && h.t_start_ms < w.2 && w.1 < h.t_end_ms
        };
        let found = truth
            .iter()
            .filter(|w| hits.iter().take(10).any(|h| relevant(h, w)))
            .count();
        let recall = if truth.is_empty() {
            1.0
        } else {
            found as f64 / truth.len().min(10) as f64
        };
        let top_ok = hits
            .first()
            .is_some_and(|h| truth.iter().any(|w| relevant(h, w)));
        let debug = std::env::var_os("ORCHESIS_RETRIEVAL_DEBUG").is_some();
        if debug && (!top_ok || recall < 1.0) {
            println!(
                "phrase {i} ({} signs, {}, mirror {}): recall {recall:.2}, top hit {}; truth {truth:?}; hits {:?}",
                p.signs.len(),
                p.part.name(),
                p.mirror,
                if top_ok { "right" } else { "wrong" },
                hits.iter()
                    .take(10)
                    .map(|h| (
                        h.key,
                        h.t_start_ms.round(),
                        h.t_end_ms.round(),
                        (h.similarity * 100.0).round()
                    ))
                    .collect::<Vec<_>>()
            );
        }
        for w in &truth {
            if debug && !hits.iter().take(10).any(|h| relevant(h, w)) {
                let planted = w.0 / COPIES == i && w.0 < PHRASES * COPIES;
                let only = |k: u128| k == w.0 as u128;
                let brute = index.brute_force(&q, Some(&only));
                let tenth = hits.get(9).map_or(0.0, |h| h.similarity);
                let idx = index.search(&q, Some(&only));
                println!(
                    "    index alone there: {:?}",
                    idx.first()
                        .map(|h| (h.t_start_ms.round(), h.t_end_ms.round(), h.similarity))
                );
                println!(
                    "  missed motion {} (planted: {planted}, copy {}), {:.0}-{:.0}; brute force there {:?}; 10th hit {tenth:.3}",
                    w.0,
                    w.0 % COPIES,
                    w.1,
                    w.2,
                    brute.first().map(|h| (
                        h.t_start_ms.round(),
                        h.t_end_ms.round(),
                        (h.similarity * 1000.0).round() / 1000.0,
                        h.tempo
                    ))
                );
            }
        }
        recall_sum += recall;
        top_right += usize::from(top_ok);
        occurrences_total += truth.len();
    }
    (
        recall_sum / PHRASES as f64,
        top_right as f64 / PHRASES as f64,
        occurrences_total,
    )
}
