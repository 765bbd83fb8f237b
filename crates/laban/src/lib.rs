//! Labanotation for Orchesis: the score model ([`Score`], versioned JSON), generation of a score
//! from a motion ([`notate`]), a score played back as a motion ([`animate`]), LabanotationSuite JSON both
//! ways ([`read_ls`], [`write_ls`]; arm columns only), the Laban query language ([`query`]), retrieval
//! by symbols ([`index`]), random scores for tests and benchmarks ([`random`]) and SVG staves
//! ([`render_svg`]).
//! Pure compute: no I/O, no clock, no threads, nothing of sqlx or axum.
//!
//! # The score JSON (version 1)
//! ```json
//! {
//!   "version": 1, "fps": 30.0, "duration_ms": 5133.3,
//!   "tempo": {"bpm": 96.0, "source": "estimated"},          // "given" | "estimated" | "default"
//!   "meter": {"beats_per_bar": 4, "beat_unit": 4},
//!   "columns": ["left_forearm", "left_upper_arm", "right_upper_arm", "right_forearm"],
//!   "start_position": {"right_upper_arm": {"dir": "place", "level": "low"}},
//!   "keyframes": [{"frame": 0, "t_ms": 0.0}, {"frame": 25, "t_ms": 833.3}],
//!   "symbols": [{"part": "right_upper_arm", "kind": "direction", "dir": "right", "level": "high",
//!                "start_beat": 1.5, "dur_beats": 1.0, "t_start_ms": 833.3, "t_end_ms": 1400.0,
//!                "confidence": 0.62}],
//!   "turns": [{"rotation": "right", "eighths": 2, "start_beat": 4.0, "dur_beats": 1.0,
//!              "t_start_ms": 2500.0, "t_end_ms": 3100.0, "confidence": 0.8}],
//!   "jumps": [{"start_beat": 6.0, "dur_beats": 0.5, "t_start_ms": 3750.0, "t_end_ms": 3950.0,
//!              "confidence": 1.0}],
//!   "frames": [{"t_ms": 0.0, "parts": {"right_upper_arm": {"dir": "place", "level": "low"}}}]
//! }
//! ```
//! Part names are the query language's (`right_upper_arm`, `left_forearm`, `right_arm`, `right_leg`,
//! `left_support`, `torso`, `head`, …); directions are `place`, `forward`, `left-forward`, `left`,
//! `left-back`, `back`, `right-back`, `right`, `right-forward`; levels `high`, `middle`, `low`.
//! A `direction` symbol is a movement that arrives at its direction and level at `t_end_ms`; a `hold`
//! keeps the position the column was left in. Beats are on a half-beat grid from the first frame;
//! milliseconds are exact. `frames[]` is the per-frame track before segmentation.

pub mod animate;
pub mod index;
pub mod lsjson;
pub mod notate;
pub mod query;
pub mod random;
mod svg;

mod score;

pub use animate::{AnimateError, AnimateOptions, animate};
pub use index::{Hit, Index, IndexStats, MatchedSymbol, Tokens, TokensError};
pub use lsjson::{LsFlavour, LsJsonError, read_ls, write_ls};
pub use notate::{NotateError, NotateOptions, notate};
pub use score::{
    Direction, FrameSample, Jump, Keyframe, Level, Meter, Part, Pose, Rotation, SCORE_VERSION,
    Score, ScoreError, Symbol, SymbolKind, Tempo, TempoSource, Turn,
};
pub use svg::render_svg;
