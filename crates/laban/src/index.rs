//! Retrieval by Laban symbols: the token streams of stored scores, an n-gram inverted index over
//! them, and the multichannel subsequence DTW that verifies and ranks candidates
//! (`../shared/SCIENCE.md` §5).
//!
//! # Representation
//! A score becomes [`Tokens`]: one stream per channel (each staff column, a merged `support` column
//! and a turn column) on the score's **half-beat grid**. A slot holds the sign its column is in during
//! that half beat — a direction symbol fills its own span with its destination, a hold its held
//! position, the start position fills the slots before the first symbol, a turn fills the turn
//! column — or *empty* (a leg gesture column while that leg carries weight). Streams are stored
//! run-length encoded ([`Tokens::encode`]); that byte string is what the metadata store keeps per
//! motion, and the inverted lists are rebuilt from it in memory.
//!
//! # Index and ranking
//! Runs of equal slots are collapsed into a token sequence per channel; every 2-gram and 3-gram of it
//! goes into a posting list of (document, slot where the n-gram starts). A query is compiled into slots
//! the same way; each of its n-grams is expanded to the neighbouring signs whose cost is within the
//! tolerance, the postings vote for (document, time offset), and the best-voted windows are verified by
//! subsequence DTW over all queried channels at once. Slope limits of the step pattern bound the tempo
//! of a match to ×0.5…×2; `@tempo` narrows that. `@mirror` also runs the mirrored query.
//!
//! # Costs
//! Between direction signs: the angle between their unit vectors / 180°, θ = 45° high, 90° middle,
//! 135° low, place high = up, place low = down (so a 45° neighbour costs 0.25, one level 0.25, the
//! opposite 1). Place middle (at the body) costs 0 to itself and 0.5 to any other sign. In the support
//! columns the horizontal step direction (place to a step 0.5, else angle / 180°) and the level (0.25
//! per level) add up, at most 1. A turn costs 0.25 per eighth of difference in the same rotation, else
//! 1. An empty slot costs 1 against any sign.

use rustc_hash::FxHashMap;

use crate::query::{Duration, Query, Sign};
use crate::score::{Direction, Level, Part, Pose, Rotation, Score};

/// Number of channels of a token stream.
pub const CHANNELS: usize = 14;

/// Channel of each part; `None` for parts without one.
const CHANNEL_PARTS: [Part; CHANNELS - 1] = [
    Part::RightUpperArm,
    Part::RightForearm,
    Part::RightArm,
    Part::LeftUpperArm,
    Part::LeftForearm,
    Part::LeftArm,
    Part::RightLeg,
    Part::LeftLeg,
    Part::RightSupport,
    Part::LeftSupport,
    Part::Support,
    Part::Torso,
    Part::Head,
];

/// The turn column (turns of the whole body).
const TURN_CH: usize = CHANNELS - 1;

/// Default tolerance: a sign may match its 45° neighbours and one level up or down.
pub const DEFAULT_TOL: f64 = 0.25;
/// Default number of hits.
pub const DEFAULT_TOP: usize = 20;
/// Penalty of a non-diagonal DTW step. Uniform tempo changes are tried as speeds (see `verify`), so
/// these steps only absorb uneven timing and cost like a neighbouring sign.
const KAPPA: f32 = 0.2;
/// Postings a query reads for its votes, beyond its two most selective n-grams.
const POSTING_BUDGET: usize = 150_000;
/// Width of a vote bucket in slots (half beats); buckets overlap by half.
const BUCKET: i64 = 32;
/// Beat length used to place millisecond durations before a document is known.
const NOMINAL_BEAT_MS: f64 = 500.0;

fn channel_of(part: Part) -> usize {
    CHANNEL_PARTS
        .iter()
        .position(|&p| p == part)
        .expect("every part has a channel")
}

fn part_of(ch: usize) -> Option<Part> {
    CHANNEL_PARTS.get(ch).copied()
}

/// A slot value: 0 empty, 1..=27 a direction sign (direction × level), 28..=59 a turn.
type Tok = u8;
const EMPTY: Tok = 0;
const POSES: u8 = 27;
/// Turns up to two full turns have their own token; longer ones share the last.
const MAX_TURN_TOKEN_EIGHTHS: u32 = 16;
const ALPHABET: usize = 1 + POSES as usize + 2 * MAX_TURN_TOKEN_EIGHTHS as usize;

fn dir_index(d: Direction) -> u8 {
    Direction::ALL.iter().position(|&x| x == d).expect("listed") as u8
}

fn level_index(l: Level) -> u8 {
    Level::ALL.iter().position(|&x| x == l).expect("listed") as u8
}

fn pose_tok(p: Pose) -> Tok {
    1 + dir_index(p.dir) * 3 + level_index(p.level)
}

fn tok_pose(t: Tok) -> Option<Pose> {
    (1..=POSES).contains(&t).then(|| Pose {
        dir: Direction::ALL[((t - 1) / 3) as usize],
        level: Level::ALL[((t - 1) % 3) as usize],
    })
}

fn turn_tok(rotation: Rotation, eighths: u32) -> Tok {
    let e = eighths.clamp(1, MAX_TURN_TOKEN_EIGHTHS) as u8;
    let r = match rotation {
        Rotation::Right => 0,
        Rotation::Left => MAX_TURN_TOKEN_EIGHTHS as u8,
    };
    1 + POSES + r + (e - 1)
}

fn tok_turn(t: Tok) -> Option<(Rotation, u32)> {
    let base = 1 + POSES;
    if t < base || usize::from(t) >= ALPHABET {
        return None;
    }
    let k = u32::from(t - base);
    let rotation = if k < MAX_TURN_TOKEN_EIGHTHS {
        Rotation::Right
    } else {
        Rotation::Left
    };
    Some((rotation, k % MAX_TURN_TOKEN_EIGHTHS + 1))
}

fn mirror_tok(t: Tok) -> Tok {
    if let Some(p) = tok_pose(t) {
        pose_tok(Pose {
            dir: p.dir.mirror(),
            level: p.level,
        })
    } else if let Some((r, e)) = tok_turn(t) {
        let r = match r {
            Rotation::Right => Rotation::Left,
            Rotation::Left => Rotation::Right,
        };
        turn_tok(r, e)
    } else {
        t
    }
}

