//! Copying a whole archive's metadata from one store into another, e.g. from the embedded
//! SQLite file to PostgreSQL (`orchesis admin copy-store`).
//!
//! The tables, their columns and their foreign keys are read from the source's own catalogue
//! rather than listed here, so a table added by a later migration is copied without a change
//! to this file; parents are copied before children. The source is read in one transaction
//! (one consistent snapshot, even while a server writes to it) and the target written in one
//! transaction, so a copy that fails leaves the target as empty as it was. Both must be at the
//! same migration. This module copies rows only: checking the blobs the rows name is the
//! caller's job (the store knows nothing of blobs' bytes); [`Store::blob_refs`] lists them.

use std::collections::{BTreeMap, BTreeSet};

use futures_util::TryStreamExt;
use sqlx::Row;
use sqlx::any::AnyRow;

use crate::{Backend, Store, StoreError};

/// The migrations table belongs to sqlx; the target gets its own by migrating.
const MIGRATIONS_TABLE: &str = "_sqlx_migrations";
/// Bound parameters per INSERT; below SQLite's (32766) and PostgreSQL's (65535) limits.
const MAX_PARAMS: usize = 30_000;

/// How a column's values are carried across: the few storage classes our schemas use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Int,
    Real,
    Text,
    Bool,
    Bytes,
}

impl Kind {
    fn of(declared: &str) -> Option<Self> {
        let t = declared.to_ascii_uppercase();
        if t.contains("INT") || t.contains("SERIAL") {
            Some(Self::Int)
        } else if t.contains("DOUB") || t.contains("REAL") || t.contains("FLOA") {
            Some(Self::Real)
        } else if t.contains("BOOL") {
            Some(Self::Bool)
        } else if t.contains("BYTEA") || t.contains("BLOB") {
            Some(Self::Bytes)
        } else if t.contains("TEXT") || t.contains("CHAR") || t.contains("CLOB") {
            Some(Self::Text)
        } else {
            None
        }
    }
}

#[derive(Debug, Clone)]
struct Table {
    name: String,
    columns: Vec<(String, Kind)>,
    /// Tables this one references (foreign keys), other than itself.
    parents: BTreeSet<String>,
}

/// One value in flight from source to target.
#[derive(Debug, Clone)]
enum Value {
    Int(Option<i64>),
    Real(Option<f64>),
    Text(Option<String>),
    Bool(Option<bool>),
    Bytes(Option<Vec<u8>>),
}

/// What a copy did: rows per table, in the order they were copied.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CopyReport {
    pub tables: Vec<(String, u64)>,
}

impl CopyReport {
    pub fn rows(&self) -> u64 {
        self.tables.iter().map(|t| t.1).sum()
    }
}

fn copy_error(detail: impl Into<String>) -> StoreError {
    StoreError::Config(detail.into())
}

/// Quotes an identifier from the catalogue for use in SQL (both backends use `"`).
fn ident(name: &str) -> String {
    format!("\"{}\"", name.replace('"', "\"\""))
}

