//! The webhook sender: posts due job-end events from the outbox, signed, and logs each
//! attempt. The events themselves are written by the store in the transaction that ends a job
//! (`store::webhooks`); this task only sends them, so any number of `serve` processes can run
//! it on one database (a delivery is claimed under a lease, like a job).
//!
//! Each POST carries `Orchesis-Signature: t=<unix seconds>,v1=<hex>`, where the hex is
//! HMAC-SHA256 with the webhook's secret over `<t>.<body>` (the decimal timestamp, a dot, and
//! the exact body bytes). Receivers check it and the timestamp's age, and drop repeats by the
//! event id (`Orchesis-Event-Id`, also `id` in the body): delivery is at least once.

use std::time::Duration;

use hmac::{Hmac, Mac};
use sha2::Sha256;
use store::Store;
use store::model::Timestamp;
use store::webhooks::{AttemptOutcome, ClaimedDelivery, DeliveryState};
use tokio::sync::watch;

/// The header carrying the signature.
pub const SIGNATURE_HEADER: &str = "Orchesis-Signature";

/// How the sender behaves; from `serve`'s `--webhook-…` flags.
#[derive(Debug, Clone)]
pub struct SenderConfig {
    /// Attempts per event before it is marked failed.
    pub max_attempts: i64,
    /// Delay after the first failed attempt; doubles each time (with jitter) up to `retry_max`.
    pub retry_base: Duration,
    pub retry_max: Duration,
    /// Time allowed for one POST, connect to last byte of the answer's head.
    pub timeout: Duration,
    /// Longest wait before looking for due events again (others may be queued by other
    /// processes, which cannot wake this one).
    pub poll: Duration,
    /// Events posted at the same time, so one slow receiver does not hold up the others.
    pub concurrency: usize,
}

impl Default for SenderConfig {
    fn default() -> Self {
        Self {
            max_attempts: 8,
            retry_base: Duration::from_secs(10),
            retry_max: Duration::from_secs(3600),
            timeout: Duration::from_secs(10),
            poll: Duration::from_secs(1),
            concurrency: 4,
        }
    }
}

/// `t=<timestamp_secs>,v1=<hex HMAC-SHA256(secret, "<timestamp_secs>.<body>")>`.
pub fn signature(secret: &[u8], timestamp_secs: i64, body: &[u8]) -> String {
    // HMAC accepts keys of any length, so `new_from_slice` cannot fail here.
    let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(secret)
        .unwrap_or_else(|_| unreachable!("HMAC takes keys of any length"));
    mac.update(timestamp_secs.to_string().as_bytes());
    mac.update(b".");
    mac.update(body);
    format!(
        "t={timestamp_secs},v1={}",
        hex::encode(mac.finalize().into_bytes())
    )
}

/// An error and its causes on one line, without the URL (which may carry a receiver's own
/// token in its query and is shown to admins in the webhook listing, not in logs).
fn describe(err: reqwest::Error) -> String {
    let err = err.without_url();
    let mut text = err.to_string();
    let mut source = std::error::Error::source(&err);
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}