/// Unit vector of a direction sign (x forward, y left, z up); `None` for place middle.
fn pose_vector(p: Pose) -> Option<[f64; 3]> {
    let theta: f64 = match (p.dir, p.level) {
        (Direction::Place, Level::High) => 0.0,
        (Direction::Place, Level::Low) => 180.0,
        (Direction::Place, Level::Middle) => return None,
        (_, Level::High) => 45.0,
        (_, Level::Middle) => 90.0,
        (_, Level::Low) => 135.0,
    };
    let phi = p.dir.phi_deg().unwrap_or(0.0).to_radians();
    let t = theta.to_radians();
    Some([t.sin() * phi.cos(), t.sin() * phi.sin(), t.cos()])
}

/// The angular cost between two direction signs of a gesture column, in [0, 1] (see the module
/// docs): 0.25 for a 45° neighbour or one level, 1 for the opposite sign.
pub fn sign_cost(a: Pose, b: Pose) -> f64 {
    f64::from(gesture_cost(a, b))
}

fn gesture_cost(a: Pose, b: Pose) -> f32 {
    if a == b {
        return 0.0;
    }
    match (pose_vector(a), pose_vector(b)) {
        (Some(u), Some(v)) => {
            let dot = (u[0] * v[0] + u[1] * v[1] + u[2] * v[2]).clamp(-1.0, 1.0);
            (dot.acos().to_degrees() / 180.0) as f32
        }
        _ => 0.5,
    }
}

fn support_cost(a: Pose, b: Pose) -> f32 {
    let dir = match (a.dir.phi_deg(), b.dir.phi_deg()) {
        (None, None) => 0.0,
        (Some(x), Some(y)) => {
            let d = (x - y).rem_euclid(360.0);
            d.min(360.0 - d) / 180.0
        }
        _ => 0.5,
    };
    let level = f64::from(level_index(a.level).abs_diff(level_index(b.level))) * 0.25;
    (dir + level).min(1.0) as f32
}

fn turn_cost(a: (Rotation, u32), b: (Rotation, u32)) -> f32 {
    if a.0 != b.0 {
        return 1.0;
    }
    (0.25 * a.1.abs_diff(b.1) as f32).min(1.0)
}

fn is_support(ch: usize) -> bool {
    matches!(
        part_of(ch),
        Some(Part::RightSupport | Part::LeftSupport | Part::Support)
    )
}

/// The cost tables: `cost[support as usize][query token][stream token]`.
struct Costs {
    table: [Vec<f32>; 2],
}

impl Costs {
    fn new() -> Costs {
        let build = |support: bool| {
            let mut t = vec![1.0f32; ALPHABET * ALPHABET];
            for a in 0..ALPHABET as u8 {
                for b in 0..ALPHABET as u8 {
                    let c = match (tok_pose(a), tok_pose(b), tok_turn(a), tok_turn(b)) {
                        (Some(p), Some(q), _, _) if support => support_cost(p, q),
                        (Some(p), Some(q), _, _) => gesture_cost(p, q),
                        (_, _, Some(x), Some(y)) => turn_cost(x, y),
                        _ if a == b => 0.0,
                        _ => 1.0,
                    };
                    t[usize::from(a) * ALPHABET + usize::from(b)] = c;
                }
            }
            t
        };
        Costs {
            table: [build(false), build(true)],
        }
    }

    #[inline]
    fn get(&self, support: bool, q: Tok, s: Tok) -> f32 {
        self.table[usize::from(support)][usize::from(q) * ALPHABET + usize::from(s)]
    }
}

fn costs() -> &'static Costs {
    static COSTS: std::sync::OnceLock<Costs> = std::sync::OnceLock::new();
    COSTS.get_or_init(Costs::new)
}

/// The token streams of one score on its half-beat grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Tokens {
    /// Length of a beat in milliseconds (the score's tempo).
    pub beat_ms: f64,
    /// Number of half-beat slots.
    pub slots: usize,
    /// Per channel, `slots` tokens.
    streams: Vec<Vec<Tok>>,
}

/// Why stored token bytes could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("token streams: {0}")]
pub struct TokensError(String);

/// Version byte of [`Tokens::encode`].
const TOKENS_VERSION: u8 = 1;
/// Longest stream accepted from storage: 24 hours at 240 beats per minute, in half beats.
const MAX_SLOTS: usize = 24 * 60 * 240 * 2;

impl Tokens {
    /// The streams of a score.
    pub fn from_score(score: &Score) -> Tokens {
        let beat_ms = score.tempo.beat_ms();
        let slot_of = |beat: f64| (beat * 2.0).round().max(0.0) as usize;
        let mut slots = (score.duration_ms / beat_ms * 2.0).ceil().max(0.0) as usize;
        for s in &score.symbols {
            slots = slots.max(slot_of(s.start_beat + s.dur_beats));
        }
        for t in &score.turns {
            slots = slots.max(slot_of(t.start_beat + t.dur_beats));
        }
        let slots = slots.min(MAX_SLOTS);
        let mut streams = vec![vec![EMPTY; slots]; CHANNELS];
        for (&part, &pose) in &score.start_position {
            let ch = channel_of(part);
            let first = score
                .column(part)
                .map(|s| slot_of(s.start_beat))
                .min()
                .unwrap_or(slots)
                .min(slots);
            streams[ch][..first].fill(pose_tok(pose));
        }
        for s in &score.symbols {
            if s.part == Part::Support {
                continue;
            }
            let (a, b) = (
                slot_of(s.start_beat).min(slots),
                slot_of(s.start_beat + s.dur_beats).min(slots),
            );
            streams[channel_of(s.part)][a..b].fill(pose_tok(Pose {
                dir: s.dir,
                level: s.level,
            }));
        }
        for t in &score.turns {
            let (a, b) = (
                slot_of(t.start_beat).min(slots),
                slot_of(t.start_beat + t.dur_beats).min(slots),
            );
            streams[TURN_CH][a..b].fill(turn_tok(t.rotation, t.eighths));
        }
        // The merged support column: the foot that steps somewhere wins, else the right one.
        let (r, l, both) = (
            channel_of(Part::RightSupport),
            channel_of(Part::LeftSupport),
            channel_of(Part::Support),
        );
        let merged: Vec<Tok> = streams[r]
            .iter()
            .zip(&streams[l])
            .map(|(&a, &b)| {
                let steps = |t: Tok| tok_pose(t).is_some_and(|p| p.dir != Direction::Place);
                if a == EMPTY || (steps(b) && !steps(a)) {
                    b
                } else {
                    a
                }
            })
            .collect();
        streams[both] = merged;
        Tokens {
            beat_ms,
            slots,
            streams,
        }
    }

