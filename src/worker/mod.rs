//! The worker pool: claim a job, run it on the blocking pool under a heartbeat, report.
//!
//! [`Worker::run_one`] does one job or reports the queue empty, so tests can drain the
//! queue deterministically; [`run_pool`] loops it in N tasks with wake-ups, a reaper for
//! expired leases and a bounded shutdown. CPU work never runs on an async thread: it goes to
//! `spawn_blocking`, bounded by a semaphore. A panic fails the job, not the process.
//! A pool's worker claims short jobs in local batches and reports a batch's successes with
//! the claim of the next in one commit ([`Worker::run_batch`]); a job that runs long holds
//! no other job back.
//!
//! Wake-ups: an idle worker waits on the store's [`Store::job_wake`] (notified in this
//! process whenever a job becomes runnable), on PostgreSQL also fed by a `LISTEN` on its own
//! connection (other processes' jobs), and polls as a fallback. Shutdown: workers stop
//! claiming, batches release the jobs they have not started, running jobs get
//! `shutdown_grace` to finish, and the leases of those that do not are released (back to
//! `queued`, the attempt not counted) so another worker can run them at once. This module
//! does not know what jobs compute; `execute` dispatches.

pub mod estimate;
mod import;
mod noop;
mod notate;

use std::collections::{HashSet, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use store::Store;
use store::jobs::{Job, JobKind, JobState, Progress};
use tokio::sync::{Notify, Semaphore, watch};
use tokio_util::sync::CancellationToken;

use crate::metrics::Metrics;

/// What `run_one` did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunOutcome {
    /// Ran a job; its state afterwards (`None` if the lease was lost, it was cancelled
    /// while running, or it was released at shutdown, so no result was reported).
    Done(Option<JobState>),
    /// No job was runnable.
    Empty,
}

/// What [`Worker::run_batch`] did.
#[derive(Debug, Default)]
pub struct BatchOutcome {
    /// The outcome of each job the batch ran or dropped, in the order they ended (jobs
    /// given back to the queue unstarted are absent).
    pub done: Vec<(uuid::Uuid, RunOutcome)>,
    /// Jobs claimed in the transaction that reported the batch: the caller runs them next
    /// (or releases them).
    pub next: Vec<Job>,
    /// How long that transaction took, when it claimed jobs.
    pub claim_took: Option<Duration>,
    /// A job ran longer than [`LONG_JOB`].
    pub long: bool,
}

/// Most jobs a worker claims at once. Its batch starts at one job and doubles with every
/// batch of short jobs; one long job brings it back to one. Sixteen short jobs per commit
/// lift the PostgreSQL queue well past one WAL flush per job (3.7 ms on this disk); eight
/// left it near the target on a loaded machine (see the README's figures).
pub const CLAIM_BATCH_MAX: usize = 16;

/// A job that runs longer than this is long: its batch reports the successes it holds and
/// releases its unstarted jobs, and the worker claims one job at a time after it. Longer
/// than a trivial job, shorter than anything a user waits for.
pub const LONG_JOB: Duration = Duration::from_millis(20);

/// First pause before retrying a report after a transient database error; it doubles.
const REPORT_RETRY_FIRST: Duration = Duration::from_millis(50);

/// How a job failed.
#[derive(Debug)]
pub enum JobError {
    /// Worth retrying (I/O, a transient condition).
    Retryable(String),
    /// No retry can fix it (bad parameters, unsupported kind).
    Permanent(String),
}

/// What a running job can see and say: progress, and whether it should stop.
#[derive(Debug, Clone, Default)]
pub struct JobContext {
    progress: Arc<Mutex<Progress>>,
    stop: Arc<AtomicBool>,
}

impl JobContext {
    /// Records progress; the heartbeat sends it.
    pub fn report(&self, done: i64, total: i64, stage: &str) {
        if let Ok(mut p) = self.progress.lock() {
            p.done = done;
            p.total = total;
            p.stage = Some(stage.to_owned());
        }
    }

