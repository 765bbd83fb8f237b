//! tus uploads in flight, and turning a verified blob into an asset of a take.
//!
//! The store keeps what an upload is for (take, camera, kind, declared length and
//! checksum, expiry); the bytes and the durable offset live with the blob store.

use serde::Serialize;
use sqlx::Row;
use utoipa::ToSchema;
use uuid::Uuid;

use crate::entity::{Entity, Record};
use crate::model::{AssetData, AssetKind, Timestamp, check_file_name, is_media_type};
use crate::{FieldError, Store, StoreError, now_ms, put_blob_tx};

/// What a client declares when it creates an upload.
#[derive(Debug, Clone)]
pub struct NewUpload {
    pub take_id: Uuid,
    pub camera_id: Option<Uuid>,
    pub kind: AssetKind,
    pub name: String,
    pub media_type: String,
    pub length: i64,
    /// Expected SHA-256 of the whole file (lowercase hex), when the client knows it.
    pub sha256: Option<String>,
    /// The client's `Upload-Metadata`, kept as given.
    pub metadata: serde_json::Value,
    pub expires_ms: i64,
}

/// An upload in flight (or finished, then `asset_id` is set).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Upload {
    pub id: Uuid,
    pub take_id: Uuid,
    pub camera_id: Option<Uuid>,
    pub kind: AssetKind,
    pub name: String,
    pub media_type: String,
    pub length: i64,
    pub sha256: Option<String>,
    pub asset_id: Option<Uuid>,
    pub expires_at: Timestamp,
    pub created_at: Timestamp,
}

const UPLOAD_COLUMNS: &str = "id, take_id, camera_id, kind, name, media_type, length, sha256, asset_id, expires_ms, created_ms";

fn parse_uuid(s: &str) -> Result<Uuid, StoreError> {
    Uuid::parse_str(s).map_err(|e| StoreError::Corrupt {
        table: "uploads",
        detail: e.to_string(),
    })
}

fn upload_from_row(row: &sqlx::any::AnyRow) -> Result<Upload, StoreError> {
    let opt_uuid = |col: &str| -> Result<Option<Uuid>, StoreError> {
        row.try_get::<Option<String>, _>(col)?
            .as_deref()
            .map(parse_uuid)
            .transpose()
    };
    Ok(Upload {
        id: parse_uuid(&row.try_get::<String, _>("id")?)?,
        take_id: parse_uuid(&row.try_get::<String, _>("take_id")?)?,
        camera_id: opt_uuid("camera_id")?,
        kind: row
            .try_get::<String, _>("kind")?
            .parse()
            .map_err(|detail| StoreError::Corrupt {
                table: "uploads",
                detail,
            })?,
        name: row.try_get("name")?,
        media_type: row.try_get("media_type")?,
        length: row.try_get("length")?,
        sha256: row.try_get("sha256")?,
        asset_id: opt_uuid("asset_id")?,
        expires_at: Timestamp(row.try_get("expires_ms")?),
        created_at: Timestamp(row.try_get("created_ms")?),
    })
}

