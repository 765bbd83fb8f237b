//! Generic create/read/update/delete/list over the archive's record types.
//!
//! Each record type implements [`Entity`] (its table, columns and rules); the SQL lives here
//! once. Every record row has `id` (UUIDv7, so ids sort by creation time and serve as the
//! pagination cursor), `version` (bumped on each update, exposed as the ETag) and
//! `created_ms`/`updated_ms`.

use serde::Serialize;
use serde::de::DeserializeOwned;
use sqlx::Row;
use sqlx::any::AnyRow;
use utoipa::ToSchema;
use uuid::Uuid;

use crate::model::Timestamp;
use crate::{FieldError, Store, StoreError, now_ms};

/// One column value, in the few types both backends share.
#[derive(Debug, Clone)]
pub enum Val {
    Text(Option<String>),
    Int(Option<i64>),
    Real(Option<f64>),
}

type AnyQuery<'q> = sqlx::query::Query<'q, sqlx::Any, sqlx::any::AnyArguments<'q>>;

fn bind_all(mut q: AnyQuery<'_>, vals: Vec<Val>) -> AnyQuery<'_> {
    for v in vals {
        q = match v {
            Val::Text(t) => q.bind(t),
            Val::Int(i) => q.bind(i),
            Val::Real(r) => q.bind(r),
        };
    }
    q
}

/// A field of a record that names another record, which must exist.
#[derive(Debug, Clone)]
pub struct Reference {
    pub path: String,
    pub table: &'static str,
    pub id: Uuid,
    /// The referenced row must also belong to this parent (`column = id`).
    pub parent: Option<(&'static str, Uuid)>,
}

impl Reference {
    pub fn new(path: impl Into<String>, table: &'static str, id: Uuid) -> Self {
        Self {
            path: path.into(),
            table,
            id,
            parent: None,
        }
    }

    /// Requires the referenced row's `column` to equal `parent`.
    pub fn within(mut self, column: &'static str, parent: Uuid) -> Self {
        self.parent = Some((column, parent));
        self
    }
}

/// A many-to-many link table kept in step with a list of ids in the record.
#[derive(Debug)]
pub struct Links<'a> {
    pub table: &'static str,
    pub owner_column: &'static str,
    pub other_column: &'static str,
    pub ids: &'a [Uuid],
}

/// A record type of the archive: its storage and its rules.
pub trait Entity:
    Sized + Clone + Serialize + DeserializeOwned + Send + Sync + Unpin + 'static
{
    const TABLE: &'static str;
    /// Singular name used in messages and the audit log.
    const NAME: &'static str;
    /// Columns searched by the free-text filter `q`.
    const TEXT_COLUMNS: &'static [&'static str];
    /// Data columns, in the order of [`Entity::values`].
    const COLUMNS: &'static [&'static str];

    fn values(&self) -> Vec<Val>;
    fn from_row(row: &AnyRow) -> Result<Self, sqlx::Error>;

    /// Field-level problems; empty when the record is valid.
    fn validate(&self) -> Vec<FieldError> {
        Vec::new()
    }
    /// Other records this one names; each must exist.
    fn references(&self) -> Vec<Reference> {
        Vec::new()
    }
    fn links(&self) -> Option<Links<'_>> {
        None
    }
    /// Problems with changing `old` into `new` (immutable fields).
    fn check_update(_old: &Self, _new: &Self) -> Vec<FieldError> {
        Vec::new()
    }
    fn unique_violation_message(&self) -> String {
        format!("a {} with these values already exists", Self::NAME)
    }
}

/// A stored record: its identity and version, and its data.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Record<T> {
    pub id: Uuid,
    /// Incremented by every update; the `ETag` is `"<version>"`.
    pub version: i64,
    pub created_at: Timestamp,
    pub updated_at: Timestamp,
    #[serde(flatten)]
    pub data: T,
}