    /// True once the job was cancelled or its lease lost: stop and return.
    pub fn should_stop(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    fn snapshot(&self) -> Progress {
        self.progress.lock().map(|p| p.clone()).unwrap_or_default()
    }
}

/// What a job may use besides its parameters: the stores, and the runtime to reach them from
/// the blocking thread the job runs on.
#[derive(Debug, Clone)]
pub struct JobEnv {
    pub store: Store,
    /// Where inputs are read and results written; jobs that need it fail permanently without.
    pub blobs: Option<blob::BlobStore>,
    pub runtime: tokio::runtime::Handle,
}

/// Runs one job's computation (on a blocking thread).
fn execute(job: &Job, ctx: &JobContext, env: &JobEnv) -> Result<serde_json::Value, JobError> {
    match job.kind {
        JobKind::Noop => noop::run(&job.params, ctx),
        JobKind::Import => import::run(job, ctx, env),
        JobKind::Notate => notate::run(job, ctx, env),
        JobKind::Estimate => estimate::run(job, ctx, env),
        JobKind::Export => Err(JobError::Permanent(format!(
            "job kind `{}` is not available in this version of Orchesis",
            job.kind
        ))),
    }
}

/// One worker: an identity (the lease owner) and the shared limits.
#[derive(Debug, Clone)]
pub struct Worker {
    store: Store,
    blobs: Option<blob::BlobStore>,
    owner: String,
    lease_ms: i64,
    cpu: Arc<Semaphore>,
    metrics: Option<Arc<Metrics>>,
    /// Cancelled when shutdown's grace period is over: a running job is told to stop and
    /// its lease released.
    abandon: CancellationToken,
    /// Cancelled when shutdown begins: a batch starts no more jobs and releases the rest.
    draining: CancellationToken,
    /// Most jobs claimed at once (see [`CLAIM_BATCH_MAX`]).
    batch_max: usize,
}

impl Worker {
    pub fn new(store: Store, owner: String, lease: Duration, cpu: Arc<Semaphore>) -> Self {
        Self {
            store,
            blobs: None,
            owner,
            lease_ms: lease.as_millis() as i64,
            cpu,
            metrics: None,
            abandon: CancellationToken::new(),
            draining: CancellationToken::new(),
            batch_max: CLAIM_BATCH_MAX,
        }
    }

    /// Gives the worker's jobs a blob store to read inputs from and write results to.
    pub fn with_blobs(mut self, blobs: Option<blob::BlobStore>) -> Self {
        self.blobs = blobs;
        self
    }

    /// Records job durations, retries and claim latency in `metrics`.
    pub fn with_metrics(mut self, metrics: Arc<Metrics>) -> Self {
        self.metrics = Some(metrics);
        self
    }

    /// When `abandon` is cancelled, a running job is told to stop and its lease is
    /// released without waiting for it (see [`run_pool`]'s shutdown).
    pub fn with_abandon(mut self, abandon: CancellationToken) -> Self {
        self.abandon = abandon;
        self
    }

    /// When `draining` is cancelled, a batch starts no more of its jobs and releases them
    /// (see [`run_pool`]'s shutdown).
    pub fn with_draining(mut self, draining: CancellationToken) -> Self {
        self.draining = draining;
        self
    }

    /// At most `n` (≥ 1) jobs per claim; 1 turns local batches off.
    pub fn with_batch_max(mut self, n: usize) -> Self {
        self.batch_max = n.max(1);
        self
    }

    /// The lease owner this worker claims as.
    pub fn owner(&self) -> &str {
        &self.owner
    }

    /// Claims and runs one job, or reports the queue empty.
    pub async fn run_one(&self) -> Result<RunOutcome, store::StoreError> {
        match self.claim().await? {
            Some(job) => self.run(job).await,
            None => Ok(RunOutcome::Empty),
        }
    }

    /// Claims the next runnable job for this worker, if any. `run_one` is `claim` then
    /// [`Worker::run`]; they are separate so the pool can wake a second worker between
    /// them and the queue bench can time the claim alone.
    pub async fn claim(&self) -> Result<Option<Job>, store::StoreError> {
        Ok(self.claim_many(1).await?.pop())
    }

    /// Claims up to `n` runnable jobs for this worker in one statement, each under its own
    /// lease (see [`Worker::run_batch`]).
    pub async fn claim_many(&self, n: usize) -> Result<Vec<Job>, store::StoreError> {
        let start = Instant::now();
        let jobs = self.store.claim_many(&self.owner, self.lease_ms, n).await?;
        if let (Some(m), false) = (&self.metrics, jobs.is_empty()) {
            m.job_claim_seconds.observe(start.elapsed().as_secs_f64());
        }
        Ok(jobs)
    }

