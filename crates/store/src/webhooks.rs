//! Webhooks: registered callbacks, the outbox of job-end events and the delivery log.
//!
//! When a job ends (succeeded, failed, dead, cancelled), [`record_job_end`] inserts one
//! delivery row per matching webhook *in the transaction that ends the job*, so an event
//! exists exactly when the end does, whatever process dies afterwards. A sender (the server's
//! delivery task) claims a due delivery under a lease, exactly as workers claim jobs, posts
//! it, and records the attempt; a failed attempt is retried after a backoff until the
//! sender's attempt limit. Delivery is therefore at least once: a sender that dies between
//! posting and recording leaves the lease to expire and the event is posted again, under the
//! same event id. This module knows nothing of HTTP: it stores, it does not send.

use std::collections::BTreeSet;
use std::fmt;

use rand::RngCore;
use serde::Serialize;
use sqlx::Row;
use utoipa::ToSchema;
use uuid::Uuid;

use crate::jobs::{JOB_COLUMNS, JobState, job_from_row};
use crate::model::Timestamp;
use crate::{Backend, Store, StoreError, now_ms};

/// Results larger than this (as JSON text) are left out of the event; the receiver fetches
/// them from `/api/v1/jobs/{id}/result`. Keeps outbox rows and posts small.
const MAX_INLINE_RESULT_BYTES: usize = 64 * 1024;
const MAX_URL_BYTES: usize = 2048;

/// A registered webhook as listed: never its secret.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Webhook {
    pub id: Uuid,
    /// Where events are POSTed (http or https).
    pub url: String,
    /// Only jobs enqueued by this token, if set.
    pub token_id: Option<Uuid>,
    /// Only jobs whose inputs include a blob of an asset in this session, if set.
    pub session_id: Option<Uuid>,
    pub description: Option<String>,
    pub created_at: Timestamp,
    /// Deliveries by state.
    pub deliveries: DeliveryCounts,
}

/// How many of a webhook's events are in each state.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, ToSchema)]
pub struct DeliveryCounts {
    pub pending: i64,
    pub delivered: i64,
    pub failed: i64,
}

/// What an admin registers.
#[derive(Debug, Clone, Default)]
pub struct NewWebhook {
    pub url: String,
    /// The shared secret; generated when absent.
    pub secret: Option<String>,
    pub token_id: Option<Uuid>,
    pub session_id: Option<Uuid>,
    pub description: Option<String>,
}

/// A webhook's signing secret. `Debug` does not print it.
#[derive(Clone)]
pub struct WebhookSecret(String);

impl WebhookSecret {
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for WebhookSecret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("WebhookSecret(***)")
    }
}

/// A freshly registered webhook and its secret (shown this once).
#[derive(Debug, Clone)]
pub struct CreatedWebhook {
    pub webhook: Webhook,
    pub secret: WebhookSecret,
}

/// Where one event is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum DeliveryState {
    /// Not yet accepted by the receiver; will be (re)tried.
    Pending,
    /// The receiver answered 2xx.
    Delivered,
    /// Every attempt failed; no more will be made.
    Failed,
}

impl DeliveryState {
    fn as_str(self) -> &'static str {
        match self {
            Self::Pending => "pending",
            Self::Delivered => "delivered",
            Self::Failed => "failed",
        }
    }

    fn parse(s: &str) -> Result<Self, StoreError> {
        match s {
            "pending" => Ok(Self::Pending),
            "delivered" => Ok(Self::Delivered),
            "failed" => Ok(Self::Failed),
            other => Err(corrupt(format!("unknown delivery state `{other}`"))),
        }
    }
}

/// A due delivery claimed by a sender, with what it needs to post it.
#[derive(Debug, Clone)]
pub struct ClaimedDelivery {
    /// The event id: the same on every attempt, so receivers can drop duplicates.
    pub id: Uuid,
    pub webhook_id: Uuid,
    pub job_id: Uuid,
    /// `job.succeeded`, `job.failed`, `job.dead` or `job.cancelled`.
    pub event: String,
    /// The event body, without the per-attempt fields (`attempt`, `delivered_at`).
    pub payload: serde_json::Value,
    /// Attempts made before this one.
    pub attempts: i64,
    pub url: String,
    pub secret: WebhookSecret,
}