    /// Run-length encoded bytes: version, beat length (f64), slot count, then per channel its runs
    /// as (token, length) with LEB128 lengths.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = vec![TOKENS_VERSION];
        out.extend_from_slice(&self.beat_ms.to_le_bytes());
        put_varint(&mut out, self.slots as u64);
        for s in &self.streams {
            let runs = runs(s);
            put_varint(&mut out, runs.len() as u64);
            for (tok, _, len) in runs {
                out.push(tok);
                put_varint(&mut out, len as u64);
            }
        }
        out
    }

    /// Reads [`Tokens::encode`]'s bytes, checking every length.
    pub fn decode(bytes: &[u8]) -> Result<Tokens, TokensError> {
        let err = |m: &str| TokensError(m.to_owned());
        let mut r = Reader { b: bytes, pos: 0 };
        if r.byte()? != TOKENS_VERSION {
            return Err(err("unknown version"));
        }
        let beat_ms = f64::from_le_bytes(r.take(8)?.try_into().expect("8 bytes"));
        if !(beat_ms.is_finite() && beat_ms > 0.0) {
            return Err(err("bad beat length"));
        }
        let slots = r.varint()? as usize;
        if slots > MAX_SLOTS {
            return Err(err("too many slots"));
        }
        let mut streams = Vec::with_capacity(CHANNELS);
        for _ in 0..CHANNELS {
            let n = r.varint()? as usize;
            if n > slots {
                return Err(err("more runs than slots"));
            }
            let mut s = Vec::with_capacity(slots);
            for _ in 0..n {
                let tok = r.byte()?;
                if usize::from(tok) >= ALPHABET {
                    return Err(err("unknown token"));
                }
                let len = r.varint()? as usize;
                if len == 0 || s.len() + len > slots {
                    return Err(err("runs do not add up to the slot count"));
                }
                s.resize(s.len() + len, tok);
            }
            if s.len() != slots {
                return Err(err("runs do not add up to the slot count"));
            }
            streams.push(s);
        }
        if r.pos != bytes.len() {
            return Err(err("trailing bytes"));
        }
        Ok(Tokens {
            beat_ms,
            slots,
            streams,
        })
    }
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], TokensError> {
        let s = self
            .b
            .get(self.pos..self.pos + n)
            .ok_or_else(|| TokensError("truncated".into()))?;
        self.pos += n;
        Ok(s)
    }

    fn byte(&mut self) -> Result<u8, TokensError> {
        Ok(self.take(1)?[0])
    }

    fn varint(&mut self) -> Result<u64, TokensError> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = self.byte()?;
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(TokensError("varint too long".into()))
    }
}

/// Runs of equal tokens: (token, first slot, length).
fn runs(s: &[Tok]) -> Vec<(Tok, usize, usize)> {
    let mut out: Vec<(Tok, usize, usize)> = Vec::new();
    for (i, &t) in s.iter().enumerate() {
        match out.last_mut() {
            Some(r) if r.0 == t => r.2 += 1,
            _ => out.push((t, i, 1)),
        }
    }
    out
}

/// Key of an n-gram (n = 2 or 3) of one channel.
fn gram_key(ch: usize, toks: &[Tok]) -> u32 {
    let mut k = (ch as u32) << 26 | (toks.len() as u32) << 24;
    for (i, &t) in toks.iter().enumerate() {
        k |= u32::from(t) << (6 * i);
    }
    k
}

/// One query n-gram's lookups: its query slot, the posting lists of its expansions with their vote
/// weights, and their total length.
type Lookup<'a> = (i64, Vec<(&'a [Posting], f32)>, usize);

#[derive(Debug, Clone, Copy)]
struct Posting {
    doc: u32,
    slot: u32,
}

#[derive(Debug)]
struct Doc {
    key: u128,
    tokens: Tokens,
    alive: bool,
}

/// A query ready to run: slots per track, in beats or milliseconds.
#[derive(Debug, Clone)]
struct Compiled {
    tracks: Vec<CTrack>,
    mirrored: bool,
}

#[derive(Debug, Clone)]
struct CTrack {
    part: Part,
    items: Vec<CItem>,
}

#[derive(Debug, Clone, Copy)]
struct CItem {
    /// Channel and token, `None` for `_`.
    sign: Option<(usize, Tok)>,
    duration: Duration,
}

impl Compiled {
    fn new(q: &Query, mirrored: bool) -> Compiled {
        let tracks = q
            .tracks
            .iter()
            .map(|t| {
                let part = if mirrored { t.part.mirror() } else { t.part };
                let ch = channel_of(part);
                let mut prev: Option<(usize, Tok)> = None;
                let items = t
                    .items
                    .iter()
                    .map(|it| {
                        let sign = match it.sign {
                            Sign::Direction { dir, level } => {
                                let tok = pose_tok(Pose { dir, level });
                                Some((ch, if mirrored { mirror_tok(tok) } else { tok }))
                            }
                            Sign::Hold => prev,
                            Sign::Turn { rotation, eighths } => {
                                let tok = turn_tok(rotation, eighths);
                                Some((TURN_CH, if mirrored { mirror_tok(tok) } else { tok }))
                            }
                            Sign::Any => None,
                        };
                        prev = sign;
                        CItem {
                            sign,
                            duration: it.duration,
                        }
                    })
                    .collect();
                CTrack { part, items }
            })
            .collect();
        Compiled { tracks, mirrored }
    }