/// One page of a list, and the cursor of the next page if there is one.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Page<T> {
    pub items: Vec<Record<T>>,
    /// Pass as `cursor` to get the next page; absent on the last page.
    pub next_cursor: Option<String>,
}

/// Filters of a list request. Which apply depends on the record type; one that does not
/// apply is refused rather than silently ignored.
#[derive(Debug, Clone, Default)]
pub struct ListFilter {
    pub session: Option<Uuid>,
    pub take: Option<Uuid>,
    pub performer: Option<Uuid>,
    pub work: Option<Uuid>,
    pub tradition: Option<String>,
    pub date_from: Option<String>,
    pub date_to: Option<String>,
    pub q: Option<String>,
}

/// A SQL `WHERE` clause under construction, with `$n` placeholders numbered as bound.
#[derive(Debug, Default)]
struct Where {
    clauses: Vec<String>,
    vals: Vec<Val>,
}

impl Where {
    /// Adds `clause`, whose `?` marks are replaced by the next placeholders.
    fn push(&mut self, clause: &str, vals: Vec<Val>) {
        let mut out = String::with_capacity(clause.len() + 8);
        for c in clause.chars() {
            if c == '?' {
                self.vals.push(Val::Int(None)); // placeholder, replaced below
                out.push_str(&format!("${}", self.vals.len()));
            } else {
                out.push(c);
            }
        }
        let n = vals.len();
        let start = self.vals.len() - n;
        for (slot, v) in self.vals[start..].iter_mut().zip(vals) {
            *slot = v;
        }
        self.clauses.push(out);
    }

    fn sql(&self) -> String {
        if self.clauses.is_empty() {
            String::new()
        } else {
            format!(" WHERE {}", self.clauses.join(" AND "))
        }
    }
}

fn text(s: &str) -> Val {
    Val::Text(Some(s.to_owned()))
}

/// `%needle%` for `LIKE … ESCAPE '\'`, lower-cased.
fn like_pattern(needle: &str) -> String {
    let mut p = String::from("%");
    for c in needle.to_lowercase().chars() {
        if matches!(c, '%' | '_' | '\\') {
            p.push('\\');
        }
        p.push(c);
    }
    p.push('%');
    p
}

/// Builds the filter of a list of `T`, refusing filters that do not apply to `T`.
fn build_filter<T: Entity>(f: &ListFilter) -> Result<Where, StoreError> {
    let mut w = Where::default();
    let mut unsupported = Vec::new();
    let table = T::TABLE;
    // Which session rows a session-level filter selects; takes filter through their session.
    let mut session_clauses = Where::default();
    if let Some(p) = f.performer {
        session_clauses.push(
            "id IN (SELECT session_id FROM session_performers WHERE performer_id = ?)",
            vec![text(&p.to_string())],
        );
    }
    if let Some(wk) = f.work {
        session_clauses.push("work_id = ?", vec![text(&wk.to_string())]);
    }
    if let Some(t) = &f.tradition {
        session_clauses.push(
            "work_id IN (SELECT id FROM works WHERE LOWER(COALESCE(tradition, '')) LIKE ? ESCAPE '\\')",
            vec![text(&like_pattern(t))],
        );
    }
    if let Some(d) = &f.date_from {
        session_clauses.push("date >= ?", vec![text(d)]);
    }
    if let Some(d) = &f.date_to {
        session_clauses.push("date <= ?", vec![text(d)]);
    }
    match table {
        "sessions" => w = session_clauses,
        "takes" => {
            if !session_clauses.clauses.is_empty() {
                w.push_raw(
                    format!(
                        "session_id IN (SELECT id FROM sessions{})",
                        session_clauses.sql()
                    ),
                    session_clauses.vals,
                );
            }
        }
        _ => {
            for (name, set) in [
                ("performer", f.performer.is_some()),
                ("work", f.work.is_some()),
                ("tradition", f.tradition.is_some()),
                ("date_from", f.date_from.is_some()),
                ("date_to", f.date_to.is_some()),
            ] {
                if set {
                    unsupported.push(name);
                }
            }
        }
    }
    if let Some(s) = f.session {
        if table == "takes" {
            w.push("session_id = ?", vec![text(&s.to_string())]);
        } else {
            unsupported.push("session");
        }
    }
    if let Some(t) = f.take {
        if table == "cameras" || table == "assets" || table == "motions" {
            w.push("take_id = ?", vec![text(&t.to_string())]);
        } else {
            unsupported.push("take");
        }
    }
    if let Some(q) = f.q.as_deref().filter(|q| !q.is_empty()) {
        let ors: Vec<String> = T::TEXT_COLUMNS
            .iter()
            .map(|c| format!("LOWER(COALESCE({c}, '')) LIKE ? ESCAPE '\\'"))
            .collect();
        let pattern = like_pattern(q);
        w.push(
            &format!("({})", ors.join(" OR ")),
            T::TEXT_COLUMNS.iter().map(|_| text(&pattern)).collect(),
        );
    }
    if !unsupported.is_empty() {
        return Err(StoreError::Invalid(
            unsupported
                .into_iter()
                .map(|n| {
                    FieldError::new(
                        format!("/{n}"),
                        format!("filter `{n}` does not apply to {}", T::TABLE),
                    )
                })
                .collect(),
        ));
    }
    Ok(w)
}

