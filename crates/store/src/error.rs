//! The store's error type: what went wrong, in terms the API layer can map to a status.

/// One invalid field of an input, named by its JSON pointer (`/intrinsics/0`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct FieldError {
    /// JSON pointer to the bad field, e.g. `/world_from_camera/rotation`.
    pub path: String,
    /// What is wrong with it.
    pub message: String,
}

impl FieldError {
    pub fn new(path: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            message: message.into(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{entity} {id} not found")]
    NotFound { entity: &'static str, id: String },
    /// The row changed since the caller read it (its version differs from `If-Match`).
    #[error("{entity} {id} was modified: current version is {current}")]
    VersionMismatch {
        entity: &'static str,
        id: String,
        current: i64,
    },
    /// A uniqueness rule was broken, e.g. two cameras of one take with the same name.
    #[error("{0}")]
    Conflict(String),
    /// The row is still referenced by others and cannot be deleted.
    #[error("{0}")]
    StillReferenced(String),
    #[error("invalid input")]
    Invalid(Vec<FieldError>),
    #[error("configuration: {0}")]
    Config(String),
    #[error("migration failed: {0}")]
    Migration(String),
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    #[error("corrupt row in {table}: {detail}")]
    Corrupt { table: &'static str, detail: String },
}

impl StoreError {
    pub(crate) fn invalid(path: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid(vec![FieldError::new(path, message)])
    }

    /// SQLite's "database is locked"/"busy" past the busy timeout (codes SQLITE_BUSY,
    /// SQLITE_LOCKED and their extended forms): a transient condition a caller may retry.
    pub fn is_busy(&self) -> bool {
        match self {
            Self::Database(e) => e
                .as_database_error()
                .and_then(|d| d.code())
                .is_some_and(|c| matches!(c.as_ref(), "5" | "6" | "517" | "261" | "262")),
            _ => false,
        }
    }

    /// A condition that may pass if the same statement is tried again: a lost or refused
    /// connection, a pool that had no connection free in time, PostgreSQL's deadlock,
    /// serialization and admin-shutdown errors (SQLSTATE classes 08, 40, 53, 57P), and
    /// SQLite busy past its timeout ([`StoreError::is_busy`]).
    pub fn is_transient(&self) -> bool {
        let Self::Database(e) = self else {
            return false;
        };
        match e {
            sqlx::Error::Io(_) | sqlx::Error::PoolTimedOut | sqlx::Error::WorkerCrashed => true,
            sqlx::Error::Database(d) => {
                // PostgreSQL's SQLSTATEs have five characters; SQLite's numeric codes
                // (at most four digits, and some share those prefixes) are shorter.
                self.is_busy()
                    || d.code().is_some_and(|c| {
                        c.len() == 5
                            && (c.starts_with("08")
                                || c.starts_with("40")
                                || c.starts_with("53")
                                || c.starts_with("57P"))
                    })
            }
            _ => false,
        }
    }

    /// True for a unique-constraint violation reported by either backend.
    pub(crate) fn is_unique_violation(err: &sqlx::Error) -> bool {
        err.as_database_error()
            .is_some_and(|e| e.is_unique_violation())
    }

    /// True for a foreign-key violation reported by either backend.
    pub(crate) fn is_foreign_key_violation(err: &sqlx::Error) -> bool {
        err.as_database_error()
            .is_some_and(|e| e.is_foreign_key_violation())
    }
}