    /// Slots per track for a document of the given beat length, played `speed` times faster than
    /// written: (channel, token) or `None`.
    fn slots(&self, beat_ms: f64, speed: f64) -> Vec<Vec<Option<(usize, Tok)>>> {
        self.tracks
            .iter()
            .map(|t| {
                let mut out = Vec::new();
                for it in &t.items {
                    let half_beats = match it.duration {
                        Duration::Beats(b) => b * 2.0,
                        Duration::Ms(ms) => ms / beat_ms * 2.0,
                    };
                    let n = (half_beats / speed).round().max(1.0) as usize;
                    out.extend(std::iter::repeat_n(it.sign, n));
                }
                out
            })
            .collect()
    }

    /// The n-grams of every track: (channel, tokens, query slot of the first token), at a nominal
    /// tempo. Only runs of signs in one channel make n-grams; `_` and a change of channel break them.
    fn grams(&self) -> Vec<(usize, Vec<Tok>, i64)> {
        let mut out = Vec::new();
        for t in self.slots(NOMINAL_BEAT_MS, 1.0) {
            let mut chain: Vec<(usize, Tok, usize)> = Vec::new();
            // Every 2-gram and 3-gram: a sign the notation missed or added breaks the 3-grams
            // across it, but leaves 2-grams on either side.
            let mut flush = |chain: &mut Vec<(usize, Tok, usize)>| {
                for n in [2, 3] {
                    for w in chain.windows(n) {
                        out.push((w[0].0, w.iter().map(|x| x.1).collect(), w[0].2 as i64));
                    }
                }
                chain.clear();
            };
            let mut last: Option<(usize, Tok)> = None;
            for (i, s) in t.iter().enumerate() {
                if *s == last && s.is_some() {
                    continue;
                }
                match *s {
                    Some((ch, tok)) => {
                        if chain.last().is_some_and(|c| c.0 != ch) {
                            flush(&mut chain);
                        }
                        chain.push((ch, tok, i));
                    }
                    None => flush(&mut chain),
                }
                last = *s;
            }
            flush(&mut chain);
        }
        out
    }
}

/// One matched symbol of a hit.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MatchedSymbol {
    /// Column of the stored score.
    pub part: Part,
    /// `direction` or `turn`.
    pub kind: &'static str,
    /// Direction (direction signs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dir: Option<Direction>,
    /// Level (direction signs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub level: Option<Level>,
    /// Rotation (turns).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotation: Option<Rotation>,
    /// Amount in eighths (turns).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eighths: Option<u32>,
    /// Start on the score's beat grid.
    pub start_beat: f64,
    /// Length in beats.
    pub dur_beats: f64,
    /// Start in milliseconds from the motion's first frame.
    pub t_start_ms: f64,
    /// End in milliseconds.
    pub t_end_ms: f64,
}

/// A passage that matches a query.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Hit {
    /// The document's key (the motion id).
    #[serde(skip)]
    pub key: u128,
    /// Start of the matched window, milliseconds from the motion's first frame.
    pub t_start_ms: f64,
    /// End of the matched window.
    pub t_end_ms: f64,
    /// Start on the score's beat grid.
    pub start_beat: f64,
    /// End on the score's beat grid.
    pub end_beat: f64,
    /// 1 for an exact match, falling with the DTW cost per query slot; in [0, 1].
    pub similarity: f64,
    /// Whether the mirrored query matched.
    pub mirrored: bool,
    /// Played tempo relative to the query: query length / matched length on the beat grid.
    pub tempo: f64,
    /// The stored symbols in the window, in the queried columns.
    pub symbols: Vec<MatchedSymbol>,
}

/// Which documents a search may return; `None` is all.
pub type Allow<'a> = Option<&'a dyn Fn(u128) -> bool>;

/// Sizes of an index, for reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct IndexStats {
    /// Live documents.
    pub docs: usize,
    /// Posting entries (including those of removed documents not yet compacted).
    pub postings: usize,
    /// Distinct n-gram keys.
    pub keys: usize,
    /// Bytes the index holds in memory (posting lists and token streams), approximately.
    pub memory_bytes: usize,
}

/// An in-memory inverted index of token streams, keyed by a `u128` per document (a motion id).
/// Adding a key again replaces its document; removed documents leave dead postings until
/// [`Index::compact`] (run automatically when they outnumber the live ones).
#[derive(Debug, Default)]
pub struct Index {
    docs: Vec<Doc>,
    by_key: FxHashMap<u128, u32>,
    postings: FxHashMap<u32, Vec<Posting>>,
    dead: usize,
    posting_count: usize,
}

impl Index {
    /// An empty index.
    pub fn new() -> Index {
        Index::default()
    }

    /// Number of live documents.
    pub fn len(&self) -> usize {
        self.by_key.len()
    }

    /// Whether no document is live.
    pub fn is_empty(&self) -> bool {
        self.by_key.is_empty()
    }

    /// Adds a document, replacing the one with the same key.
    pub fn insert(&mut self, key: u128, tokens: Tokens) {
        self.remove(key);
        let doc = u32::try_from(self.docs.len()).expect("fewer than 2³² documents");
        for (ch, s) in tokens.streams.iter().enumerate() {
            let r = runs(s);
            for n in [2usize, 3] {
                for w in r.windows(n) {
                    let toks: Vec<Tok> = w.iter().map(|x| x.0).collect();
                    self.postings
                        .entry(gram_key(ch, &toks))
                        .or_default()
                        .push(Posting {
                            doc,
                            slot: w[0].1 as u32,
                        });
                    self.posting_count += 1;
                }
            }
        }
        self.docs.push(Doc {
            key,
            tokens,
            alive: true,
        });
        self.by_key.insert(key, doc);
    }

    /// Removes a document; returns whether it was there.
    pub fn remove(&mut self, key: u128) -> bool {
        let Some(doc) = self.by_key.remove(&key) else {
            return false;
        };
        let d = &mut self.docs[doc as usize];
        d.alive = false;
        d.tokens.streams = Vec::new();
        self.dead += 1;
        if self.dead > 1024 && self.dead > self.by_key.len() {
            self.compact();
        }
        true
    }

    /// Drops removed documents and their postings, renumbering the rest.
    pub fn compact(&mut self) {
        let docs = std::mem::take(&mut self.docs);
        *self = Index::new();
        for d in docs.into_iter().filter(|d| d.alive) {
            self.insert(d.key, d.tokens);
        }
    }