/// Posts one claimed event and records the attempt.
async fn deliver(
    client: reqwest::Client,
    store: Store,
    owner: String,
    config: SenderConfig,
    delivery: ClaimedDelivery,
) {
    let attempt = delivery.attempts + 1;
    let started_ms = store::now_ms();
    let mut body = delivery.payload.clone();
    if let Some(obj) = body.as_object_mut() {
        obj.insert("attempt".into(), attempt.into());
        obj.insert(
            "delivered_at".into(),
            serde_json::to_value(Timestamp(started_ms)).unwrap_or_default(),
        );
    }
    let bytes = serde_json::to_vec(&body).unwrap_or_default();
    let signed = signature(
        delivery.secret.expose().as_bytes(),
        started_ms / 1000,
        &bytes,
    );
    let sent = client
        .post(&delivery.url)
        .header(reqwest::header::CONTENT_TYPE, "application/json")
        .header(SIGNATURE_HEADER, signed)
        .header("Orchesis-Event-Id", delivery.id.to_string())
        .header("Orchesis-Event", &delivery.event)
        .header("Orchesis-Delivery-Attempt", attempt.to_string())
        .body(bytes)
        .send()
        .await;
    let (status_code, error) = match sent {
        Ok(r) if r.status().is_success() => (Some(r.status().as_u16()), None),
        Ok(r) => (
            Some(r.status().as_u16()),
            Some(format!("the receiver answered {}", r.status())),
        ),
        Err(e) => (e.status().map(|s| s.as_u16()), Some(describe(e))),
    };
    let outcome = AttemptOutcome {
        status_code,
        error,
        started_ms,
        finished_ms: store::now_ms(),
    };
    let retry_ms = store::jobs::backoff_delay_ms(
        attempt,
        config.retry_base.as_millis() as i64,
        config.retry_max.as_millis() as i64,
        rand::random(),
    );
    match store
        .record_attempt(&delivery, &owner, &outcome, config.max_attempts, retry_ms)
        .await
    {
        Ok(Some(DeliveryState::Delivered)) => tracing::info!(
            webhook = %delivery.webhook_id, event = %delivery.id, attempt, status = ?status_code,
            "webhook delivered"
        ),
        Ok(Some(state)) => tracing::warn!(
            webhook = %delivery.webhook_id, event = %delivery.id, attempt,
            error = outcome.error.as_deref().unwrap_or(""),
            will_retry = state == DeliveryState::Pending,
            "webhook delivery failed"
        ),
        Ok(None) => tracing::info!(
            webhook = %delivery.webhook_id, event = %delivery.id,
            "webhook attempt not recorded: the webhook was deleted or the lease lost"
        ),
        Err(e) => {
            tracing::warn!(error = %e, event = %delivery.id, "recording a webhook attempt failed")
        }
    }
}

/// Sends due events until `shutdown` turns true; then lets posts in flight finish within
/// their timeout (a post cut off there is sent again by whoever claims it next).
pub async fn run_sender(
    store: Store,
    config: SenderConfig,
    mut shutdown: watch::Receiver<bool>,
) -> anyhow::Result<()> {
    let client = reqwest::Client::builder()
        .timeout(config.timeout)
        // A redirect is an answer, not a delivery: following it could post signed events to a
        // host nobody registered.
        .redirect(reqwest::redirect::Policy::none())
        .user_agent(concat!("orchesis/", env!("CARGO_PKG_VERSION")))
        .build()?;
    let owner = format!(
        "pid{}-webhooks-{}",
        std::process::id(),
        uuid::Uuid::new_v4().simple()
    );
    // Long enough for one post and its bookkeeping; a sender that dies loses its claims
    // after this.
    let lease_ms = (config.timeout + Duration::from_secs(30)).as_millis() as i64;
    let concurrency = config.concurrency.max(1);
    let mut tasks = tokio::task::JoinSet::new();
    loop {
        if *shutdown.borrow() {
            break;
        }
        let mut queue_empty = false;
        while tasks.len() < concurrency {
            match store.claim_delivery(&owner, lease_ms).await {
                Ok(Some(d)) => {
                    tasks.spawn(deliver(
                        client.clone(),
                        store.clone(),
                        owner.clone(),
                        config.clone(),
                        d,
                    ));
                }
                Ok(None) => {
                    queue_empty = true;
                    break;
                }
                Err(e) => {
                    tracing::warn!(error = %e, "claiming a webhook delivery failed");
                    queue_empty = true;
                    break;
                }
            }
        }
        let wait = if queue_empty {
            match store.next_delivery_due().await {
                Ok(Some(due)) => {
                    let ms = (due - store::now_ms()).clamp(10, config.poll.as_millis() as i64);
                    Duration::from_millis(ms as u64)
                }
                _ => config.poll,
            }
        } else {
            config.poll
        };
        tokio::select! {
            _ = shutdown.changed() => {}
            Some(_) = tasks.join_next(), if !tasks.is_empty() => {}
            () = tokio::time::sleep(wait) => {}
        }
    }
    if tokio::time::timeout(config.timeout + Duration::from_secs(1), async {
        while tasks.join_next().await.is_some() {}
    })
    .await
    .is_err()
    {
        tasks.abort_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signature_matches_openssl() {
        // HMAC-SHA256 of "1700000000.{}" with key "secret", computed independently with
        // `printf '1700000000.{}' | openssl dgst -sha256 -hmac secret`.
        assert_eq!(
            signature(b"secret", 1_700_000_000, b"{}"),
            "t=1700000000,v1=b8569b78799ff9e3cbff0fc2d63a33a2b57f3282abd07c37ae5e8e7d79a5f163"
        );
    }
}
