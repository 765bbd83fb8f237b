//! The durable job queue: jobs are rows, claimed under a lease renewed by heartbeat.
//!
//! A claim is one statement, of one job or of a worker's batch: on PostgreSQL `UPDATE …
//! WHERE id = ANY(ARRAY(SELECT … LIMIT n FOR UPDATE SKIP LOCKED)) RETURNING …`; on SQLite
//! `… WHERE id IN (SELECT … LIMIT n)` inside `BEGIN IMMEDIATE` (SQLite has one writer, so
//! the claim is exclusive). Every claimed job has its own lease and counts an attempt. No
//! transaction is held while a job computes. A job whose lease expires goes back to
//! `queued` (its worker is presumed dead); after `max_attempts` it is `dead`, keeping its
//! last error. Results are keyed by (kind, input hashes, parameters, algorithm version), so a
//! re-run writes the same result row again rather than a second one.
//!
//! Lookups by id name no other indexed column. A lease owner is set exactly while a job is
//! `running` (the claim sets it; every way out of `running` clears it), so an owner check
//! needs no `state = 'running'` beside it; and the claim's outer `UPDATE` needs no
//! `state = 'queued'`, because its subquery locked the row and rechecked that condition on
//! the row's latest version. This matters on PostgreSQL: a plan cached while the table was
//! small may otherwise look the row up through a `state`-led index and scan every row in
//! that state (or every dead entry left by jobs that passed through it) for each job.
//!
//! Wake-ups: whenever a job becomes runnable now (enqueue, lease expiry, release at
//! shutdown) the store wakes this process's idle workers through [`Store::job_wake`], and on
//! PostgreSQL also sends `NOTIFY orchesis_jobs` in the same transaction, which other
//! processes hear through [`JobListener`]. Both are hints: workers poll as well, so a lost
//! wake-up delays a job, never loses it.

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use sqlx::Row;
use utoipa::ToSchema;
use uuid::Uuid;

use crate::model::Timestamp;
use crate::{Backend, Store, StoreError, now_ms};

/// What a job does. A closed set: the worker dispatches on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobKind {
    /// Import a mocap file into a motion.
    Import,
    /// Estimate 3D pose from multi-view video.
    Estimate,
    /// Generate Labanotation from a motion.
    Notate,
    /// Build an export file.
    Export,
    /// Does nothing but sleep, fail or panic as asked: for tests and benchmarks.
    Noop,
}

/// Where a job is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobState {
    Queued,
    Running,
    Succeeded,
    /// Failed for good without retries (reserved for errors no retry can fix).
    Failed,
    /// Failed `max_attempts` times; its last error is kept.
    Dead,
    Cancelled,
}

macro_rules! text_enum {
    ($t:ty { $($v:ident => $s:literal),* $(,)? }) => {
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(match self { $(Self::$v => $s),* })
            }
        }
        impl FromStr for $t {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($s => Ok(Self::$v),)*
                    other => Err(format!("unknown {} `{other}`", stringify!($t))),
                }
            }
        }
    };
}
impl JobKind {
    pub const ALL: [JobKind; 5] = [
        JobKind::Import,
        JobKind::Estimate,
        JobKind::Notate,
        JobKind::Export,
        JobKind::Noop,
    ];
}

impl JobState {
    pub const ALL: [JobState; 6] = [
        JobState::Queued,
        JobState::Running,
        JobState::Succeeded,
        JobState::Failed,
        JobState::Dead,
        JobState::Cancelled,
    ];
}

text_enum!(JobKind { Import => "import", Estimate => "estimate", Notate => "notate", Export => "export", Noop => "noop" });
text_enum!(JobState {
    Queued => "queued", Running => "running", Succeeded => "succeeded", Failed => "failed", Dead => "dead",
    Cancelled => "cancelled",
});

/// A job to enqueue.
#[derive(Debug, Clone)]
pub struct NewJob {
    pub kind: JobKind,
    pub params: serde_json::Value,
    /// Content hashes (or ids) of the inputs, in a meaningful order.
    pub inputs: Vec<String>,
    /// Higher runs first.
    pub priority: i64,
    pub max_attempts: i64,
    /// Version of the algorithm that will compute the result; part of the result key.
    pub algorithm_version: u32,
    /// The take the job works on, if it works on one (not part of the result key).
    pub take: Option<Uuid>,
}

impl NewJob {
    pub fn new(kind: JobKind, params: serde_json::Value) -> Self {
        Self {
            kind,
            params,
            inputs: Vec::new(),
            priority: 0,
            max_attempts: 5,
            algorithm_version: 1,
            take: None,
        }
    }

    /// The key the job's result is stored under: SHA-256 over kind, inputs, parameters and
    /// algorithm version (`serde_json` maps are ordered, so equal parameters hash equally).
    pub fn result_key(&self) -> String {
        let canonical = serde_json::json!([
            self.kind.to_string(),
            self.inputs,
            self.params,
            self.algorithm_version
        ]);
        hex::encode(Sha256::digest(canonical.to_string().as_bytes()))
    }
}

/// Which jobs a list returns; `None` matches all.
#[derive(Debug, Clone, Copy, Default)]
pub struct JobFilter {
    pub state: Option<JobState>,
    pub kind: Option<JobKind>,
    pub take: Option<Uuid>,
}