    /// Sizes.
    pub fn stats(&self) -> IndexStats {
        let lists: usize = self
            .postings
            .values()
            .map(|v| v.capacity() * std::mem::size_of::<Posting>() + 32)
            .sum();
        let streams: usize = self
            .docs
            .iter()
            .map(|d| d.tokens.streams.iter().map(Vec::capacity).sum::<usize>() + 64)
            .sum();
        IndexStats {
            docs: self.len(),
            postings: self.posting_count,
            keys: self.postings.len(),
            memory_bytes: lists + streams,
        }
    }

    /// Runs a query through the index: n-gram candidates, then DTW on each candidate window.
    pub fn search(&self, q: &Query, allow: Allow<'_>) -> Vec<Hit> {
        let top = q.top.map_or(DEFAULT_TOP, |t| t as usize);
        let tol = q.tol.unwrap_or(DEFAULT_TOL);
        let mut hits = Vec::new();
        for c in variants(q) {
            let grams = c.grams();
            if grams.is_empty() {
                // No n-gram to look up (every track a single sign): verify every document.
                hits.extend(self.scan(&c, q, allow));
                continue;
            }
            let candidates = self.candidates(&grams, tol, (6 * top).max(64), allow);
            let qlen = c
                .slots(NOMINAL_BEAT_MS, 1.0)
                .iter()
                .map(Vec::len)
                .max()
                .unwrap_or(0) as i64;
            for (doc, bucket) in candidates {
                let d = &self.docs[doc as usize];
                let lo = bucket * BUCKET / 2 - 2 * qlen - BUCKET;
                let hi = bucket * BUCKET / 2 + BUCKET + 3 * qlen + BUCKET;
                let lo = lo.clamp(0, d.tokens.slots as i64) as usize;
                let hi = hi.clamp(0, d.tokens.slots as i64) as usize;
                // This candidate's own match: one that starts near its offset (another
                // occurrence in the same window is another candidate's).
                let s0 = (bucket * BUCKET / 2 - qlen).max(0) as usize;
                let s1 = (bucket * BUCKET / 2 + BUCKET + qlen).max(0) as usize;
                if let Some(h) = verify(d, &c, q, lo, hi, Some((s0, s1))) {
                    hits.push(h);
                }
            }
        }
        finish(hits, top)
    }

    /// The same query by DTW over every document, with no index: the reference for the index's
    /// recall and speed.
    pub fn brute_force(&self, q: &Query, allow: Allow<'_>) -> Vec<Hit> {
        let top = q.top.map_or(DEFAULT_TOP, |t| t as usize);
        let mut hits = Vec::new();
        for c in variants(q) {
            hits.extend(self.scan(&c, q, allow));
        }
        finish(hits, top)
    }

    fn scan(&self, c: &Compiled, q: &Query, allow: Allow<'_>) -> Vec<Hit> {
        self.docs
            .iter()
            .filter(|d| d.alive && allow.is_none_or(|f| f(d.key)))
            .filter_map(|d| verify(d, c, q, 0, d.tokens.slots, None))
            .collect()
    }

    /// Votes of the expanded n-grams for (document, offset bucket); the best `limit` candidates.
    fn candidates(
        &self,
        grams: &[(usize, Vec<Tok>, i64)],
        tol: f64,
        limit: usize,
        allow: Allow<'_>,
    ) -> Vec<(u32, i64)> {
        let costs = costs();
        // Votes per (document, bucket): the sum over query n-grams of the best match's weight,
        // 1 for an exact n-gram, less for one within the tolerance.
        let mut votes: FxHashMap<u64, f32> = FxHashMap::default();
        let mut mine: Vec<(u64, f32)> = Vec::new();
        // 2-grams are looked up exactly when 3-grams exist: their lists are long, and expanded they
        // would vote for nearly every document; 3-grams carry the tolerance.
        let has_trigrams = grams.iter().any(|g| g.1.len() == 3);
        // First the lookups: every expansion of every n-gram, its posting list and weight.
        let mut lookups: Vec<Lookup<'_>> = Vec::with_capacity(grams.len());
        for (ch, toks, qslot) in grams {
            let support = is_support(*ch);
            let tol = if has_trigrams && toks.len() == 2 {
                0.0
            } else {
                tol
            };
            // Each query sign's neighbours within the tolerance, with their costs.
            let options: Vec<Vec<(Tok, f32)>> = toks
                .iter()
                .map(|&t| {
                    (0..ALPHABET as u8)
                        .filter(|&s| s != EMPTY)
                        .map(|s| (s, costs.get(support, t, s)))
                        .filter(|&(_, c)| f64::from(c) <= tol + 1e-9)
                        .collect()
                })
                .collect();
            let mut lists: Vec<(&[Posting], f32)> = Vec::new();
            let mut total = 0usize;
            let mut pick = vec![0usize; toks.len()];
            let mut combo: Vec<Tok> = vec![EMPTY; toks.len()];
            loop {
                let mut cost = 0.0f32;
                for ((c, &i), o) in combo.iter_mut().zip(&pick).zip(&options) {
                    *c = o[i].0;
                    cost += o[i].1;
                }
                // Runs are collapsed, so an n-gram never repeats a token.
                if combo.windows(2).all(|w| w[0] != w[1])
                    && let Some(list) = self.postings.get(&gram_key(*ch, &combo))
                {
                    // An exact n-gram counts most, a 3-gram twice a 2-gram; a neighbour match
                    // counts less the further it is.
                    let n = toks.len() as f32;
                    let weight = (n - 1.0) * (1.0 - 2.0 * cost / n).max(0.1);
                    lists.push((list.as_slice(), weight));
                    total += list.len();
                }
                // Next combination.
                let mut i = 0;
                while i < pick.len() {
                    pick[i] += 1;
                    if pick[i] < options[i].len() {
                        break;
                    }
                    pick[i] = 0;
                    i += 1;
                }
                if i == pick.len() {
                    break;
                }
            }
            lookups.push((*qslot, lists, total));
        }
        // The most selective n-grams first, and no more postings than the budget once two n-grams
        // have voted: a common n-gram (an upright torso, arms hanging) says little and costs most.
        lookups.sort_by_key(|l| l.2);
        let mut spent = 0usize;
        for (used, (qslot, lists, total)) in lookups.into_iter().enumerate() {
            if used >= 2 && spent + total > POSTING_BUDGET {
                break;
            }
            spent += total;
            mine.clear();
            for (list, weight) in lists {
                for p in list {
                    let offset = i64::from(p.slot) - qslot;
                    let b = offset.div_euclid(BUCKET / 2);
                    // Two overlapping buckets of width BUCKET: b−1 and b.
                    for bucket in [b - 1, b] {
                        let key = (u64::from(p.doc) << 32) | ((bucket + (1 << 30)) as u64);
                        mine.push((key, weight));
                    }
                }
            }
            // One vote per query n-gram and candidate: its best weight.
            mine.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(b.1.total_cmp(&a.1)));
            mine.dedup_by_key(|x| x.0);
            for &(k, w) in &mine {
                *votes.entry(k).or_insert(0.0) += w;
            }
        }
        let mut counted: Vec<(f32, u64)> = votes.into_iter().map(|(k, w)| (w, k)).collect();
        counted.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let mut out = Vec::with_capacity(limit);
        for (_, v) in counted {
            let doc = (v >> 32) as u32;
            let d = &self.docs[doc as usize];
            if !d.alive || allow.is_some_and(|f| !f(d.key)) {
                continue;
            }
            out.push((doc, (v & 0xffff_ffff) as i64 - (1 << 30)));
            if out.len() == limit {
                break;
            }
        }
        out
    }
}