impl Store {
    /// The tables of this store (without sqlx's), with columns and foreign-key parents.
    async fn tables(&self) -> Result<BTreeMap<String, Table>, StoreError> {
        let pool = self.pool();
        let names: Vec<String> = match self.backend() {
            Backend::Sqlite => sqlx::query_scalar(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' \
                     AND name <> $1 ORDER BY name",
            )
            .bind(MIGRATIONS_TABLE)
            .fetch_all(pool)
            .await?,
            Backend::Postgres => {
                // information_schema uses its own domain types, which the Any driver cannot
                // decode: cast to text.
                sqlx::query_scalar(
                    "SELECT CAST(table_name AS TEXT) FROM information_schema.tables WHERE table_schema = \
                     current_schema() AND table_type = 'BASE TABLE' AND table_name <> $1 ORDER BY 1",
                )
                .bind(MIGRATIONS_TABLE)
                .fetch_all(pool)
                .await?
            }
        };
        let mut tables = BTreeMap::new();
        for name in names {
            let (columns, parents): (Vec<(String, String)>, Vec<String>) = match self.backend() {
                Backend::Sqlite => (
                    sqlx::query_as("SELECT name, type FROM pragma_table_info($1) ORDER BY cid")
                        .bind(&name)
                        .fetch_all(pool)
                        .await?,
                    sqlx::query_scalar("SELECT DISTINCT \"table\" FROM pragma_foreign_key_list($1)")
                        .bind(&name)
                        .fetch_all(pool)
                        .await?,
                ),
                Backend::Postgres => (
                    sqlx::query_as(
                        "SELECT CAST(column_name AS TEXT), CAST(data_type AS TEXT) FROM information_schema.columns \
                         WHERE table_schema = current_schema() AND table_name = $1 ORDER BY ordinal_position",
                    )
                    .bind(&name)
                    .fetch_all(pool)
                    .await?,
                    sqlx::query_scalar(
                        "SELECT DISTINCT CAST(p.relname AS TEXT) FROM pg_constraint c \
                         JOIN pg_class t ON t.oid = c.conrelid JOIN pg_class p ON p.oid = c.confrelid \
                         JOIN pg_namespace n ON n.oid = t.relnamespace \
                         WHERE c.contype = 'f' AND t.relname = $1 AND n.nspname = current_schema()",
                    )
                    .bind(&name)
                    .fetch_all(pool)
                    .await?,
                ),
            };
            let columns = columns
                .into_iter()
                .map(|(c, t)| match Kind::of(&t) {
                    Some(k) => Ok((c, k)),
                    None => Err(copy_error(format!(
                        "column {name}.{c} has type `{t}`, which copy-store does not know how to copy"
                    ))),
                })
                .collect::<Result<Vec<_>, _>>()?;
            let parents = parents.into_iter().filter(|p| *p != name).collect();
            tables.insert(
                name.clone(),
                Table {
                    name,
                    columns,
                    parents,
                },
            );
        }
        Ok(tables)
    }

    /// Versions of the migrations applied to this store.
    async fn applied_migrations(&self) -> Result<Vec<i64>, StoreError> {
        Ok(sqlx::query_scalar(&format!(
            "SELECT version FROM {MIGRATIONS_TABLE} WHERE success ORDER BY version"
        ))
        .fetch_all(self.pool())
        .await?)
    }