impl Store {
    /// Registers a new upload after checking what it will become: the take (and camera of
    /// that take) must exist and no asset of the take may already have its name.
    pub async fn create_upload(&self, actor: &str, new: NewUpload) -> Result<Upload, StoreError> {
        let mut problems = Vec::new();
        check_file_name(&mut problems, "/name", &new.name);
        if !is_media_type(&new.media_type) {
            problems.push(FieldError::new(
                "/media_type",
                "must be a media type such as video/mp4",
            ));
        }
        if new.length < 0 {
            problems.push(FieldError::new("/length", "must not be negative"));
        }
        if !problems.is_empty() {
            return Err(StoreError::Invalid(problems));
        }
        let mut tx = self.begin_write().await?;
        let take: Option<i64> = sqlx::query_scalar("SELECT 1 FROM takes WHERE id = $1")
            .bind(new.take_id.to_string())
            .fetch_optional(&mut *tx)
            .await?;
        if take.is_none() {
            return Err(StoreError::invalid(
                "/take_id",
                format!("take {} does not exist", new.take_id),
            ));
        }
        if let Some(cam) = new.camera_id {
            let found: Option<i64> =
                sqlx::query_scalar("SELECT 1 FROM cameras WHERE id = $1 AND take_id = $2")
                    .bind(cam.to_string())
                    .bind(new.take_id.to_string())
                    .fetch_optional(&mut *tx)
                    .await?;
            if found.is_none() {
                return Err(StoreError::invalid(
                    "/camera_id",
                    format!("camera {cam} does not exist in take {}", new.take_id),
                ));
            }
        }
        let clash: Option<i64> =
            sqlx::query_scalar("SELECT 1 FROM assets WHERE take_id = $1 AND name = $2")
                .bind(new.take_id.to_string())
                .bind(&new.name)
                .fetch_optional(&mut *tx)
                .await?;
        if clash.is_some() {
            return Err(StoreError::Conflict(format!(
                "take {} already has an asset named `{}`",
                new.take_id, new.name
            )));
        }
        let id = Uuid::now_v7();
        let now = now_ms();
        sqlx::query(
            "INSERT INTO uploads (id, take_id, camera_id, kind, name, media_type, length, sha256, metadata, \
             expires_ms, created_ms) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11)",
        )
        .bind(id.to_string())
        .bind(new.take_id.to_string())
        .bind(new.camera_id.map(|c| c.to_string()))
        .bind(new.kind.to_string())
        .bind(&new.name)
        .bind(&new.media_type)
        .bind(new.length)
        .bind(new.sha256.clone())
        .bind(new.metadata.to_string())
        .bind(new.expires_ms)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        Self::audit(&mut tx, actor, "create", "upload", &id.to_string()).await?;
        tx.commit().await?;
        Ok(Upload {
            id,
            take_id: new.take_id,
            camera_id: new.camera_id,
            kind: new.kind,
            name: new.name,
            media_type: new.media_type,
            length: new.length,
            sha256: new.sha256,
            asset_id: None,
            expires_at: Timestamp(new.expires_ms),
            created_at: Timestamp(now),
        })
    }

    pub async fn get_upload(&self, id: Uuid) -> Result<Upload, StoreError> {
        let row = sqlx::query(&format!(
            "SELECT {UPLOAD_COLUMNS} FROM uploads WHERE id = $1"
        ))
        .bind(id.to_string())
        .fetch_optional(self.pool())
        .await?;
        match row {
            Some(row) => upload_from_row(&row),
            None => Err(StoreError::NotFound {
                entity: "upload",
                id: id.to_string(),
            }),
        }
    }