impl Where {
    /// Adds an already-numbered clause whose placeholders start at `$1`, renumbering them.
    fn push_raw(&mut self, clause: String, vals: Vec<Val>) {
        let offset = self.vals.len();
        let mut out = String::with_capacity(clause.len());
        let bytes = clause.as_bytes();
        let mut i = 0;
        while i < bytes.len() {
            if bytes[i] == b'$' {
                let mut j = i + 1;
                while j < bytes.len() && bytes[j].is_ascii_digit() {
                    j += 1;
                }
                let n: usize = clause[i + 1..j].parse().unwrap_or(0);
                out.push_str(&format!("${}", n + offset));
                i = j;
            } else {
                let ch_len = clause[i..].chars().next().map_or(1, char::len_utf8);
                out.push_str(&clause[i..i + ch_len]);
                i += ch_len;
            }
        }
        self.vals.extend(vals);
        self.clauses.push(out);
    }
}

fn select_sql<T: Entity>() -> String {
    format!(
        "SELECT id, version, created_ms, updated_ms, {} FROM {}",
        T::COLUMNS.join(", "),
        T::TABLE
    )
}

fn record_from_row<T: Entity>(row: &AnyRow) -> Result<Record<T>, StoreError> {
    let corrupt = |e: sqlx::Error| StoreError::Corrupt {
        table: T::TABLE,
        detail: e.to_string(),
    };
    let id: String = row.try_get("id")?;
    Ok(Record {
        id: Uuid::parse_str(&id).map_err(|e| StoreError::Corrupt {
            table: T::TABLE,
            detail: e.to_string(),
        })?,
        version: row.try_get("version")?,
        created_at: Timestamp(row.try_get("created_ms")?),
        updated_at: Timestamp(row.try_get("updated_ms")?),
        data: T::from_row(row).map_err(corrupt)?,
    })
}

type Tx = sqlx::Transaction<'static, sqlx::Any>;

async fn check_references<T: Entity>(tx: &mut Tx, data: &T) -> Result<(), StoreError> {
    let mut missing = Vec::new();
    for r in data.references() {
        let singular = r.table.trim_end_matches('s');
        let found = match r.parent {
            None => {
                sqlx::query(&format!("SELECT 1 FROM {} WHERE id = $1", r.table))
                    .bind(r.id.to_string())
                    .fetch_optional(&mut **tx)
                    .await?
            }
            Some((column, parent)) => {
                sqlx::query(&format!(
                    "SELECT 1 FROM {} WHERE id = $1 AND {column} = $2",
                    r.table
                ))
                .bind(r.id.to_string())
                .bind(parent.to_string())
                .fetch_optional(&mut **tx)
                .await?
            }
        };
        if found.is_none() {
            let message = match r.parent {
                None => format!("{singular} {} does not exist", r.id),
                Some((column, parent)) => {
                    format!("{singular} {} does not exist in {column} {parent}", r.id)
                }
            };
            missing.push(FieldError::new(r.path, message));
        }
    }
    if missing.is_empty() {
        Ok(())
    } else {
        Err(StoreError::Invalid(missing))
    }
}

