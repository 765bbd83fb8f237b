//! The worker pool: claim a job, run it on the blocking pool under a heartbeat, report.
//!
//! [`Worker::run_one`] does one job or reports the queue empty, so tests can drain the
//! queue deterministically; [`run_pool`] loops it in N tasks with wake-ups and a reaper for
//! expired leases. CPU work never runs on an async thread: it goes to `spawn_blocking`,
//! bounded by a semaphore. A panic fails the job, not the process.

mod import;
mod noop;
mod notate;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use store::Store;
use store::jobs::{Job, JobKind, JobState, Progress};
use tokio::sync::{Notify, Semaphore, watch};

/// What `run_one` did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunOutcome {
    /// Ran a job; its state afterwards (`None` if the lease was lost or it was cancelled
    /// while running, so the result was not reported).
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
}

impl Worker {
    pub fn new(store: Store, owner: String, lease: Duration, cpu: Arc<Semaphore>) -> Self {
        Self {
            store,
            blobs: None,
            owner,
            lease_ms: lease.as_millis() as i64,
            cpu,
        }
    }

    /// Gives the worker's jobs a blob store to read inputs from and write results to.
    pub fn with_blobs(mut self, blobs: Option<blob::BlobStore>) -> Self {
        self.blobs = blobs;
        self
    }

    /// Claims and runs one job, or reports the queue empty.
    pub async fn run_one(&self) -> Result<RunOutcome, store::StoreError> {
        let Some(job) = self.store.claim(&self.owner, self.lease_ms).await? else {
            return Ok(RunOutcome::Empty);
        };
        tracing::debug!(job = %job.id, kind = %job.kind, attempt = job.attempts, "claimed");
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
            let result = tokio::task::spawn_blocking(move || {
                let _permit = permit;
                execute(&job2, &ctx2, &env)
            })
            .await;
            beat.abort();
            result
        };
        if ctx.should_stop() {
            tracing::info!(job = %job.id, "job stopped: cancelled or lease lost; not reporting");
            return Ok(RunOutcome::Done(None));
        }
        let jitter: f64 = rand::random();
        let state = match outcome {
            Ok(Ok(value)) => self
                .store
                .complete(job.id, &self.owner, &value)
                .await?
                .then_some(JobState::Succeeded),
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
        Ok(RunOutcome::Done(state))
    }
}

/// Configuration of a pool of workers.
#[derive(Debug, Clone)]
pub struct PoolConfig {
    pub workers: usize,
    pub lease: Duration,
    /// How often an idle worker looks for work without a wake-up.
    pub poll: Duration,
    /// How long shutdown waits for running jobs before leaving them to lease expiry.
    pub shutdown_grace: Duration,
    /// The blob store jobs read their inputs from and write their results to.
    pub blobs: Option<blob::BlobStore>,
}

impl Default for PoolConfig {
    fn default() -> Self {
        Self {
            workers: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(2),
            lease: Duration::from_secs(10),
            poll: Duration::from_millis(500),
            shutdown_grace: Duration::from_secs(20),
            blobs: None,
        }
    }
}

/// Runs `config.workers` workers until `shutdown` turns true; `wake` is notified when jobs
/// are enqueued in this process. Also re-queues jobs whose lease expired.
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
    let host = std::process::id();
    let mut tasks = tokio::task::JoinSet::new();
    for i in 0..config.workers {
        let worker = Worker::new(
            store.clone(),
            format!("pid{host}-w{i}-{}", uuid::Uuid::new_v4().simple()),
            config.lease,
            cpu.clone(),
        )
        .with_blobs(config.blobs.clone());
        let (wake, mut shutdown, poll) = (wake.clone(), shutdown.clone(), config.poll);
        tasks.spawn(async move {
            loop {
                if *shutdown.borrow() {
                    return;
                }
                match worker.run_one().await {
                    Ok(RunOutcome::Done(_)) => continue,
                    Ok(RunOutcome::Empty) => {}
                    Err(e) => tracing::warn!(error = %e, "claiming a job failed"),
                }
                tokio::select! {
                    () = wake.notified() => {}
                    () = tokio::time::sleep(poll) => {}
                    _ = shutdown.changed() => {}
                }
            }
        });
    }
    let reaper = {
        let (store, lease) = (store.clone(), config.lease);
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(lease / 2);
            loop {
                tick.tick().await;
                match store.requeue_expired().await {
                    Ok(0) => {}
                    Ok(n) => tracing::info!(
                        jobs = n,
                        "re-queued jobs whose worker stopped renewing its lease"
                    ),
                    Err(e) => tracing::warn!(error = %e, "re-queueing expired jobs failed"),
                }
            }
        })
    };
    let _ = shutdown.wait_for(|stop| *stop).await;
    reaper.abort();
    // Running jobs finish within the grace period; past it they are left to lease expiry,
    // which re-runs them elsewhere.
    if tokio::time::timeout(config.shutdown_grace, async {
        while tasks.join_next().await.is_some() {}
    })
    .await
    .is_err()
    {
        tracing::warn!(
            "jobs still running at shutdown; their leases will expire and they will run again"
        );
        tasks.abort_all();
    }
}
