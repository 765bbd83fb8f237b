//! The webhook outbox's contract, on SQLite and (when `ORCHESIS_TEST_POSTGRES_URL` is set)
//! PostgreSQL: every way a job ends writes its event; claims are exclusive under concurrent
//! senders; leases expire; attempts are owner-checked; attempts run out into `failed`.

use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;

use store::Store;
use store::jobs::{JobKind, JobState, NewJob};
use store::testing::{POSTGRES_URL_VAR, ScratchDb, sqlite_store};
use store::webhooks::{AttemptOutcome, DeliveryState, NewWebhook};

macro_rules! contract {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn sqlite() {
                let dir = tempfile::tempdir().unwrap();
                let store = super::sqlite_store(dir.path()).await.unwrap();
                super::$name(store).await;
            }

            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn postgres() {
                let Ok(url) = std::env::var(super::POSTGRES_URL_VAR) else {
                    eprintln!("{} not set: PostgreSQL webhook test skipped", super::POSTGRES_URL_VAR);
                    return;
                };
                let db = super::ScratchDb::create(&url).await.unwrap();
                let store = super::Store::connect(&db.url).await.unwrap();
                store.migrate().await.unwrap();
                super::$name(store.clone()).await;
                store.close().await;
                db.drop_database().await.unwrap();
            }
        }
    )*};
}

contract!(
    every_job_end_writes_one_event,
    claims_are_exclusive_and_leases_expire,
    attempts_are_owner_checked_and_run_out,
    batch_reports_write_one_event_per_job,
);

async fn hook(store: &Store) -> uuid::Uuid {
    store
        .create_webhook(
            "test",
            NewWebhook {
                url: "http://127.0.0.1:9/hook".into(),
                ..NewWebhook::default()
            },
        )
        .await
        .unwrap()
        .webhook
        .id
}

fn failure() -> AttemptOutcome {
    AttemptOutcome {
        status_code: Some(500),
        error: Some("the receiver answered 500".into()),
        started_ms: store::now_ms(),
        finished_ms: store::now_ms(),
    }
}

/// Claims every due delivery; returns (job id, event) pairs.
async fn drain(store: &Store) -> Vec<(uuid::Uuid, String)> {
    let mut out = Vec::new();
    while let Some(d) = store.claim_delivery("drain", 60_000).await.unwrap() {
        out.push((d.job_id, d.event.clone()));
        let ok = AttemptOutcome {
            status_code: Some(200),
            error: None,
            ..failure()
        };
        store.record_attempt(&d, "drain", &ok, 5, 0).await.unwrap();
    }
    out.sort();
    out
}

async fn every_job_end_writes_one_event(store: Store) {
    // No webhook, no event: ending a job writes nothing.
    let quiet = store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({})))
        .await
        .unwrap();
    let c = store.claim("w", 60_000).await.unwrap().unwrap();
    assert!(
        store
            .complete(c.id, "w", &serde_json::json!({}))
            .await
            .unwrap()
    );
    assert_eq!(store.next_delivery_due().await.unwrap(), None, "{quiet:?}");

    hook(&store).await;
    let mut want = Vec::new();
    // Succeeded.
    let j = store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({"n": 1})))
        .await
        .unwrap();
    let c = store.claim("w", 60_000).await.unwrap().unwrap();
    assert!(
        store
            .complete(c.id, "w", &serde_json::json!({"ok": 1}))
            .await
            .unwrap()
    );
    want.push((j.id, "job.succeeded".to_owned()));
    // Failed for good, and a retry (which is not an end, so no event).
    let j = store
        .enqueue("t", NewJob::new(JobKind::Export, serde_json::json!({})))
        .await
        .unwrap();
    let c = store.claim("w", 60_000).await.unwrap().unwrap();
    assert_eq!(
        store.fail(c.id, "w", "no", 0.5, false).await.unwrap(),
        Some(JobState::Failed)
    );
    want.push((j.id, "job.failed".to_owned()));
    let retried = store
        .enqueue(
            "t",
            NewJob {
                max_attempts: 2,
                ..NewJob::new(JobKind::Noop, serde_json::json!({"n": 2}))
            },
        )
        .await
        .unwrap();
    let c = store.claim("w", 60_000).await.unwrap().unwrap();
    assert_eq!(c.id, retried.id);
    assert_eq!(
        store.fail(c.id, "w", "again", 0.5, true).await.unwrap(),
        Some(JobState::Queued)
    );
    assert_eq!(drain(&store).await, want, "a retry is not an end");
    want.clear();
    // Dead by lease expiry: its worker vanished on its last attempt.
    let dead = store
        .enqueue(
            "t",
            NewJob {
                max_attempts: 1,
                // Claimed before the retried job above, whenever its backoff ends.
                priority: 10,
                ..NewJob::new(JobKind::Noop, serde_json::json!({"n": 3}))
            },
        )
        .await
        .unwrap();
    let c = store.claim("w", 1).await.unwrap().unwrap();
    assert_eq!(c.id, dead.id);
    tokio::time::sleep(Duration::from_millis(20)).await;
    assert_eq!(store.requeue_expired().await.unwrap(), 1);
    assert_eq!(store.get_job(dead.id).await.unwrap().state, JobState::Dead);
    // Cancelled while queued.
    let cancelled = store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({"n": 4})))
        .await
        .unwrap();
    store.cancel_job("t", cancelled.id).await.unwrap();
    let mut want = vec![
        (dead.id, "job.dead".to_owned()),
        (cancelled.id, "job.cancelled".to_owned()),
    ];
    want.sort();
    assert_eq!(drain(&store).await, want);
    assert_eq!(drain(&store).await, vec![], "each end is told once");
}