/// Progress a job reports while it runs.
#[derive(Debug, Clone, Default, PartialEq, Serialize, ToSchema)]
pub struct Progress {
    pub done: i64,
    pub total: i64,
    pub stage: Option<String>,
    pub message: Option<String>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Job {
    pub id: Uuid,
    pub kind: JobKind,
    #[schema(value_type = Object)]
    pub params: serde_json::Value,
    pub inputs: Vec<String>,
    pub result_key: String,
    pub state: JobState,
    pub priority: i64,
    pub attempts: i64,
    pub max_attempts: i64,
    pub run_after: Timestamp,
    pub lease_owner: Option<String>,
    pub lease_expires_at: Option<Timestamp>,
    pub progress: Progress,
    pub last_error: Option<String>,
    pub created_at: Timestamp,
    pub updated_at: Timestamp,
    pub finished_at: Option<Timestamp>,
    /// The take the job works on, if any.
    pub take_id: Option<Uuid>,
}

pub(crate) const JOB_COLUMNS: &str = "id, kind, params, inputs, result_key, state, priority, attempts, max_attempts, \
    run_after_ms, lease_owner, lease_expires_ms, progress_done, progress_total, progress_stage, progress_message, \
    last_error, created_ms, updated_ms, finished_ms, take_id";

fn corrupt(detail: impl fmt::Display) -> StoreError {
    StoreError::Corrupt {
        table: "jobs",
        detail: detail.to_string(),
    }
}

fn checkpoint_corrupt(detail: impl fmt::Display) -> StoreError {
    StoreError::Corrupt {
        table: "job_checkpoints",
        detail: detail.to_string(),
    }
}

pub(crate) fn job_from_row(row: &sqlx::any::AnyRow) -> Result<Job, StoreError> {
    let text = |c: &str| row.try_get::<String, _>(c);
    Ok(Job {
        id: Uuid::parse_str(&text("id")?).map_err(corrupt)?,
        kind: text("kind")?.parse().map_err(corrupt)?,
        params: serde_json::from_str(&text("params")?).map_err(corrupt)?,
        inputs: serde_json::from_str(&text("inputs")?).map_err(corrupt)?,
        result_key: text("result_key")?,
        state: text("state")?.parse().map_err(corrupt)?,
        priority: row.try_get("priority")?,
        attempts: row.try_get("attempts")?,
        max_attempts: row.try_get("max_attempts")?,
        run_after: Timestamp(row.try_get("run_after_ms")?),
        lease_owner: row.try_get("lease_owner")?,
        lease_expires_at: row
            .try_get::<Option<i64>, _>("lease_expires_ms")?
            .map(Timestamp),
        progress: Progress {
            done: row.try_get("progress_done")?,
            total: row.try_get("progress_total")?,
            stage: row.try_get("progress_stage")?,
            message: row.try_get("progress_message")?,
        },
        last_error: row.try_get("last_error")?,
        created_at: Timestamp(row.try_get("created_ms")?),
        updated_at: Timestamp(row.try_get("updated_ms")?),
        finished_at: row.try_get::<Option<i64>, _>("finished_ms")?.map(Timestamp),
        take_id: row
            .try_get::<Option<String>, _>("take_id")?
            .map(|t| Uuid::parse_str(&t).map_err(corrupt))
            .transpose()?,
    })
}

/// Retry delay after the `attempt`-th failure (1-based): exponential from `base_ms`, capped
/// at `max_ms`, with "equal jitter" — half fixed, half scaled by `unit_random` ∈ [0, 1) —
/// so retries of many jobs that failed together spread out.
pub fn backoff_delay_ms(attempt: i64, base_ms: i64, max_ms: i64, unit_random: f64) -> i64 {
    let exp = base_ms.saturating_mul(1_i64 << attempt.clamp(1, 40).saturating_sub(1).min(40));
    let capped = exp.min(max_ms).max(0);
    let half = capped / 2;
    half + (half as f64 * unit_random.clamp(0.0, 1.0)) as i64
}

/// Base and cap of the retry backoff.
pub const BACKOFF_BASE_MS: i64 = 1_000;
pub const BACKOFF_MAX_MS: i64 = 10 * 60_000;

/// Version of the mocap import; part of its result key, so a new version imports again.
pub const IMPORT_ALGORITHM_VERSION: u32 = 1;

/// The `import` job that turns asset `asset` (content `sha256`) into what it holds: a mocap
/// file into a motion, a calibration into the take's cameras. Uploads enqueue it in the
/// transaction that creates the asset, so no such asset is left unimported.
pub fn import_job(asset: Uuid, take: Uuid, sha256: &str) -> NewJob {
    let mut job = NewJob::new(JobKind::Import, serde_json::json!({ "asset": asset }));
    job.inputs = vec![sha256.to_owned()];
    job.algorithm_version = IMPORT_ALGORITHM_VERSION;
    job.take = Some(take);
    job
}

/// Version of Labanotation generation; part of the notate job's result key.
pub const NOTATE_ALGORITHM_VERSION: u32 = 1;

/// The `notate` job that writes motion `motion` (motion JSON `sha256`) down as a Labanotation
/// score. The import enqueues it for every motion it stores.
pub fn notate_job(motion: Uuid, take: Uuid, sha256: &str) -> NewJob {
    let mut job = NewJob::new(JobKind::Notate, serde_json::json!({ "motion": motion }));
    job.inputs = vec![sha256.to_owned()];
    job.algorithm_version = NOTATE_ALGORITHM_VERSION;
    job.take = Some(take);
    job
}

/// Version of markerless pose estimation; part of the estimate job's result key.
pub const ESTIMATE_ALGORITHM_VERSION: u32 = 1;

/// The `estimate` job that turns take `take`'s multi-view video into a motion. `params` are the
/// job's parameters with every default filled in (so equal requests have equal result keys);
/// `inputs` are content hashes of what it reads, one per camera in the order it uses them
/// (calibration and media), so new media or a new calibration make a new result.
pub fn estimate_job(take: Uuid, params: serde_json::Value, inputs: Vec<String>) -> NewJob {
    let mut job = NewJob::new(JobKind::Estimate, params);
    job.inputs = inputs;
    job.algorithm_version = ESTIMATE_ALGORITHM_VERSION;
    job.take = Some(take);
    job
}

/// The PostgreSQL channel on which the store announces runnable jobs.
const JOBS_CHANNEL: &str = "orchesis_jobs";

/// How many jobs one [`Store::enqueue_many`] call takes (one transaction; the bound keeps
/// the transaction short).
pub const ENQUEUE_BATCH_MAX: usize = 1000;

/// Where a result row came from, and when it was first and last written. A row written
/// twice (`updated_at > created_at`) means a job's result was reported by two runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ResultMeta {
    pub job_id: Uuid,
    pub created_at: Timestamp,
    pub updated_at: Timestamp,
}

/// A long job's checkpoint (see [`Store::put_checkpoint`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// The job that wrote it last.
    pub job_id: Uuid,
    /// How far it got, in the job's own unit (frames, for `estimate`).
    pub done: i64,
    /// What a run of the same key needs to continue from there.
    pub data: serde_json::Value,
    pub updated_at: Timestamp,
}

/// Announcements of runnable jobs from other processes: PostgreSQL `LISTEN` on a
/// connection of its own (not one of the pool's).
pub struct JobListener {
    inner: sqlx::postgres::PgListener,
}

impl fmt::Debug for JobListener {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("JobListener").finish_non_exhaustive()
    }
}

impl JobListener {
    /// Waits for the next announcement. `Ok(true)`: a job was announced; `Ok(false)`: the
    /// connection was lost and has been re-established, so announcements may have been
    /// missed meanwhile (look for work anyway). An error leaves the listener unusable:
    /// drop it and make a new one.
    pub async fn next(&mut self) -> Result<bool, StoreError> {
        Ok(self.inner.try_recv().await?.is_some())
    }
}