/// What one attempt to post an event came to.
#[derive(Debug, Clone)]
pub struct AttemptOutcome {
    /// The receiver's status code, if it answered.
    pub status_code: Option<u16>,
    /// Why the attempt failed (transport error or non-2xx), if it did.
    pub error: Option<String>,
    pub started_ms: i64,
    pub finished_ms: i64,
}

impl AttemptOutcome {
    pub fn succeeded(&self) -> bool {
        self.error.is_none() && self.status_code.is_some_and(|s| (200..300).contains(&s))
    }
}

/// One line of a webhook's delivery log: one attempt to post one event.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct DeliveryAttempt {
    /// Id of this attempt (sorts by time; the `cursor` of the next page).
    pub id: Uuid,
    /// The event id (the `id` in the posted body and the `Orchesis-Event-Id` header).
    pub delivery_id: Uuid,
    pub job_id: Uuid,
    pub event: String,
    /// 1 for the first attempt at this event.
    pub attempt: i64,
    /// The receiver's status code; absent when it could not be reached.
    pub status_code: Option<i64>,
    pub error: Option<String>,
    pub started_at: Timestamp,
    pub finished_at: Timestamp,
    /// The event's state now.
    pub delivery_state: DeliveryState,
}

fn corrupt(detail: impl fmt::Display) -> StoreError {
    StoreError::Corrupt {
        table: "webhooks",
        detail: detail.to_string(),
    }
}

fn parse_id(s: &str) -> Result<Uuid, StoreError> {
    Uuid::parse_str(s).map_err(corrupt)
}

fn parse_opt_id(s: Option<String>) -> Result<Option<Uuid>, StoreError> {
    s.as_deref().map(parse_id).transpose()
}

/// Checks a callback URL: absolute http or https with a host, no credentials (they would be
/// shown in listings), no fragment, at most 2 KiB.
pub fn validate_url(raw: &str) -> Result<(), StoreError> {
    let bad = |m: &str| StoreError::invalid("/url", m);
    if raw.len() > MAX_URL_BYTES {
        return Err(bad("must be at most 2048 bytes"));
    }
    let url = url::Url::parse(raw).map_err(|e| bad(&format!("is not an absolute URL: {e}")))?;
    if !matches!(url.scheme(), "http" | "https") {
        return Err(bad(&format!(
            "must use http or https, not `{}`",
            url.scheme()
        )));
    }
    if url.host_str().is_none_or(str::is_empty) {
        return Err(bad("must name a host"));
    }
    if !url.username().is_empty() || url.password().is_some() {
        return Err(bad(
            "must not carry credentials; the receiver checks the signature instead",
        ));
    }
    if url.fragment().is_some() {
        return Err(bad("must not have a #fragment"));
    }
    Ok(())
}

fn validate_secret(secret: &str) -> Result<(), StoreError> {
    if !(16..=256).contains(&secret.len()) || !secret.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(StoreError::invalid(
            "/secret",
            "must be 16 to 256 printable ASCII characters without spaces",
        ));
    }
    Ok(())
}

fn new_secret() -> String {
    use base64::Engine;
    let mut bytes = [0u8; 32];
    rand::rngs::OsRng.fill_bytes(&mut bytes);
    format!(
        "whsec_{}",
        base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(bytes)
    )
}

const WEBHOOK_COLUMNS: &str = "w.id, w.url, w.token_id, w.session_id, w.description, w.created_ms, \
    (SELECT COUNT(*) FROM webhook_deliveries d WHERE d.webhook_id = w.id AND d.state = 'pending') AS n_pending, \
    (SELECT COUNT(*) FROM webhook_deliveries d WHERE d.webhook_id = w.id AND d.state = 'delivered') AS n_delivered, \
    (SELECT COUNT(*) FROM webhook_deliveries d WHERE d.webhook_id = w.id AND d.state = 'failed') AS n_failed";

