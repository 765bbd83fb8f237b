//! Scores as the search index needs them: each motion's token streams (opaque bytes to the store;
//! `laban::Tokens` reads them), written with the score in one transaction, and the metadata filters
//! a search may apply. Every server builds its own in-memory index from these rows; the
//! [`ScoreStamp`] tells it cheaply whether anything changed since it last looked.

use std::collections::HashSet;

use sqlx::Row;
use uuid::Uuid;

use crate::entity::Record;
use crate::model::MotionInfo;
use crate::{Store, StoreError, put_blob_tx};

/// Changes whenever a score's tokens are added, replaced or removed (by a motion's deletion too):
/// the row count and the highest write sequence number, which is never reused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ScoreStamp {
    /// Rows.
    pub count: i64,
    /// Highest `seq`.
    pub max_seq: i64,
}

/// Metadata conditions of a search; every given one must hold.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MotionFilter {
    /// A performer of the take's session, by id or name (case-insensitive).
    pub performer: Option<String>,
    /// The session's work, by id or title (case-insensitive).
    pub work: Option<String>,
    /// Part of the work's tradition or genre (case-insensitive), e.g. `huaihua`.
    pub tradition: Option<String>,
    /// Sessions on or after this date (`YYYY-MM-DD`).
    pub date_from: Option<String>,
    /// Sessions on or before this date.
    pub date_to: Option<String>,
}

impl MotionFilter {
    /// Whether no condition is set.
    pub fn is_empty(&self) -> bool {
        *self == MotionFilter::default()
    }
}

fn corrupt(e: impl std::fmt::Display) -> StoreError {
    StoreError::Corrupt {
        table: "score_tokens",
        detail: e.to_string(),
    }
}

impl Store {
    /// Records the Labanotation score of motion `id` (a blob just stored) and its search tokens,
    /// replacing any earlier ones, in one transaction.
    pub async fn set_motion_score(
        &self,
        actor: &str,
        id: Uuid,
        sha256: &str,
        size: i64,
        tokens: &[u8],
    ) -> Result<Record<MotionInfo>, StoreError> {
        let mut tx = self.begin_write().await?;
        put_blob_tx(&mut tx, sha256, size).await?;
        let n = sqlx::query(
            "UPDATE motions SET score_sha256 = $1, version = version + 1, updated_ms = $2 WHERE id = $3",
        )
        .bind(sha256)
        .bind(crate::now_ms())
        .bind(id.to_string())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if n == 0 {
            return Err(StoreError::NotFound {
                entity: "motion",
                id: id.to_string(),
            });
        }
        // The counter row serialises concurrent writers on PostgreSQL for the length of this short
        // transaction; that is what makes seq grow with every write.
        let seq: i64 = sqlx::query_scalar(
            "INSERT INTO counters (name, value) VALUES ('score_tokens', 1) \
             ON CONFLICT (name) DO UPDATE SET value = counters.value + 1 RETURNING value",
        )
        .fetch_one(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO score_tokens (motion_id, seq, tokens) VALUES ($1, $2, $3) \
             ON CONFLICT (motion_id) DO UPDATE SET seq = excluded.seq, tokens = excluded.tokens",
        )
        .bind(id.to_string())
        .bind(seq)
        .bind(tokens.to_vec())
        .execute(&mut *tx)
        .await?;
        Self::audit(&mut tx, actor, "score", "motion", &id.to_string()).await?;
        tx.commit().await?;
        self.get(id).await
    }

    /// The current [`ScoreStamp`].
    pub async fn score_stamp(&self) -> Result<ScoreStamp, StoreError> {
        let row = sqlx::query("SELECT COUNT(*), COALESCE(MAX(seq), 0) FROM score_tokens")
            .fetch_one(self.pool())
            .await?;
        Ok(ScoreStamp {
            count: row.try_get(0)?,
            max_seq: row.try_get(1)?,
        })
    }

    /// Every motion with search tokens and the sequence number of its last write.
    pub async fn score_seqs(&self) -> Result<Vec<(Uuid, i64)>, StoreError> {
        let rows = sqlx::query("SELECT motion_id, seq FROM score_tokens")
            .fetch_all(self.pool())
            .await?;
        rows.iter()
            .map(|r| {
                let id: String = r.try_get(0)?;
                Ok((Uuid::parse_str(&id).map_err(corrupt)?, r.try_get(1)?))
            })
            .collect()
    }

    /// The tokens of the given motions (those that have them): (id, seq, bytes).
    pub async fn score_tokens(
        &self,
        ids: &[Uuid],
    ) -> Result<Vec<(Uuid, i64, Vec<u8>)>, StoreError> {
        let mut out = Vec::with_capacity(ids.len());
        for chunk in ids.chunks(500) {
            let marks: Vec<String> = (1..=chunk.len()).map(|i| format!("${i}")).collect();
            let sql = format!(
                "SELECT motion_id, seq, tokens FROM score_tokens WHERE motion_id IN ({})",
                marks.join(", ")
            );
            let mut q = sqlx::query(&sql);
            for id in chunk {
                q = q.bind(id.to_string());
            }
            for r in q.fetch_all(self.pool()).await? {
                let id: String = r.try_get(0)?;
                out.push((
                    Uuid::parse_str(&id).map_err(corrupt)?,
                    r.try_get(1)?,
                    r.try_get(2)?,
                ));
            }
        }
        Ok(out)
    }

    /// The motions whose take's session satisfies every condition of `filter`.
    pub async fn motions_matching(
        &self,
        filter: &MotionFilter,
    ) -> Result<HashSet<Uuid>, StoreError> {
        let mut sql = String::from(
            "SELECT m.id FROM motions m JOIN takes t ON t.id = m.take_id \
             JOIN sessions s ON s.id = t.session_id LEFT JOIN works w ON w.id = s.work_id WHERE 1 = 1",
        );
        let mut binds: Vec<String> = Vec::new();
        let arg = |binds: &mut Vec<String>, v: &str| {
            binds.push(v.to_owned());
            format!("${}", binds.len())
        };
        if let Some(p) = &filter.performer {
            let a = arg(&mut binds, p);
            let b = arg(&mut binds, &p.to_lowercase());
            sql.push_str(&format!(
                " AND EXISTS (SELECT 1 FROM session_performers sp JOIN performers p \
                 ON p.id = sp.performer_id WHERE sp.session_id = s.id \
                 AND (p.id = {a} OR LOWER(p.name) = {b}))"
            ));
        }
        if let Some(w) = &filter.work {
            let a = arg(&mut binds, w);
            let b = arg(&mut binds, &w.to_lowercase());
            sql.push_str(&format!(" AND (w.id = {a} OR LOWER(w.title) = {b})"));
        }
        if let Some(t) = &filter.tradition {
            let a = arg(&mut binds, &format!("%{}%", t.to_lowercase()));
            sql.push_str(&format!(
                " AND (LOWER(w.tradition) LIKE {a} OR LOWER(w.genre) LIKE {a})"
            ));
        }
        if let Some(d) = &filter.date_from {
            let a = arg(&mut binds, d);
            sql.push_str(&format!(" AND s.date >= {a}"));
        }
        if let Some(d) = &filter.date_to {
            let a = arg(&mut binds, d);
            sql.push_str(&format!(" AND s.date <= {a}"));
        }
        let mut q = sqlx::query(&sql);
        for b in &binds {
            q = q.bind(b.clone());
        }
        let rows = q.fetch_all(self.pool()).await?;
        rows.iter()
            .map(|r| {
                let id: String = r.try_get(0)?;
                Uuid::parse_str(&id).map_err(corrupt)
            })
            .collect()
    }
}
