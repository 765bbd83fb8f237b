//! Metadata store: one contract over SQLite and PostgreSQL.
//!
//! Everything the archive knows about its recordings (performers, works, sessions, takes,
//! cameras, assets, blobs, uploads, tokens, jobs, webhooks and the audit log) lives behind
//! [`Store`]. Both backends run the same SQL through sqlx's `Any` driver; the schemas in
//! `migrations/sqlite` and `migrations/postgres` are kept column-for-column identical, so
//! that every query in this crate is written once. This crate knows nothing of HTTP, blobs'
//! bytes or compute.

pub mod copy;
mod entity;
mod error;
pub mod jobs;
pub mod model;
mod motions;
mod scores;
pub mod testing;
mod tokens;
mod uploads;
pub mod webhooks;

use std::path::Path;
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use std::sync::Arc;

use sqlx::any::{AnyConnectOptions, AnyPoolOptions};
use sqlx::{AnyPool, Executor};
use tokio::sync::Notify;

pub use entity::{Entity, ListFilter, Page, Record};
pub use error::{FieldError, StoreError};
pub use scores::{MotionFilter, ScoreStamp};
pub use tokens::{NewToken, Scope, Token, TokenSecret};
pub use uploads::{NewUpload, Upload};

/// Which database a [`Store`] talks to. Chosen once, from the database URL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

/// Handle to the metadata store; cheap to clone (a connection pool inside).
#[derive(Clone)]
pub struct Store {
    pool: AnyPool,
    backend: Backend,
    /// The URL connected to, kept for connections outside the pool (the job queue's
    /// `LISTEN`). It may hold a password: never print it unredacted.
    url: Arc<str>,
    /// Wakes idle workers of this process when a job becomes runnable (see `jobs.rs`).
    job_wake: Arc<Notify>,
    /// Takes turns among this process's job-queue writers on SQLite (see `jobs.rs`).
    queue_writes: Arc<tokio::sync::Mutex<()>>,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("backend", &self.backend)
            .field("url", &redact_url(&self.url))
            .finish_non_exhaustive()
    }
}

/// How long a SQLite connection waits for another writer (another process, e.g. an admin
/// command while the server runs) before giving up. Long enough that a client never sees
/// "database is locked" under any load this archive is built for.
const SQLITE_BUSY_TIMEOUT_MS: u32 = 30_000;

static SQLITE_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations/sqlite");
static POSTGRES_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations/postgres");

