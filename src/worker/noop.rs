//! The `noop` job: sleeps, fails or panics as its parameters ask. For tests and benchmarks
//! of the queue itself.

use std::time::Duration;

use serde::Deserialize;

use super::{JobContext, JobError};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
    /// Milliseconds to sleep (at most one minute), in steps that notice a cancel.
    #[serde(default)]
    sleep_ms: u64,
    /// Fail (retryably) instead of succeeding.
    #[serde(default)]
    fail: bool,
    /// Panic, to exercise the worker's panic handling.
    #[serde(default)]
    panic: bool,
}

pub fn run(params: &serde_json::Value, ctx: &JobContext) -> Result<serde_json::Value, JobError> {
    let p: Params = serde_json::from_value(params.clone())
        .map_err(|e| JobError::Permanent(format!("invalid noop parameters: {e}")))?;
    let total = p.sleep_ms.min(60_000);
    let mut slept = 0;
    while slept < total {
        if ctx.should_stop() {
            return Err(JobError::Retryable("stopped".into()));
        }
        let step = (total - slept).min(50);
        std::thread::sleep(Duration::from_millis(step));
        slept += step;
        ctx.report(slept as i64, total as i64, "sleeping");
    }
    if p.panic {
        panic!("noop job asked to panic");
    }
    if p.fail {
        return Err(JobError::Retryable("noop job asked to fail".into()));
    }
    Ok(serde_json::json!({ "slept_ms": slept }))
}