fn webhook_from_row(row: &sqlx::any::AnyRow) -> Result<Webhook, StoreError> {
    Ok(Webhook {
        id: parse_id(&row.try_get::<String, _>("id")?)?,
        url: row.try_get("url")?,
        token_id: parse_opt_id(row.try_get("token_id")?)?,
        session_id: parse_opt_id(row.try_get("session_id")?)?,
        description: row.try_get("description")?,
        created_at: Timestamp(row.try_get("created_ms")?),
        deliveries: DeliveryCounts {
            pending: row.try_get("n_pending")?,
            delivered: row.try_get("n_delivered")?,
            failed: row.try_get("n_failed")?,
        },
    })
}

impl Store {
    /// Registers a webhook. The secret (the one given, or a new random one) is returned this
    /// once; listings never include it.
    pub async fn create_webhook(
        &self,
        actor: &str,
        new: NewWebhook,
    ) -> Result<CreatedWebhook, StoreError> {
        let mut problems = Vec::new();
        if let Err(StoreError::Invalid(mut e)) = validate_url(&new.url) {
            problems.append(&mut e);
        }
        if let Some(secret) = &new.secret
            && let Err(StoreError::Invalid(mut e)) = validate_secret(secret)
        {
            problems.append(&mut e);
        }
        if let Some(d) = &new.description
            && (d.len() > 1000 || d.contains('\0'))
        {
            problems.push(crate::FieldError::new(
                "/description",
                "must be at most 1000 bytes, without NUL",
            ));
        }
        let mut tx = self.begin_write().await?;
        if let Some(token) = new.token_id {
            let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM tokens WHERE id = $1")
                .bind(token.to_string())
                .fetch_one(&mut *tx)
                .await?;
            if n == 0 {
                problems.push(crate::FieldError::new(
                    "/token_id",
                    format!("token {token} does not exist"),
                ));
            }
        }
        if let Some(session) = new.session_id {
            let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM sessions WHERE id = $1")
                .bind(session.to_string())
                .fetch_one(&mut *tx)
                .await?;
            if n == 0 {
                problems.push(crate::FieldError::new(
                    "/session_id",
                    format!("session {session} does not exist"),
                ));
            }
        }
        if !problems.is_empty() {
            return Err(StoreError::Invalid(problems));
        }
        let secret = new.secret.unwrap_or_else(new_secret);
        let id = Uuid::now_v7();
        sqlx::query(
            "INSERT INTO webhooks (id, url, secret, token_id, session_id, description, created_by, created_ms) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        )
        .bind(id.to_string())
        .bind(&new.url)
        .bind(&secret)
        .bind(new.token_id.map(|t| t.to_string()))
        .bind(new.session_id.map(|s| s.to_string()))
        .bind(new.description)
        .bind(actor)
        .bind(now_ms())
        .execute(&mut *tx)
        .await?;
        Self::audit(&mut tx, actor, "create", "webhook", &id.to_string()).await?;
        tx.commit().await?;
        Ok(CreatedWebhook {
            webhook: self.get_webhook(id).await?,
            secret: WebhookSecret(secret),
        })
    }

    pub async fn list_webhooks(&self) -> Result<Vec<Webhook>, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT {WEBHOOK_COLUMNS} FROM webhooks w ORDER BY w.id"
        ))
        .fetch_all(self.pool())
        .await?;
        rows.iter().map(webhook_from_row).collect()
    }

    pub async fn get_webhook(&self, id: Uuid) -> Result<Webhook, StoreError> {
        let row = sqlx::query(&format!(
            "SELECT {WEBHOOK_COLUMNS} FROM webhooks w WHERE w.id = $1"
        ))
        .bind(id.to_string())
        .fetch_optional(self.pool())
        .await?;
        match row {
            Some(r) => webhook_from_row(&r),
            None => Err(StoreError::NotFound {
                entity: "webhook",
                id: id.to_string(),
            }),
        }
    }

    /// Removes a webhook with its pending events and its delivery log.
    pub async fn delete_webhook(&self, actor: &str, id: Uuid) -> Result<(), StoreError> {
        let mut tx = self.begin_write().await?;
        // Children first: the cascade would do it, but SQLite enforces it only with
        // foreign keys on, and this keeps both backends' behaviour visibly the same.
        sqlx::query("DELETE FROM webhook_attempts WHERE webhook_id = $1")
            .bind(id.to_string())
            .execute(&mut *tx)
            .await?;
        sqlx::query("DELETE FROM webhook_deliveries WHERE webhook_id = $1")
            .bind(id.to_string())
            .execute(&mut *tx)
            .await?;
        let n = sqlx::query("DELETE FROM webhooks WHERE id = $1")
            .bind(id.to_string())
            .execute(&mut *tx)
            .await?
            .rows_affected();
        if n == 0 {
            return Err(StoreError::NotFound {
                entity: "webhook",
                id: id.to_string(),
            });
        }
        Self::audit(&mut tx, actor, "delete", "webhook", &id.to_string()).await?;
        tx.commit().await?;
        Ok(())
    }

    /// A webhook's delivery log, oldest attempt first, after `cursor` (an attempt id).
    pub async fn webhook_attempts(
        &self,
        webhook: Uuid,
        cursor: Option<Uuid>,
        limit: u32,
    ) -> Result<Vec<DeliveryAttempt>, StoreError> {
        // Fails with NotFound for an unknown webhook rather than answering an empty log.
        self.get_webhook(webhook).await?;
        let rows = sqlx::query(
            "SELECT a.id, a.delivery_id, d.job_id, d.event, a.attempt, a.status_code, a.error, a.started_ms, \
             a.finished_ms, d.state FROM webhook_attempts a JOIN webhook_deliveries d ON d.id = a.delivery_id \
             WHERE a.webhook_id = $1 AND a.id > $2 ORDER BY a.id LIMIT $3",
        )
        .bind(webhook.to_string())
        .bind(cursor.map(|c| c.to_string()).unwrap_or_default())
        .bind(i64::from(limit.clamp(1, 1000)))
        .fetch_all(self.pool())
        .await?;
        rows.iter()
            .map(|r| {
                Ok(DeliveryAttempt {
                    id: parse_id(&r.try_get::<String, _>("id")?)?,
                    delivery_id: parse_id(&r.try_get::<String, _>("delivery_id")?)?,
                    job_id: parse_id(&r.try_get::<String, _>("job_id")?)?,
                    event: r.try_get("event")?,
                    attempt: r.try_get("attempt")?,
                    status_code: r.try_get("status_code")?,
                    error: r.try_get("error")?,
                    started_at: Timestamp(r.try_get("started_ms")?),
                    finished_at: Timestamp(r.try_get("finished_ms")?),
                    delivery_state: DeliveryState::parse(&r.try_get::<String, _>("state")?)?,
                })
            })
            .collect()
    }

    /// Claims the oldest due delivery for `owner` under a lease of `lease_ms`, if any. As
    /// with job claims, one statement: `FOR UPDATE SKIP LOCKED` on PostgreSQL, `BEGIN
    /// IMMEDIATE` on SQLite. An expired lease (its sender died) makes the delivery due again.
    pub async fn claim_delivery(
        &self,
        owner: &str,
        lease_ms: i64,
    ) -> Result<Option<ClaimedDelivery>, StoreError> {
        let now = now_ms();
        let lock = match self.backend() {
            Backend::Postgres => "FOR UPDATE SKIP LOCKED",
            Backend::Sqlite => "",
        };
        let sql = format!(
            "UPDATE webhook_deliveries SET lease_owner = $1, lease_expires_ms = $2, updated_ms = $3 \
             WHERE state = 'pending' AND id = (SELECT id FROM webhook_deliveries WHERE state = 'pending' \
             AND next_attempt_ms <= $4 AND (lease_expires_ms IS NULL OR lease_expires_ms < $5) \
             ORDER BY next_attempt_ms, id LIMIT 1 {lock}) \
             RETURNING id, webhook_id, job_id, event, payload, attempts"
        );
        let mut tx = self.begin_write().await?;
        let Some(row) = sqlx::query(&sql)
            .bind(owner)
            .bind(now + lease_ms)
            .bind(now)
            .bind(now)
            .bind(now)
            .fetch_optional(&mut *tx)
            .await?
        else {
            tx.commit().await?;
            return Ok(None);
        };
        let webhook_id: String = row.try_get("webhook_id")?;
        let (url, secret): (String, String) =
            sqlx::query_as("SELECT url, secret FROM webhooks WHERE id = $1")
                .bind(&webhook_id)
                .fetch_one(&mut *tx)
                .await?;
        tx.commit().await?;
        Ok(Some(ClaimedDelivery {
            id: parse_id(&row.try_get::<String, _>("id")?)?,
            webhook_id: parse_id(&webhook_id)?,
            job_id: parse_id(&row.try_get::<String, _>("job_id")?)?,
            event: row.try_get("event")?,
            payload: serde_json::from_str(&row.try_get::<String, _>("payload")?)
                .map_err(corrupt)?,
            attempts: row.try_get("attempts")?,
            url,
            secret: WebhookSecret(secret),
        }))
    }

    /// Logs one attempt at `delivery` and moves it on: `delivered` on success, `failed` once
    /// `max_attempts` attempts have failed, otherwise due again after `retry_delay_ms`.
    /// Returns the new state, or `None` if `owner` no longer held the lease or the webhook
    /// was deleted meanwhile (then nothing is recorded).
    pub async fn record_attempt(
        &self,
        delivery: &ClaimedDelivery,
        owner: &str,
        outcome: &AttemptOutcome,
        max_attempts: i64,
        retry_delay_ms: i64,
    ) -> Result<Option<DeliveryState>, StoreError> {
        let now = now_ms();
        let attempt = delivery.attempts + 1;
        let state = if outcome.succeeded() {
            DeliveryState::Delivered
        } else if attempt >= max_attempts {
            DeliveryState::Failed
        } else {
            DeliveryState::Pending
        };
        let mut tx = self.begin_write().await?;
        let n = sqlx::query(
            "UPDATE webhook_deliveries SET state = $1, attempts = $2, next_attempt_ms = $3, lease_owner = NULL, \
             lease_expires_ms = NULL, updated_ms = $4, finished_ms = $5 \
             WHERE id = $6 AND lease_owner = $7 AND state = 'pending'",
        )
        .bind(state.as_str())
        .bind(attempt)
        .bind(now + retry_delay_ms.max(0))
        .bind(now)
        .bind((state != DeliveryState::Pending).then_some(now))
        .bind(delivery.id.to_string())
        .bind(owner)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if n == 0 {
            tx.commit().await?;
            return Ok(None);
        }
        let error: Option<String> = outcome
            .error
            .as_ref()
            .map(|e| e.chars().take(2000).collect());
        sqlx::query(
            "INSERT INTO webhook_attempts (id, delivery_id, webhook_id, attempt, status_code, error, started_ms, \
             finished_ms) VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        )
        .bind(Uuid::now_v7().to_string())
        .bind(delivery.id.to_string())
        .bind(delivery.webhook_id.to_string())
        .bind(attempt)
        .bind(outcome.status_code.map(i64::from))
        .bind(error)
        .bind(outcome.started_ms)
        .bind(outcome.finished_ms)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Some(state))
    }

    /// When the next pending delivery falls due (ms since the epoch), if any is pending.
    pub async fn next_delivery_due(&self) -> Result<Option<i64>, StoreError> {
        // MIN over BIGINT stays BIGINT on PostgreSQL (unlike SUM), so Any decodes it.
        let due: Option<i64> = sqlx::query_scalar(
            "SELECT MIN(CASE WHEN lease_expires_ms IS NOT NULL AND lease_expires_ms > next_attempt_ms \
             THEN lease_expires_ms ELSE next_attempt_ms END) FROM webhook_deliveries WHERE state = 'pending'",
        )
        .fetch_one(self.pool())
        .await?;
        Ok(due)
    }
}