async fn write_links<T: Entity>(tx: &mut Tx, id: Uuid, data: &T) -> Result<(), StoreError> {
    let Some(links) = data.links() else {
        return Ok(());
    };
    sqlx::query(&format!(
        "DELETE FROM {} WHERE {} = $1",
        links.table, links.owner_column
    ))
    .bind(id.to_string())
    .execute(&mut **tx)
    .await?;
    let sql = format!(
        "INSERT INTO {} ({}, {}) VALUES ($1, $2)",
        links.table, links.owner_column, links.other_column
    );
    for other in links.ids {
        sqlx::query(&sql)
            .bind(id.to_string())
            .bind(other.to_string())
            .execute(&mut **tx)
            .await?;
    }
    Ok(())
}

fn map_write_error<T: Entity>(data: &T, e: StoreError) -> StoreError {
    match e {
        StoreError::Database(db) if StoreError::is_unique_violation(&db) => {
            StoreError::Conflict(data.unique_violation_message())
        }
        other => other,
    }
}

impl Store {
    /// Creates a record after validating it and checking that what it references exists.
    pub async fn create<T: Entity>(&self, actor: &str, data: T) -> Result<Record<T>, StoreError> {
        let problems = data.validate();
        if !problems.is_empty() {
            return Err(StoreError::Invalid(problems));
        }
        let mut tx = self.begin_write().await?;
        let record = Self::insert_tx(&mut tx, actor, data).await?;
        tx.commit().await?;
        Ok(record)
    }

    /// Replaces every data column of record `id` inside an open write transaction, bumping its
    /// version (used where a job's re-run rewrites what it made before).
    pub(crate) async fn replace_tx<T: Entity>(
        tx: &mut Tx,
        actor: &str,
        id: Uuid,
        data: T,
    ) -> Result<Record<T>, StoreError> {
        check_references(tx, &data).await?;
        let now = now_ms();
        let sets: Vec<String> = T::COLUMNS
            .iter()
            .enumerate()
            .map(|(i, c)| format!("{c} = ${}", i + 3))
            .collect();
        let sql = format!(
            "UPDATE {} SET version = version + 1, updated_ms = $1, {} WHERE id = $2 RETURNING version, created_ms",
            T::TABLE,
            sets.join(", ")
        );
        let q = sqlx::query(&sql).bind(now).bind(id.to_string());
        let row = bind_all(q, data.values())
            .fetch_optional(&mut **tx)
            .await
            .map_err(|e| map_write_error(&data, e.into()))?
            .ok_or_else(|| StoreError::NotFound {
                entity: T::NAME,
                id: id.to_string(),
            })?;
        write_links(tx, id, &data).await?;
        Self::audit(tx, actor, "replace", T::NAME, &id.to_string()).await?;
        Ok(Record {
            id,
            version: row.try_get("version")?,
            created_at: Timestamp(row.try_get("created_ms")?),
            updated_at: Timestamp(now),
            data,
        })
    }