/// The query and, with `@mirror`, its mirror image.
fn variants(q: &Query) -> Vec<Compiled> {
    let mut v = vec![Compiled::new(q, false)];
    if q.mirror {
        v.push(Compiled::new(q, true));
    }
    v
}

/// Sorts hits by similarity, keeps the best of overlapping hits in one document, cuts to `top`.
fn finish(mut hits: Vec<Hit>, top: usize) -> Vec<Hit> {
    hits.sort_by(|a, b| {
        b.similarity
            .total_cmp(&a.similarity)
            .then(a.key.cmp(&b.key))
            .then(a.t_start_ms.total_cmp(&b.t_start_ms))
    });
    let mut out: Vec<Hit> = Vec::new();
    for h in hits {
        let overlaps = out
            .iter()
            .any(|o| o.key == h.key && o.t_start_ms < h.t_end_ms && h.t_start_ms < o.t_end_ms);
        if !overlaps {
            out.push(h);
            if out.len() == top {
                break;
            }
        }
    }
    out
}

/// The speeds to try for a query: the grid within its `@tempo` range (or ×0.5…×2) and the range's
/// ends, nearest to 1 first.
fn speeds(q: &Query) -> Vec<f64> {
    let (lo, hi) = q.tempo.map_or((0.5, 2.0), |t| (t.min, t.max));
    // Half an octave apart, ×0.25…×4 (the query language's limits); the DTW steps absorb the rest.
    let mut v: Vec<f64> = (-4..=4)
        .map(|k| 2f64.powf(f64::from(k) / 2.0))
        .filter(|&x| x >= lo - 1e-9 && x <= hi + 1e-9)
        .chain([lo, hi])
        .collect();
    v.sort_by(|a, b| a.ln().abs().total_cmp(&b.ln().abs()).then(a.total_cmp(b)));
    v.dedup_by(|a, b| (*a - *b).abs() < 1e-3);
    v
}

/// Subsequence DTW of the compiled query against slots `lo..hi` of a document, at every playback
/// speed the query allows (so a phrase played uniformly faster or slower costs nothing, and only
/// uneven timing pays the non-diagonal steps): the best window.
fn verify(
    d: &Doc,
    c: &Compiled,
    q: &Query,
    lo: usize,
    hi: usize,
    starts: Option<(usize, usize)>,
) -> Option<Hit> {
    let mut best: Option<(f64, usize, usize, f64)> = None;
    for speed in speeds(q) {
        if let Some((sim, a, b)) = dtw(d, c, speed, lo, hi, starts)
            && best.is_none_or(|x| sim > x.0 + 1e-9)
        {
            best = Some((sim, a, b, speed));
        }
    }
    let (similarity, a, b, speed) = best?;
    // With `@tempo`, the window itself must be played within the range (a quarter octave of slack,
    // the grid's spacing): the non-diagonal steps must not stretch a slower rendition into it.
    if let Some(r) = q.tempo {
        let written = c
            .slots(d.tokens.beat_ms, 1.0)
            .iter()
            .map(Vec::len)
            .max()
            .unwrap_or(0);
        let played = written as f64 / (b - a).max(1) as f64;
        let slack = 2f64.powf(0.25);
        if played < r.min / slack || played > r.max * slack {
            return None;
        }
    }
    Some(hit(d, c, similarity, lo + a, lo + b, speed))
}

