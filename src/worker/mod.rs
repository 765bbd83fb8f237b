//! The worker pool: claim a job, run it on the blocking pool under a heartbeat, report.
//!
//! [`Worker::run_one`] does one job or reports the queue empty, so tests can drain the
//! queue deterministically; [`run_pool`] loops it in N tasks with wake-ups, a reaper for
//! expired leases and a bounded shutdown. CPU work never runs on an async thread: it goes to
//! `spawn_blocking`, bounded by a semaphore. A panic fails the job, not the process.
//!
//! Wake-ups: an idle worker waits on the store's [`Store::job_wake`] (notified in this
//! process whenever a job becomes runnable), on PostgreSQL also fed by a `LISTEN` on its own
//! connection (other processes' jobs), and polls as a fallback. Shutdown: workers stop
//! claiming, running jobs get `shutdown_grace` to finish, and the leases of those that do
//! not are released (back to `queued`, the attempt not counted) so another worker can run
//! them at once. This module does not know what jobs compute; `execute` dispatches.

mod import;
mod noop;
mod notate;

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
        JobKind::Estimate | JobKind::Export => Err(JobError::Permanent(format!(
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
        let start = Instant::now();
        let job = self.store.claim(&self.owner, self.lease_ms).await?;
        if let (Some(m), Some(_)) = (&self.metrics, &job) {
            m.job_claim_seconds.observe(start.elapsed().as_secs_f64());
        }
        Ok(job)
    }

    /// Runs a job this worker has claimed, under a heartbeat, and reports its outcome.
    pub async fn run(&self, job: Job) -> Result<RunOutcome, store::StoreError> {
        Ok(self.run_then_claim(job, false).await?.0)
    }

    /// [`Worker::run`], and with `claim_next`, when the job succeeds, the claim of this
    /// worker's next job in the transaction that records the success (one commit per job
    /// instead of two). Returns that job with the time the claiming transaction took; the
    /// caller runs or releases it.
    pub async fn run_then_claim(
        &self,
        job: Job,
        claim_next: bool,
    ) -> Result<(RunOutcome, Option<(Job, Duration)>), store::StoreError> {
        tracing::debug!(job = %job.id, kind = %job.kind, attempt = job.attempts, "claimed");
        let started = Instant::now();
        let ctx = JobContext::default();

        // Heartbeat: renew the lease a few times per lease period and send progress; a lost
        // lease (or a cancel) tells the job to stop.
        let beat = {
            let (store, owner, ctx, id, lease_ms) = (
                self.store.clone(),
                self.owner.clone(),
                ctx.clone(),
                job.id,
                self.lease_ms,
            );
            tokio::spawn(async move {
                let mut tick =
                    tokio::time::interval(Duration::from_millis((lease_ms / 3).max(50) as u64));
                tick.tick().await;
                loop {
                    tick.tick().await;
                    match store.heartbeat(id, &owner, lease_ms, &ctx.snapshot()).await {
                        Ok(true) => {}
                        Ok(false) => {
                            ctx.stop.store(true, Ordering::Relaxed);
                            return;
                        }
                        Err(e) => tracing::warn!(error = %e, "heartbeat failed; retrying"),
                    }
                }
            })
        };

        let outcome = {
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
            let result = tokio::select! {
                // A job that finishes as shutdown gives up on it still reports.
                biased;
                result = &mut handle => Some(result),
                () = self.abandon.cancelled() => None,
            };
            beat.abort();
            result
        };
        let Some(outcome) = outcome else {
            // Shutdown's grace period is over. The blocking thread cannot be killed: it is
            // told to stop and left behind (a cooperative job returns within moments; the
            // process exits without waiting for one that does not). The lease goes back now,
            // so another worker can run the job at once instead of after lease expiry.
            ctx.stop.store(true, Ordering::Relaxed);
            let released = self.store.release(job.id, &self.owner).await?;
            tracing::info!(job = %job.id, released, "shutting down: job released to the queue");
            self.observe(&job, "released", started);
            return Ok((RunOutcome::Done(None), None));
        };
        if ctx.should_stop() {
            tracing::info!(job = %job.id, "job stopped: cancelled or lease lost; not reporting");
            self.observe(&job, "stopped", started);
            return Ok((RunOutcome::Done(None), None));
        }
        let jitter: f64 = rand::random();
        let mut next = None;
        let state = match outcome {
            Ok(Ok(value)) => {
                let start = Instant::now();
                let (succeeded, claimed) = self
                    .store
                    .complete_then_claim(
                        job.id,
                        &self.owner,
                        &value,
                        claim_next.then_some(self.lease_ms),
                    )
                    .await?;
                // A claim that rides on a completion is timed with it (an upper bound).
                let took = start.elapsed();
                if let (Some(m), Some(_)) = (&self.metrics, &claimed) {
                    m.job_claim_seconds.observe(took.as_secs_f64());
                }
                next = claimed.map(|job| (job, took));
                succeeded.then_some(JobState::Succeeded)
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
        let outcome = match state {
            Some(JobState::Succeeded) => "succeeded",
            Some(JobState::Queued) => "retried",
            Some(JobState::Dead) => "dead",
            Some(JobState::Failed) => "failed",
            Some(JobState::Running | JobState::Cancelled) | None => "lost",
        };
        if let (Some(m), Some(JobState::Queued)) = (&self.metrics, state) {
            m.job_retries
                .get_or_create(&crate::metrics::KindLabels {
                    kind: job.kind.to_string(),
                })
                .inc();
        }
        self.observe(&job, outcome, started);
        Ok((RunOutcome::Done(state), next))
    }

    /// Gives a claimed job that this worker will not run back to the queue (shutdown).
    pub async fn release(&self, job: &Job) {
        match self.store.release(job.id, &self.owner).await {
            Ok(_) => {
                tracing::debug!(job = %job.id, "shutting down: released a job before running it")
            }
            Err(e) => {
                tracing::warn!(job = %job.id, error = %e, "releasing a job failed; it runs again after its lease expires")
            }
        }
    }

    fn observe(&self, job: &Job, outcome: &str, started: Instant) {
        if let Some(m) = &self.metrics {
            m.job_duration_seconds
                .get_or_create(&crate::metrics::JobOutcomeLabels {
                    kind: job.kind.to_string(),
                    outcome: outcome.to_owned(),
                })
                .observe(started.elapsed().as_secs_f64());
        }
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
        .with_abandon(abandon.clone());
        if let Some(m) = &config.metrics {
            worker = worker.with_metrics(m.clone());
        }
        let (wake, mut shutdown, poll) = (wake.clone(), shutdown.clone(), config.poll);
        tasks.spawn(async move {
            // A job claimed together with the last one's success.
            let mut next: Option<Job> = None;
            loop {
                if *shutdown.borrow() {
                    if let Some(job) = next.take() {
                        worker.release(&job).await;
                    }
                    return;
                }
                let claimed = match next.take() {
                    Some(job) => Ok(Some(job)),
                    None => worker.claim().await,
                };
                match claimed {
                    Ok(Some(job)) => {
                        // There may be more: let another idle worker look too. (One
                        // announcement can stand for a whole batch of jobs.)
                        wake.notify_one();
                        let claim_next = !*shutdown.borrow();
                        match worker.run_then_claim(job, claim_next).await {
                            Ok((_, claimed)) => next = claimed.map(|(job, _)| job),
                            Err(e) => tracing::warn!(error = %e, "reporting a job failed; its lease will expire"),
                        }
                        continue;
                    }
                    Ok(None) => {}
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