    /// Runs a job this worker has claimed, under a heartbeat, and reports its outcome.
    pub async fn run(&self, job: Job) -> Result<RunOutcome, store::StoreError> {
        let id = job.id;
        let batch = self.run_batch(vec![job], false).await?;
        Ok(batch
            .done
            .into_iter()
            .find(|(j, _)| *j == id)
            .map_or(RunOutcome::Done(None), |(_, outcome)| outcome))
    }

    /// Runs jobs this worker has claimed (its local batch), one after another under one
    /// heartbeat that renews every lease the worker holds, and reports them. Successes are
    /// reported together at the end, in one transaction (one commit for the batch); with
    /// `claim_next` that transaction also claims the next batch, of twice as many jobs (at
    /// most [`CLAIM_BATCH_MAX`]) while jobs are short, of one after a long job. Failures are
    /// reported at once, each in its own transaction, as before batching.
    ///
    /// A batch never makes a job wait behind a long one: once a job has run for
    /// [`LONG_JOB`], the successes held so far are reported and the unstarted jobs released
    /// to the queue (runnable at once, attempt not counted), so other workers can run them.
    /// Nor does a success wait long for its report: one older than [`LONG_JOB`] is reported
    /// before the next job starts, so a success is durable within two [`LONG_JOB`]s.
    /// When the pool drains for shutdown the unstarted jobs are released too; when the
    /// grace period ends the running job's lease is released as well.
    pub async fn run_batch(
        &self,
        jobs: Vec<Job>,
        claim_next: bool,
    ) -> Result<BatchOutcome, store::StoreError> {
        let size = jobs.len();
        let held = Arc::new(Mutex::new(Held {
            waiting: jobs.iter().map(|j| j.id).collect(),
            ..Held::default()
        }));
        let _beat = AbortOnDrop(self.spawn_heartbeat(held.clone()));
        let mut queue: VecDeque<Job> = jobs.into();
        let mut out = BatchOutcome::default();
        let mut successes = Vec::new();
        let ran = self
            .run_queue(&mut queue, &held, &mut successes, &mut out)
            .await;
        // Whatever ends the batch early (drain, abandon, an error), unstarted jobs go back.
        self.give_back(&mut queue, &held).await;
        let stopping = self.draining.is_cancelled() || self.abandon.is_cancelled();
        let next = match (&ran, claim_next && !stopping) {
            (Ok(()), true) if out.long => 1,
            (Ok(()), true) => (size * 2).clamp(1, self.batch_max),
            _ => 0,
        };
        self.report(&mut successes, &held, next, &mut out).await?;
        ran?;
        Ok(out)
    }

