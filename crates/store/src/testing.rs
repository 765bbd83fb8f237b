//! Scratch databases for tests: a fresh SQLite file or a fresh PostgreSQL database, migrated.

use sqlx::AnyConnection;
use sqlx::Connection;
use sqlx::Executor;

use crate::{Store, StoreError};

/// The environment variable naming a PostgreSQL server for tests, e.g.
/// `postgres://postgres@127.0.0.1:5432/postgres`. Tests of the PostgreSQL backend run only
/// when it is set (`.ci/run` sets it).
pub const POSTGRES_URL_VAR: &str = "ORCHESIS_TEST_POSTGRES_URL";

/// A PostgreSQL database made for one test; [`ScratchDb::drop_database`] removes it.
#[derive(Debug)]
pub struct ScratchDb {
    admin_url: String,
    name: String,
    /// URL of the scratch database.
    pub url: String,
}

impl ScratchDb {
    /// Creates an empty database on the server at `admin_url` (which must allow
    /// `CREATE DATABASE`).
    pub async fn create(admin_url: &str) -> Result<Self, StoreError> {
        sqlx::any::install_default_drivers();
        let name = format!("orchesis_t_{}", uuid::Uuid::new_v4().simple());
        let mut conn = AnyConnection::connect(admin_url).await?;
        conn.execute(format!("CREATE DATABASE {name}").as_str())
            .await?;
        conn.close().await?;
        let url = match admin_url.rfind('/') {
            Some(slash) if slash > "postgres://".len() => {
                let (base, rest) = admin_url.split_at(slash);
                let query = rest.find('?').map(|q| &rest[q..]).unwrap_or("");
                format!("{base}/{name}{query}")
            }
            _ => format!("{}/{name}", admin_url.trim_end_matches('/')),
        };
        Ok(Self {
            admin_url: admin_url.to_owned(),
            name,
            url,
        })
    }

    /// Runs `sql` (one or more statements) on the scratch database, outside any store: for
    /// fixtures a test sets up on the server, such as a trigger that injects failures.
    pub async fn execute(&self, sql: &str) -> Result<(), StoreError> {
        let mut conn = AnyConnection::connect(&self.url).await?;
        conn.execute(sql).await?;
        conn.close().await?;
        Ok(())
    }

    /// Drops the database (closing other sessions on it first).
    pub async fn drop_database(self) -> Result<(), StoreError> {
        let mut conn = AnyConnection::connect(&self.admin_url).await?;
        conn.execute(format!("DROP DATABASE IF EXISTS {} WITH (FORCE)", self.name).as_str())
            .await?;
        conn.close().await?;
        Ok(())
    }
}

/// A migrated store on a new SQLite file inside `dir`.
pub async fn sqlite_store(dir: &std::path::Path) -> Result<Store, StoreError> {
    let store = Store::open_sqlite(&dir.join("test.db")).await?;
    store.migrate().await?;
    Ok(store)
}
