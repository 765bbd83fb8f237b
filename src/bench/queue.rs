//! `orchesis bench queue`: throughput and claim latency of the job queue itself, on SQLite
//! and on PostgreSQL. Owns its runtime and its scratch databases (a SQLite file in a temp
//! directory; a PostgreSQL database it creates and drops); it changes nothing in the queue.
//!
//! Each timed run starts from an empty, migrated store. A producer task enqueues `noop`
//! jobs (params `{}`, so they do nothing; distinct `inputs`, so every job has its own result
//! key) in transactions of [`ENQUEUE_BATCH`] while [`WORKERS`] workers drain the queue
//! concurrently. The workers are the real [`Worker`] (a claim, or the claim that rides on
//! the previous batch's report; then [`Worker::run_batch`]: the blocking pool, the heartbeat
//! task and the report), in the same loop as the pool's, but timing each claim. Like the
//! pool's workers they claim local batches: one job after idling, then twice as many after
//! each batch of short jobs, at most [`CLAIM_BATCH_MAX`]; every job is still claimed,
//! leased, run and marked succeeded with its result row written, one by one in the rows,
//! and only the commits are shared. A warm-up of a few hundred jobs on the same store
//! opens the pool's connections first.
//!
//! Cases `queue_sqlite` and `queue_postgres` (figures beyond the common fields, which time
//! whole runs from the first enqueue until the last job has succeeded):
//! - `jobs_per_s`: jobs ÷ the median run's time;
//! - `claim_p50_ms`, `claim_p99_ms`: latency of the claim statements that returned jobs,
//!   over all timed runs; a claim made in a report's transaction counts that whole
//!   transaction (an upper bound on the claim's share);
//! - `claims` (such statements), `jobs_per_claim` (jobs they returned, on average),
//!   `claim_batch_max`, `jobs`, `workers`, `enqueue_batch`.
//!
//! PostgreSQL comes from `--database-url` or `ORCHESIS_TEST_POSTGRES_URL`; when neither is
//! set or the server cannot be reached (or refuses `CREATE DATABASE`), the case is skipped
//! with a message on stderr. `--quick` runs 400 jobs once.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde_json::json;
use store::jobs::{JobKind, JobState, NewJob};
use store::testing::{POSTGRES_URL_VAR, ScratchDb};
use store::{Store, redact_url};
use tokio::sync::Semaphore;
use tokio_util::sync::CancellationToken;

use super::{Record, Timing};
use crate::worker::{CLAIM_BATCH_MAX, RunOutcome, Worker};

const SUITE: &str = "queue";
/// Workers draining the queue, as the target states.
const WORKERS: usize = 4;
/// Jobs per enqueue transaction.
const ENQUEUE_BATCH: usize = 100;
const WARMUP_JOBS: usize = 200;
/// Lease of the bench's workers; noop jobs end long before a heartbeat is due.
const LEASE: Duration = Duration::from_secs(30);
/// The pool's default poll; with wake-ups a worker rarely waits for it.
const POLL: Duration = Duration::from_millis(500);

struct Plan {
    jobs: usize,
    runs: usize,
}