/// One DTW pass at one speed: (similarity, window start, window end) relative to `lo`, the start
/// within `starts` (absolute slots) when given.
fn dtw(
    d: &Doc,
    c: &Compiled,
    speed: f64,
    lo: usize,
    hi: usize,
    starts: Option<(usize, usize)>,
) -> Option<(f64, usize, usize)> {
    let tracks = c.slots(d.tokens.beat_ms, speed);
    let len = tracks.iter().map(Vec::len).max().unwrap_or(0);
    let w = hi.saturating_sub(lo);
    if len == 0 || w == 0 {
        return None;
    }
    let costs = costs();
    // cost[s * w + t]: mean over the tracks that constrain query slot s.
    let mut cost = vec![0f32; len * w];
    let mut active = 0usize;
    for s in 0..len {
        let signs: Vec<(usize, Tok)> = tracks
            .iter()
            .filter_map(|t| t.get(s).copied().flatten())
            .collect();
        if signs.is_empty() {
            continue;
        }
        active += 1;
        let inv = 1.0 / signs.len() as f32;
        let row = &mut cost[s * w..(s + 1) * w];
        for &(ch, tok) in &signs {
            let stream = &d.tokens.streams[ch][lo..hi];
            let support = is_support(ch);
            for (x, &st) in row.iter_mut().zip(stream) {
                *x += costs.get(support, tok, st) * inv;
            }
        }
    }
    if active == 0 {
        return None;
    }
    // D and start over (len + 1) × (w + 1); row 0 is free (a match may start anywhere).
    let stride = w + 1;
    let mut dist = vec![f32::INFINITY; (len + 1) * stride];
    let mut start = vec![0u32; (len + 1) * stride];
    for t in 0..=w {
        dist[t] = 0.0;
        start[t] = t as u32;
    }
    let c_at = |s: usize, t: usize| cost[(s - 1) * w + (t - 1)];
    for s in 1..=len {
        for t in 1..=w {
            let i = s * stride + t;
            // Diagonal: one query slot on one document slot.
            let mut best = dist[(s - 1) * stride + t - 1] + c_at(s, t);
            let mut from = start[(s - 1) * stride + t - 1];
            // One query slot on two document slots (played slower).
            if t >= 2 {
                let v =
                    dist[(s - 1) * stride + t - 2] + (c_at(s, t - 1) + c_at(s, t)) / 2.0 + KAPPA;
                if v < best {
                    best = v;
                    from = start[(s - 1) * stride + t - 2];
                }
            }
            // Two query slots on one document slot (played faster).
            if s >= 2 {
                let v = dist[(s - 2) * stride + t - 1] + c_at(s - 1, t) + c_at(s, t) + KAPPA;
                if v < best {
                    best = v;
                    from = start[(s - 2) * stride + t - 1];
                }
            }
            dist[i] = best;
            start[i] = from;
        }
    }
    let mut best: Option<(f32, usize, usize)> = None;
    for t in 1..=w {
        let v = dist[len * stride + t];
        let a = start[len * stride + t] as usize;
        let placed = starts.is_none_or(|(s0, s1)| (s0..s1).contains(&(lo + a)));
        if v.is_finite() && placed && best.is_none_or(|b| v < b.0) {
            best = Some((v, a, t));
        }
    }
    let (v, a, b) = best?;
    Some(((1.0 - f64::from(v) / active as f64).clamp(0.0, 1.0), a, b))
}

