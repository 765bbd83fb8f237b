//! The Laban query language: its syntax tree, the parser (errors name the byte position and what was
//! expected there), the printer (`parse(&print(&q)) == q`) and the same query as JSON. It does not
//! search; the index and ranking live with the server.
//!
//! ```text
//! query    = track { ";" track } { option } ;
//! track    = part ":" item { "," item } ;
//! item     = ( direction [ level ] | "hold" | "turn" ("right"|"left") fraction | "_" ) [ duration ] ;
//! duration = number [ "ms" ] ;                       (* beats by default; default 1 beat *)
//! fraction = int [ "/" int ] ;                       (* of a full turn, in eighths: 1/8 … 8 *)
//! option   = "@mirror" | "@tempo=" num ".." num | "@tol=" num | "@top=" int
//!          | "@where" cond { cond } ;
//! cond     = ( "performer" | "work" | "tradition" | "date_from" | "date_to" ) "=" ( word | string ) ;
//! ```
//! Directions: `forward back left right left-forward right-forward left-back right-back place`, also
//! `side-left side-right` and `f b l r lf rf lb rb p`; levels `high middle low` or `h m l` (default
//! middle). Parts are [`Part`] names. For example
//! `right_arm: forward high 1, side-right middle 1 ; support: place low 2 @mirror @tempo=0.7..1.4 @top=20`.

use serde::{Deserialize, Serialize};

use crate::score::{Direction, Level, Part, Rotation};

/// Longest query text accepted, in bytes.
pub const MAX_QUERY_BYTES: usize = 4096;
/// Most items in one track.
pub const MAX_ITEMS: usize = 256;
/// Largest `@top`.
pub const MAX_TOP: u32 = 1000;
/// Longest duration in beats.
pub const MAX_BEATS: f64 = 1000.0;
/// Longest duration in milliseconds (10 minutes).
pub const MAX_MS: f64 = 600_000.0;
/// Tempo factors `@tempo` may span.
pub const TEMPO_LIMITS: (f64, f64) = (0.25, 4.0);
/// Largest turn, in eighths (eight full turns).
pub const MAX_TURN_EIGHTHS: u32 = 64;
/// Longest `@where` value, in bytes.
pub const MAX_FILTER_VALUE: usize = 200;

/// A parsed query: parallel tracks that start together, and options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Query {
    /// One track per queried part, in the order written.
    pub tracks: Vec<Track>,
    /// `@mirror`: also match with left and right swapped.
    #[serde(default)]
    pub mirror: bool,
    /// `@tempo=a..b`: the tempo factors a match may be played at.
    #[serde(default)]
    pub tempo: Option<TempoRange>,
    /// `@tol=x`: the symbol cost tolerated per symbol (0 exact … 1 anything).
    #[serde(default)]
    pub tol: Option<f64>,
    /// `@top=n`: how many hits to return.
    #[serde(default)]
    pub top: Option<u32>,
    /// `@where` conditions on the take's metadata, all of which must hold.
    #[serde(default)]
    pub filters: Vec<Filter>,
}

/// The tempo factors a match may be played at (1 = as written).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TempoRange {
    /// Slowest factor.
    pub min: f64,
    /// Fastest factor.
    pub max: f64,
}

/// The items of one part, in sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Track {
    /// The part.
    pub part: Part,
    /// Its items.
    pub items: Vec<Item>,
}

/// One written symbol and its length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Item {
    /// What is written.
    #[serde(flatten)]
    pub sign: Sign,
    /// How long; one beat unless given.
    #[serde(default = "one_beat")]
    pub duration: Duration,
}

fn one_beat() -> Duration {
    Duration::Beats(1.0)
}

fn middle() -> Level {
    Level::Middle
}

/// The sign of an item.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "sign", rename_all = "snake_case")]
pub enum Sign {
    /// A direction sign with its level.
    Direction {
        /// Direction.
        dir: Direction,
        /// Level (middle unless given).
        #[serde(default = "middle")]
        level: Level,
    },
    /// A hold: the part stays.
    Hold,
    /// A turn of the whole body.
    Turn {
        /// Which way.
        rotation: Rotation,
        /// How far, in eighths of a full turn.
        eighths: u32,
    },
    /// `_`: anything (a gap in the query).
    Any,
}