pub fn run(quick: bool, database_url: Option<&str>) -> anyhow::Result<Vec<Record>> {
    let plan = if quick {
        Plan { jobs: 400, runs: 1 }
    } else {
        Plan {
            jobs: 10_000,
            runs: 5,
        }
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let mut out = vec![runtime.block_on(sqlite_case(&plan))?];
    let pg_url = database_url
        .map(str::to_owned)
        .or_else(|| std::env::var(POSTGRES_URL_VAR).ok());
    match pg_url {
        None => eprintln!(
            "bench queue: no PostgreSQL server given (--database-url or {POSTGRES_URL_VAR}); \
             queue_postgres skipped"
        ),
        Some(url) => match runtime.block_on(postgres_case(&plan, &url)) {
            Ok(record) => out.push(record),
            Err(e) => eprintln!(
                "bench queue: PostgreSQL at {} is not usable ({e:#}); queue_postgres skipped",
                redact_url(&url)
            ),
        },
    }
    Ok(out)
}

/// Where the SQLite files go: `ORCHESIS_BENCH_DIR`, else `./target` (the data disk of a
/// checkout, not a tmpfs `/tmp`), else the current directory.
fn bench_parent() -> anyhow::Result<PathBuf> {
    if let Some(dir) = std::env::var_os("ORCHESIS_BENCH_DIR") {
        return Ok(PathBuf::from(dir));
    }
    let target = PathBuf::from("target");
    if target.is_dir() {
        return Ok(target);
    }
    std::env::current_dir().context("current directory")
}

async fn sqlite_case(plan: &Plan) -> anyhow::Result<Record> {
    let parent = bench_parent()?;
    let mut results = Vec::new();
    for run in 0..plan.runs {
        let dir = tempfile::Builder::new()
            .prefix("orchesis-bench-queue-")
            .tempdir_in(&parent)
            .with_context(|| format!("creating a temp dir in {}", parent.display()))?;
        let store = store::testing::sqlite_store(dir.path())
            .await
            .context("opening the SQLite store")?;
        let result = timed_run(&store, plan.jobs, run).await;
        store.close().await;
        results.push(result?);
    }
    Ok(record("queue_sqlite", "sqlite", plan, results))
}

async fn postgres_case(plan: &Plan, admin_url: &str) -> anyhow::Result<Record> {
    let mut results = Vec::new();
    for run in 0..plan.runs {
        let db = ScratchDb::create(admin_url)
            .await
            .context("creating a scratch database")?;
        let result = async {
            let store = Store::connect(&db.url).await?;
            store.migrate().await?;
            let result = timed_run(&store, plan.jobs, run).await;
            store.close().await;
            result
        }
        .await;
        db.drop_database()
            .await
            .context("dropping the scratch database")?;
        results.push(result?);
    }
    Ok(record("queue_postgres", "postgres", plan, results))
}

/// One run's wall time and the latency of each claim that returned a job.
struct RunResult {
    ms: f64,
    /// Every claim that returned jobs: its latency (ms) and how many jobs it returned.
    claims: Vec<(f64, usize)>,
}

/// Warms the store up, then times `jobs` jobs from the first enqueue to the last success.
async fn timed_run(store: &Store, jobs: usize, run: usize) -> anyhow::Result<RunResult> {
    drain(store, WARMUP_JOBS, &format!("warmup-{run}")).await?;
    let (elapsed, claims) = drain(store, jobs, &format!("run-{run}")).await?;
    let (states, results) = store.job_counts().await?;
    let succeeded = states
        .iter()
        .find(|(s, _)| *s == JobState::Succeeded)
        .map_or(0, |(_, n)| *n);
    let want = (WARMUP_JOBS + jobs) as i64;
    if succeeded != want || results != want {
        bail!(
            "after the run: {succeeded} jobs succeeded and {results} result rows, expected {want} of each"
        );
    }
    Ok(RunResult {
        ms: elapsed.as_secs_f64() * 1e3,
        claims,
    })
}

/// Enqueues `jobs` noop jobs (inputs tagged `tag`) while `WORKERS` workers run them; returns
/// the time from the first enqueue until the last job succeeded, and the latency of every
/// claim that returned a job.
async fn drain(
    store: &Store,
    jobs: usize,
    tag: &str,
) -> anyhow::Result<(Duration, Vec<(f64, usize)>)> {
    let jobs_total = jobs;
    let start = Instant::now();
    let succeeded = Arc::new(AtomicUsize::new(0));
    let done = CancellationToken::new();
    let finished = Arc::new(std::sync::OnceLock::<Duration>::new());
    let cpu = Arc::new(Semaphore::new(WORKERS));
    let mut workers = tokio::task::JoinSet::new();
    for w in 0..WORKERS {
        let worker = Worker::new(store.clone(), format!("bench-w{w}"), LEASE, cpu.clone());
        let (store, succeeded, done, finished) = (
            store.clone(),
            succeeded.clone(),
            done.clone(),
            finished.clone(),
        );
        workers.spawn(async move {
            let wake = store.job_wake();
            let mut claims = Vec::new();
            // Any error ends the whole drain, so no worker waits for jobs that never come.
            let _stop_all_on_exit = done.clone().drop_guard();
            let mut next = Vec::new();
            while !done.is_cancelled() {
                let jobs = if next.is_empty() {
                    let t = Instant::now();
                    let Some(job) = worker.claim().await? else {
                        tokio::select! {
                            () = wake.notified() => {}
                            () = tokio::time::sleep(POLL) => {}
                            () = done.cancelled() => {}
                        }
                        continue;
                    };
                    claims.push((t.elapsed().as_secs_f64() * 1e3, 1));
                    vec![job]
                } else {
                    std::mem::take(&mut next)
                };
                // As the pool does: there may be more, let another idle worker look.
                wake.notify_one();
                let batch = worker.run_batch(jobs, true).await?;
                if let (Some(took), false) = (batch.claim_took, batch.next.is_empty()) {
                    // The claim rode on the completion: its time is the whole completing
                    // transaction's, an upper bound.
                    claims.push((took.as_secs_f64() * 1e3, batch.next.len()));
                }
                next = batch.next;
                for (_, outcome) in batch.done {
                    match outcome {
                        RunOutcome::Done(Some(JobState::Succeeded)) => {
                            if succeeded.fetch_add(1, Ordering::SeqCst) + 1 == jobs_total {
                                let _ = finished.set(start.elapsed());
                                done.cancel();
                            }
                        }
                        other => bail!("a noop job ended {other:?}"),
                    }
                }
            }
            if !next.is_empty() {
                bail!("a job was claimed after the last one succeeded");
            }
            Ok(claims)
        });
    }
    let producer = {
        let (store, tag) = (store.clone(), tag.to_owned());
        let done = done.clone();
        tokio::spawn(async move {
            let stop_all_on_error = done.drop_guard();
            let mut i = 0;
            while i < jobs {
                let batch: Vec<NewJob> = (i..(i + ENQUEUE_BATCH).min(jobs))
                    .map(|j| NewJob {
                        inputs: vec![format!("{tag}-{j}")],
                        ..NewJob::new(JobKind::Noop, json!({}))
                    })
                    .collect();
                i += batch.len();
                store.enqueue_many("bench", &batch).await?;
            }
            stop_all_on_error.disarm();
            anyhow::Ok(())
        })
    };
    producer.await.context("producer task")??;
    let mut claims = Vec::with_capacity(jobs);
    while let Some(r) = workers.join_next().await {
        claims.extend(r.context("worker task")??);
    }
    let elapsed = finished
        .get()
        .copied()
        .context("the workers stopped before every job succeeded")?;
    Ok((elapsed, claims))
}

fn record(case: &str, backend: &str, plan: &Plan, results: Vec<RunResult>) -> Record {
    let timing = Timing::from_samples(results.iter().map(|r| r.ms).collect());
    let all: Vec<(f64, usize)> = results.into_iter().flat_map(|r| r.claims).collect();
    let claimed: usize = all.iter().map(|c| c.1).sum();
    let mut claims: Vec<f64> = all.iter().map(|c| c.0).collect();
    claims.sort_by(f64::total_cmp);
    Record::new(SUITE, case, timing)
        .with("backend", backend)
        .with("jobs", plan.jobs)
        .with("workers", WORKERS)
        .with("enqueue_batch", ENQUEUE_BATCH)
        .with("claim_batch_max", CLAIM_BATCH_MAX)
        .with(
            "jobs_per_s",
            round1(plan.jobs as f64 / (timing.median_ms / 1e3)),
        )
        .with("claims", claims.len())
        .with(
            "jobs_per_claim",
            round3(claimed as f64 / claims.len().max(1) as f64),
        )
        .with("claim_p50_ms", round3(percentile(&claims, 0.50)))
        .with("claim_p99_ms", round3(percentile(&claims, 0.99)))
}

/// The `q`-quantile of sorted samples (nearest rank); NaN for none.
fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn round1(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::percentile;

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.50), 50.0);
        assert_eq!(percentile(&v, 0.99), 99.0);
        assert_eq!(percentile(&v, 1.0), 100.0);
        assert_eq!(percentile(&[7.0], 0.99), 7.0);
        assert!(percentile(&[], 0.5).is_nan());
    }
}