    /// The loop of [`Worker::run_batch`]: runs `queue`'s jobs until it is empty, the pool
    /// drains, or shutdown's grace period ends.
    async fn run_queue(
        &self,
        queue: &mut VecDeque<Job>,
        held: &Arc<Mutex<Held>>,
        successes: &mut Vec<Success>,
        out: &mut BatchOutcome,
    ) -> Result<(), store::StoreError> {
        while let Some(job) = queue.pop_front() {
            if self.draining.is_cancelled() || self.abandon.is_cancelled() {
                queue.push_front(job);
                return Ok(());
            }
            // No success waits longer than a long job to be reported, however many short
            // jobs the batch still holds.
            if successes
                .first()
                .is_some_and(|s| s.at.elapsed() >= LONG_JOB)
            {
                self.report(successes, held, 0, out).await?;
            }
            let ctx = JobContext::default();
            {
                let mut h = lock(held);
                h.waiting.retain(|id| *id != job.id);
                if h.lost.contains(&job.id) {
                    // Cancelled or expired while it waited: not ours to run.
                    out.done.push((job.id, RunOutcome::Done(None)));
                    continue;
                }
                h.running = Some((job.id, ctx.clone()));
            }
            tracing::debug!(job = %job.id, kind = %job.kind, attempt = job.attempts, "running");
            let started = Instant::now();
            let permit = self.cpu.clone().acquire_owned().await;
            let (job2, ctx2) = (job.clone(), ctx.clone());
            let env = JobEnv {
                store: self.store.clone(),
                blobs: self.blobs.clone(),
                runtime: tokio::runtime::Handle::current(),
            };
            let mut handle = tokio::task::spawn_blocking(move || {
                let _permit = permit;
                execute(&job2, &ctx2, &env)
            });
            let long_at = tokio::time::Instant::from_std(started + LONG_JOB);
            let outcome = loop {
                tokio::select! {
                    // A job that finishes as shutdown gives up on it still reports.
                    biased;
                    result = &mut handle => break Some(result),
                    () = self.abandon.cancelled() => break None,
                    () = tokio::time::sleep_until(long_at), if !out.long => {
                        // A long job holds nothing else back: what is done is reported,
                        // what has not started goes back to the queue.
                        out.long = true;
                        self.give_back(queue, held).await;
                        self.report(successes, held, 0, out).await?;
                    }
                }
            };
            lock(held).running = None;
            let Some(outcome) = outcome else {
                // Shutdown's grace period is over. The blocking thread cannot be killed: it
                // is told to stop and left behind (a cooperative job returns within
                // moments; the process exits without waiting for one that does not). The
                // lease goes back now, so another worker can run the job at once instead of
                // after lease expiry.
                ctx.stop.store(true, Ordering::Relaxed);
                let released = self.store.release(job.id, &self.owner).await?;
                tracing::info!(job = %job.id, released, "shutting down: job released to the queue");
                self.observe(&job, "released", started.elapsed());
                out.done.push((job.id, RunOutcome::Done(None)));
                return Ok(());
            };
            if ctx.should_stop() {
                tracing::info!(job = %job.id, "job stopped: cancelled or lease lost; not reporting");
                self.observe(&job, "stopped", started.elapsed());
                out.done.push((job.id, RunOutcome::Done(None)));
                continue;
            }
            let jitter: f64 = rand::random();
            let state = match outcome {
                Ok(Ok(value)) => {
                    // A long job's last progress (its total reached) is recorded with its lease
                    // once more: the heartbeat may not have sent it before the job ended. Short
                    // jobs, batched, skip this write; their progress is not worth a commit.
                    if started.elapsed() >= LONG_JOB {
                        let progress = ctx.snapshot();
                        if let Err(e) = self
                            .store
                            .heartbeat(job.id, &self.owner, self.lease_ms, &progress)
                            .await
                        {
                            tracing::warn!(job = %job.id, error = %e, "recording a job's last progress failed");
                        }
                    }
                    // Reported with the rest of the batch; its lease is renewed meanwhile.
                    lock(held).waiting.push(job.id);
                    let took = started.elapsed();
                    successes.push(Success {
                        job,
                        value,
                        took,
                        at: Instant::now(),
                    });
                    continue;
                }
                Ok(Err(JobError::Retryable(e))) => {
                    self.store
                        .fail(job.id, &self.owner, &e, jitter, true)
                        .await?
                }
                Ok(Err(JobError::Permanent(e))) => {
                    self.store
                        .fail(job.id, &self.owner, &e, jitter, false)
                        .await?
                }
                Err(join) => {
                    let message = if join.is_panic() {
                        let payload = join.into_panic();
                        let text = payload
                            .downcast_ref::<&str>()
                            .map(|s| (*s).to_owned())
                            .or_else(|| payload.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "unknown panic".to_owned());
                        format!("the job panicked: {text}")
                    } else {
                        "the job was aborted".to_owned()
                    };
                    tracing::error!(job = %job.id, "{message}");
                    self.store
                        .fail(job.id, &self.owner, &message, jitter, true)
                        .await?
                }
            };
            if let (Some(m), Some(JobState::Queued)) = (&self.metrics, state) {
                m.job_retries
                    .get_or_create(&crate::metrics::KindLabels {
                        kind: job.kind.to_string(),
                    })
                    .inc();
            }
            self.observe(&job, outcome_label(state), started.elapsed());
            out.done.push((job.id, RunOutcome::Done(state)));
        }
        Ok(())
    }