    /// Inserts inside an open write transaction (used by uploads that create an asset).
    pub(crate) async fn insert_tx<T: Entity>(
        tx: &mut Tx,
        actor: &str,
        data: T,
    ) -> Result<Record<T>, StoreError> {
        check_references(tx, &data).await?;
        let id = Uuid::now_v7();
        let now = now_ms();
        let placeholders: Vec<String> =
            (5..5 + T::COLUMNS.len()).map(|i| format!("${i}")).collect();
        let sql = format!(
            "INSERT INTO {} (id, version, created_ms, updated_ms, {}) VALUES ($1, $2, $3, $4, {})",
            T::TABLE,
            T::COLUMNS.join(", "),
            placeholders.join(", ")
        );
        let q = sqlx::query(&sql)
            .bind(id.to_string())
            .bind(1_i64)
            .bind(now)
            .bind(now);
        bind_all(q, data.values())
            .execute(&mut **tx)
            .await
            .map_err(|e| map_write_error(&data, e.into()))?;
        write_links(tx, id, &data).await?;
        Self::audit(tx, actor, "create", T::NAME, &id.to_string()).await?;
        Ok(Record {
            id,
            version: 1,
            created_at: Timestamp(now),
            updated_at: Timestamp(now),
            data,
        })
    }

    /// Reads one record.
    pub async fn get<T: Entity>(&self, id: Uuid) -> Result<Record<T>, StoreError> {
        let row = sqlx::query(&format!("{} WHERE id = $1", select_sql::<T>()))
            .bind(id.to_string())
            .fetch_optional(self.pool())
            .await?;
        match row {
            Some(row) => record_from_row(&row),
            None => Err(StoreError::NotFound {
                entity: T::NAME,
                id: id.to_string(),
            }),
        }
    }

    /// Replaces a record's data with `change(current)`, if its version is still
    /// `if_version` (when given). Validation and references are checked on the result.
    pub async fn update<T: Entity>(
        &self,
        actor: &str,
        id: Uuid,
        if_version: Option<i64>,
        change: impl FnOnce(&T) -> Result<T, StoreError>,
    ) -> Result<Record<T>, StoreError> {
        let mut tx = self.begin_write().await?;
        let row = sqlx::query(&format!("{} WHERE id = $1", select_sql::<T>()))
            .bind(id.to_string())
            .fetch_optional(&mut *tx)
            .await?;
        let Some(row) = row else {
            return Err(StoreError::NotFound {
                entity: T::NAME,
                id: id.to_string(),
            });
        };
        let current: Record<T> = record_from_row(&row)?;
        if let Some(v) = if_version
            && v != current.version
        {
            return Err(StoreError::VersionMismatch {
                entity: T::NAME,
                id: id.to_string(),
                current: current.version,
            });
        }
        let data = change(&current.data)?;
        let mut problems = data.validate();
        problems.extend(T::check_update(&current.data, &data));
        if !problems.is_empty() {
            return Err(StoreError::Invalid(problems));
        }
        check_references(&mut tx, &data).await?;
        let now = now_ms();
        let sets: Vec<String> = T::COLUMNS
            .iter()
            .enumerate()
            .map(|(i, c)| format!("{c} = ${}", i + 3))
            .collect();
        let sql = format!(
            "UPDATE {} SET version = version + 1, updated_ms = $1, {} WHERE id = $2",
            T::TABLE,
            sets.join(", ")
        );
        let q = sqlx::query(&sql).bind(now).bind(id.to_string());
        bind_all(q, data.values())
            .execute(&mut *tx)
            .await
            .map_err(|e| map_write_error(&data, e.into()))?;
        write_links(&mut tx, id, &data).await?;
        Self::audit(&mut tx, actor, "update", T::NAME, &id.to_string()).await?;
        tx.commit().await?;
        Ok(Record {
            id,
            version: current.version + 1,
            created_at: current.created_at,
            updated_at: Timestamp(now),
            data,
        })
    }