/// The length of an item.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Duration {
    /// In beats of the score's tempo.
    Beats(f64),
    /// In milliseconds.
    Ms(f64),
}

/// A metadata condition.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Filter {
    /// Which field.
    pub key: FilterKey,
    /// The value it must have (dates as `YYYY-MM-DD`).
    pub value: String,
}

/// The metadata fields `@where` can test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterKey {
    /// Performer name or id.
    Performer,
    /// Work title or id.
    Work,
    /// Tradition.
    Tradition,
    /// Sessions on or after this date.
    DateFrom,
    /// Sessions on or before this date.
    DateTo,
}

impl FilterKey {
    const ALL: [FilterKey; 5] = [
        FilterKey::Performer,
        FilterKey::Work,
        FilterKey::Tradition,
        FilterKey::DateFrom,
        FilterKey::DateTo,
    ];

    fn name(self) -> &'static str {
        match self {
            FilterKey::Performer => "performer",
            FilterKey::Work => "work",
            FilterKey::Tradition => "tradition",
            FilterKey::DateFrom => "date_from",
            FilterKey::DateTo => "date_to",
        }
    }
}

/// A syntax error: where, what was expected there and what was found.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("at byte {pos}: expected {expected}, found {found}")]
pub struct ParseError {
    /// Byte offset into the query text.
    pub pos: usize,
    /// What the grammar allows there.
    pub expected: String,
    /// The text found there (shortened), or `end of query`.
    pub found: String,
}

