//! `orchesis bench laban`: retrieval by Laban symbols at archive scale. It generates 100,000 random
//! scores of 60 s each (about 1,700 hours; `--quick`: 2,000), builds the index as the server does
//! (token streams encoded as the metadata store keeps them, then the inverted lists), and times typed
//! queries of 3–8 symbols taken from random scores, against DTW over every score for the same queries.

use std::time::Instant;

use laban::index::{Index, Tokens};
use laban::query::{Duration, Item, Query, Sign, Track};
use laban::random::{Rng, random_score};
use laban::{Part, Pose, Score, SymbolKind};

use super::{Record, Timing, time_runs};

const SUITE: &str = "laban";

/// Score length in seconds.
const SCORE_SECONDS: f64 = 60.0;

/// Runs every case.
pub fn run(quick: bool) -> Vec<Record> {
    let mut out = Vec::new();
    out.extend(notate_case(quick));
    let docs: u64 = if quick { 2_000 } else { 100_000 };
    let seed = |k: u64| k.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x5EED;
    let score_of = |k: u64| random_score(&mut Rng::new(seed(k)), SCORE_SECONDS);

    // Index build: score → token streams → stored bytes → decoded → inverted lists, as the server
    // loads them from the metadata store.
    let start = Instant::now();
    let mut index = Index::new();
    let mut stored_bytes = 0usize;
    for k in 0..docs {
        let bytes = Tokens::from_score(&score_of(k)).encode();
        stored_bytes += bytes.len();
        let tokens = Tokens::decode(&bytes).expect("own encoding");
        index.insert(u128::from(k), tokens);
    }
    let build_ms = start.elapsed().as_secs_f64() * 1e3;
    let stats = index.stats();
    out.push(
        Record::new(SUITE, "index_build", Timing::from_samples(vec![build_ms]))
            .with("index_build_s", build_ms / 1e3)
            .with("scores", docs)
            .with("hours", docs as f64 * SCORE_SECONDS / 3600.0)
            .with("index_disk_bytes", stored_bytes)
            .with("index_memory_bytes", stats.memory_bytes)
            .with("postings", stats.postings)
            .with("keys", stats.keys),
    );

    // Queries: 3–8 consecutive signs of one or two columns of a random score.
    let mut rng = Rng::new(7);
    let n_queries = if quick { 20 } else { 200 };
    let queries: Vec<(u64, Query)> = (0..n_queries)
        .map(|_| {
            let k = rng.below(docs as usize) as u64;
            (k, query_from(&score_of(k), &mut rng))
        })
        .collect();
    let mut lat = Vec::with_capacity(queries.len());
    let mut found = 0usize;
    for (k, q) in &queries {
        let t = Instant::now();
        let hits = index.search(q, None);
        lat.push(t.elapsed().as_secs_f64() * 1e3);
        if hits.iter().take(10).any(|h| h.key == u128::from(*k)) {
            found += 1;
        }
    }
    let mut sorted = lat.clone();
    sorted.sort_by(f64::total_cmp);
    let pct = |p: f64| sorted[((sorted.len() - 1) as f64 * p).round() as usize];
    let (p50, p95) = (pct(0.5), pct(0.95));
    out.push(
        Record::new(SUITE, "query", Timing::from_samples(lat))
            .with("query_p50_ms", p50)
            .with("query_p95_ms", p95)
            .with("queries", queries.len())
            .with("source_in_top10", found as f64 / queries.len() as f64)
            .with("scores", docs),
    );

    // The same queries by DTW over everything, on a few of them (each takes seconds at full size).
    let n_brute = if quick { 3 } else { 4 };
    let mut i = 0;
    let brute = time_runs(n_brute - 1, || {
        let q = &queries[i % queries.len()].1;
        i += 1;
        index.brute_force(q, None)
    });
    out.push(
        Record::new(SUITE, "brute_force", brute)
            .with("brute_force_ms", brute.median_ms)
            .with("speedup_vs_index_p50", brute.median_ms / p50)
            .with("scores", docs),
    );
    out
}

/// A typed query read off a score: 3–8 consecutive distinct signs of one column, and sometimes a
/// second column over the same span.
fn query_from(score: &Score, rng: &mut Rng) -> Query {
    let parts = [
        Part::RightUpperArm,
        Part::LeftUpperArm,
        Part::RightForearm,
        Part::LeftArm,
        Part::Torso,
        Part::Head,
    ];
    let part = rng.pick(&parts);
    let signs: Vec<(Pose, f64, f64)> = collapse(score, part);
    let len = 3 + rng.below(6);
    let len = len.min(signs.len());
    let at = rng.below(signs.len() - len + 1);
    let phrase = &signs[at..at + len];
    let items = |phrase: &[(Pose, f64, f64)]| {
        phrase
            .iter()
            .map(|&(pose, _, dur)| Item {
                sign: Sign::Direction {
                    dir: pose.dir,
                    level: pose.level,
                },
                duration: Duration::Beats(dur),
            })
            .collect()
    };
    let mut tracks = vec![Track {
        part,
        items: items(phrase),
    }];
    if rng.unit() < 0.3 {
        // The other arm over the same beats.
        let other = part.mirror();
        let (t0, t1) = (phrase[0].1, phrase[len - 1].1 + phrase[len - 1].2);
        let second: Vec<_> = collapse(score, other)
            .into_iter()
            .filter(|s| s.1 >= t0 && s.1 + s.2 <= t1)
            .collect();
        if other != part && second.len() >= 2 {
            tracks.push(Track {
                part: other,
                items: items(&second),
            });
        }
    }
    Query {
        tracks,
        mirror: false,
        tempo: None,
        tol: None,
        top: Some(10),
        filters: Vec::new(),
    }
}

/// A column's signs with holds merged into what they hold: (pose, start beat, beats).
fn collapse(score: &Score, part: Part) -> Vec<(Pose, f64, f64)> {
    let mut out: Vec<(Pose, f64, f64)> = Vec::new();
    for s in score.column(part) {
        let pose = Pose {
            dir: s.dir,
            level: s.level,
        };
        match out.last_mut() {
            Some(last) if s.kind == SymbolKind::Hold || last.0 == pose => last.2 += s.dur_beats,
            _ => out.push((pose, s.start_beat, s.dur_beats)),
        }
    }
    out
}

/// Notation speed on one core: a long humanoid take (the formats bench's), notated whole.
fn notate_case(quick: bool) -> Vec<Record> {
    let frames = if quick { 3_000 } else { 36_000 };
    let take = ::formats::synth::humanoid_take(frames, 120.0);
    let options = laban::NotateOptions::default();
    let mut symbols = 0;
    let timing = time_runs(if quick { 1 } else { 5 }, || {
        let score = laban::notate(&take, &options);
        symbols = score.as_ref().map_or(0, |s| s.symbols.len());
        score.is_ok()
    });
    if symbols == 0 {
        // A notation that fails or writes nothing is no speed figure.
        return vec![
            Record::new(SUITE, "notate", timing)
                .with("error", "the bench take could not be notated"),
        ];
    }
    vec![
        Record::new(SUITE, "notate", timing)
            .with(
                "notate_frames_per_s",
                frames as f64 / (timing.median_ms / 1e3),
            )
            .with("frames", frames)
            .with("joints", take.skeleton.len())
            .with("symbols", symbols),
    ]
}