/// Queues one event per matching webhook for job `job_id`, which has just ended inside `tx`.
/// Called by the job queue from the transaction that ends the job (the outbox): the event
/// commits with the end, or neither does.
pub(crate) async fn record_job_end(
    tx: &mut sqlx::Transaction<'static, sqlx::Any>,
    job_id: Uuid,
) -> Result<(), StoreError> {
    let hooks: Vec<(String, Option<String>, Option<String>)> =
        sqlx::query_as("SELECT id, token_id, session_id FROM webhooks ORDER BY id")
            .fetch_all(&mut **tx)
            .await?;
    if hooks.is_empty() {
        return Ok(());
    }
    let row = sqlx::query(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1"))
        .bind(job_id.to_string())
        .fetch_one(&mut **tx)
        .await?;
    let job = job_from_row(&row)?;
    let event = match job.state {
        JobState::Succeeded => "job.succeeded",
        JobState::Failed => "job.failed",
        JobState::Dead => "job.dead",
        JobState::Cancelled => "job.cancelled",
        // Not an end: nothing to tell.
        JobState::Queued | JobState::Running => return Ok(()),
    };

    // Who enqueued the job is in the audit log (the jobs table does not keep it).
    let creator: Option<String> = if hooks.iter().any(|h| h.1.is_some()) {
        sqlx::query_scalar(
            "SELECT actor FROM audit_log WHERE entity = 'job' AND entity_id = $1 AND action = 'create' \
             ORDER BY seq LIMIT 1",
        )
        .bind(job_id.to_string())
        .fetch_optional(&mut **tx)
        .await?
    } else {
        None
    };
    // Sessions the job's inputs belong to: inputs are content hashes of assets.
    let mut sessions = BTreeSet::new();
    if hooks.iter().any(|h| h.2.is_some()) {
        for input in &job.inputs {
            let found: Vec<String> = sqlx::query_scalar(
                "SELECT DISTINCT t.session_id FROM assets a JOIN takes t ON t.id = a.take_id WHERE a.sha256 = $1",
            )
            .bind(input)
            .fetch_all(&mut **tx)
            .await?;
            sessions.extend(found);
        }
    }

    let mut job_json = serde_json::to_value(&job).map_err(corrupt)?;
    if job.state == JobState::Succeeded {
        let data: Option<String> =
            sqlx::query_scalar("SELECT data FROM job_results WHERE key = $1")
                .bind(&job.result_key)
                .fetch_optional(&mut **tx)
                .await?;
        if let (Some(data), Some(obj)) = (data, job_json.as_object_mut()) {
            if data.len() <= MAX_INLINE_RESULT_BYTES {
                let value: serde_json::Value = serde_json::from_str(&data).map_err(corrupt)?;
                obj.insert("result".into(), value);
            } else {
                obj.insert("result_omitted".into(), serde_json::Value::Bool(true));
            }
        }
    }
    let now = now_ms();
    for (hook_id, token, session) in hooks {
        if token.is_some() && token != creator {
            continue;
        }
        if let Some(s) = &session
            && !sessions.contains(s)
        {
            continue;
        }
        let id = Uuid::now_v7();
        let payload = serde_json::json!({
            "id": id,
            "type": event,
            "webhook_id": hook_id,
            "created_at": Timestamp(now),
            "job": job_json,
        });
        sqlx::query(
            "INSERT INTO webhook_deliveries (id, webhook_id, job_id, event, payload, state, attempts, \
             next_attempt_ms, created_ms, updated_ms) VALUES ($1, $2, $3, $4, $5, 'pending', 0, $6, $7, $8)",
        )
        .bind(id.to_string())
        .bind(&hook_id)
        .bind(job_id.to_string())
        .bind(event)
        .bind(payload.to_string())
        .bind(now)
        .bind(now)
        .bind(now)
        .execute(&mut **tx)
        .await?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_are_checked() {
        for ok in [
            "http://127.0.0.1:9000/hook",
            "https://studio.example/orchesis?x=1",
        ] {
            validate_url(ok).unwrap();
        }
        for bad in [
            "ftp://example.org/x",
            "file:///etc/passwd",
            "not a url",
            "/relative",
            "https://user:pw@example.org/",
            "https://example.org/#frag",
        ] {
            assert!(
                matches!(validate_url(bad), Err(StoreError::Invalid(_))),
                "{bad}"
            );
        }
    }

    #[test]
    fn secrets_are_checked_and_redacted() {
        assert!(validate_secret("short").is_err());
        assert!(validate_secret("has a space in it....").is_err());
        validate_secret("0123456789abcdef").unwrap();
        let s = new_secret();
        validate_secret(&s).unwrap();
        assert_eq!(
            format!("{:?}", WebhookSecret(s)),
            "WebhookSecret(***)",
            "Debug never prints a secret"
        );
    }
}