/// The hit for window `a..b` (document slots) found at `speed`.
fn hit(d: &Doc, c: &Compiled, similarity: f64, a: usize, b: usize, speed: f64) -> Hit {
    let half = d.tokens.beat_ms / 2.0;
    let mut symbols = Vec::new();
    for t in &c.tracks {
        let mut chans: Vec<usize> = t.items.iter().filter_map(|i| i.sign.map(|s| s.0)).collect();
        chans.dedup();
        for ch in chans {
            for (tok, s, n) in runs(&d.tokens.streams[ch][a..b]) {
                if tok == EMPTY {
                    continue;
                }
                let (s0, s1) = (a + s, a + s + n);
                let pose = tok_pose(tok);
                let turn = tok_turn(tok);
                symbols.push(MatchedSymbol {
                    part: part_of(ch).unwrap_or(t.part),
                    kind: if turn.is_some() { "turn" } else { "direction" },
                    dir: pose.map(|p| p.dir),
                    level: pose.map(|p| p.level),
                    rotation: turn.map(|x| x.0),
                    eighths: turn.map(|x| x.1),
                    start_beat: s0 as f64 / 2.0,
                    dur_beats: n as f64 / 2.0,
                    t_start_ms: s0 as f64 * half,
                    t_end_ms: s1 as f64 * half,
                });
            }
        }
    }
    Hit {
        key: d.key,
        t_start_ms: a as f64 * half,
        t_end_ms: b as f64 * half,
        start_beat: a as f64 / 2.0,
        end_beat: b as f64 / 2.0,
        similarity,
        mirrored: c.mirrored,
        tempo: speed,
        symbols,
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::query::parse;
    use crate::score::{Meter, SCORE_VERSION, Symbol, SymbolKind, Tempo, TempoSource, Turn};

    fn pose(dir: Direction, level: Level) -> Pose {
        Pose { dir, level }
    }

    /// A score at 120 bpm whose right upper arm moves through `signs`, one beat each, and whose
    /// left upper arm stays low.
    fn score(signs: &[(Direction, Level)], beats: f64) -> Score {
        sided(signs, beats, false)
    }

    /// The same, mirrored when `mirror`: the left upper arm moves through the mirrored signs.
    fn sided(signs: &[(Direction, Level)], beats: f64, mirror: bool) -> Score {
        let beat_ms = 500.0;
        let mut symbols = Vec::new();
        let mut t = 0.0;
        for &(dir, level) in signs {
            let (moving, resting) = if mirror {
                (Part::LeftUpperArm, Part::RightUpperArm)
            } else {
                (Part::RightUpperArm, Part::LeftUpperArm)
            };
            let dir = if mirror { dir.mirror() } else { dir };
            for (part, dir, level) in [
                (moving, dir, level),
                (resting, Direction::Place, Level::Low),
            ] {
                symbols.push(Symbol {
                    part,
                    kind: SymbolKind::Direction,
                    dir,
                    level,
                    start_beat: t,
                    dur_beats: beats,
                    t_start_ms: t * beat_ms,
                    t_end_ms: (t + beats) * beat_ms,
                    confidence: 1.0,
                });
            }
            t += beats;
        }
        Score {
            version: SCORE_VERSION,
            fps: 30.0,
            duration_ms: t * beat_ms,
            tempo: Tempo {
                bpm: 120.0,
                source: TempoSource::Given,
            },
            meter: Meter {
                beats_per_bar: 4,
                beat_unit: 4,
            },
            columns: vec![Part::RightUpperArm, Part::LeftUpperArm],
            start_position: BTreeMap::new(),
            keyframes: vec![],
            symbols,
            turns: vec![],
            jumps: vec![],
            frames: vec![],
        }
    }

    const D: [Direction; 8] = [
        Direction::Forward,
        Direction::LeftForward,
        Direction::Left,
        Direction::LeftBack,
        Direction::Back,
        Direction::RightBack,
        Direction::Right,
        Direction::RightForward,
    ];

    /// A deterministic pseudo-random sign sequence (no two neighbours equal).
    fn noise(seed: u64, n: usize) -> Vec<(Direction, Level)> {
        let mut x = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut out: Vec<(Direction, Level)> = Vec::new();
        while out.len() < n {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let s = (D[(x % 8) as usize], Level::ALL[((x >> 8) % 3) as usize]);
            if out.last() != Some(&s) {
                out.push(s);
            }
        }
        out
    }

    #[test]
    fn costs_follow_the_angles() {
        let c = |a, b| gesture_cost(a, b);
        let fm = pose(Direction::Forward, Level::Middle);
        assert!((c(fm, pose(Direction::LeftForward, Level::Middle)) - 0.25).abs() < 1e-6);
        assert!((c(fm, pose(Direction::Forward, Level::High)) - 0.25).abs() < 1e-6);
        assert!((c(fm, pose(Direction::Back, Level::Middle)) - 1.0).abs() < 1e-6);
        assert!(
            (c(
                pose(Direction::Place, Level::High),
                pose(Direction::Place, Level::Low)
            ) - 1.0)
                .abs()
                < 1e-6
        );
        assert_eq!(c(fm, fm), 0.0);
        let s = support_cost(
            pose(Direction::Place, Level::Middle),
            pose(Direction::Forward, Level::Low),
        );
        assert!((s - 0.75).abs() < 1e-6, "{s}");
        for t in 0..ALPHABET as u8 {
            assert_eq!(mirror_tok(mirror_tok(t)), t);
            assert_eq!(costs().get(false, t, t), 0.0);
        }
    }

    #[test]
    fn tokens_survive_encoding() {
        let mut s = score(&noise(1, 30), 1.5);
        s.turns.push(Turn {
            rotation: Rotation::Left,
            eighths: 2,
            start_beat: 3.0,
            dur_beats: 1.0,
            t_start_ms: 1500.0,
            t_end_ms: 2000.0,
            confidence: 1.0,
        });
        let t = Tokens::from_score(&s);
        assert_eq!(t.slots, 90);
        let bytes = t.encode();
        assert_eq!(Tokens::decode(&bytes).unwrap(), t);
        for cut in [0, 1, 5, bytes.len() - 1] {
            assert!(Tokens::decode(&bytes[..cut]).is_err());
        }
        let mut extra = bytes.clone();
        extra.push(0);
        assert!(Tokens::decode(&extra).is_err());
    }

    /// A planted phrase is found where it was planted, by the index and by brute force alike; the
    /// mirrored phrase only with @mirror; a slower rendition within @tempo.
    #[test]
    fn planted_phrases_are_found() {
        let phrase = [
            (Direction::Forward, Level::High),
            (Direction::Right, Level::Middle),
            (Direction::LeftBack, Level::Low),
            (Direction::Place, Level::High),
        ];
        let mut index = Index::new();
        for k in 0..300u128 {
            index.insert(k, Tokens::from_score(&score(&noise(k as u64 + 7, 40), 1.0)));
        }
        // Plain at beat 10 in doc 1000, mirrored in 1001, twice as slow in 1002.
        let mut planted = noise(99, 10);
        planted.extend(phrase);
        planted.extend(noise(98, 10));
        index.insert(1000, Tokens::from_score(&score(&planted, 1.0)));
        index.insert(1001, Tokens::from_score(&sided(&planted, 1.0, true)));
        let mut slow = noise(97, 5);
        slow.extend(phrase);
        slow.extend(noise(96, 5));
        index.insert(1002, Tokens::from_score(&score(&slow, 2.0)));

        let q =
            parse("right_upper_arm: forward high 1, right middle 1, left-back low 1, place high 1")
                .unwrap();
        let hits = index.search(&q, None);
        assert_eq!(hits[0].key, 1000, "{hits:?}");
        assert_eq!(hits[0].similarity, 1.0);
        assert_eq!((hits[0].start_beat, hits[0].end_beat), (10.0, 14.0));
        assert_eq!(hits[0].t_start_ms, 5000.0);
        assert!(hits[0].symbols.iter().any(|s| s.part == Part::RightUpperArm
            && s.dir == Some(Direction::Right)
            && s.start_beat == 11.0));
        let slow_hit = hits
            .iter()
            .find(|h| h.key == 1002)
            .expect("the slow rendition");
        assert!(slow_hit.similarity > 0.8, "{slow_hit:?}");
        // The ends of a held sign are free to a subsequence match, so the window may start inside
        // the first sign and end inside the last: the tempo is read as 0.5–0.7.
        assert!((0.5..=0.7).contains(&slow_hit.tempo), "{slow_hit:?}");
        assert_eq!(index.brute_force(&q, None)[0], hits[0]);

        let mut qm = q.clone();
        qm.mirror = true;
        let hits = index.search(&qm, None);
        let m = hits
            .iter()
            .find(|h| h.key == 1001)
            .expect("the mirrored one");
        assert!(m.mirrored && m.similarity == 1.0, "{m:?}");

        let mut qt = q.clone();
        qt.tempo = Some(crate::query::TempoRange {
            min: 0.8,
            max: 1.25,
        });
        assert!(
            index
                .search(&qt, None)
                .iter()
                .all(|h| h.key != 1002 || h.similarity < 0.8)
        );
        // Two occurrences in one document are two hits.
        let mut twice = noise(95, 6);
        twice.extend(phrase);
        twice.extend(noise(94, 12));
        twice.extend(phrase);
        twice.extend(noise(93, 6));
        index.insert(1003, Tokens::from_score(&score(&twice, 1.0)));
        let both: Vec<f64> = index
            .search(&q, None)
            .iter()
            .filter(|h| h.key == 1003 && h.similarity == 1.0)
            .map(|h| h.start_beat)
            .collect();
        assert_eq!(both, vec![6.0, 22.0]);
        index.remove(1003);
        // Filters exclude, replacing removes.
        let only_1002 = |k: u128| k == 1002;
        assert!(
            index
                .search(&q, Some(&only_1002))
                .iter()
                .all(|h| h.key == 1002)
        );
        index.remove(1000);
        assert!(index.search(&q, None).iter().all(|h| h.key != 1000));
        index.compact();
        assert_eq!(index.len(), 302);
        assert_eq!(index.search(&q, None)[0].key, 1002);
    }
}