    pub async fn delete_upload(&self, actor: &str, id: Uuid) -> Result<(), StoreError> {
        let mut tx = self.begin_write().await?;
        let n = sqlx::query("DELETE FROM uploads WHERE id = $1")
            .bind(id.to_string())
            .execute(&mut *tx)
            .await?
            .rows_affected();
        if n == 0 {
            return Err(StoreError::NotFound {
                entity: "upload",
                id: id.to_string(),
            });
        }
        Self::audit(&mut tx, actor, "delete", "upload", &id.to_string()).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Unfinished uploads whose expiry has passed.
    pub async fn expired_uploads(&self, now_ms: i64) -> Result<Vec<Uuid>, StoreError> {
        let ids: Vec<String> = sqlx::query_scalar(
            "SELECT id FROM uploads WHERE expires_ms < $1 AND asset_id IS NULL ORDER BY id",
        )
        .bind(now_ms)
        .fetch_all(self.pool())
        .await?;
        ids.iter().map(|s| parse_uuid(s)).collect()
    }

    /// Records the finished upload's verified blob and creates its asset, in one
    /// transaction. Idempotent: a second call returns the asset made by the first.
    pub async fn complete_upload(
        &self,
        actor: &str,
        id: Uuid,
        sha256: &str,
        size: i64,
    ) -> Result<Record<AssetData>, StoreError> {
        let upload = self.get_upload(id).await?;
        if let Some(asset) = upload.asset_id {
            return self.get(asset).await;
        }
        // The client's own file name, if it sent one, is kept as metadata.
        let metadata: String = sqlx::query_scalar("SELECT metadata FROM uploads WHERE id = $1")
            .bind(id.to_string())
            .fetch_one(self.pool())
            .await?;
        let original_name = serde_json::from_str::<serde_json::Value>(&metadata)
            .ok()
            .and_then(|m| {
                m.get("filename")
                    .and_then(|f| f.as_str())
                    .map(str::to_owned)
            })
            .filter(|f| !f.is_empty() && f.len() <= 1024 && !f.contains('\0'));
        let data = AssetData {
            take_id: upload.take_id,
            camera_id: upload.camera_id,
            kind: upload.kind,
            name: upload.name,
            sha256: sha256.to_owned(),
            media_type: upload.media_type,
            size,
            original_name,
        };
        let problems = data.validate();
        if !problems.is_empty() {
            return Err(StoreError::Invalid(problems));
        }
        let mut tx = self.begin_write().await?;
        // Another request may have completed it since we looked.
        let done: Option<Option<String>> =
            sqlx::query_scalar("SELECT asset_id FROM uploads WHERE id = $1")
                .bind(id.to_string())
                .fetch_optional(&mut *tx)
                .await?;
        match done {
            None => {
                return Err(StoreError::NotFound {
                    entity: "upload",
                    id: id.to_string(),
                });
            }
            Some(Some(asset)) => {
                drop(tx);
                return self.get(parse_uuid(&asset)?).await;
            }
            Some(None) => {}
        }
        put_blob_tx(&mut tx, sha256, size).await?;
        let record = Self::insert_tx(&mut tx, actor, data).await?;
        let woken = self.enqueue_follow_up(&mut tx, actor, &record).await?;
        sqlx::query("UPDATE uploads SET asset_id = $1 WHERE id = $2")
            .bind(record.id.to_string())
            .bind(id.to_string())
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        self.wake_local(woken);
        Ok(record)
    }

    /// Creates an asset whose blob was just stored (the small-file `PUT`). If the take
    /// already has an asset of that name with the same content, that asset is returned
    /// (a retried PUT is harmless) with `false`; different content is a conflict.
    pub async fn put_asset(
        &self,
        actor: &str,
        data: AssetData,
    ) -> Result<(Record<AssetData>, bool), StoreError> {
        let problems = data.validate();
        if !problems.is_empty() {
            return Err(StoreError::Invalid(problems));
        }
        let mut tx = self.begin_write().await?;
        let existing: Option<String> =
            sqlx::query_scalar("SELECT id FROM assets WHERE take_id = $1 AND name = $2")
                .bind(data.take_id.to_string())
                .bind(&data.name)
                .fetch_optional(&mut *tx)
                .await?;
        if let Some(existing) = existing {
            drop(tx);
            let record: Record<AssetData> = self.get(parse_uuid(&existing)?).await?;
            return if record.data.sha256 == data.sha256 {
                Ok((record, false))
            } else {
                Err(StoreError::Conflict(format!(
                    "take {} already has an asset named `{}` with other content; delete it first",
                    data.take_id, data.name
                )))
            };
        }
        put_blob_tx(&mut tx, &data.sha256, data.size).await?;
        let record = Self::insert_tx(&mut tx, actor, data).await?;
        let woken = self.enqueue_follow_up(&mut tx, actor, &record).await?;
        tx.commit().await?;
        self.wake_local(woken);
        Ok((record, true))
    }

    /// Enqueues what a new asset needs, in the transaction that creates it: a mocap asset is
    /// imported into a motion, a calibration into the take's cameras.
    async fn enqueue_follow_up(
        &self,
        tx: &mut sqlx::Transaction<'static, sqlx::Any>,
        actor: &str,
        asset: &Record<AssetData>,
    ) -> Result<usize, StoreError> {
        if matches!(asset.data.kind, AssetKind::Mocap | AssetKind::Calibration) {
            self.enqueue_tx(
                tx,
                actor,
                crate::jobs::import_job(asset.id, asset.data.take_id, &asset.data.sha256),
            )
            .await?;
            return Ok(1);
        }
        Ok(0)
    }
}