    /// Copies every row of `self` into `target`, which must be migrated to the same version
    /// and hold no rows at all. Rows go in INSERTs of up to `batch` rows; parents before
    /// children; all in one target transaction.
    pub async fn copy_into(&self, target: &Store, batch: usize) -> Result<CopyReport, StoreError> {
        let (source_versions, target_versions) = (
            self.applied_migrations().await?,
            target.applied_migrations().await?,
        );
        if source_versions != target_versions {
            return Err(copy_error(format!(
                "the source is at migrations {source_versions:?} but the target at {target_versions:?}: \
                 run `orchesis migrate --database-url SOURCE` with this binary first"
            )));
        }
        let tables = self.tables().await?;
        let target_tables = target.tables().await?;
        for (name, t) in &tables {
            let same = target_tables.get(name).is_some_and(|tt| {
                tt.columns
                    .iter()
                    .map(|c| &c.0)
                    .eq(t.columns.iter().map(|c| &c.0))
            });
            if !same {
                return Err(copy_error(format!(
                    "table {name} differs between source and target (columns or presence)"
                )));
            }
        }
        let order = copy_order(&tables)?;

        let mut not_empty = Vec::new();
        for name in &order {
            let n: i64 = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM {}", ident(name)))
                .fetch_one(target.pool())
                .await?;
            if n > 0 {
                not_empty.push(format!("{name} ({n} rows)"));
            }
        }
        if !not_empty.is_empty() {
            return Err(copy_error(format!(
                "the target is not empty: {}; copy-store only copies into an empty database",
                not_empty.join(", ")
            )));
        }

        // One snapshot of the source: a read-only repeatable-read transaction on PostgreSQL; on
        // SQLite (WAL) a read transaction sees one snapshot from its first read on.
        let mut source_tx = match self.backend() {
            Backend::Postgres => {
                self.pool()
                    .begin_with("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY")
                    .await?
            }
            Backend::Sqlite => self.pool().begin().await?,
        };
        let mut target_tx = target.begin_write().await?;
        let mut report = CopyReport::default();
        for name in &order {
            let table = &tables[name];
            let per_insert = batch.clamp(1, (MAX_PARAMS / table.columns.len().max(1)).max(1));
            let columns = table
                .columns
                .iter()
                .map(|c| ident(&c.0))
                .collect::<Vec<_>>()
                .join(", ");
            let select = format!("SELECT {columns} FROM {}", ident(&table.name));
            let mut rows = sqlx::query(&select).fetch(&mut *source_tx);
            let mut pending: Vec<Vec<Value>> = Vec::with_capacity(per_insert);
            let mut copied = 0u64;
            while let Some(row) = rows.try_next().await? {
                pending.push(read_row(&row, table)?);
                if pending.len() == per_insert {
                    insert_rows(&mut target_tx, table, &columns, &pending).await?;
                    copied += pending.len() as u64;
                    pending.clear();
                }
            }
            drop(rows);
            if !pending.is_empty() {
                insert_rows(&mut target_tx, table, &columns, &pending).await?;
                copied += pending.len() as u64;
            }
            report.tables.push((name.clone(), copied));
        }
        if target.backend() == Backend::Postgres {
            // Explicit ids do not advance a serial column's sequence; move each past its maximum
            // so the next insert (e.g. an audit line) does not collide.
            let serials: Vec<(String, String)> = sqlx::query_as(
                "SELECT CAST(table_name AS TEXT), CAST(column_name AS TEXT) FROM information_schema.columns \
                 WHERE table_schema = current_schema() AND column_default LIKE 'nextval(%'",
            )
            .fetch_all(&mut *target_tx)
            .await?;
            for (table, column) in serials {
                let sql = format!(
                    "SELECT CAST(setval(pg_get_serial_sequence($1, $2), COALESCE(MAX({c}), 0) + 1, false) AS BIGINT) \
                     FROM {t}",
                    c = ident(&column),
                    t = ident(&table)
                );
                let _: i64 = sqlx::query_scalar(&sql)
                    .bind(&table)
                    .bind(&column)
                    .fetch_one(&mut *target_tx)
                    .await?;
            }
        }
        target_tx.commit().await?;
        source_tx.rollback().await?;
        Ok(report)
    }

    /// Rows per table (without sqlx's), e.g. to compare a copy with its source.
    pub async fn row_counts(&self) -> Result<Vec<(String, u64)>, StoreError> {
        let mut out = Vec::new();
        for name in self.tables().await?.into_keys() {
            let n: i64 = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM {}", ident(&name)))
                .fetch_one(self.pool())
                .await?;
            out.push((name, n.max(0) as u64));
        }
        Ok(out)
    }

    /// Every blob the metadata names, by SHA-256 (hex) with its recorded size: the `blobs`
    /// rows and any asset's hash (an asset's hash is always in `blobs` while foreign keys
    /// hold; listed anyway, so a database that lost that guarantee is still checked).
    pub async fn blob_refs(&self) -> Result<BTreeMap<String, i64>, StoreError> {
        let mut refs: BTreeMap<String, i64> = BTreeMap::new();
        let blobs: Vec<(String, i64)> = sqlx::query_as("SELECT sha256, size FROM blobs")
            .fetch_all(self.pool())
            .await?;
        refs.extend(blobs);
        let assets: Vec<(String, i64)> = sqlx::query_as(
            "SELECT a.sha256, a.size FROM assets a LEFT JOIN blobs b ON b.sha256 = a.sha256 WHERE b.sha256 IS NULL",
        )
        .fetch_all(self.pool())
        .await?;
        for (sha, size) in assets {
            refs.entry(sha).or_insert(size);
        }
        Ok(refs)
    }
}