/// Why a query was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QueryError {
    /// The text does not parse.
    #[error(transparent)]
    Parse(#[from] ParseError),
    /// The JSON form is not a query.
    #[error("invalid query JSON: {0}")]
    Json(String),
    /// The JSON form parses but breaks a rule; `path` is the JSON pointer of the bad value.
    #[error("{path}: {reason}")]
    Invalid {
        /// JSON pointer of the offending value.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// Parses the text form of a query.
pub fn parse(text: &str) -> Result<Query, ParseError> {
    if text.len() > MAX_QUERY_BYTES {
        return Err(ParseError {
            pos: MAX_QUERY_BYTES,
            expected: format!("a query of at most {MAX_QUERY_BYTES} bytes"),
            found: format!("{} bytes", text.len()),
        });
    }
    Parser { s: text, pos: 0 }.query()
}

/// Reads the JSON form of a query and checks it by the same rules as the parser.
pub fn from_json(json: &str) -> Result<Query, QueryError> {
    if json.len() > 16 * MAX_QUERY_BYTES {
        return Err(QueryError::Json(format!(
            "{} bytes is longer than the {} allowed",
            json.len(),
            16 * MAX_QUERY_BYTES
        )));
    }
    let q: Query = serde_json::from_str(json).map_err(|e| QueryError::Json(e.to_string()))?;
    q.validate()?;
    Ok(q)
}

/// Prints a query in the canonical text form (every level and duration written out).
pub fn print(q: &Query) -> String {
    let mut out = String::new();
    for (i, t) in q.tracks.iter().enumerate() {
        if i > 0 {
            out.push_str("; ");
        }
        out.push_str(t.part.name());
        out.push(':');
        for (j, item) in t.items.iter().enumerate() {
            out.push_str(if j == 0 { " " } else { ", " });
            match item.sign {
                Sign::Direction { dir, level } => {
                    out.push_str(dir.name());
                    out.push(' ');
                    out.push_str(level.name());
                }
                Sign::Hold => out.push_str("hold"),
                Sign::Turn { rotation, eighths } => {
                    out.push_str("turn ");
                    out.push_str(match rotation {
                        Rotation::Right => "right",
                        Rotation::Left => "left",
                    });
                    out.push(' ');
                    out.push_str(&fraction(eighths));
                }
                Sign::Any => out.push('_'),
            }
            match item.duration {
                Duration::Beats(b) => out.push_str(&format!(" {b}")),
                Duration::Ms(ms) => out.push_str(&format!(" {ms}ms")),
            }
        }
    }
    if q.mirror {
        out.push_str(" @mirror");
    }
    if let Some(t) = q.tempo {
        out.push_str(&format!(" @tempo={}..{}", t.min, t.max));
    }
    if let Some(tol) = q.tol {
        out.push_str(&format!(" @tol={tol}"));
    }
    if let Some(top) = q.top {
        out.push_str(&format!(" @top={top}"));
    }
    for f in &q.filters {
        out.push_str(" @where ");
        out.push_str(f.key.name());
        out.push('=');
        out.push_str(&quote(&f.value));
    }
    out
}

/// A turn amount in eighths as the shortest fraction of a full turn (`2` → `1/4`, `8` → `1`).
fn fraction(eighths: u32) -> String {
    let g = gcd(eighths, 8);
    let (n, d) = (eighths / g.max(1), 8 / g.max(1));
    if d == 1 {
        n.to_string()
    } else {
        format!("{n}/{d}")
    }
}

fn gcd(a: u32, b: u32) -> u32 {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// A `@where` value: bare when it is a plain word, else a quoted string with `\"` and `\\`.
fn quote(v: &str) -> String {
    if !v.is_empty() && v.bytes().all(is_bare) {
        return v.to_owned();
    }
    let mut s = String::from("\"");
    for c in v.chars() {
        if c == '"' || c == '\\' {
            s.push('\\');
        }
        s.push(c);
    }
    s.push('"');
    s
}

fn is_bare(b: u8) -> bool {
    b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.' | b':')
}

impl Query {
    /// Checks the rules the parser enforces, for a query that came as JSON.
    pub fn validate(&self) -> Result<(), QueryError> {
        let bad = |path: String, reason: String| Err(QueryError::Invalid { path, reason });
        if self.tracks.is_empty() {
            return bad("/tracks".into(), "at least one track is needed".into());
        }
        for (i, t) in self.tracks.iter().enumerate() {
            if self.tracks[..i].iter().any(|u| u.part == t.part) {
                return bad(
                    format!("/tracks/{i}/part"),
                    format!("part {} has a track already", t.part.name()),
                );
            }
            if t.items.is_empty() {
                return bad(
                    format!("/tracks/{i}/items"),
                    "a track needs at least one item".into(),
                );
            }
            if t.items.len() > MAX_ITEMS {
                return bad(
                    format!("/tracks/{i}/items"),
                    format!("more than {MAX_ITEMS} items"),
                );
            }
            for (j, item) in t.items.iter().enumerate() {
                if let Err(reason) = check_duration(item.duration) {
                    return bad(format!("/tracks/{i}/items/{j}/duration"), reason);
                }
                if let Sign::Turn { eighths, .. } = item.sign
                    && !(1..=MAX_TURN_EIGHTHS).contains(&eighths)
                {
                    return bad(
                        format!("/tracks/{i}/items/{j}/eighths"),
                        format!("a turn of 1 to {MAX_TURN_EIGHTHS} eighths"),
                    );
                }
            }
        }
        if let Some(t) = self.tempo
            && let Err(reason) = check_tempo(t)
        {
            return bad("/tempo".into(), reason);
        }
        if let Some(tol) = self.tol
            && let Err(reason) = check_tol(tol)
        {
            return bad("/tol".into(), reason);
        }
        if let Some(top) = self.top
            && let Err(reason) = check_top(top)
        {
            return bad("/top".into(), reason);
        }
        for (i, f) in self.filters.iter().enumerate() {
            if let Err(reason) = check_filter_value(&f.value) {
                return bad(format!("/filters/{i}/value"), reason);
            }
        }
        Ok(())
    }
}

fn check_duration(d: Duration) -> Result<(), String> {
    let (v, max, unit) = match d {
        Duration::Beats(b) => (b, MAX_BEATS, "beats"),
        Duration::Ms(ms) => (ms, MAX_MS, "ms"),
    };
    if v.is_finite() && v > 0.0 && v <= max {
        Ok(())
    } else {
        Err(format!(
            "a duration above 0 and at most {max} {unit}, not {v}"
        ))
    }
}

fn check_tempo(t: TempoRange) -> Result<(), String> {
    let (lo, hi) = TEMPO_LIMITS;
    if t.min.is_finite() && t.max.is_finite() && lo <= t.min && t.min <= t.max && t.max <= hi {
        Ok(())
    } else {
        Err(format!(
            "tempo factors with {lo} ≤ min ≤ max ≤ {hi}, not {}..{}",
            t.min, t.max
        ))
    }
}

fn check_tol(tol: f64) -> Result<(), String> {
    if tol.is_finite() && (0.0..=1.0).contains(&tol) {
        Ok(())
    } else {
        Err(format!("a tolerance from 0 to 1, not {tol}"))
    }
}

fn check_top(top: u32) -> Result<(), String> {
    if (1..=MAX_TOP).contains(&top) {
        Ok(())
    } else {
        Err(format!("a @top from 1 to {MAX_TOP}, not {top}"))
    }
}

fn check_filter_value(v: &str) -> Result<(), String> {
    if v.is_empty() || v.len() > MAX_FILTER_VALUE {
        Err(format!("a value of 1 to {MAX_FILTER_VALUE} bytes"))
    } else {
        Ok(())
    }
}

/// Parts as the grammar lists them.
const PARTS_EXPECTED: &str = "a part (right_arm, left_arm, right_upper_arm, right_forearm, left_upper_arm, left_forearm, right_leg, left_leg, right_support, left_support, support, torso, head)";
const ITEM_EXPECTED: &str = "a direction (forward, back, left, right, left-forward, right-forward, left-back, right-back, place, or f b l r lf rf lb rb p), `hold`, `turn` or `_`";

fn part_of(w: &str) -> Option<Part> {
    Part::ALL.into_iter().find(|p| p.name() == w)
}

fn direction_of(w: &str) -> Option<Direction> {
    Some(match w {
        "forward" | "f" => Direction::Forward,
        "back" | "b" => Direction::Back,
        "left" | "side-left" | "l" => Direction::Left,
        "right" | "side-right" | "r" => Direction::Right,
        "left-forward" | "lf" => Direction::LeftForward,
        "right-forward" | "rf" => Direction::RightForward,
        "left-back" | "lb" => Direction::LeftBack,
        "right-back" | "rb" => Direction::RightBack,
        "place" | "p" => Direction::Place,
        _ => return None,
    })
}

fn level_of(w: &str) -> Option<Level> {
    Some(match w {
        "high" | "h" => Level::High,
        "middle" | "m" => Level::Middle,
        "low" | "l" => Level::Low,
        _ => return None,
    })
}

/// A recursive-descent parser over the text. Hand-written rather than built on a parser-combinator
/// crate: the grammar is a dozen rules, and errors must carry exact byte offsets and the grammar's own
/// names for what was expected, which is simplest to control directly.
struct Parser<'a> {
    s: &'a str,
    pos: usize,
}

impl<'a> Parser<'a> {
    fn rest(&self) -> &'a str {
        &self.s[self.pos..]
    }

    fn ws(&mut self) {
        let r = self.rest();
        self.pos += r.len() - r.trim_start().len();
    }

    fn peek(&self) -> Option<char> {
        self.rest().chars().next()
    }

    fn at_end(&mut self) -> bool {
        self.ws();
        self.pos == self.s.len()
    }

    /// An error at `at`: what was expected, and the text found there.
    fn error(&self, at: usize, expected: impl Into<String>) -> ParseError {
        let r = &self.s[at..];
        let found = if r.is_empty() {
            "end of query".to_owned()
        } else {
            let token: String = r
                .chars()
                .take_while(|c| !c.is_whitespace() && !",;:@=".contains(*c))
                .take(24)
                .collect();
            if token.is_empty() {
                // A punctuation character (always one char).
                format!("`{}`", r.chars().next().unwrap_or(' '))
            } else {
                format!("`{token}`")
            }
        };
        ParseError {
            pos: at,
            expected: expected.into(),
            found,
        }
    }

    fn eat(&mut self, c: char) -> bool {
        self.ws();
        if self.peek() == Some(c) {
            self.pos += c.len_utf8();
            true
        } else {
            false
        }
    }

    fn expect(&mut self, c: char, what: &str) -> Result<(), ParseError> {
        if self.eat(c) {
            Ok(())
        } else {
            Err(self.error(self.pos, what))
        }
    }

    /// A word: a letter or `_`, then letters, digits, `_` and `-`. Returns its start and text.
    fn word(&mut self) -> Option<(usize, &'a str)> {
        self.ws();
        let r = self.rest();
        let first = r.bytes().next()?;
        if !(first.is_ascii_alphabetic() || first == b'_') {
            return None;
        }
        let len = r
            .bytes()
            .position(|b| !(b.is_ascii_alphanumeric() || b == b'_' || b == b'-'))
            .unwrap_or(r.len());
        let start = self.pos;
        self.pos += len;
        Some((start, &r[..len]))
    }

    /// Peeks the next word without consuming it.
    fn peek_word(&mut self) -> Option<&'a str> {
        let save = self.pos;
        let w = self.word().map(|(_, w)| w);
        self.pos = save;
        w
    }

    /// An unsigned decimal number (`12`, `0.5`); `None` without consuming when there is none.
    fn number(&mut self) -> Option<(usize, f64)> {
        self.ws();
        let r = self.rest();
        let b = r.as_bytes();
        let mut len = b.iter().take_while(|c| c.is_ascii_digit()).count();
        if len == 0 {
            return None;
        }
        if b.get(len) == Some(&b'.') && b.get(len + 1).is_some_and(u8::is_ascii_digit) {
            len += 1 + b[len + 1..]
                .iter()
                .take_while(|c| c.is_ascii_digit())
                .count();
        }
        let v: f64 = r[..len].parse().ok()?;
        let start = self.pos;
        self.pos += len;
        Some((start, v))
    }

    fn query(&mut self) -> Result<Query, ParseError> {
        let mut q = Query {
            tracks: Vec::new(),
            mirror: false,
            tempo: None,
            tol: None,
            top: None,
            filters: Vec::new(),
        };
        loop {
            let track = self.track(&q.tracks)?;
            q.tracks.push(track);
            if !self.eat(';') {
                break;
            }
        }
        while self.eat('@') {
            self.option(&mut q)?;
        }
        if !self.at_end() {
            return Err(self.error(self.pos, "`,`, `;`, an @option or the end of the query"));
        }
        Ok(q)
    }

    fn track(&mut self, earlier: &[Track]) -> Result<Track, ParseError> {
        self.ws();
        let at = self.pos;
        let part = self
            .word()
            .and_then(|(_, w)| part_of(w))
            .ok_or_else(|| self.error(at, PARTS_EXPECTED))?;
        if earlier.iter().any(|t| t.part == part) {
            return Err(self.error(at, "a part without a track yet"));
        }
        self.expect(':', "`:` after the part")?;
        let mut items = vec![self.item()?];
        while self.eat(',') {
            if items.len() == MAX_ITEMS {
                return Err(self.error(self.pos, format!("at most {MAX_ITEMS} items in a track")));
            }
            items.push(self.item()?);
        }
        Ok(Track { part, items })
    }

    fn item(&mut self) -> Result<Item, ParseError> {
        self.ws();
        let at = self.pos;
        let Some((_, w)) = self.word() else {
            return Err(self.error(at, ITEM_EXPECTED));
        };
        let sign = match w {
            "_" => Sign::Any,
            "hold" => Sign::Hold,
            "turn" => {
                self.ws();
                let at = self.pos;
                let rotation = match self.word() {
                    Some((_, "right")) => Rotation::Right,
                    Some((_, "left")) => Rotation::Left,
                    _ => return Err(self.error(at, "`right` or `left` after `turn`")),
                };
                Sign::Turn {
                    rotation,
                    eighths: self.fraction()?,
                }
            }
            _ => {
                let dir = direction_of(w).ok_or_else(|| self.error(at, ITEM_EXPECTED))?;
                let level = match self.peek_word().and_then(level_of) {
                    Some(l) => {
                        self.word();
                        l
                    }
                    None => Level::Middle,
                };
                Sign::Direction { dir, level }
            }
        };
        Ok(Item {
            sign,
            duration: self.duration()?,
        })
    }

    /// A turn amount: `n` or `n/d` of a full turn, a whole number of eighths from 1/8 to 8.
    fn fraction(&mut self) -> Result<u32, ParseError> {
        self.ws();
        let at = self.pos;
        let expected =
            "a turn amount in eighths of a full turn (1/8, 1/4, 3/8, 1/2, …, 1, 2, …, 8)";
        let whole = |v: f64| v.fract() == 0.0 && v >= 1.0;
        let Some((_, n)) = self.number().filter(|&(_, n)| whole(n)) else {
            return Err(self.error(at, expected));
        };
        let d = if self.rest().starts_with('/') {
            self.pos += 1;
            match self.number() {
                Some((_, d)) if whole(d) => d,
                _ => return Err(self.error(self.pos, "a whole denominator after `/`")),
            }
        } else {
            1.0
        };
        let eighths = n * 8.0 / d;
        if eighths.fract() != 0.0 || !(1.0..=f64::from(MAX_TURN_EIGHTHS)).contains(&eighths) {
            return Err(self.error(at, expected));
        }
        Ok(eighths as u32)
    }

    fn duration(&mut self) -> Result<Duration, ParseError> {
        self.ws();
        let at = self.pos;
        if self.peek() == Some('-') {
            return Err(self.error(at, "a positive duration"));
        }
        let Some((_, v)) = self.number() else {
            return Ok(Duration::Beats(1.0));
        };
        let d = if self.rest().starts_with("ms") {
            self.pos += 2;
            Duration::Ms(v)
        } else if self.peek_word() == Some("ms") {
            self.word();
            Duration::Ms(v)
        } else {
            Duration::Beats(v)
        };
        check_duration(d).map_err(|reason| self.error(at, reason))?;
        Ok(d)
    }

    fn option(&mut self, q: &mut Query) -> Result<(), ParseError> {
        let at = self.pos;
        let expected = "an option: mirror, tempo=, tol=, top= or where";
        // No space is allowed between `@` and the option's name.
        if self.peek().is_none_or(char::is_whitespace) {
            return Err(self.error(at, expected));
        }
        let Some((_, name)) = self.word() else {
            return Err(self.error(at, expected));
        };
        match name {
            "mirror" => q.mirror = true,
            "tempo" => {
                self.expect('=', "`=` after @tempo")?;
                let at = self.pos;
                let min = self.num("the slowest tempo factor")?;
                self.ws();
                if !self.rest().starts_with("..") {
                    return Err(self.error(self.pos, "`..` between the tempo factors"));
                }
                self.pos += 2;
                let max = self.num("the fastest tempo factor")?;
                let t = TempoRange { min, max };
                check_tempo(t).map_err(|r| self.error(at, r))?;
                q.tempo = Some(t);
            }
            "tol" => {
                self.expect('=', "`=` after @tol")?;
                let at = self.pos;
                let tol = self.num("a tolerance from 0 to 1")?;
                check_tol(tol).map_err(|r| self.error(at, r))?;
                q.tol = Some(tol);
            }
            "top" => {
                self.expect('=', "`=` after @top")?;
                self.ws();
                let at = self.pos;
                let expected = format!("a whole number of hits from 1 to {MAX_TOP}");
                let top = match self.number() {
                    Some((_, v)) if v.fract() == 0.0 && v >= 1.0 && v <= f64::from(MAX_TOP) => {
                        v as u32
                    }
                    _ => return Err(self.error(at, expected)),
                };
                // `@top=2.5` would stop the number before `.5`; refuse rather than read 2.
                if self.rest().starts_with('.') {
                    return Err(self.error(at, expected));
                }
                q.top = Some(top);
            }
            "where" => {
                let mut any = false;
                while let Some(w) = self.peek_word() {
                    self.ws();
                    let at = self.pos;
                    let Some(key) = FilterKey::ALL.into_iter().find(|k| k.name() == w) else {
                        return Err(
                            self.error(at, "performer, work, tradition, date_from or date_to")
                        );
                    };
                    self.word();
                    self.expect('=', "`=` after the field name")?;
                    let value = self.value()?;
                    q.filters.push(Filter { key, value });
                    any = true;
                }
                if !any {
                    self.ws();
                    return Err(self.error(
                        self.pos,
                        "a condition (performer=, work=, tradition=, date_from=, date_to=)",
                    ));
                }
            }
            _ => return Err(self.error(at, expected)),
        }
        Ok(())
    }

    fn num(&mut self, what: &str) -> Result<f64, ParseError> {
        self.ws();
        let at = self.pos;
        self.number()
            .map(|(_, v)| v)
            .ok_or_else(|| self.error(at, what))
    }

    /// A `@where` value: a bare word (letters, digits, `_ - . :`) or a quoted string.
    fn value(&mut self) -> Result<String, ParseError> {
        self.ws();
        let at = self.pos;
        let r = self.rest();
        let v = if let Some(body) = r.strip_prefix('"') {
            let mut v = String::new();
            let mut chars = body.char_indices();
            loop {
                match chars.next() {
                    None => return Err(self.error(self.s.len(), "a closing `\"`")),
                    Some((i, '"')) => {
                        self.pos += 1 + i + 1;
                        break;
                    }
                    Some((_, '\\')) => match chars.next() {
                        Some((_, c @ ('"' | '\\'))) => v.push(c),
                        Some((i, _)) => {
                            return Err(self.error(at + 1 + i, "`\\\"` or `\\\\` after `\\`"));
                        }
                        None => return Err(self.error(self.s.len(), "a closing `\"`")),
                    },
                    Some((_, c)) => v.push(c),
                }
            }
            v
        } else {
            let len = r.bytes().position(|b| !is_bare(b)).unwrap_or(r.len());
            self.pos += len;
            r[..len].to_owned()
        };
        check_filter_value(&v).map_err(|reason| self.error(at, reason))?;
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_issue_example_parses() {
        let q = parse(
            "right_arm: forward high 1, side-right middle 1 ; support: place low 2 @mirror @tempo=0.7..1.4 @top=20",
        )
        .unwrap();
        assert_eq!(q.tracks.len(), 2);
        assert_eq!(q.tracks[0].part, Part::RightArm);
        assert_eq!(
            q.tracks[0].items[1],
            Item {
                sign: Sign::Direction {
                    dir: Direction::Right,
                    level: Level::Middle
                },
                duration: Duration::Beats(1.0)
            }
        );
        assert_eq!(q.tracks[1].part, Part::Support);
        assert_eq!(q.tracks[1].items[0].duration, Duration::Beats(2.0));
        assert!(q.mirror);
        assert_eq!(q.tempo, Some(TempoRange { min: 0.7, max: 1.4 }));
        assert_eq!(q.top, Some(20));
        assert_eq!(
            print(&q),
            "right_arm: forward high 1, right middle 1; support: place low 2 @mirror @tempo=0.7..1.4 @top=20"
        );
    }

    #[test]
    fn short_forms_defaults_turns_and_filters() {
        let q = parse(
            "left_forearm: l l, f, p h 500ms, _ 0.5, hold, turn right 1/4 2 @tol=0.25 @where performer=\"Li Na\" tradition=dong",
        )
        .unwrap();
        let signs: Vec<Sign> = q.tracks[0].items.iter().map(|i| i.sign).collect();
        assert_eq!(
            signs,
            vec![
                Sign::Direction {
                    dir: Direction::Left,
                    level: Level::Low
                },
                Sign::Direction {
                    dir: Direction::Forward,
                    level: Level::Middle
                },
                Sign::Direction {
                    dir: Direction::Place,
                    level: Level::High
                },
                Sign::Any,
                Sign::Hold,
                Sign::Turn {
                    rotation: Rotation::Right,
                    eighths: 2
                },
            ]
        );
        assert_eq!(q.tracks[0].items[2].duration, Duration::Ms(500.0));
        assert_eq!(q.tracks[0].items[3].duration, Duration::Beats(0.5));
        assert_eq!(q.tracks[0].items[5].duration, Duration::Beats(2.0));
        assert_eq!(q.tol, Some(0.25));
        assert_eq!(q.filters.len(), 2);
        assert_eq!(q.filters[0].value, "Li Na");
        assert_eq!(parse(&print(&q)).unwrap(), q);
    }

    fn err(text: &str) -> ParseError {
        match parse(text) {
            Err(e) => e,
            Ok(q) => panic!("{text:?} parsed as {q:?}"),
        }
    }

    #[test]
    fn bad_queries_name_the_position_and_the_expected_token() {
        let e = err("right_hand: forward");
        assert_eq!(e.pos, 0);
        assert!(e.expected.starts_with("a part"), "{e}");
        assert_eq!(e.found, "`right_hand`");

        let e = err("right_arm: upward high");
        assert_eq!((e.pos, e.found.as_str()), (11, "`upward`"));
        assert!(e.expected.starts_with("a direction"), "{e}");

        // An empty track.
        let e = err("right_arm: ; left_arm: f");
        assert_eq!((e.pos, e.found.as_str()), (11, "`;`"));
        let e = err("right_arm:");
        assert_eq!((e.pos, e.found.as_str()), (10, "end of query"));

        // Durations of zero or below.
        let e = err("right_arm: f 0");
        assert_eq!(e.pos, 13);
        assert!(e.expected.contains("above 0"), "{e}");
        let e = err("right_arm: f -1");
        assert_eq!((e.pos, e.expected.as_str()), (13, "a positive duration"));
        assert!(err("right_arm: f 0ms").expected.contains("above 0"));

        // Absurd options.
        let e = err("right_arm: f @top=1000000");
        assert_eq!(e.pos, 18);
        assert!(e.expected.contains("1 to 1000"), "{e}");
        assert_eq!(err("right_arm: f @top=0").pos, 18);
        assert_eq!(err("right_arm: f @top=2.5").pos, 18);
        assert_eq!(err("right_arm: f @tempo=1.4..0.7").pos, 20);
        assert_eq!(err("right_arm: f @tol=3").pos, 18);
        assert_eq!(err("right_arm: f @loud").pos, 14);
        assert_eq!(err("right_arm: f @where colour=red").pos, 20);
        assert_eq!(err("right_arm: f @where").pos, 19);
        assert_eq!(err("right_arm: f @where work=\"open").pos, 30);

        assert_eq!(err("right_arm: turn up 1/4").pos, 16);
        assert_eq!(err("right_arm: turn right 1/3").pos, 22);
        assert_eq!(err("right_arm: turn right 9").pos, 22);
        assert_eq!(err("right_arm: f; right_arm: b").pos, 14);
        assert_eq!(err("right_arm: f high low").pos, 18);
        assert_eq!(err("").found, "end of query");

        // Multi-byte text is reported at a byte offset on a character boundary.
        let e = err("right_arm: vorwärts");
        assert_eq!((e.pos, e.found.as_str()), (11, "`vorwärts`"));
        let e = err("right_arm: f, ü");
        assert_eq!(e.pos, 14);
    }

    #[test]
    fn ten_kilobytes_of_junk_is_an_error_not_a_panic() {
        let junk: String = (0..10_240)
            .map(|i| ["@", ";", ":", "ü", "x", " ", "1", ".", "\"", ","][i * 7 % 10])
            .collect();
        let e = err(&junk);
        assert_eq!(e.pos, MAX_QUERY_BYTES);
        // Junk under the length limit fails at its first byte.
        let short: String = junk.chars().take(900).collect();
        let e = err(&short);
        assert_eq!(e.pos, 0);
    }

    #[test]
    fn json_form_is_the_same_query_and_is_checked() {
        let q = parse("right_arm: forward high 1, hold 500ms; head: _ @mirror @top=5").unwrap();
        let json = serde_json::to_string(&q).unwrap();
        assert_eq!(from_json(&json).unwrap(), q);
        let hand = r#"{"tracks": [{"part": "right_arm", "items": [
            {"sign": "direction", "dir": "forward", "level": "high"},
            {"sign": "hold", "duration": {"ms": 500}}]},
            {"part": "head", "items": [{"sign": "any"}]}],
            "mirror": true, "top": 5}"#;
        let mut expected = q.clone();
        expected.tracks[0].items[0].duration = Duration::Beats(1.0);
        assert_eq!(from_json(hand).unwrap(), expected);
        let e = from_json(r#"{"tracks": [{"part": "right_arm", "items": []}]}"#).unwrap_err();
        assert_eq!(
            e,
            QueryError::Invalid {
                path: "/tracks/0/items".into(),
                reason: "a track needs at least one item".into()
            }
        );
        let e = from_json(
            r#"{"tracks": [{"part": "right_arm", "items": [{"sign": "hold", "duration": {"beats": -2}}]}]}"#,
        )
        .unwrap_err();
        assert!(
            matches!(&e, QueryError::Invalid { path, .. } if path == "/tracks/0/items/0/duration"),
            "{e}"
        );
        assert!(matches!(
            from_json(r#"{"tracks": [{"part": "tail", "items": [{"sign": "hold"}]}]}"#),
            Err(QueryError::Json(_))
        ));
        assert!(matches!(
            from_json(r#"{"tracks": [{"part": "head", "items": [{"sign": "hold"}]}], "top": 0}"#),
            Err(QueryError::Invalid { .. })
        ));
    }

    #[test]
    fn fractions_print_in_lowest_terms() {
        assert_eq!(fraction(1), "1/8");
        assert_eq!(fraction(2), "1/4");
        assert_eq!(fraction(4), "1/2");
        assert_eq!(fraction(8), "1");
        assert_eq!(fraction(12), "3/2");
        assert_eq!(fraction(16), "2");
    }
}