impl Store {
    /// Connects to `url` (`sqlite://PATH` or `postgres://…`). A SQLite file is created if it
    /// does not exist; it is opened in WAL mode with a busy timeout and foreign keys on.
    pub async fn connect(url: &str) -> Result<Self, StoreError> {
        sqlx::any::install_default_drivers();
        let backend = if url.starts_with("sqlite:") {
            Backend::Sqlite
        } else if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            Backend::Postgres
        } else {
            return Err(StoreError::Config(format!(
                "unsupported database URL `{}`: expected sqlite://PATH or postgres://…",
                redact_url(url)
            )));
        };
        let mut url = url.to_owned();
        if backend == Backend::Sqlite && !url.contains("mode=") {
            url.push_str(if url.contains('?') {
                "&mode=rwc"
            } else {
                "?mode=rwc"
            });
        }
        let options = AnyConnectOptions::from_str(&url)
            .map_err(|e| StoreError::Config(format!("invalid database URL: {e}")))?;
        let pool_options = match backend {
            Backend::Sqlite => AnyPoolOptions::new()
                // SQLite allows one writer at a time; more connections only help readers.
                .max_connections(8)
                // An embedded connection cannot be lost the way a socket can, so the ping
                // sqlx sends before handing out an idle connection is a wasted round trip to
                // the connection's worker thread: measured (`bench ingest`, probes around the
                // token lookup of a tus PATCH) it was about half of a 0.3 ms query.
                .test_before_acquire(false)
                .after_connect(|conn, _meta| {
                    Box::pin(async move {
                        conn.execute(
                            format!(
                                "PRAGMA busy_timeout = {SQLITE_BUSY_TIMEOUT_MS}; \
                                 PRAGMA journal_mode = WAL; PRAGMA synchronous = NORMAL; \
                                 PRAGMA foreign_keys = ON;"
                            )
                            .as_str(),
                        )
                        .await?;
                        Ok(())
                    })
                }),
            Backend::Postgres => AnyPoolOptions::new().max_connections(16),
        };
        let pool = pool_options
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(options)
            .await
            .map_err(|e| {
                StoreError::Config(format!("cannot open database {}: {e}", redact_url(&url)))
            })?;
        Ok(Self {
            pool,
            backend,
            url: url.into(),
            job_wake: Arc::new(Notify::new()),
            queue_writes: Arc::new(tokio::sync::Mutex::new(())),
        })
    }

    /// Opens the SQLite database file at `path`.
    pub async fn open_sqlite(path: &Path) -> Result<Self, StoreError> {
        Self::connect(&format!("sqlite://{}", path.display())).await
    }

    /// Applies pending migrations of this backend. Safe to run concurrently from several
    /// processes: sqlx takes a database-level lock around migrations.
    pub async fn migrate(&self) -> Result<(), StoreError> {
        let migrator = match self.backend {
            Backend::Sqlite => &SQLITE_MIGRATOR,
            Backend::Postgres => &POSTGRES_MIGRATOR,
        };
        migrator
            .run(&self.pool)
            .await
            .map_err(|e| StoreError::Migration(e.to_string()))
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Runs a trivial query; used by `/readyz`.
    pub async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    /// Closes every connection (on shutdown, so SQLite checkpoints its WAL).
    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// Starts a write transaction. On SQLite this is `BEGIN IMMEDIATE`, which takes the
    /// write lock up front (waiting up to the busy timeout): a deferred transaction that
    /// reads and then writes can fail with "database is locked" when another connection
    /// commits in between, whatever the timeout.
    pub(crate) async fn begin_write(
        &self,
    ) -> Result<sqlx::Transaction<'static, sqlx::Any>, StoreError> {
        Ok(match self.backend {
            Backend::Sqlite => self.pool.begin_with("BEGIN IMMEDIATE").await?,
            Backend::Postgres => self.pool.begin().await?,
        })
    }

    pub(crate) fn pool(&self) -> &AnyPool {
        &self.pool
    }

    /// Appends one line to the audit log inside `tx`.
    pub(crate) async fn audit(
        tx: &mut sqlx::Transaction<'static, sqlx::Any>,
        actor: &str,
        action: &str,
        entity: &str,
        entity_id: &str,
    ) -> Result<(), StoreError> {
        sqlx::query(
            "INSERT INTO audit_log (at_ms, actor, action, entity, entity_id) VALUES ($1, $2, $3, $4, $5)",
        )
        .bind(now_ms())
        .bind(actor)
        .bind(action)
        .bind(entity)
        .bind(entity_id)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// The newest audit log entries, newest first.
    pub async fn audit_log(&self, limit: i64) -> Result<Vec<model::AuditEntry>, StoreError> {
        use sqlx::Row;
        let rows = sqlx::query(
            "SELECT seq, at_ms, actor, action, entity, entity_id FROM audit_log ORDER BY seq DESC LIMIT $1",
        )
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(model::AuditEntry {
                    seq: r.try_get("seq")?,
                    at: model::Timestamp(r.try_get("at_ms")?),
                    actor: r.try_get("actor")?,
                    action: r.try_get("action")?,
                    entity: r.try_get("entity")?,
                    entity_id: r.try_get("entity_id")?,
                })
            })
            .collect()
    }

    /// Records a verified blob (idempotent: a blob with the same hash is kept as it is).
    pub async fn put_blob(&self, sha256: &str, size: i64) -> Result<(), StoreError> {
        let mut tx = self.begin_write().await?;
        put_blob_tx(&mut tx, sha256, size).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Number of blobs and their total size in bytes.
    pub async fn blob_stats(&self) -> Result<(i64, i64), StoreError> {
        use sqlx::Row;
        // SUM over BIGINT is NUMERIC on PostgreSQL, which the Any driver cannot decode.
        let row = sqlx::query(
            "SELECT COUNT(*) AS n, CAST(COALESCE(SUM(size), 0) AS BIGINT) AS bytes FROM blobs",
        )
        .fetch_one(&self.pool)
        .await?;
        let bytes: i64 = row.try_get("bytes")?;
        Ok((row.try_get("n")?, bytes))
    }
}

pub(crate) async fn put_blob_tx(
    tx: &mut sqlx::Transaction<'static, sqlx::Any>,
    sha256: &str,
    size: i64,
) -> Result<(), StoreError> {
    sqlx::query("INSERT INTO blobs (sha256, size, created_ms) VALUES ($1, $2, $3) ON CONFLICT (sha256) DO NOTHING")
        .bind(sha256)
        .bind(size)
        .bind(now_ms())
        .execute(&mut **tx)
        .await?;
    Ok(())
}

/// Milliseconds since the Unix epoch, UTC.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// A database URL with any password replaced, safe to print or log.
pub fn redact_url(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(scheme_end), Some(at)) if at > scheme_end => {
            let userinfo = &url[scheme_end + 3..at];
            match userinfo.find(':') {
                Some(colon) => format!(
                    "{}{}:***{}",
                    &url[..scheme_end + 3],
                    &userinfo[..colon],
                    &url[at..]
                ),
                None => url.to_owned(),
            }
        }
        _ => url.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::redact_url;

    #[test]
    fn redacts_passwords_only() {
        assert_eq!(
            redact_url("postgres://u:secret@h:5432/db"),
            "postgres://u:***@h:5432/db"
        );
        assert_eq!(redact_url("postgres://u@h/db"), "postgres://u@h/db");
        assert_eq!(
            redact_url("sqlite://./data/orchesis.db"),
            "sqlite://./data/orchesis.db"
        );
    }
}