    /// Reports `successes` (and claims `next` jobs, if not 0) in one transaction, retrying
    /// after transient database errors (a dropped connection, a deadlock, a busy database)
    /// for up to half a lease, while the heartbeat keeps the leases: a completion is
    /// idempotent (results are upserted under their key; only the lease holder marks a job
    /// succeeded), so retrying is safe. Retries claim nothing: had the failed attempt in
    /// fact committed, its claimed jobs would otherwise be joined by more; they come back
    /// after lease expiry. Gives up with the last error, leaving the jobs to lease expiry
    /// (they run again), as before retries.
    async fn report(
        &self,
        successes: &mut Vec<Success>,
        held: &Arc<Mutex<Held>>,
        next: usize,
        out: &mut BatchOutcome,
    ) -> Result<(), store::StoreError> {
        if successes.is_empty() && next == 0 {
            return Ok(());
        }
        let done: Vec<(uuid::Uuid, serde_json::Value)> = successes
            .iter()
            .map(|s| (s.job.id, s.value.clone()))
            .collect();
        let give_up_at = Instant::now() + Duration::from_millis((self.lease_ms / 2) as u64);
        let mut delay = REPORT_RETRY_FIRST;
        let mut next = (next > 0).then_some((self.lease_ms, next));
        let completed = loop {
            let start = Instant::now();
            match self
                .store
                .complete_many_then_claim(&self.owner, &done, next)
                .await
            {
                Ok(completed) => break (completed, start.elapsed()),
                Err(e) if e.is_transient() && Instant::now() + delay < give_up_at => {
                    tracing::warn!(error = %e, jobs = done.len(), retry_in_ms = delay.as_millis() as u64,
                        "reporting jobs failed; retrying");
                    tokio::time::sleep(delay).await;
                    delay *= 2;
                    next = None;
                }
                Err(e) => return Err(e),
            }
        };
        let (completed, took) = completed;
        {
            let mut h = lock(held);
            h.waiting.retain(|id| !done.iter().any(|(d, _)| d == id));
        }
        for s in successes.drain(..) {
            let state = completed
                .succeeded
                .contains(&s.job.id)
                .then_some(JobState::Succeeded);
            self.observe(&s.job, outcome_label(state), s.took);
            out.done.push((s.job.id, RunOutcome::Done(state)));
        }
        if !completed.next.is_empty() {
            // A claim that rides on a completion is timed with it (an upper bound).
            if let Some(m) = &self.metrics {
                m.job_claim_seconds.observe(took.as_secs_f64());
            }
            out.claim_took = Some(took);
        }
        out.next.extend(completed.next);
        Ok(())
    }

    /// Releases the jobs left in `queue` (claimed, not started) and forgets them.
    async fn give_back(&self, queue: &mut VecDeque<Job>, held: &Arc<Mutex<Held>>) {
        if queue.is_empty() {
            return;
        }
        let ids: Vec<uuid::Uuid> = queue.drain(..).map(|j| j.id).collect();
        lock(held).waiting.retain(|id| !ids.contains(id));
        self.release_ids(&ids).await;
    }

    /// Heartbeat of a batch: a few times per lease period renews the running job's lease
    /// with its progress and the leases of the jobs waiting in the batch. A lost lease (or
    /// a cancel) stops the running job; a waiting job whose lease is gone is not run.
    fn spawn_heartbeat(&self, held: Arc<Mutex<Held>>) -> tokio::task::JoinHandle<()> {
        let (store, owner, lease_ms) = (self.store.clone(), self.owner.clone(), self.lease_ms);
        tokio::spawn(async move {
            let mut tick =
                tokio::time::interval(Duration::from_millis((lease_ms / 3).max(50) as u64));
            tick.tick().await;
            loop {
                tick.tick().await;
                let (running, waiting) = {
                    let h = lock(&held);
                    (h.running.clone(), h.waiting.clone())
                };
                if let Some((id, ctx)) = running {
                    match store.heartbeat(id, &owner, lease_ms, &ctx.snapshot()).await {
                        Ok(true) => {}
                        Ok(false) => ctx.stop.store(true, Ordering::Relaxed),
                        Err(e) => tracing::warn!(error = %e, "heartbeat failed; retrying"),
                    }
                }
                if !waiting.is_empty() {
                    match store.renew_leases(&owner, lease_ms, &waiting).await {
                        Ok(kept) => {
                            let mut h = lock(&held);
                            h.lost
                                .extend(waiting.into_iter().filter(|id| !kept.contains(id)));
                        }
                        Err(e) => tracing::warn!(error = %e, "renewing leases failed; retrying"),
                    }
                }
            }
        })
    }

    /// Gives claimed jobs that this worker will not run back to the queue (shutdown).
    pub async fn release(&self, jobs: &[Job]) {
        let ids: Vec<uuid::Uuid> = jobs.iter().map(|j| j.id).collect();
        self.release_ids(&ids).await;
    }

    async fn release_ids(&self, ids: &[uuid::Uuid]) {
        if ids.is_empty() {
            return;
        }
        match self.store.release_many(&self.owner, ids).await {
            Ok(n) => tracing::debug!(jobs = n, "released jobs before running them"),
            Err(e) => {
                tracing::warn!(jobs = ids.len(), error = %e, "releasing jobs failed; they run again after their leases expire")
            }
        }
    }

