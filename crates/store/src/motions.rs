//! Motions made by jobs: stored under the result key of the job that made them, so that a
//! re-run after a crash, or a second import of the same asset, rewrites one row.

use uuid::Uuid;

use crate::entity::Record;
use crate::model::MotionInfo;
use crate::{Store, StoreError, put_blob_tx};

impl Store {
    /// Records a motion whose JSON blob was just stored: creates it, or replaces the motion
    /// made earlier under the same `source_key` (keeping its id).
    pub async fn put_motion(
        &self,
        actor: &str,
        data: MotionInfo,
    ) -> Result<Record<MotionInfo>, StoreError> {
        // Two PostgreSQL transactions may both find no row and both insert; the second then
        // fails on the unique key and is retried once, finding the first one's row.
        let mut attempt = 0;
        loop {
            attempt += 1;
            match self.put_motion_once(actor, data.clone()).await {
                Err(StoreError::Conflict(_)) if attempt < 2 => continue,
                other => return other,
            }
        }
    }

    async fn put_motion_once(
        &self,
        actor: &str,
        data: MotionInfo,
    ) -> Result<Record<MotionInfo>, StoreError> {
        let mut tx = self.begin_write().await?;
        put_blob_tx(&mut tx, &data.sha256, data.size).await?;
        let existing: Option<String> =
            sqlx::query_scalar("SELECT id FROM motions WHERE source_key = $1")
                .bind(&data.source_key)
                .fetch_optional(&mut *tx)
                .await?;
        let record = match existing {
            None => Self::insert_tx(&mut tx, actor, data).await?,
            Some(id) => {
                let id = Uuid::parse_str(&id).map_err(|e| StoreError::Corrupt {
                    table: "motions",
                    detail: e.to_string(),
                })?;
                Self::replace_tx(&mut tx, actor, id, data).await?
            }
        };
        tx.commit().await?;
        Ok(record)
    }

    /// The motion made under `source_key`, if there is one.
    pub async fn motion_by_source_key(
        &self,
        source_key: &str,
    ) -> Result<Option<Record<MotionInfo>>, StoreError> {
        let id: Option<String> = sqlx::query_scalar("SELECT id FROM motions WHERE source_key = $1")
            .bind(source_key)
            .fetch_optional(self.pool())
            .await?;
        match id {
            None => Ok(None),
            Some(id) => {
                let id = Uuid::parse_str(&id).map_err(|e| StoreError::Corrupt {
                    table: "motions",
                    detail: e.to_string(),
                })?;
                self.get(id).await.map(Some)
            }
        }
    }
}

impl Store {
    /// Creates or replaces cameras of a take by name, in one transaction (a calibration import:
    /// a camera the take already has under that name gets the new calibration, keeping its id).
    pub async fn put_cameras(
        &self,
        actor: &str,
        cameras: Vec<crate::model::CameraData>,
    ) -> Result<Vec<Record<crate::model::CameraData>>, StoreError> {
        use crate::entity::Entity as _;
        let mut problems = Vec::new();
        for (i, c) in cameras.iter().enumerate() {
            problems.extend(c.validate().into_iter().map(|mut p| {
                p.path = format!("/cameras/{i}{}", p.path);
                p
            }));
        }
        if !problems.is_empty() {
            return Err(StoreError::Invalid(problems));
        }
        let mut tx = self.begin_write().await?;
        let mut out = Vec::with_capacity(cameras.len());
        for c in cameras {
            let existing: Option<String> =
                sqlx::query_scalar("SELECT id FROM cameras WHERE take_id = $1 AND name = $2")
                    .bind(c.take_id.to_string())
                    .bind(&c.name)
                    .fetch_optional(&mut *tx)
                    .await?;
            out.push(match existing {
                None => Self::insert_tx(&mut tx, actor, c).await?,
                Some(id) => {
                    let id = Uuid::parse_str(&id).map_err(|e| StoreError::Corrupt {
                        table: "cameras",
                        detail: e.to_string(),
                    })?;
                    Self::replace_tx(&mut tx, actor, id, c).await?
                }
            });
        }
        tx.commit().await?;
        Ok(out)
    }
}