/// Tables ordered so that every table comes after the tables it references.
fn copy_order(tables: &BTreeMap<String, Table>) -> Result<Vec<String>, StoreError> {
    let mut done: BTreeSet<String> = BTreeSet::new();
    let mut order = Vec::new();
    while order.len() < tables.len() {
        let ready: Vec<String> = tables
            .values()
            .filter(|t| !done.contains(&t.name))
            .filter(|t| {
                t.parents
                    .iter()
                    .all(|p| done.contains(p) || !tables.contains_key(p))
            })
            .map(|t| t.name.clone())
            .collect();
        if ready.is_empty() {
            let left: Vec<&String> = tables.keys().filter(|n| !done.contains(*n)).collect();
            return Err(copy_error(format!(
                "foreign keys form a cycle among {left:?}; copy-store cannot order them"
            )));
        }
        for name in ready {
            done.insert(name.clone());
            order.push(name);
        }
    }
    Ok(order)
}

fn read_row(row: &AnyRow, table: &Table) -> Result<Vec<Value>, StoreError> {
    table
        .columns
        .iter()
        .enumerate()
        .map(|(i, (_, kind))| {
            Ok(match kind {
                Kind::Int => Value::Int(row.try_get(i)?),
                Kind::Real => Value::Real(row.try_get(i)?),
                Kind::Text => Value::Text(row.try_get(i)?),
                Kind::Bool => Value::Bool(row.try_get(i)?),
                Kind::Bytes => Value::Bytes(row.try_get(i)?),
            })
        })
        .collect()
}

async fn insert_rows(
    tx: &mut sqlx::Transaction<'static, sqlx::Any>,
    table: &Table,
    columns: &str,
    rows: &[Vec<Value>],
) -> Result<(), StoreError> {
    let width = table.columns.len();
    let mut sql = format!("INSERT INTO {} ({columns}) VALUES ", ident(&table.name));
    for r in 0..rows.len() {
        if r > 0 {
            sql.push_str(", ");
        }
        sql.push('(');
        for c in 0..width {
            if c > 0 {
                sql.push_str(", ");
            }
            sql.push_str(&format!("${}", r * width + c + 1));
        }
        sql.push(')');
    }
    let mut query = sqlx::query(&sql);
    for row in rows {
        for value in row {
            query = match value.clone() {
                Value::Int(v) => query.bind(v),
                Value::Real(v) => query.bind(v),
                Value::Text(v) => query.bind(v),
                Value::Bool(v) => query.bind(v),
                Value::Bytes(v) => query.bind(v),
            };
        }
    }
    query.execute(&mut **tx).await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(name: &str, parents: &[&str]) -> Table {
        Table {
            name: name.into(),
            columns: vec![("id".into(), Kind::Text)],
            parents: parents.iter().map(|p| p.to_string()).collect(),
        }
    }

    #[test]
    fn parents_come_first_and_cycles_are_refused() {
        let tables: BTreeMap<String, Table> = [
            table("assets", &["takes", "blobs"]),
            table("blobs", &[]),
            table("takes", &["sessions"]),
            table("sessions", &["works"]),
            table("works", &[]),
        ]
        .into_iter()
        .map(|t| (t.name.clone(), t))
        .collect();
        let order = copy_order(&tables).unwrap();
        let pos = |n: &str| order.iter().position(|o| o == n).unwrap();
        assert!(pos("works") < pos("sessions"));
        assert!(pos("sessions") < pos("takes"));
        assert!(pos("takes") < pos("assets") && pos("blobs") < pos("assets"));

        let cycle: BTreeMap<String, Table> = [table("a", &["b"]), table("b", &["a"])]
            .into_iter()
            .map(|t| (t.name.clone(), t))
            .collect();
        assert!(copy_order(&cycle).is_err());
    }

    #[test]
    fn declared_types_map_to_kinds() {
        assert_eq!(Kind::of("INTEGER"), Some(Kind::Int));
        assert_eq!(Kind::of("bigint"), Some(Kind::Int));
        assert_eq!(Kind::of("DOUBLE PRECISION"), Some(Kind::Real));
        assert_eq!(Kind::of("double precision"), Some(Kind::Real));
        assert_eq!(Kind::of("text"), Some(Kind::Text));
        assert_eq!(Kind::of("boolean"), Some(Kind::Bool));
        assert_eq!(Kind::of("bytea"), Some(Kind::Bytes));
        assert_eq!(Kind::of("tsvector"), None);
    }
}