    fn observe(&self, job: &Job, outcome: &str, took: Duration) {
        if let Some(m) = &self.metrics {
            m.job_duration_seconds
                .get_or_create(&crate::metrics::JobOutcomeLabels {
                    kind: job.kind.to_string(),
                    outcome: outcome.to_owned(),
                })
                .observe(took.as_secs_f64());
        }
    }
}

/// The metrics label of a job's state after a run.
fn outcome_label(state: Option<JobState>) -> &'static str {
    match state {
        Some(JobState::Succeeded) => "succeeded",
        Some(JobState::Queued) => "retried",
        Some(JobState::Dead) => "dead",
        Some(JobState::Failed) => "failed",
        Some(JobState::Running | JobState::Cancelled) | None => "lost",
    }
}

/// What a batch's heartbeat renews, shared with the batch's runner.
#[derive(Debug, Default)]
struct Held {
    /// The job running now, with its context (for progress and the stop flag).
    running: Option<(uuid::Uuid, JobContext)>,
    /// Jobs held but not running: not started yet, or succeeded and not reported yet.
    waiting: Vec<uuid::Uuid>,
    /// Waiting jobs whose lease the heartbeat found gone (cancelled, or expired).
    lost: HashSet<uuid::Uuid>,
}

fn lock(held: &Mutex<Held>) -> std::sync::MutexGuard<'_, Held> {
    // The lock guards plain data and no code panics while holding it.
    held.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A job that succeeded and awaits its report.
struct Success {
    job: Job,
    value: serde_json::Value,
    took: Duration,
    /// When it ended.
    at: Instant,
}

/// Aborts a task when dropped (the batch's heartbeat, whichever way the batch ends).
struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// Configuration of a pool of workers.
#[derive(Debug, Clone)]
pub struct PoolConfig {
    pub workers: usize,
    pub lease: Duration,
    /// How often an idle worker looks for work without a wake-up.
    pub poll: Duration,
    /// How long shutdown lets running jobs finish before it releases their leases.
    pub shutdown_grace: Duration,
    /// The blob store jobs read their inputs from and write their results to.
    pub blobs: Option<blob::BlobStore>,
    /// Where job durations, retries and claim latency are counted (`serve` passes its own).
    pub metrics: Option<Arc<Metrics>>,
}

/// Default of `--shutdown-grace-secs`: long enough for short jobs to finish, short enough
/// for a service manager's stop timeout (systemd's default is 90 s, Docker's 10 s).
pub const DEFAULT_SHUTDOWN_GRACE: Duration = Duration::from_secs(5);

impl Default for PoolConfig {
    fn default() -> Self {
        Self {
            workers: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(2),
            lease: Duration::from_secs(10),
            poll: Duration::from_millis(500),
            shutdown_grace: DEFAULT_SHUTDOWN_GRACE,
            blobs: None,
            metrics: None,
        }
    }
}

/// How long shutdown waits, after the grace period, for workers to release their leases
/// (one short transaction each) before it gives up and leaves them to lease expiry.
const RELEASE_TIMEOUT: Duration = Duration::from_secs(5);