/// The claim statement, run on `executor` (the pool, or an open write transaction): marks
/// up to `n` runnable jobs `running` under `owner`'s lease and returns them, highest
/// priority first. On PostgreSQL the ids are gathered with `= ANY(ARRAY(…))`, an init plan
/// followed by primary-key lookups: with `IN (…)` the generic plan (which guesses hundreds
/// of rows for `LIMIT $6`) hashes the subquery and scans the whole table.
async fn claim_rows<'e, E>(
    backend: Backend,
    executor: E,
    owner: &str,
    lease_ms: i64,
    n: usize,
    now: i64,
) -> Result<Vec<Job>, StoreError>
where
    E: sqlx::Executor<'e, Database = sqlx::Any>,
{
    if n == 0 {
        return Ok(Vec::new());
    }
    let (open, lock, close) = match backend {
        Backend::Postgres => ("= ANY(ARRAY(", "FOR UPDATE SKIP LOCKED", "))"),
        Backend::Sqlite => ("IN (", "", ")"),
    };
    let sql = format!(
        "UPDATE jobs SET state = 'running', lease_owner = $1, lease_expires_ms = $2, heartbeat_ms = $3, \
         attempts = attempts + 1, updated_ms = $4 \
         WHERE id {open}SELECT id FROM jobs WHERE state = 'queued' AND run_after_ms <= $5 \
         ORDER BY priority DESC, id LIMIT $6 {lock}{close} RETURNING {JOB_COLUMNS}"
    );
    let rows = sqlx::query(&sql)
        .bind(owner)
        .bind(now + lease_ms)
        .bind(now)
        .bind(now)
        .bind(now)
        .bind(n as i64)
        .fetch_all(executor)
        .await?;
    let mut jobs = rows
        .iter()
        .map(job_from_row)
        .collect::<Result<Vec<_>, _>>()?;
    // RETURNING's row order is not promised: run them in claim order.
    jobs.sort_by(|a, b| b.priority.cmp(&a.priority).then(a.id.cmp(&b.id)));
    Ok(jobs)
}