async fn claims_are_exclusive_and_leases_expire(store: Store) {
    hook(&store).await;
    hook(&store).await;
    for i in 0..10 {
        store
            .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({"i": i})))
            .await
            .unwrap();
        let c = store.claim("w", 60_000).await.unwrap().unwrap();
        store
            .complete(c.id, "w", &serde_json::json!({}))
            .await
            .unwrap();
    }
    // 20 events (10 jobs × 2 webhooks); 8 senders claim at once, holding their leases.
    let claimed = Arc::new(tokio::sync::Mutex::new(Vec::new()));
    let mut tasks = Vec::new();
    for s in 0..8 {
        let (store, claimed) = (store.clone(), claimed.clone());
        tasks.push(tokio::spawn(async move {
            while let Some(d) = store
                .claim_delivery(&format!("sender{s}"), 60_000)
                .await
                .unwrap()
            {
                claimed.lock().await.push(d.id);
            }
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    let claimed = claimed.lock().await.clone();
    let distinct: HashSet<_> = claimed.iter().collect();
    assert_eq!(claimed.len(), 20, "every event claimed");
    assert_eq!(
        distinct.len(),
        20,
        "none claimed twice while its lease is live"
    );

    // An expired lease (its sender died) makes the event claimable again, same event id.
    store
        .enqueue(
            "t",
            NewJob::new(JobKind::Noop, serde_json::json!({"late": 1})),
        )
        .await
        .unwrap();
    let c = store.claim("w", 60_000).await.unwrap().unwrap();
    store
        .complete(c.id, "w", &serde_json::json!({}))
        .await
        .unwrap();
    let first = store.claim_delivery("dies", 1).await.unwrap().unwrap();
    tokio::time::sleep(Duration::from_millis(20)).await;
    // The oldest due event comes first, and the expired claim is due again.
    let again = store.claim_delivery("next", 60_000).await.unwrap().unwrap();
    assert_eq!(again.id, first.id, "the expired claim is taken over");
    // The dead sender's late report is not recorded.
    assert_eq!(
        store
            .record_attempt(&first, "dies", &failure(), 5, 0)
            .await
            .unwrap(),
        None
    );
}

async fn attempts_are_owner_checked_and_run_out(store: Store) {
    let webhook = hook(&store).await;
    store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({})))
        .await
        .unwrap();
    let c = store.claim("w", 60_000).await.unwrap().unwrap();
    store
        .complete(c.id, "w", &serde_json::json!({}))
        .await
        .unwrap();

    let d = store.claim_delivery("s", 60_000).await.unwrap().unwrap();
    assert_eq!(d.attempts, 0);
    assert_eq!(d.payload["type"], "job.succeeded");
    assert_eq!(d.payload["job"]["id"], c.id.to_string());
    // Someone else's report is refused and changes nothing.
    assert_eq!(
        store
            .record_attempt(&d, "intruder", &failure(), 2, 0)
            .await
            .unwrap(),
        None
    );
    assert_eq!(
        store
            .record_attempt(&d, "s", &failure(), 2, 0)
            .await
            .unwrap(),
        Some(DeliveryState::Pending)
    );
    let d = store.claim_delivery("s", 60_000).await.unwrap().unwrap();
    assert_eq!(d.attempts, 1);
    assert_eq!(
        store
            .record_attempt(&d, "s", &failure(), 2, 0)
            .await
            .unwrap(),
        Some(DeliveryState::Failed),
        "two attempts of two"
    );
    assert!(store.claim_delivery("s", 60_000).await.unwrap().is_none());
    let log = store.webhook_attempts(webhook, None, 100).await.unwrap();
    assert_eq!(log.len(), 2);
    assert_eq!(
        log.iter().map(|a| a.attempt).collect::<Vec<_>>(),
        vec![1, 2]
    );
    assert!(
        log.iter()
            .all(|a| a.delivery_state == DeliveryState::Failed)
    );
    let w = store.get_webhook(webhook).await.unwrap();
    assert_eq!((w.deliveries.failed, w.deliveries.pending), (1, 0));
    // Deleting the webhook takes its log with it.
    store.delete_webhook("t", webhook).await.unwrap();
    assert!(store.webhook_attempts(webhook, None, 100).await.is_err());
}

/// A worker's batch reported in one transaction while a webhook is registered: one event
/// per job that succeeded, none for a job whose lease was lost, and the next batch claimed.
async fn batch_reports_write_one_event_per_job(store: Store) {
    hook(&store).await;
    let new = |i: usize| NewJob {
        inputs: vec![format!("b{i}")],
        ..NewJob::new(JobKind::Noop, serde_json::json!({}))
    };
    let jobs = store
        .enqueue_many("t", &(0..6).map(new).collect::<Vec<_>>())
        .await
        .unwrap();
    let batch = store.claim_many("w", 60_000, 3).await.unwrap();
    assert_eq!(batch.len(), 3);
    store.cancel_job("t", batch[2].id).await.unwrap();
    let report: Vec<(uuid::Uuid, serde_json::Value)> = batch
        .iter()
        .map(|j| (j.id, serde_json::json!({"ok": 1})))
        .collect();
    let done = store
        .complete_many_then_claim("w", &report, Some((60_000, 3)))
        .await
        .unwrap();
    assert_eq!(done.succeeded.len(), 2);
    assert_eq!(done.next.len(), 3);
    let mut want = vec![
        (jobs[0].id, "job.succeeded".to_owned()),
        (jobs[1].id, "job.succeeded".to_owned()),
        (jobs[2].id, "job.cancelled".to_owned()),
    ];
    want.sort();
    assert_eq!(drain(&store).await, want);
}