/// Runs `config.workers` workers until `shutdown` turns true (or its sender is dropped);
/// `wake` is what idle workers wait on (the store's [`Store::job_wake`], notified when jobs
/// become runnable in this process). On PostgreSQL a listener feeds `wake` with other
/// processes' announcements. Also re-queues jobs whose lease expired. Returns once every
/// worker has stopped: running jobs finished within `shutdown_grace`, or released.
pub async fn run_pool(
    store: Store,
    config: PoolConfig,
    wake: Arc<Notify>,
    mut shutdown: watch::Receiver<bool>,
) {
    if config.workers == 0 {
        return;
    }
    let cpu = Arc::new(Semaphore::new(config.workers));
    let abandon = CancellationToken::new();
    let draining = CancellationToken::new();
    let host = std::process::id();
    let mut tasks = tokio::task::JoinSet::new();
    for i in 0..config.workers {
        let mut worker = Worker::new(
            store.clone(),
            format!("pid{host}-w{i}-{}", uuid::Uuid::new_v4().simple()),
            config.lease,
            cpu.clone(),
        )
        .with_blobs(config.blobs.clone())
        .with_abandon(abandon.clone())
        .with_draining(draining.clone());
        if let Some(m) = &config.metrics {
            worker = worker.with_metrics(m.clone());
        }
        let (wake, mut shutdown, poll) = (wake.clone(), shutdown.clone(), config.poll);
        tasks.spawn(async move {
            // Jobs claimed together with the last batch's successes.
            let mut next: Vec<Job> = Vec::new();
            loop {
                if *shutdown.borrow() {
                    worker.release(&next).await;
                    return;
                }
                let claimed = if next.is_empty() {
                    worker.claim().await.map(|job| job.into_iter().collect())
                } else {
                    Ok(std::mem::take(&mut next))
                };
                match claimed {
                    Ok(jobs) if !jobs.is_empty() => {
                        // There may be more: let another idle worker look too. (One
                        // announcement can stand for a whole batch of jobs.)
                        wake.notify_one();
                        let claim_next = !*shutdown.borrow();
                        match worker.run_batch(jobs, claim_next).await {
                            Ok(batch) => next = batch.next,
                            Err(e) => tracing::warn!(error = %e, "reporting jobs failed; their leases will expire"),
                        }
                        continue;
                    }
                    Ok(_) => {}
                    Err(e) => tracing::warn!(error = %e, "claiming a job failed"),
                }
                tokio::select! {
                    () = wake.notified() => {}
                    () = tokio::time::sleep(poll) => {}
                    changed = shutdown.changed() => if changed.is_err() { return },
                }
            }
        });
    }
    let reaper = {
        let (store, lease, metrics) = (store.clone(), config.lease, config.metrics.clone());
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(lease / 2);
            loop {
                tick.tick().await;
                match store.requeue_expired().await {
                    Ok(0) => {}
                    Ok(n) => {
                        if let Some(m) = &metrics {
                            m.job_leases_expired.inc_by(n);
                        }
                        tracing::info!(
                            jobs = n,
                            "re-queued jobs whose worker stopped renewing its lease"
                        );
                    }
                    Err(e) => tracing::warn!(error = %e, "re-queueing expired jobs failed"),
                }
            }
        })
    };
    let listener = tokio::spawn(listen_for_jobs(store.clone(), wake.clone()));
    // A dropped sender means nobody can ask any more: stop as if asked.
    let _ = shutdown.wait_for(|stop| *stop).await;
    // Batches start no more jobs: their unstarted jobs go back to the queue at once.
    draining.cancel();
    reaper.abort();
    listener.abort();
    // Workers claim no more; running jobs get the grace period to finish and report.
    if tokio::time::timeout(config.shutdown_grace, drain(&mut tasks))
        .await
        .is_ok()
    {
        return;
    }
    tracing::warn!(
        grace_secs = config.shutdown_grace.as_secs_f64(),
        "jobs still running at the end of the shutdown grace period; releasing their leases"
    );
    abandon.cancel();
    if tokio::time::timeout(RELEASE_TIMEOUT, drain(&mut tasks))
        .await
        .is_err()
    {
        tracing::warn!(
            "could not release every lease in time; those jobs run again after lease expiry"
        );
        tasks.abort_all();
    }
}

async fn drain(tasks: &mut tokio::task::JoinSet<()>) {
    while tasks.join_next().await.is_some() {}
}

/// Feeds `wake` with jobs announced by other processes (PostgreSQL `LISTEN`, on a
/// connection of its own), reconnecting with backoff after errors. Returns at once on
/// SQLite. Wakes the workers after every (re)connect too, since announcements made while
/// it was not listening are lost; the pool's poll covers the time it is down.
async fn listen_for_jobs(store: Store, wake: Arc<Notify>) {
    const MIN_BACKOFF: Duration = Duration::from_millis(250);
    const MAX_BACKOFF: Duration = Duration::from_secs(10);
    let mut backoff = MIN_BACKOFF;
    loop {
        match store.listen_jobs().await {
            Ok(None) => return,
            Ok(Some(mut listener)) => {
                tracing::debug!("listening for jobs announced by other processes");
                backoff = MIN_BACKOFF;
                wake.notify_one();
                loop {
                    match listener.next().await {
                        Ok(_) => wake.notify_one(),
                        Err(e) => {
                            tracing::warn!(error = %e, "job announcements lost; reconnecting (polling meanwhile)");
                            break;
                        }
                    }
                }
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot listen for job announcements; polling meanwhile")
            }
        }
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(MAX_BACKOFF);
    }
}