/// `$first, $first+1, …` for `n` values (an `IN` list; the `Any` driver binds no arrays).
fn placeholders(first: usize, n: usize) -> String {
    (first..first + n)
        .map(|i| format!("${i}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// What [`Store::complete_many_then_claim`] did.
#[derive(Debug, Default)]
pub struct Completed {
    /// The jobs marked succeeded (their lease was still held).
    pub succeeded: Vec<Uuid>,
    /// The jobs claimed in the same transaction, in claim order.
    pub next: Vec<Job>,
}

/// Inserts `new` in one multi-row `INSERT INTO jobs … RETURNING` (and their audit lines in
/// one more statement), in the order given: two statements for a whole batch rather than
/// two per job.
async fn insert_jobs(
    tx: &mut sqlx::Transaction<'static, sqlx::Any>,
    actor: &str,
    new: &[NewJob],
    now: i64,
) -> Result<Vec<Job>, StoreError> {
    const COLUMNS: usize = 11;
    let ids: Vec<Uuid> = new.iter().map(|_| Uuid::now_v7()).collect();
    let rows = (0..new.len())
        .map(|r| {
            let p = |c: usize| format!("${}", r * COLUMNS + c + 1);
            format!(
                "({}, {}, {}, {}, {}, 'queued', {}, 0, {}, {}, 0, 0, {}, {}, {})",
                p(0),
                p(1),
                p(2),
                p(3),
                p(4),
                p(5),
                p(6),
                p(7),
                p(8),
                p(9),
                p(10)
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    let sql = format!(
        "INSERT INTO jobs (id, kind, params, inputs, result_key, state, priority, attempts, max_attempts, \
         run_after_ms, progress_done, progress_total, created_ms, updated_ms, take_id) VALUES {rows} RETURNING {JOB_COLUMNS}"
    );
    let mut query = sqlx::query(&sql);
    for (n, id) in new.iter().zip(&ids) {
        query = query
            .bind(id.to_string())
            .bind(n.kind.to_string())
            .bind(n.params.to_string())
            .bind(serde_json::to_string(&n.inputs).unwrap_or_else(|_| "[]".into()))
            .bind(n.result_key())
            .bind(n.priority)
            .bind(n.max_attempts)
            .bind(now)
            .bind(now)
            .bind(now)
            .bind(n.take.map(|t| t.to_string()));
    }
    let mut by_id = std::collections::HashMap::with_capacity(new.len());
    for row in query.fetch_all(&mut **tx).await? {
        let job = job_from_row(&row)?;
        by_id.insert(job.id, job);
    }
    // The audit log's one line per created job, as `Store::audit` writes it.
    let rows = (0..new.len())
        .map(|r| {
            format!(
                "(${}, ${}, 'create', 'job', ${})",
                3 * r + 1,
                3 * r + 2,
                3 * r + 3
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    let sql =
        format!("INSERT INTO audit_log (at_ms, actor, action, entity, entity_id) VALUES {rows}");
    let mut query = sqlx::query(&sql);
    for id in &ids {
        query = query.bind(now).bind(actor).bind(id.to_string());
    }
    query.execute(&mut **tx).await?;
    // RETURNING's row order is not promised (SQLite says so): put the jobs in input order.
    ids.iter()
        .map(|id| {
            by_id
                .remove(id)
                .ok_or_else(|| corrupt(format!("insert returned no row for job {id}")))
        })
        .collect()
}

impl Store {
    /// Adds a job to the queue.
    pub async fn enqueue(&self, actor: &str, new: NewJob) -> Result<Job, StoreError> {
        let mut jobs = self.enqueue_many(actor, std::slice::from_ref(&new)).await?;
        jobs.pop()
            .ok_or_else(|| corrupt("an insert returned no row"))
    }

    /// Adds jobs to the queue in one transaction (all or none), at most
    /// [`ENQUEUE_BATCH_MAX`] at a time. One commit for many jobs is what makes bulk
    /// submissions (an importer's, a benchmark's) cheap: on PostgreSQL a commit waits for
    /// the WAL to reach the disk.
    pub async fn enqueue_many(&self, actor: &str, new: &[NewJob]) -> Result<Vec<Job>, StoreError> {
        if new.len() > ENQUEUE_BATCH_MAX {
            return Err(StoreError::invalid(
                "",
                format!("at most {ENQUEUE_BATCH_MAX} jobs per batch"),
            ));
        }
        if new.is_empty() {
            return Ok(Vec::new());
        }
        // Checked before the transaction, so bad input never takes the write lock. A single
        // job's errors point into the job itself, a batch's into its element.
        for (i, n) in new.iter().enumerate() {
            if n.max_attempts < 1 || n.max_attempts > 100 {
                let path = if new.len() == 1 {
                    "/max_attempts".to_owned()
                } else {
                    format!("/{i}/max_attempts")
                };
                return Err(StoreError::invalid(path, "must be between 1 and 100"));
            }
        }
        let now = now_ms();
        let (_turn, mut tx) = self.begin_queue_write().await?;
        let jobs = insert_jobs(&mut tx, actor, new, now).await?;
        self.announce(&mut tx).await?;
        tx.commit().await?;
        self.wake_local(jobs.len());
        Ok(jobs)
    }

    /// A write transaction of the queue. On SQLite this process's queue writers first take
    /// turns on an async mutex, held until the transaction ends: a writer that finds the
    /// database locked waits in SQLite's busy handler, which sleeps 1, 2, 5, 10… ms between
    /// tries while the lock is held for tens of microseconds, so four workers and a producer
    /// contending for it spent most of their time asleep. Other processes (and the rest of
    /// the store) still meet the busy handler, as before. PostgreSQL needs no turns.
    async fn begin_queue_write(
        &self,
    ) -> Result<
        (
            Option<tokio::sync::OwnedMutexGuard<()>>,
            sqlx::Transaction<'static, sqlx::Any>,
        ),
        StoreError,
    > {
        let turn = match self.backend() {
            Backend::Sqlite => Some(self.queue_writes.clone().lock_owned().await),
            Backend::Postgres => None,
        };
        Ok((turn, self.begin_write().await?))
    }

    /// The handle this process's idle workers wait on; the store notifies it whenever a
    /// job becomes runnable now. Clones of a `Store` share it.
    pub fn job_wake(&self) -> Arc<tokio::sync::Notify> {
        self.job_wake.clone()
    }

    /// Wakes up to `jobs` idle workers of this process (each `notify_one` wakes one waiter
    /// or leaves one permit for the next worker to wait).
    pub(crate) fn wake_local(&self, jobs: usize) {
        for _ in 0..jobs.min(64) {
            self.job_wake.notify_one();
        }
    }

    /// On PostgreSQL, `NOTIFY`s the jobs channel inside `tx`; PostgreSQL delivers it when
    /// (and only if) `tx` commits.
    async fn announce(
        &self,
        tx: &mut sqlx::Transaction<'static, sqlx::Any>,
    ) -> Result<(), StoreError> {
        if self.backend() == Backend::Postgres {
            sqlx::query(&format!("NOTIFY {JOBS_CHANNEL}"))
                .execute(&mut **tx)
                .await?;
        }
        Ok(())
    }

    /// Listens for jobs announced by other processes (PostgreSQL; `None` on SQLite, where
    /// every writer shares this machine and the poll is the cross-process fallback).
    pub async fn listen_jobs(&self) -> Result<Option<JobListener>, StoreError> {
        if self.backend() != Backend::Postgres {
            return Ok(None);
        }
        let mut inner = sqlx::postgres::PgListener::connect(&self.url).await?;
        inner.listen(JOBS_CHANNEL).await?;
        Ok(Some(JobListener { inner }))
    }

    /// Adds a job inside an open write transaction (uploads enqueue an asset's import in the
    /// transaction that creates the asset). The caller wakes local workers after committing
    /// ([`Store::wake_local`]); PostgreSQL's `NOTIFY` goes out with the commit.
    pub(crate) async fn enqueue_tx(
        &self,
        tx: &mut sqlx::Transaction<'static, sqlx::Any>,
        actor: &str,
        new: NewJob,
    ) -> Result<Uuid, StoreError> {
        if new.max_attempts < 1 || new.max_attempts > 100 {
            return Err(StoreError::invalid(
                "/max_attempts",
                "must be between 1 and 100",
            ));
        }
        let jobs = insert_jobs(tx, actor, std::slice::from_ref(&new), now_ms()).await?;
        self.announce(tx).await?;
        jobs.first()
            .map(|j| j.id)
            .ok_or_else(|| corrupt("an insert returned no row"))
    }

    pub async fn get_job(&self, id: Uuid) -> Result<Job, StoreError> {
        let row = sqlx::query(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1"))
            .bind(id.to_string())
            .fetch_optional(self.pool())
            .await?;
        match row {
            Some(r) => job_from_row(&r),
            None => Err(StoreError::NotFound {
                entity: "job",
                id: id.to_string(),
            }),
        }
    }

    /// Jobs in creation order after `cursor`, optionally in one state.
    pub async fn list_jobs(
        &self,
        filter: &JobFilter,
        cursor: Option<Uuid>,
        limit: u32,
    ) -> Result<Vec<Job>, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE ($1 = '' OR state = $1) AND ($2 = '' OR kind = $2) \
             AND ($3 = '' OR take_id = $3) AND id > $4 ORDER BY id LIMIT $5"
        ))
        .bind(filter.state.map(|s| s.to_string()).unwrap_or_default())
        .bind(filter.kind.map(|k| k.to_string()).unwrap_or_default())
        .bind(filter.take.map(|t| t.to_string()).unwrap_or_default())
        .bind(cursor.map(|c| c.to_string()).unwrap_or_default())
        .bind(i64::from(limit.clamp(1, 1000)))
        .fetch_all(self.pool())
        .await?;
        rows.iter().map(job_from_row).collect()
    }

    /// Claims the next runnable job for `owner` with a lease of `lease_ms`, if any.
    pub async fn claim(&self, owner: &str, lease_ms: i64) -> Result<Option<Job>, StoreError> {
        Ok(self.claim_many(owner, lease_ms, 1).await?.pop())
    }

    /// Claims up to `n` runnable jobs for `owner`, each under its own lease of `lease_ms`,
    /// in one statement (a worker's local batch), highest priority first. Each claimed
    /// job's attempt is counted now, as with a single claim.
    pub async fn claim_many(
        &self,
        owner: &str,
        lease_ms: i64,
        n: usize,
    ) -> Result<Vec<Job>, StoreError> {
        let now = now_ms();
        match self.backend() {
            // One statement is its own transaction: no BEGIN/COMMIT round trips.
            Backend::Postgres => {
                claim_rows(self.backend(), self.pool(), owner, lease_ms, n, now).await
            }
            // SQLite needs the write lock before the statement reads (see `begin_write`).
            Backend::Sqlite => {
                let (_turn, mut tx) = self.begin_queue_write().await?;
                let jobs = claim_rows(self.backend(), &mut *tx, owner, lease_ms, n, now).await?;
                tx.commit().await?;
                Ok(jobs)
            }
        }
    }

    /// Renews `owner`'s lease and records progress. `false` means the lease is gone (it
    /// expired and the job was re-queued or claimed by another worker, or the job was
    /// cancelled): the worker must stop and not report a result.
    pub async fn heartbeat(
        &self,
        id: Uuid,
        owner: &str,
        lease_ms: i64,
        progress: &Progress,
    ) -> Result<bool, StoreError> {
        let now = now_ms();
        let (_turn, mut tx) = self.begin_queue_write().await?;
        let n = sqlx::query(
            "UPDATE jobs SET lease_expires_ms = $1, heartbeat_ms = $2, progress_done = $3, progress_total = $4, \
             progress_stage = $5, progress_message = $6, updated_ms = $7 \
             WHERE id = $8 AND lease_owner = $9",
        )
        .bind(now + lease_ms)
        .bind(now)
        .bind(progress.done)
        .bind(progress.total)
        .bind(progress.stage.clone())
        .bind(progress.message.clone())
        .bind(now)
        .bind(id.to_string())
        .bind(owner)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        Ok(n == 1)
    }

    /// Renews `owner`'s leases on `ids` (jobs a worker holds but is not running: the rest of
    /// its claimed batch, and successes not yet reported) without touching their progress.
    /// Returns the ids whose lease `owner` still held.
    pub async fn renew_leases(
        &self,
        owner: &str,
        lease_ms: i64,
        ids: &[Uuid],
    ) -> Result<Vec<Uuid>, StoreError> {
        if ids.is_empty() {
            return Ok(Vec::new());
        }
        let now = now_ms();
        let (_turn, mut tx) = self.begin_queue_write().await?;
        let sql = format!(
            "UPDATE jobs SET lease_expires_ms = $1, heartbeat_ms = $2, updated_ms = $3 \
             WHERE lease_owner = $4 AND id IN ({}) RETURNING id",
            placeholders(5, ids.len())
        );
        let mut query = sqlx::query_scalar::<_, String>(&sql)
            .bind(now + lease_ms)
            .bind(now)
            .bind(now)
            .bind(owner);
        for id in ids {
            query = query.bind(id.to_string());
        }
        let held = query.fetch_all(&mut *tx).await?;
        tx.commit().await?;
        held.iter()
            .map(|id| Uuid::parse_str(id).map_err(corrupt))
            .collect()
    }

    /// Stores the result under the job's result key and marks the job succeeded, in one
    /// transaction. The result row is written whether or not the lease is still held (a
    /// result is a pure function of its key, so a late duplicate is the same result); the
    /// job is marked succeeded only by the lease holder. Returns whether it was.
    pub async fn complete(
        &self,
        id: Uuid,
        owner: &str,
        result: &serde_json::Value,
    ) -> Result<bool, StoreError> {
        Ok(self.complete_then_claim(id, owner, result, None).await?.0)
    }

    /// [`Store::complete`], and with `next_lease_ms` also a claim of the next runnable job
    /// for `owner` in the same transaction: a busy worker then commits once per job instead
    /// of twice (on PostgreSQL every commit waits for the WAL to reach the disk). The claim
    /// is the same statement as [`Store::claim`]'s, so it is exclusive in the same way.
    pub async fn complete_then_claim(
        &self,
        id: Uuid,
        owner: &str,
        result: &serde_json::Value,
        next_lease_ms: Option<i64>,
    ) -> Result<(bool, Option<Job>), StoreError> {
        let mut done = self
            .complete_many_then_claim(
                owner,
                &[(id, result.clone())],
                next_lease_ms.map(|l| (l, 1)),
            )
            .await?;
        Ok((done.succeeded.contains(&id), done.next.pop()))
    }

    /// [`Store::complete`] for several jobs of one owner, and with `next = Some((lease_ms,
    /// n))` a claim of up to `n` more, all in one transaction: a worker that runs a batch of
    /// short jobs commits once per batch (on PostgreSQL every commit waits for the WAL to
    /// reach the disk, a few milliseconds here). Each job is judged on its own: results are
    /// upserted under their keys whether or not the lease is still held, and only jobs whose
    /// lease `owner` still holds are marked succeeded (and their webhook events recorded).
    /// A job that does not exist is `NotFound`, and then nothing is written or claimed.
    pub async fn complete_many_then_claim(
        &self,
        owner: &str,
        done: &[(Uuid, serde_json::Value)],
        next: Option<(i64, usize)>,
    ) -> Result<Completed, StoreError> {
        let now = now_ms();
        // On PostgreSQL `None` means a webhook is registered: its events need the
        // transaction below.
        if self.backend() == Backend::Postgres
            && let Some(completed) = self
                .complete_many_then_claim_postgres(owner, done, next, now)
                .await?
        {
            return Ok(completed);
        }
        let (_turn, mut tx) = self.begin_queue_write().await?;
        let mut succeeded = Vec::with_capacity(done.len());
        for (id, result) in done {
            // The result row takes its key and kind from the job row in the same statement.
            // (SQLite parses `ON CONFLICT` after `INSERT … SELECT` as an upsert only when the
            // SELECT has a WHERE clause, which this one has.)
            let written = sqlx::query(
                "INSERT INTO job_results (key, kind, job_id, data, created_ms, updated_ms) \
                 SELECT result_key, kind, id, $1, $2, $3 FROM jobs WHERE id = $4 \
                 ON CONFLICT (key) DO UPDATE SET job_id = excluded.job_id, data = excluded.data, updated_ms = excluded.updated_ms",
            )
            .bind(result.to_string())
            .bind(now)
            .bind(now)
            .bind(id.to_string())
            .execute(&mut *tx)
            .await?
            .rows_affected();
            if written == 0 {
                // Dropping `tx` rolls back what this call wrote so far.
                return Err(StoreError::NotFound {
                    entity: "job",
                    id: id.to_string(),
                });
            }
            let n = sqlx::query(
                "UPDATE jobs SET state = 'succeeded', lease_owner = NULL, lease_expires_ms = NULL, last_error = NULL, \
                 finished_ms = $1, updated_ms = $2 WHERE id = $3 AND lease_owner = $4",
            )
            .bind(now)
            .bind(now)
            .bind(id.to_string())
            .bind(owner)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            if n == 1 {
                crate::webhooks::record_job_end(&mut tx, *id).await?;
                succeeded.push(*id);
            }
        }
        let next = match next {
            Some((lease_ms, n)) => {
                claim_rows(self.backend(), &mut *tx, owner, lease_ms, n, now).await?
            }
            None => Vec::new(),
        };
        tx.commit().await?;
        Ok(Completed { succeeded, next })
    }

    /// [`Store::complete_many_then_claim`] on PostgreSQL while no webhook is registered: the
    /// same writes as data-modifying CTEs of one statement, which is its own transaction;
    /// `None` (having written nothing) when a webhook is registered, whose events need
    /// several reads. Checking for webhooks inside the statement costs no round trip and
    /// sees the same snapshot as the writes, as `record_job_end` would. This is the one place
    /// where the two backends run different SQL for the same step, for a measured reason:
    /// each round trip inside a transaction costs a network hop and, on a busy machine, a
    /// scheduling delay of both processes, and this is the statement every successful job
    /// goes through (see `orchesis bench queue`). SQLite has no data-modifying CTEs and no
    /// network hop. All CTEs see one snapshot: the result rows read the job rows as they
    /// were before `done` changed them, and `next` cannot pick a job being completed (it is
    /// running). The contract suite runs both paths.
    ///
    /// Order matters, and PostgreSQL does not promise one between CTEs, so the `LATERAL`
    /// join makes `next` run only after `done` has. The claim's `FOR UPDATE SKIP LOCKED` can
    /// lock a row it then does not return (a row that looked queued in a statement snapshot
    /// taken before its claim committed, and fails the recheck) and keeps that lock until
    /// commit. Had `next` run first, two completions could each hold such a lock on a job
    /// the other was completing and wait for each other: the bench hit that deadlock. With
    /// `done` first, a statement that waits on a job's row holds no other job row yet. Two
    /// jobs of one batch may share a result key (a duplicate submission): `DISTINCT ON`
    /// writes it once, as an upsert may touch a row only once per statement. Jobs are found
    /// by `= ANY(ARRAY(…))` for the reason given at `claim_rows`: a join with the input
    /// alone is planned as a hash join over the whole table.
    async fn complete_many_then_claim_postgres(
        &self,
        owner: &str,
        done: &[(Uuid, serde_json::Value)],
        next: Option<(i64, usize)>,
        now: i64,
    ) -> Result<Option<Completed>, StoreError> {
        let input = serde_json::Value::Array(
            done.iter()
                .map(|(id, result)| serde_json::json!({ "id": id, "data": result.to_string() }))
                .collect(),
        );
        let sql = format!(
            "WITH input AS (SELECT c.id, c.data FROM json_to_recordset($1::json) AS c(id TEXT, data TEXT)), \
             found AS (SELECT j.id, j.result_key, j.kind, i.data FROM jobs j JOIN input i ON i.id = j.id \
             WHERE j.id = ANY(ARRAY(SELECT id FROM input))), \
             go AS (SELECT NOT EXISTS (SELECT 1 FROM webhooks) AS hookless, (SELECT COUNT(*) FROM found) AS n_found), \
             done AS (\
                UPDATE jobs SET state = 'succeeded', lease_owner = NULL, lease_expires_ms = NULL, last_error = NULL, \
                finished_ms = $2, updated_ms = $2 \
                WHERE (SELECT hookless AND n_found = $4 FROM go) AND id = ANY(ARRAY(SELECT id FROM input)) \
                AND lease_owner = $3 RETURNING id\
             ), written AS (\
                INSERT INTO job_results (key, kind, job_id, data, created_ms, updated_ms) \
                SELECT DISTINCT ON (result_key) result_key, kind, id, data, $2, $2 FROM found \
                WHERE (SELECT hookless AND n_found = $4 FROM go) ORDER BY result_key, id \
                ON CONFLICT (key) DO UPDATE SET job_id = excluded.job_id, data = excluded.data, \
                updated_ms = excluded.updated_ms RETURNING key\
             ), next AS (\
                UPDATE jobs SET state = 'running', lease_owner = $3, lease_expires_ms = $5, heartbeat_ms = $2, \
                attempts = attempts + 1, updated_ms = $2 \
                WHERE (SELECT hookless AND n_found = $4 FROM go) AND id = ANY(ARRAY(\
                SELECT id FROM jobs WHERE state = 'queued' AND run_after_ms <= $2 \
                ORDER BY priority DESC, id LIMIT $6 FOR UPDATE SKIP LOCKED)) RETURNING {JOB_COLUMNS}\
             ) \
             SELECT g.hookless, g.n_found, d.done_ids, w.n_written, nx.* \
             FROM go AS g \
             CROSS JOIN (SELECT COUNT(*) AS n_done, string_agg(id, ',') AS done_ids FROM done) AS d \
             CROSS JOIN (SELECT COUNT(*) AS n_written FROM written) AS w \
             LEFT JOIN LATERAL (SELECT * FROM next WHERE d.n_done >= 0) AS nx ON TRUE"
        );
        let (lease_ms, n_next) = next.unwrap_or((0, 0));
        let rows = sqlx::query(&sql)
            .bind(input.to_string())
            .bind(now)
            .bind(owner)
            .bind(done.len() as i64)
            .bind(now + lease_ms)
            .bind(n_next as i64)
            .fetch_all(self.pool())
            .await?;
        let Some(first) = rows.first() else {
            return Err(corrupt("the completion statement returned no row"));
        };
        if !first.try_get::<bool, _>("hookless")? {
            return Ok(None);
        }
        if first.try_get::<i64, _>("n_found")? != done.len() as i64 {
            // Nothing was written; name a job that does not exist.
            let mut missing = done[0].0;
            for (id, _) in done {
                if matches!(self.get_job(*id).await, Err(StoreError::NotFound { .. })) {
                    missing = *id;
                    break;
                }
            }
            return Err(StoreError::NotFound {
                entity: "job",
                id: missing.to_string(),
            });
        }
        let succeeded = first
            .try_get::<Option<String>, _>("done_ids")?
            .unwrap_or_default()
            .split(',')
            .filter(|s| !s.is_empty())
            .map(|s| Uuid::parse_str(s).map_err(corrupt))
            .collect::<Result<Vec<_>, _>>()?;
        let mut next = Vec::new();
        for row in &rows {
            if row.try_get::<Option<String>, _>("id")?.is_some() {
                next.push(job_from_row(row)?);
            }
        }
        next.sort_by(|a, b| b.priority.cmp(&a.priority).then(a.id.cmp(&b.id)));
        Ok(Some(Completed { succeeded, next }))
    }

    /// Records a failed attempt: back to `queued` after a backoff, or `dead` once the job has
    /// used its attempts; `failed` at once when `retryable` is false (an error no retry can
    /// fix). `unit_random` ∈ [0, 1) drives the jitter. Returns the new state, or `None` if
    /// `owner` no longer held the lease.
    pub async fn fail(
        &self,
        id: Uuid,
        owner: &str,
        error: &str,
        unit_random: f64,
        retryable: bool,
    ) -> Result<Option<JobState>, StoreError> {
        let now = now_ms();
        let (_turn, mut tx) = self.begin_queue_write().await?;
        let row: Option<(i64, i64)> = sqlx::query_as(
            "SELECT attempts, max_attempts FROM jobs WHERE id = $1 AND lease_owner = $2",
        )
        .bind(id.to_string())
        .bind(owner)
        .fetch_optional(&mut *tx)
        .await?;
        let Some((attempts, max_attempts)) = row else {
            return Ok(None);
        };
        let error: String = error.chars().take(4000).collect();
        let state = if !retryable {
            JobState::Failed
        } else if attempts >= max_attempts {
            JobState::Dead
        } else {
            JobState::Queued
        };
        let run_after =
            now + backoff_delay_ms(attempts, BACKOFF_BASE_MS, BACKOFF_MAX_MS, unit_random);
        sqlx::query(
            "UPDATE jobs SET state = $1, last_error = $2, run_after_ms = $3, lease_owner = NULL, lease_expires_ms = NULL, \
             finished_ms = $4, updated_ms = $5 WHERE id = $6",
        )
        .bind(state.to_string())
        .bind(error)
        .bind(run_after)
        .bind((state != JobState::Queued).then_some(now))
        .bind(now)
        .bind(id.to_string())
        .execute(&mut *tx)
        .await?;
        if state != JobState::Queued {
            crate::webhooks::record_job_end(&mut tx, id).await?;
        }
        tx.commit().await?;
        Ok(Some(state))
    }

    /// Returns jobs whose lease expired to the queue (or to `dead` when their attempts are
    /// used up, keeping their last error). Returns how many were touched.
    pub async fn requeue_expired(&self) -> Result<u64, StoreError> {
        let now = now_ms();
        let (_turn, mut tx) = self.begin_queue_write().await?;
        let rows = sqlx::query(
            "UPDATE jobs SET state = CASE WHEN attempts >= max_attempts THEN 'dead' ELSE 'queued' END, \
             last_error = COALESCE(last_error, 'the worker stopped renewing its lease'), \
             lease_owner = NULL, lease_expires_ms = NULL, run_after_ms = $1, updated_ms = $2, \
             finished_ms = CASE WHEN attempts >= max_attempts THEN $3 ELSE NULL END \
             WHERE state = 'running' AND lease_expires_ms < $4 RETURNING id, state",
        )
        .bind(now)
        .bind(now)
        .bind(now)
        .bind(now)
        .fetch_all(&mut *tx)
        .await?;
        // A job whose attempts ran out here has ended: tell its webhooks (the outbox).
        for row in &rows {
            if row.try_get::<String, _>("state")? == "dead" {
                let id = Uuid::parse_str(&row.try_get::<String, _>("id")?).map_err(corrupt)?;
                crate::webhooks::record_job_end(&mut tx, id).await?;
            }
        }
        let n = rows.len() as u64;
        if n > 0 {
            self.announce(&mut tx).await?;
        }
        tx.commit().await?;
        self.wake_local(n as usize);
        Ok(n)
    }

    /// Gives a running job back to the queue because its worker is shutting down: runnable
    /// at once, and the attempt it was on is not counted (it did not fail). Only the lease
    /// holder can; returns whether it did.
    pub async fn release(&self, id: Uuid, owner: &str) -> Result<bool, StoreError> {
        Ok(self.release_many(owner, &[id]).await? == 1)
    }

    /// [`Store::release`] for several jobs in one statement (a worker's unstarted batch, or
    /// all it holds at shutdown). Returns how many `owner` still held and gave back.
    pub async fn release_many(&self, owner: &str, ids: &[Uuid]) -> Result<u64, StoreError> {
        if ids.is_empty() {
            return Ok(0);
        }
        let now = now_ms();
        let (_turn, mut tx) = self.begin_queue_write().await?;
        let sql = format!(
            "UPDATE jobs SET state = 'queued', attempts = attempts - 1, lease_owner = NULL, lease_expires_ms = NULL, \
             run_after_ms = $1, updated_ms = $2 WHERE lease_owner = $3 AND id IN ({})",
            placeholders(4, ids.len())
        );
        let mut query = sqlx::query(&sql).bind(now).bind(now).bind(owner);
        for id in ids {
            query = query.bind(id.to_string());
        }
        let n = query.execute(&mut *tx).await?.rows_affected();
        if n > 0 {
            self.announce(&mut tx).await?;
        }
        tx.commit().await?;
        self.wake_local(n as usize);
        Ok(n)
    }

    /// Cancels a job that has not finished. A running job's worker learns of it at its next
    /// heartbeat.
    pub async fn cancel_job(&self, actor: &str, id: Uuid) -> Result<Job, StoreError> {
        let now = now_ms();
        let (_turn, mut tx) = self.begin_queue_write().await?;
        let n = sqlx::query(
            "UPDATE jobs SET state = 'cancelled', lease_owner = NULL, lease_expires_ms = NULL, finished_ms = $1, \
             updated_ms = $2 WHERE id = $3 AND state IN ('queued', 'running')",
        )
        .bind(now)
        .bind(now)
        .bind(id.to_string())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if n == 1 {
            Self::audit(&mut tx, actor, "cancel", "job", &id.to_string()).await?;
            crate::webhooks::record_job_end(&mut tx, id).await?;
        }
        tx.commit().await?;
        let job = self.get_job(id).await?;
        if n == 0 && job.state != JobState::Cancelled {
            return Err(StoreError::Conflict(format!(
                "job {id} has already finished ({})",
                job.state
            )));
        }
        Ok(job)
    }

    /// Puts a job that ended without success (`failed`, `dead`, `cancelled`) back in the queue
    /// with a fresh set of attempts; its last error stays visible until the next attempt ends.
    /// A job that is queued, running or succeeded is a conflict.
    pub async fn retry_job(&self, actor: &str, id: Uuid) -> Result<Job, StoreError> {
        let now = now_ms();
        let mut tx = self.begin_write().await?;
        let n = sqlx::query(
            "UPDATE jobs SET state = 'queued', attempts = 0, run_after_ms = $1, lease_owner = NULL, \
             lease_expires_ms = NULL, finished_ms = NULL, updated_ms = $2 \
             WHERE id = $3 AND state IN ('failed', 'dead', 'cancelled')",
        )
        .bind(now)
        .bind(now)
        .bind(id.to_string())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if n == 1 {
            Self::audit(&mut tx, actor, "retry", "job", &id.to_string()).await?;
        }
        tx.commit().await?;
        let job = self.get_job(id).await?;
        if n == 0 {
            return Err(StoreError::Conflict(format!(
                "job {id} is {}; only failed, dead or cancelled jobs can be retried",
                job.state
            )));
        }
        Ok(job)
    }

    /// The result stored under `key`, if any.
    pub async fn job_result(&self, key: &str) -> Result<Option<serde_json::Value>, StoreError> {
        let data: Option<String> =
            sqlx::query_scalar("SELECT data FROM job_results WHERE key = $1")
                .bind(key)
                .fetch_optional(self.pool())
                .await?;
        data.map(|d| serde_json::from_str(&d).map_err(corrupt))
            .transpose()
    }

    /// Records a long job's checkpoint under its result key `key`: `done` units finished and
    /// `data`, what a later run of the key (a retry after a crash, in any process) needs to
    /// continue. A checkpoint only moves forward: one whose `done` is not above the stored one's
    /// is not written (a late writer that lost its lease cannot take it back). Returns whether
    /// it was written. The job keeps computing meanwhile: this is one short transaction.
    pub async fn put_checkpoint(
        &self,
        key: &str,
        job_id: Uuid,
        done: i64,
        data: &serde_json::Value,
    ) -> Result<bool, StoreError> {
        let now = now_ms();
        let mut tx = self.begin_write().await?;
        let n = sqlx::query(
            "INSERT INTO job_checkpoints (key, job_id, done, data, created_ms, updated_ms) \
             VALUES ($1, $2, $3, $4, $5, $6) \
             ON CONFLICT (key) DO UPDATE SET job_id = excluded.job_id, done = excluded.done, \
             data = excluded.data, updated_ms = excluded.updated_ms \
             WHERE job_checkpoints.done < excluded.done",
        )
        .bind(key)
        .bind(job_id.to_string())
        .bind(done)
        .bind(data.to_string())
        .bind(now)
        .bind(now)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        Ok(n == 1)
    }

    /// The checkpoint stored under `key`, if any.
    pub async fn checkpoint(&self, key: &str) -> Result<Option<Checkpoint>, StoreError> {
        let row: Option<(String, i64, String, i64)> = sqlx::query_as(
            "SELECT job_id, done, data, updated_ms FROM job_checkpoints WHERE key = $1",
        )
        .bind(key)
        .fetch_optional(self.pool())
        .await?;
        row.map(|(job_id, done, data, updated)| {
            Ok(Checkpoint {
                job_id: Uuid::parse_str(&job_id).map_err(checkpoint_corrupt)?,
                done,
                data: serde_json::from_str(&data).map_err(checkpoint_corrupt)?,
                updated_at: Timestamp(updated),
            })
        })
        .transpose()
    }

    /// Removes the checkpoint under `key` (its job's result is stored, or the checkpoint is of
    /// no use); returns whether there was one.
    pub async fn delete_checkpoint(&self, key: &str) -> Result<bool, StoreError> {
        let mut tx = self.begin_write().await?;
        let n = sqlx::query("DELETE FROM job_checkpoints WHERE key = $1")
            .bind(key)
            .execute(&mut *tx)
            .await?
            .rows_affected();
        tx.commit().await?;
        Ok(n == 1)
    }

    /// Which job last wrote the result under `key`, and when it was first and last written.
    pub async fn job_result_meta(&self, key: &str) -> Result<Option<ResultMeta>, StoreError> {
        let row: Option<(String, i64, i64)> =
            sqlx::query_as("SELECT job_id, created_ms, updated_ms FROM job_results WHERE key = $1")
                .bind(key)
                .fetch_optional(self.pool())
                .await?;
        row.map(|(job_id, created, updated)| {
            Ok(ResultMeta {
                job_id: Uuid::parse_str(&job_id).map_err(corrupt)?,
                created_at: Timestamp(created),
                updated_at: Timestamp(updated),
            })
        })
        .transpose()
    }

    /// Number of jobs per (state, kind), for the queue-depth metric. Pairs without jobs
    /// are absent.
    pub async fn job_depth(&self) -> Result<Vec<(JobState, JobKind, i64)>, StoreError> {
        let rows: Vec<(String, String, i64)> = sqlx::query_as(
            "SELECT state, kind, COUNT(*) FROM jobs GROUP BY state, kind ORDER BY state, kind",
        )
        .fetch_all(self.pool())
        .await?;
        rows.into_iter()
            .map(|(state, kind, n)| {
                Ok((
                    state.parse().map_err(corrupt)?,
                    kind.parse().map_err(corrupt)?,
                    n,
                ))
            })
            .collect()
    }

    /// Number of jobs per state, and the number of result rows (for tests and metrics).
    pub async fn job_counts(&self) -> Result<(Vec<(JobState, i64)>, i64), StoreError> {
        let rows: Vec<(String, i64)> =
            sqlx::query_as("SELECT state, COUNT(*) FROM jobs GROUP BY state ORDER BY state")
                .fetch_all(self.pool())
                .await?;
        let results: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM job_results")
            .fetch_one(self.pool())
            .await?;
        let states = rows
            .into_iter()
            .map(|(s, n)| s.parse().map(|s| (s, n)).map_err(corrupt))
            .collect::<Result<Vec<_>, _>>()?;
        Ok((states, results))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_grows_caps_and_jitters() {
        assert_eq!(backoff_delay_ms(1, 1000, 600_000, 0.0), 500);
        assert_eq!(backoff_delay_ms(1, 1000, 600_000, 0.999_999), 999);
        assert_eq!(backoff_delay_ms(3, 1000, 600_000, 0.0), 2000);
        assert_eq!(backoff_delay_ms(30, 1000, 600_000, 0.0), 300_000);
        assert_eq!(backoff_delay_ms(64, 1000, 600_000, 1.0), 600_000);
    }

    #[test]
    fn result_keys_depend_on_every_part() {
        let a = NewJob {
            inputs: vec!["x".into()],
            ..NewJob::new(JobKind::Noop, serde_json::json!({"a": 1, "b": 2}))
        };
        let same = NewJob {
            inputs: vec!["x".into()],
            ..NewJob::new(JobKind::Noop, serde_json::json!({"b": 2, "a": 1}))
        };
        assert_eq!(a.result_key(), same.result_key());
        let other_version = NewJob {
            algorithm_version: 2,
            ..a.clone()
        };
        assert_ne!(a.result_key(), other_version.result_key());
        let other_input = NewJob {
            inputs: vec!["y".into()],
            ..a.clone()
        };
        assert_ne!(a.result_key(), other_input.result_key());
        let other_kind = NewJob {
            kind: JobKind::Export,
            ..a.clone()
        };
        assert_ne!(a.result_key(), other_kind.result_key());
    }
}
