//! `orchesis bench SUITE --json`: timing harness shared by every benchmark suite.
//!
//! Each suite returns [`Record`]s; the CLI prints one JSON object per line. Suites own
//! their cases; this module owns timing and the output shape only.

mod estimate;
mod formats;
mod geometry;
pub mod ingest;
mod laban;
mod queue;
mod render;

use std::time::Instant;

use serde_json::{Map, Value};

/// One benchmark case's result: the common fields plus the case's own figures.
#[derive(Debug, Clone)]
pub struct Record {
    pub suite: &'static str,
    pub case: String,
    pub timing: Timing,
    /// Case-specific figures (`n`, `k`, `mb_per_s`, `max_residual`, …).
    pub extra: Map<String, Value>,
}

impl Record {
    pub fn new(suite: &'static str, case: impl Into<String>, timing: Timing) -> Self {
        Self {
            suite,
            case: case.into(),
            timing,
            extra: Map::new(),
        }
    }

    /// Adds a case-specific figure.
    pub fn with(mut self, key: &str, value: impl Into<Value>) -> Self {
        self.extra.insert(key.to_owned(), value.into());
        self
    }

    /// The JSON line printed for this record.
    pub fn to_json(&self) -> Value {
        let mut obj = Map::new();
        obj.insert("suite".into(), self.suite.into());
        obj.insert("case".into(), self.case.clone().into());
        obj.insert("median_ms".into(), self.timing.median_ms.into());
        obj.insert("min_ms".into(), self.timing.min_ms.into());
        obj.insert("max_ms".into(), self.timing.max_ms.into());
        obj.insert("runs".into(), self.timing.runs.into());
        for (k, v) in &self.extra {
            obj.insert(k.clone(), v.clone());
        }
        Value::Object(obj)
    }
}

/// Wall-clock statistics over repeated runs, in milliseconds.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    pub median_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
    pub runs: usize,
}

impl Timing {
    /// Statistics of a set of per-run durations (milliseconds). Panics on an empty set,
    /// which is a bug in the suite, not an input error.
    pub fn from_samples(mut samples_ms: Vec<f64>) -> Self {
        assert!(
            !samples_ms.is_empty(),
            "a benchmark case needs at least one run"
        );
        samples_ms.sort_by(f64::total_cmp);
        let n = samples_ms.len();
        let median_ms = if n % 2 == 1 {
            samples_ms[n / 2]
        } else {
            0.5 * (samples_ms[n / 2 - 1] + samples_ms[n / 2])
        };
        Self {
            median_ms,
            min_ms: samples_ms[0],
            max_ms: samples_ms[n - 1],
            runs: n,
        }
    }
}

/// Runs `f` once as a warm-up, then `runs` times, timing each run.
pub fn time_runs<T>(runs: usize, mut f: impl FnMut() -> T) -> Timing {
    std::hint::black_box(f());
    let samples = (0..runs.max(1))
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(f());
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    Timing::from_samples(samples)
}

/// The suites `orchesis bench` knows. Each suite module adds itself here.
pub const SUITES: &[&str] = &[
    "estimate", "formats", "geometry", "ingest", "laban", "queue", "render",
];

/// Runs the suite `args` names; `--quick` shrinks run counts (for smoke tests in CI).
pub fn run_suite(args: &crate::config::BenchArgs) -> anyhow::Result<Vec<Record>> {
    let quick = args.quick;
    match args.suite.as_str() {
        "formats" => Ok(formats::run(quick)),
        "geometry" => Ok(geometry::run(quick)),
        "ingest" => ingest::run(quick),
        "laban" => Ok(laban::run(quick)),
        "queue" => queue::run(quick, args.database_url.as_deref()),
        "render" => render::run(quick),
        "estimate" => estimate::run(quick),
        other => anyhow::bail!(
            "unknown bench suite `{other}`; known suites: {}",
            SUITES.join(", ")
        ),
    }
}