    /// Deletes a record (and, by cascade, what belongs to it), if its version is still
    /// `if_version` (when given). A record other records still need is not deleted.
    pub async fn delete<T: Entity>(
        &self,
        actor: &str,
        id: Uuid,
        if_version: Option<i64>,
    ) -> Result<(), StoreError> {
        let mut tx = self.begin_write().await?;
        let version: Option<i64> =
            sqlx::query_scalar(&format!("SELECT version FROM {} WHERE id = $1", T::TABLE))
                .bind(id.to_string())
                .fetch_optional(&mut *tx)
                .await?;
        let Some(version) = version else {
            return Err(StoreError::NotFound {
                entity: T::NAME,
                id: id.to_string(),
            });
        };
        if let Some(v) = if_version
            && v != version
        {
            return Err(StoreError::VersionMismatch {
                entity: T::NAME,
                id: id.to_string(),
                current: version,
            });
        }
        sqlx::query(&format!("DELETE FROM {} WHERE id = $1", T::TABLE))
            .bind(id.to_string())
            .execute(&mut *tx)
            .await
            .map_err(|e| {
                if StoreError::is_foreign_key_violation(&e) {
                    StoreError::StillReferenced(format!(
                        "{} {id} is still referenced by other records",
                        T::NAME
                    ))
                } else {
                    e.into()
                }
            })?;
        Self::audit(&mut tx, actor, "delete", T::NAME, &id.to_string()).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Lists records in creation order, `limit` at a time, after `cursor` (an id returned
    /// as `next_cursor` by the previous page).
    pub async fn list<T: Entity>(
        &self,
        filter: &ListFilter,
        cursor: Option<Uuid>,
        limit: u32,
    ) -> Result<Page<T>, StoreError> {
        let mut w = build_filter::<T>(filter)?;
        if let Some(c) = cursor {
            w.push("id > ?", vec![text(&c.to_string())]);
        }
        let limit = limit.clamp(1, 1000);
        let n = w.vals.len() + 1;
        let sql = format!("{}{} ORDER BY id LIMIT ${n}", select_sql::<T>(), w.sql());
        let mut vals = w.vals;
        vals.push(Val::Int(Some(i64::from(limit) + 1)));
        let rows = bind_all(sqlx::query(&sql), vals)
            .fetch_all(self.pool())
            .await?;
        let mut items = rows
            .iter()
            .map(record_from_row)
            .collect::<Result<Vec<Record<T>>, _>>()?;
        let next_cursor = if items.len() > limit as usize {
            items.truncate(limit as usize);
            items.last().map(|r| r.id.to_string())
        } else {
            None
        };
        Ok(Page { items, next_cursor })
    }

    /// Every record the filter matches, in creation order, following the cursor a page of
    /// 1000 at a time. For collections that stay small (a take's cameras, assets, motions).
    pub async fn list_all<T: Entity>(
        &self,
        filter: &ListFilter,
    ) -> Result<Vec<Record<T>>, StoreError> {
        let mut out = Vec::new();
        let mut cursor = None;
        loop {
            let page = self.list::<T>(filter, cursor, 1000).await?;
            out.extend(page.items);
            match page.next_cursor.and_then(|c| Uuid::parse_str(&c).ok()) {
                Some(c) => cursor = Some(c),
                None => return Ok(out),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placeholders_are_numbered_in_order() {
        let mut w = Where::default();
        w.push("a = ?", vec![text("x")]);
        w.push("(b = ? OR c = ?)", vec![text("y"), text("z")]);
        assert_eq!(w.sql(), " WHERE a = $1 AND (b = $2 OR c = $3)");
        let mut outer = Where::default();
        outer.push("k = ?", vec![text("k")]);
        outer.push_raw(format!("s IN (SELECT id FROM t{})", w.sql()), w.vals);
        assert_eq!(
            outer.sql(),
            " WHERE k = $1 AND s IN (SELECT id FROM t WHERE a = $2 AND (b = $3 OR c = $4))"
        );
        assert_eq!(outer.vals.len(), 4);
    }

    #[test]
    fn like_patterns_escape_wildcards() {
        assert_eq!(like_pattern("50%_A\\b"), "%50\\%\\_a\\\\b%");
    }
}
