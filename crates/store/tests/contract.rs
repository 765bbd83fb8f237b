//! The store contract: every test runs against SQLite and, when
//! `ORCHESIS_TEST_POSTGRES_URL` is set, against a fresh PostgreSQL database.

use store::jobs::{JobKind, JobState, NewJob, Progress};
use store::model::{
    AssetData, AssetKind, CameraData, DistortionModel, PerformerData, RigidPose, SessionData,
    TakeData, WorkData,
};
use store::testing::{POSTGRES_URL_VAR, ScratchDb, sqlite_store};
use store::{ListFilter, NewUpload, Scope, Store, StoreError};
use uuid::Uuid;

/// Declares one `#[tokio::test]` per backend for each contract function.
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
                    eprintln!("{} not set: PostgreSQL contract test skipped", super::POSTGRES_URL_VAR);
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
    crud_round_trip,
    versions_and_if_match,
    references_must_exist,
    camera_rules,
    list_filters_and_cursor,
    session_performer_links,
    tokens_lifecycle,
    bootstrap_token_once,
    uploads_become_assets,
    concurrent_writers_never_see_locked,
    audit_log_records_writes,
    migrations_are_idempotent,
    queue_claims_are_exclusive,
    queue_lease_expiry_requeues,
    queue_retries_then_dead_letters,
    queue_cancel,
    queue_results_are_idempotent,
    queue_release_returns_the_job_at_once,
    queue_batches_are_all_or_nothing,
    queue_wakes_local_workers,
    queue_depth_and_result_meta,
    queue_completion_claims_the_next_job,
    queue_batches_claim_and_complete_together,
    job_checkpoints_only_move_forward,
);

fn session(title: &str) -> SessionData {
    SessionData {
        title: title.into(),
        date: Some("2026-03-14".into()),
        place: Some("Huaihua".into()),
        studio: Some("Studio A".into()),
        notes: None,
        work_id: None,
        performer_ids: vec![],
        licence: Some("CC-BY-4.0".into()),
        performer_consent: true,
        embargo_until: None,
    }
}

fn take(session_id: Uuid, name: &str) -> TakeData {
    TakeData {
        session_id,
        name: name.into(),
        fps: Some(60.0),
        frame_count: Some(2460),
        start_timecode: Some("10:00:00:00".into()),
        notes: None,
    }
}

fn camera(take_id: Uuid, name: &str) -> CameraData {
    CameraData {
        take_id,
        name: name.into(),
        width: 1920,
        height: 1080,
        intrinsics: [1400.0, 0.0, 960.0, 0.0, 1400.0, 540.0, 0.0, 0.0, 1.0],
        distortion_model: DistortionModel::BrownConrady,
        distortion: vec![-0.1, 0.01, 0.0, 0.0, 0.0],
        world_from_camera: RigidPose {
            rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            translation: [0.0, -3.0, 1.5],
        },
    }
}

fn field_paths(e: &StoreError) -> Vec<String> {
    match e {
        StoreError::Invalid(fields) => fields.iter().map(|f| f.path.clone()).collect(),
        other => panic!("expected a validation error, got {other:?}"),
    }
}

async fn crud_round_trip(store: Store) {
    let p = store
        .create(
            "t",
            PerformerData {
                name: "Li Wei".into(),
                birth_year: Some(1990),
                notes: None,
            },
        )
        .await
        .unwrap();
    assert_eq!(p.version, 1);
    let got = store.get::<PerformerData>(p.id).await.unwrap();
    assert_eq!(got.data, p.data);
    assert_eq!(got.created_at, p.created_at);

    let updated = store
        .update::<PerformerData>("t", p.id, None, |d| {
            Ok(PerformerData {
                notes: Some("lead".into()),
                ..d.clone()
            })
        })
        .await
        .unwrap();
    assert_eq!(updated.version, 2);
    assert_eq!(
        store
            .get::<PerformerData>(p.id)
            .await
            .unwrap()
            .data
            .notes
            .as_deref(),
        Some("lead")
    );

    store
        .delete::<PerformerData>("t", p.id, None)
        .await
        .unwrap();
    assert!(matches!(
        store.get::<PerformerData>(p.id).await,
        Err(StoreError::NotFound { .. })
    ));
    assert!(matches!(
        store.delete::<PerformerData>("t", p.id, None).await,
        Err(StoreError::NotFound { .. })
    ));

    // Deleting a session cascades to its takes and their cameras.
    let s = store.create("t", session("s")).await.unwrap();
    let t = store.create("t", take(s.id, "take 1")).await.unwrap();
    let c = store.create("t", camera(t.id, "cam01")).await.unwrap();
    store.delete::<SessionData>("t", s.id, None).await.unwrap();
    assert!(matches!(
        store.get::<TakeData>(t.id).await,
        Err(StoreError::NotFound { .. })
    ));
    assert!(matches!(
        store.get::<CameraData>(c.id).await,
        Err(StoreError::NotFound { .. })
    ));
}

async fn versions_and_if_match(store: Store) {
    let w = store
        .create(
            "t",
            WorkData {
                title: "Huaihua Yang Opera".into(),
                choreographer: None,
                tradition: Some("Yang Opera, Huaihua, Hunan".into()),
                genre: Some("opera".into()),
                notes: None,
            },
        )
        .await
        .unwrap();
    let ok = store
        .update::<WorkData>("t", w.id, Some(1), |d| {
            Ok(WorkData {
                genre: Some("xi".into()),
                ..d.clone()
            })
        })
        .await
        .unwrap();
    assert_eq!(ok.version, 2);
    let stale = store
        .update::<WorkData>("t", w.id, Some(1), |d| Ok(d.clone()))
        .await;
    assert!(
        matches!(stale, Err(StoreError::VersionMismatch { current: 2, .. })),
        "{stale:?}"
    );
    assert!(matches!(
        store.delete::<WorkData>("t", w.id, Some(1)).await,
        Err(StoreError::VersionMismatch { .. })
    ));
    store.delete::<WorkData>("t", w.id, Some(2)).await.unwrap();
}

async fn references_must_exist(store: Store) {
    let missing = Uuid::now_v7();
    let err = store
        .create("t", take(missing, "orphan"))
        .await
        .unwrap_err();
    assert_eq!(field_paths(&err), vec!["/session_id"]);
    let mut s = session("refs");
    s.work_id = Some(missing);
    s.performer_ids = vec![missing];
    let err = store.create("t", s).await.unwrap_err();
    assert_eq!(field_paths(&err), vec!["/work_id", "/performer_ids/0"]);

    // A performer who appears in a session cannot be deleted from under it.
    let p = store
        .create(
            "t",
            PerformerData {
                name: "A".into(),
                birth_year: None,
                notes: None,
            },
        )
        .await
        .unwrap();
    let mut s = session("with performer");
    s.performer_ids = vec![p.id];
    store.create("t", s).await.unwrap();
    let err = store
        .delete::<PerformerData>("t", p.id, None)
        .await
        .unwrap_err();
    assert!(matches!(err, StoreError::StillReferenced(_)), "{err:?}");
    assert!(store.get::<PerformerData>(p.id).await.is_ok());
}

async fn camera_rules(store: Store) {
    let s = store.create("t", session("cams")).await.unwrap();
    let t = store.create("t", take(s.id, "t")).await.unwrap();
    store.create("t", camera(t.id, "cam01")).await.unwrap();
    let dup = store.create("t", camera(t.id, "cam01")).await.unwrap_err();
    assert!(
        matches!(dup, StoreError::Conflict(ref m) if m.contains("cam01")),
        "{dup:?}"
    );

    let mut bad = camera(t.id, "cam02");
    bad.intrinsics[0] = -1400.0;
    bad.intrinsics[4] = f64::NAN;
    bad.world_from_camera.rotation[0] = 2.0;
    bad.distortion = vec![0.1];
    let err = store.create("t", bad).await.unwrap_err();
    let paths = field_paths(&err);
    for want in [
        "/intrinsics/0",
        "/intrinsics/4",
        "/distortion",
        "/world_from_camera/rotation",
    ] {
        assert!(
            paths.iter().any(|p| p == want),
            "missing {want} in {paths:?}"
        );
    }
    // An update cannot break the rules either, and the stored camera is unchanged.
    let cams = store
        .list::<CameraData>(
            &ListFilter {
                take: Some(t.id),
                ..Default::default()
            },
            None,
            10,
        )
        .await
        .unwrap();
    let id = cams.items[0].id;
    let err = store
        .update::<CameraData>("t", id, None, |c| {
            Ok(CameraData {
                width: 0,
                ..c.clone()
            })
        })
        .await
        .unwrap_err();
    assert_eq!(field_paths(&err), vec!["/width"]);
    assert_eq!(store.get::<CameraData>(id).await.unwrap().data.width, 1920);
}

async fn list_filters_and_cursor(store: Store) {
    let yang = store
        .create(
            "t",
            WorkData {
                title: "Nuo".into(),
                choreographer: None,
                tradition: Some("Yang Opera, Huaihua, Hunan".into()),
                genre: None,
                notes: None,
            },
        )
        .await
        .unwrap();
    let p = store
        .create(
            "t",
            PerformerData {
                name: "Zhang".into(),
                birth_year: None,
                notes: None,
            },
        )
        .await
        .unwrap();
    let mut ids = Vec::new();
    for i in 0..7 {
        let mut s = session(&format!("session {i}"));
        s.date = Some(format!("2026-01-{:02}", i + 1));
        if i % 2 == 0 {
            s.work_id = Some(yang.id);
            s.performer_ids = vec![p.id];
        }
        if i == 3 {
            s.notes = Some("Rehearsal 100%_done".into());
        }
        ids.push(store.create("t", s).await.unwrap().id);
    }
    // Paging walks every record once, in creation order.
    let mut seen = Vec::new();
    let mut cursor = None;
    loop {
        let page = store
            .list::<SessionData>(&ListFilter::default(), cursor, 3)
            .await
            .unwrap();
        seen.extend(page.items.iter().map(|r| r.id));
        match page.next_cursor {
            Some(c) => cursor = Some(c.parse().unwrap()),
            None => break,
        }
    }
    assert_eq!(seen, ids);

    let by = |f: ListFilter| {
        let store = store.clone();
        async move {
            store
                .list::<SessionData>(&f, None, 100)
                .await
                .unwrap()
                .items
                .len()
        }
    };
    assert_eq!(
        by(ListFilter {
            work: Some(yang.id),
            ..Default::default()
        })
        .await,
        4
    );
    assert_eq!(
        by(ListFilter {
            performer: Some(p.id),
            ..Default::default()
        })
        .await,
        4
    );
    assert_eq!(
        by(ListFilter {
            tradition: Some("huaihua".into()),
            ..Default::default()
        })
        .await,
        4
    );
    assert_eq!(
        by(ListFilter {
            date_from: Some("2026-01-03".into()),
            date_to: Some("2026-01-05".into()),
            ..Default::default()
        })
        .await,
        3
    );
    assert_eq!(
        by(ListFilter {
            q: Some("100%_".into()),
            ..Default::default()
        })
        .await,
        1
    );
    assert_eq!(
        by(ListFilter {
            q: Some("SESSION 6".into()),
            ..Default::default()
        })
        .await,
        1
    );

    // Takes filter through their session.
    for (i, sid) in ids.iter().enumerate() {
        store
            .create("t", take(*sid, &format!("take {i}")))
            .await
            .unwrap();
    }
    let takes = store
        .list::<TakeData>(
            &ListFilter {
                performer: Some(p.id),
                ..Default::default()
            },
            None,
            100,
        )
        .await
        .unwrap();
    assert_eq!(takes.items.len(), 4);
    let takes = store
        .list::<TakeData>(
            &ListFilter {
                session: Some(ids[1]),
                ..Default::default()
            },
            None,
            100,
        )
        .await
        .unwrap();
    assert_eq!(takes.items.len(), 1);
    // A filter that does not apply is refused, not ignored.
    let err = store
        .list::<PerformerData>(
            &ListFilter {
                work: Some(yang.id),
                ..Default::default()
            },
            None,
            10,
        )
        .await
        .unwrap_err();
    assert_eq!(field_paths(&err), vec!["/work"]);
}

async fn session_performer_links(store: Store) {
    let a = store
        .create(
            "t",
            PerformerData {
                name: "A".into(),
                birth_year: None,
                notes: None,
            },
        )
        .await
        .unwrap();
    let b = store
        .create(
            "t",
            PerformerData {
                name: "B".into(),
                birth_year: None,
                notes: None,
            },
        )
        .await
        .unwrap();
    let mut s = session("duet");
    s.performer_ids = vec![a.id, b.id];
    let s = store.create("t", s).await.unwrap();
    let only_b = |f| ListFilter {
        performer: Some(f),
        ..Default::default()
    };
    assert_eq!(
        store
            .list::<SessionData>(&only_b(a.id), None, 10)
            .await
            .unwrap()
            .items
            .len(),
        1
    );
    store
        .update::<SessionData>("t", s.id, None, |d| {
            Ok(SessionData {
                performer_ids: vec![b.id],
                ..d.clone()
            })
        })
        .await
        .unwrap();
    assert_eq!(
        store
            .list::<SessionData>(&only_b(a.id), None, 10)
            .await
            .unwrap()
            .items
            .len(),
        0
    );
    assert_eq!(
        store
            .list::<SessionData>(&only_b(b.id), None, 10)
            .await
            .unwrap()
            .items
            .len(),
        1
    );
    // Now A is free to go.
    store
        .delete::<PerformerData>("t", a.id, None)
        .await
        .unwrap();
}

async fn tokens_lifecycle(store: Store) {
    let new = store
        .create_token("cli", "studio", &[Scope::Upload, Scope::Read])
        .await
        .unwrap();
    assert_eq!(new.token.scopes, vec![Scope::Read, Scope::Upload]);
    let secret = new.secret.expose().to_owned();
    assert!(secret.starts_with("orc_") && secret.len() >= 4 + 43);
    let t = store
        .authenticate(&secret)
        .await
        .unwrap()
        .expect("token authenticates");
    assert_eq!(t.id, new.token.id);
    assert!(
        store
            .authenticate("orc_not-a-token")
            .await
            .unwrap()
            .is_none()
    );
    assert!(
        store
            .authenticate(&format!("{secret}x"))
            .await
            .unwrap()
            .is_none()
    );
    let listed = store.list_tokens().await.unwrap();
    assert_eq!(listed.len(), 1);
    store.revoke_token("cli", new.token.id).await.unwrap();
    assert!(store.authenticate(&secret).await.unwrap().is_none());
    assert!(store.list_tokens().await.unwrap()[0].revoked_at.is_some());
    assert!(matches!(
        store.revoke_token("cli", Uuid::now_v7()).await,
        Err(StoreError::NotFound { .. })
    ));
    assert!(store.create_token("cli", "none", &[]).await.is_err());
}

async fn bootstrap_token_once(store: Store) {
    let (a, b) = tokio::join!(store.bootstrap_admin_token(), store.bootstrap_admin_token());
    let issued: Vec<_> = [a.unwrap(), b.unwrap()].into_iter().flatten().collect();
    assert_eq!(issued.len(), 1, "exactly one bootstrap token");
    assert_eq!(issued[0].token.scopes, vec![Scope::Admin]);
    assert!(store.bootstrap_admin_token().await.unwrap().is_none());
    // Revoking every token does not re-open the bootstrap.
    store.revoke_token("cli", issued[0].token.id).await.unwrap();
    assert!(store.bootstrap_admin_token().await.unwrap().is_none());
}

async fn uploads_become_assets(store: Store) {
    let s = store.create("t", session("up")).await.unwrap();
    let t = store.create("t", take(s.id, "t")).await.unwrap();
    let cam = store.create("t", camera(t.id, "cam01")).await.unwrap();
    let other_take = store.create("t", take(s.id, "t2")).await.unwrap();
    let new = |name: &str, camera_id| NewUpload {
        take_id: t.id,
        camera_id,
        kind: AssetKind::Video,
        name: name.into(),
        media_type: "video/mp4".into(),
        length: 10,
        sha256: None,
        metadata: serde_json::json!({"filename": name}),
        expires_ms: store::now_ms() + 60_000,
    };
    let up = store
        .create_upload("t", new("cam01.mp4", Some(cam.id)))
        .await
        .unwrap();
    let sha = "a".repeat(64);
    let asset = store.complete_upload("t", up.id, &sha, 10).await.unwrap();
    assert_eq!(asset.data.camera_id, Some(cam.id));
    assert_eq!(asset.data.size, 10);
    // Completing twice yields the same asset, not a second one.
    let again = store.complete_upload("t", up.id, &sha, 10).await.unwrap();
    assert_eq!(again.id, asset.id);
    // The name is now taken within the take.
    assert!(matches!(
        store.create_upload("t", new("cam01.mp4", None)).await,
        Err(StoreError::Conflict(_))
    ));
    // A camera of another take is refused.
    let mut wrong = new("x.mp4", Some(cam.id));
    wrong.take_id = other_take.id;
    assert_eq!(
        field_paths(&store.create_upload("t", wrong).await.unwrap_err()),
        vec!["/camera_id"]
    );
    assert_eq!(
        field_paths(
            &store
                .create_upload("t", new("../x", None))
                .await
                .unwrap_err()
        ),
        vec!["/name"]
    );

    // PUT of the same content is idempotent; other content under the name conflicts.
    let data = AssetData {
        take_id: t.id,
        camera_id: None,
        kind: AssetKind::Calibration,
        name: "calibration.toml".into(),
        sha256: "b".repeat(64),
        media_type: "application/toml".into(),
        size: 5,
        original_name: Some("Calib.toml".into()),
    };
    let (first, created) = store.put_asset("t", data.clone()).await.unwrap();
    assert!(created);
    let (second, created) = store.put_asset("t", data.clone()).await.unwrap();
    assert!(!created);
    assert_eq!(first.id, second.id);
    let other = AssetData {
        sha256: "c".repeat(64),
        ..data
    };
    assert!(matches!(
        store.put_asset("t", other).await,
        Err(StoreError::Conflict(_))
    ));
    assert_eq!(store.blob_stats().await.unwrap(), (2, 15));

    // Expiry lists only unfinished uploads past their time.
    let mut stale = new("stale.mp4", None);
    stale.expires_ms = 1;
    let stale = store.create_upload("t", stale).await.unwrap();
    assert_eq!(
        store.expired_uploads(store::now_ms()).await.unwrap(),
        vec![stale.id]
    );
    store.delete_upload("t", stale.id).await.unwrap();
    assert!(
        store
            .expired_uploads(store::now_ms())
            .await
            .unwrap()
            .is_empty()
    );
}

async fn concurrent_writers_never_see_locked(store: Store) {
    let s = store.create("t", session("busy")).await.unwrap();
    let mut tasks = Vec::new();
    for w in 0..8 {
        let store = store.clone();
        tasks.push(tokio::spawn(async move {
            for i in 0..25 {
                let t = store.create("t", take(s.id, &format!("w{w} t{i}"))).await?;
                store
                    .update::<TakeData>("t", t.id, Some(1), |d| {
                        Ok(TakeData {
                            frame_count: Some(i),
                            ..d.clone()
                        })
                    })
                    .await?;
            }
            Ok::<_, StoreError>(())
        }));
    }
    for t in tasks {
        t.await.unwrap().unwrap();
    }
    let all = store
        .list::<TakeData>(
            &ListFilter {
                session: Some(s.id),
                ..Default::default()
            },
            None,
            1000,
        )
        .await
        .unwrap();
    assert_eq!(all.items.len(), 200);
    assert!(all.items.iter().all(|t| t.version == 2));
}

async fn audit_log_records_writes(store: Store) {
    let p = store
        .create(
            "alice",
            PerformerData {
                name: "A".into(),
                birth_year: None,
                notes: None,
            },
        )
        .await
        .unwrap();
    store
        .update::<PerformerData>("bob", p.id, None, |d| Ok(d.clone()))
        .await
        .unwrap();
    store
        .delete::<PerformerData>("carol", p.id, None)
        .await
        .unwrap();
    let log = store.audit_log(10).await.unwrap();
    let got: Vec<(&str, &str)> = log
        .iter()
        .map(|e| (e.actor.as_str(), e.action.as_str()))
        .collect();
    assert_eq!(
        got,
        vec![("carol", "delete"), ("bob", "update"), ("alice", "create")]
    );
    assert!(
        log.iter()
            .all(|e| e.entity == "performer" && e.entity_id == p.id.to_string())
    );
}

async fn migrations_are_idempotent(store: Store) {
    store.migrate().await.unwrap();
    store.ping().await.unwrap();
}

async fn queue_claims_are_exclusive(store: Store) {
    for i in 0..60 {
        store
            .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({"i": i})))
            .await
            .unwrap();
    }
    // 8 claimers race; every job is claimed exactly once while its lease is live.
    let mut tasks = Vec::new();
    for w in 0..8 {
        let store = store.clone();
        tasks.push(tokio::spawn(async move {
            let mut mine = Vec::new();
            while let Some(job) = store.claim(&format!("w{w}"), 60_000).await.unwrap() {
                assert_eq!(job.state, JobState::Running);
                assert_eq!(job.attempts, 1);
                mine.push(job.id);
            }
            mine
        }));
    }
    let mut all = Vec::new();
    for t in tasks {
        all.extend(t.await.unwrap());
    }
    let n = all.len();
    all.sort();
    all.dedup();
    assert_eq!((n, all.len()), (60, 60), "no job claimed twice");
    assert!(store.claim("late", 60_000).await.unwrap().is_none());
}

async fn queue_lease_expiry_requeues(store: Store) {
    let job = store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({})))
        .await
        .unwrap();
    let claimed = store.claim("crashed-worker", 50).await.unwrap().unwrap();
    assert_eq!(claimed.id, job.id);
    // While the lease is live nothing is re-queued and nobody else gets the job.
    assert_eq!(store.requeue_expired().await.unwrap(), 0);
    assert!(store.claim("other", 60_000).await.unwrap().is_none());
    tokio::time::sleep(std::time::Duration::from_millis(80)).await;
    assert_eq!(store.requeue_expired().await.unwrap(), 1);
    // The crashed worker can neither heartbeat nor complete any more.
    assert!(
        !store
            .heartbeat(job.id, "crashed-worker", 1000, &Progress::default())
            .await
            .unwrap()
    );
    let again = store.claim("other", 60_000).await.unwrap().unwrap();
    assert_eq!((again.id, again.attempts), (job.id, 2));
    assert!(
        !store
            .complete(job.id, "crashed-worker", &serde_json::json!(1))
            .await
            .unwrap()
    );
    let progress = Progress {
        done: 5,
        total: 10,
        stage: Some("frames".into()),
        message: None,
    };
    assert!(
        store
            .heartbeat(job.id, "other", 60_000, &progress)
            .await
            .unwrap()
    );
    assert_eq!(store.get_job(job.id).await.unwrap().progress, progress);
    assert!(
        store
            .complete(job.id, "other", &serde_json::json!(2))
            .await
            .unwrap()
    );
    assert_eq!(
        store.get_job(job.id).await.unwrap().state,
        JobState::Succeeded
    );
}

async fn queue_retries_then_dead_letters(store: Store) {
    let mut new = NewJob::new(JobKind::Noop, serde_json::json!({"panic": true}));
    new.max_attempts = 3;
    let job = store.enqueue("t", new).await.unwrap();
    let mut delays = Vec::new();
    for attempt in 1..=3 {
        let claimed = store.claim("w", 60_000).await.unwrap().expect("claimable");
        assert_eq!(claimed.attempts, attempt);
        let before = store::now_ms();
        let state = store
            .fail(job.id, "w", &format!("boom {attempt}"), 0.0, true)
            .await
            .unwrap()
            .unwrap();
        let j = store.get_job(job.id).await.unwrap();
        if attempt < 3 {
            assert_eq!(state, JobState::Queued);
            delays.push(j.run_after.0 - before);
            // Not claimable before its backoff has passed.
            assert!(store.claim("w", 60_000).await.unwrap().is_none());
            sqlx_free_make_runnable(&store, job.id).await;
        } else {
            assert_eq!(state, JobState::Dead);
            assert_eq!(j.last_error.as_deref(), Some("boom 3"));
            assert!(j.finished_at.is_some());
        }
    }
    // Equal jitter with zero randomness: half of 1 s, then half of 2 s.
    assert!((450..=600).contains(&delays[0]), "{delays:?}");
    assert!((950..=1100).contains(&delays[1]), "{delays:?}");
    assert!(
        store.claim("w", 60_000).await.unwrap().is_none(),
        "dead jobs stay dead"
    );
    // An error no retry can fix fails the job at once.
    let job = store
        .enqueue("t", NewJob::new(JobKind::Import, serde_json::json!({})))
        .await
        .unwrap();
    store.claim("w", 60_000).await.unwrap().unwrap();
    let state = store
        .fail(job.id, "w", "unsupported", 0.5, false)
        .await
        .unwrap();
    assert_eq!(state, Some(JobState::Failed));
    assert_eq!(
        store.fail(job.id, "w", "again", 0.5, true).await.unwrap(),
        None,
        "no lease any more"
    );
}

/// Tests cannot wait out real backoffs; re-enqueueing is not the same job, so instead fail
/// with the job's own API and then move time: here we simply wait for the shortest backoff.
async fn sqlx_free_make_runnable(store: &Store, id: uuid::Uuid) {
    loop {
        let j = store.get_job(id).await.unwrap();
        if j.run_after.0 <= store::now_ms() {
            return;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

async fn queue_cancel(store: Store) {
    let queued = store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({"n": 1})))
        .await
        .unwrap();
    let cancelled = store.cancel_job("t", queued.id).await.unwrap();
    assert_eq!(cancelled.state, JobState::Cancelled);
    assert!(store.claim("w", 60_000).await.unwrap().is_none());
    let running = store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({"n": 2})))
        .await
        .unwrap();
    store.claim("w", 60_000).await.unwrap().unwrap();
    store.cancel_job("t", running.id).await.unwrap();
    // The worker learns at its next heartbeat, and cannot complete it.
    assert!(
        !store
            .heartbeat(running.id, "w", 60_000, &Progress::default())
            .await
            .unwrap()
    );
    assert!(
        !store
            .complete(running.id, "w", &serde_json::json!(null))
            .await
            .unwrap()
    );
    assert_eq!(
        store.get_job(running.id).await.unwrap().state,
        JobState::Cancelled
    );
    // Cancelling is idempotent; a finished job cannot be cancelled.
    store.cancel_job("t", running.id).await.unwrap();
    let done = store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({"n": 3})))
        .await
        .unwrap();
    store.claim("w", 60_000).await.unwrap().unwrap();
    store
        .complete(done.id, "w", &serde_json::json!(1))
        .await
        .unwrap();
    assert!(matches!(
        store.cancel_job("t", done.id).await,
        Err(StoreError::Conflict(_))
    ));
}

async fn queue_results_are_idempotent(store: Store) {
    let new = NewJob {
        inputs: vec!["a".repeat(64)],
        ..NewJob::new(JobKind::Noop, serde_json::json!({"x": 1}))
    };
    // A duplicate submission and a re-run after a crash land on one result row.
    let first = store.enqueue("t", new.clone()).await.unwrap();
    let dup = store.enqueue("t", new.clone()).await.unwrap();
    assert_eq!(first.result_key, dup.result_key);
    for id in [first.id, dup.id] {
        let job = store.claim("w", 60_000).await.unwrap().unwrap();
        assert_eq!(job.id, id);
        store
            .complete(id, "w", &serde_json::json!({"from": id.to_string()}))
            .await
            .unwrap();
    }
    // A worker that lost its lease and finishes late writes the same key again, not a new row.
    store
        .complete(first.id, "stale", &serde_json::json!({"from": "stale"}))
        .await
        .unwrap();
    let (_, results) = store.job_counts().await.unwrap();
    assert_eq!(results, 1);
    assert!(store.job_result(&first.result_key).await.unwrap().is_some());
    let other = store
        .enqueue(
            "t",
            NewJob {
                algorithm_version: 2,
                ..new
            },
        )
        .await
        .unwrap();
    assert_ne!(other.result_key, first.result_key);
}

async fn queue_release_returns_the_job_at_once(store: Store) {
    let job = store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({"n": 1})))
        .await
        .unwrap();
    let claimed = store.claim("stopping", 600_000).await.unwrap().unwrap();
    assert_eq!((claimed.id, claimed.attempts), (job.id, 1));
    // Only the lease holder can release.
    assert!(!store.release(job.id, "someone-else").await.unwrap());
    assert!(store.release(job.id, "stopping").await.unwrap());
    let j = store.get_job(job.id).await.unwrap();
    assert_eq!(j.state, JobState::Queued);
    assert_eq!(j.attempts, 0, "a released attempt is not counted");
    assert_eq!((j.lease_owner, j.lease_expires_at), (None, None));
    assert!(j.last_error.is_none());
    // Runnable at once, long before the 10-minute lease would have expired.
    let again = store.claim("other", 60_000).await.unwrap().unwrap();
    assert_eq!((again.id, again.attempts), (job.id, 1));
    // The releasing worker can no longer touch it; a second release is a no-op.
    assert!(!store.release(job.id, "stopping").await.unwrap());
    assert!(
        !store
            .heartbeat(job.id, "stopping", 1000, &Progress::default())
            .await
            .unwrap()
    );
    assert!(
        store
            .complete(job.id, "other", &serde_json::json!(1))
            .await
            .unwrap()
    );
    assert!(
        !store.release(job.id, "other").await.unwrap(),
        "finished jobs stay finished"
    );
    assert_eq!(
        store.get_job(job.id).await.unwrap().state,
        JobState::Succeeded
    );
}

async fn queue_batches_are_all_or_nothing(store: Store) {
    let new = |i: usize| NewJob {
        inputs: vec![format!("in-{i}")],
        ..NewJob::new(JobKind::Noop, serde_json::json!({}))
    };
    let jobs = store
        .enqueue_many("t", &(0..50).map(new).collect::<Vec<_>>())
        .await
        .unwrap();
    assert_eq!(jobs.len(), 50);
    let mut keys: Vec<_> = jobs.iter().map(|j| j.result_key.clone()).collect();
    keys.sort();
    keys.dedup();
    assert_eq!(keys.len(), 50, "distinct inputs, distinct result keys");
    assert!(
        jobs.iter()
            .all(|j| j.state == JobState::Queued && j.attempts == 0)
    );
    // One bad job refuses the whole batch, naming the element.
    let mut bad: Vec<_> = (50..53).map(new).collect();
    bad[1].max_attempts = 0;
    match store.enqueue_many("t", &bad).await {
        Err(StoreError::Invalid(errors)) => assert_eq!(errors[0].path, "/1/max_attempts"),
        other => panic!("expected invalid input, got {other:?}"),
    }
    let too_many: Vec<_> = (0..store::jobs::ENQUEUE_BATCH_MAX + 1).map(new).collect();
    assert!(matches!(
        store.enqueue_many("t", &too_many).await,
        Err(StoreError::Invalid(_))
    ));
    assert!(store.enqueue_many("t", &[]).await.unwrap().is_empty());
    let (states, _) = store.job_counts().await.unwrap();
    assert_eq!(
        states,
        vec![(JobState::Queued, 50)],
        "nothing of the refused batches"
    );
    // Each job of a batch is in the audit log like a single enqueue.
    let audited = store
        .audit_log(1000)
        .await
        .unwrap()
        .into_iter()
        .filter(|e| e.entity == "job" && e.action == "create")
        .count();
    assert_eq!(audited, 50);
}

async fn queue_wakes_local_workers(store: Store) {
    let wake = store.job_wake();
    let within = std::time::Duration::from_secs(2);
    // Nothing is pending before anything happens.
    assert!(
        tokio::time::timeout(std::time::Duration::from_millis(100), wake.notified())
            .await
            .is_err()
    );
    // An enqueue wakes a waiting worker (a clone of the store shares the handle).
    let waiter = tokio::spawn({
        let wake = store.clone().job_wake();
        async move { tokio::time::timeout(within, wake.notified()).await.is_ok() }
    });
    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    let job = store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({})))
        .await
        .unwrap();
    assert!(waiter.await.unwrap(), "enqueue wakes");
    // So do a lease expiry and a release, which make a job runnable now.
    store.claim("w", 30).await.unwrap().unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(60)).await;
    assert_eq!(store.requeue_expired().await.unwrap(), 1);
    assert!(
        tokio::time::timeout(within, wake.notified()).await.is_ok(),
        "expiry wakes"
    );
    store.claim("w", 60_000).await.unwrap().unwrap();
    assert!(store.release(job.id, "w").await.unwrap());
    assert!(
        tokio::time::timeout(within, wake.notified()).await.is_ok(),
        "release wakes"
    );
}

async fn queue_depth_and_result_meta(store: Store) {
    assert!(store.job_depth().await.unwrap().is_empty());
    let a = store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({"a": 1})))
        .await
        .unwrap();
    store
        .enqueue("t", NewJob::new(JobKind::Noop, serde_json::json!({"a": 2})))
        .await
        .unwrap();
    store
        .enqueue("t", NewJob::new(JobKind::Export, serde_json::json!({})))
        .await
        .unwrap();
    let claimed = store.claim("w", 60_000).await.unwrap().unwrap();
    assert_eq!(claimed.id, a.id);
    assert_eq!(
        store.job_depth().await.unwrap(),
        vec![
            (JobState::Queued, JobKind::Export, 1),
            (JobState::Queued, JobKind::Noop, 1),
            (JobState::Running, JobKind::Noop, 1),
        ]
    );
    assert!(
        store
            .job_result_meta(&a.result_key)
            .await
            .unwrap()
            .is_none()
    );
    store
        .complete(a.id, "w", &serde_json::json!({"ok": true}))
        .await
        .unwrap();
    let meta = store.job_result_meta(&a.result_key).await.unwrap().unwrap();
    assert_eq!(meta.job_id, a.id);
    assert_eq!(meta.created_at, meta.updated_at, "written once");
    // A second report of the same result (a late duplicate) shows as a rewrite.
    tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    store
        .complete(a.id, "stale", &serde_json::json!({"ok": true}))
        .await
        .unwrap();
    let again = store.job_result_meta(&a.result_key).await.unwrap().unwrap();
    assert!(again.updated_at.0 > again.created_at.0);
    assert_eq!(again.created_at, meta.created_at);
}

async fn queue_completion_claims_the_next_job(store: Store) {
    let new = |i: usize| NewJob {
        inputs: vec![format!("chain-{i}")],
        ..NewJob::new(JobKind::Noop, serde_json::json!({}))
    };
    let jobs = store
        .enqueue_many("t", &(0..40).map(new).collect::<Vec<_>>())
        .await
        .unwrap();
    // Without a lease for the next job, a completion claims nothing.
    let first = store.claim("solo", 60_000).await.unwrap().unwrap();
    let (ok, next) = store
        .complete_then_claim(first.id, "solo", &serde_json::json!(0), None)
        .await
        .unwrap();
    assert!(ok);
    assert!(next.is_none());
    // 8 workers that claim once and then only through their completions: every job is
    // claimed exactly once, on its first attempt, and ends succeeded with its result.
    let mut tasks = Vec::new();
    for w in 0..8 {
        let store = store.clone();
        tasks.push(tokio::spawn(async move {
            let owner = format!("w{w}");
            let mut mine = Vec::new();
            let mut job = store.claim(&owner, 60_000).await.unwrap();
            while let Some(j) = job {
                assert_eq!((j.state, j.attempts), (JobState::Running, 1));
                assert_eq!(j.lease_owner.as_deref(), Some(owner.as_str()));
                mine.push(j.id);
                let (ok, next) = store
                    .complete_then_claim(j.id, &owner, &serde_json::json!(1), Some(60_000))
                    .await
                    .unwrap();
                assert!(ok);
                job = next;
            }
            mine
        }));
    }
    let mut all = vec![first.id];
    for t in tasks {
        all.extend(t.await.unwrap());
    }
    let n = all.len();
    all.sort();
    all.dedup();
    assert_eq!((n, all.len()), (40, 40), "no job claimed twice");
    let (states, results) = store.job_counts().await.unwrap();
    assert_eq!((states, results), (vec![(JobState::Succeeded, 40)], 40));
    assert!(jobs.iter().all(|j| all.contains(&j.id)));
}

/// PostgreSQL only: a job enqueued through one `Store` (as by another process) is announced
/// to a listener on another, and the announcement survives nothing but a commit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queue_notify_reaches_other_stores_postgres() {
    let Ok(url) = std::env::var(POSTGRES_URL_VAR) else {
        eprintln!("{POSTGRES_URL_VAR} not set: PostgreSQL LISTEN/NOTIFY test skipped");
        return;
    };
    let db = ScratchDb::create(&url).await.unwrap();
    let listening = Store::connect(&db.url).await.unwrap();
    listening.migrate().await.unwrap();
    let other = Store::connect(&db.url).await.unwrap();
    let mut listener = listening
        .listen_jobs()
        .await
        .unwrap()
        .expect("a listener on PostgreSQL");
    let within = std::time::Duration::from_secs(5);
    // A refused (rolled back) enqueue announces nothing.
    let mut bad = NewJob::new(JobKind::Noop, serde_json::json!({}));
    bad.max_attempts = 0;
    let good = NewJob::new(JobKind::Noop, serde_json::json!({}));
    assert!(other.enqueue_many("t", &[good.clone(), bad]).await.is_err());
    assert!(
        tokio::time::timeout(std::time::Duration::from_millis(300), listener.next())
            .await
            .is_err(),
        "nothing announced for a refused batch"
    );
    let started = std::time::Instant::now();
    other.enqueue("t", good).await.unwrap();
    let heard = tokio::time::timeout(within, listener.next())
        .await
        .expect("announced within 5 s")
        .unwrap();
    assert!(heard);
    println!(
        "NOTIFY heard {:.1} ms after enqueue began",
        started.elapsed().as_secs_f64() * 1e3
    );
    // SQLite has no cross-process announcements: the poll covers it.
    let dir = tempfile::tempdir().unwrap();
    assert!(
        sqlite_store(dir.path())
            .await
            .unwrap()
            .listen_jobs()
            .await
            .unwrap()
            .is_none()
    );
    drop(listener);
    listening.close().await;
    other.close().await;
    db.drop_database().await.unwrap();
}

/// A worker's local batch: claimed in one statement, its leases renewed together, the
/// unstarted rest released, its successes reported (and the next batch claimed) in one
/// transaction, with every per-job rule of a single completion.
async fn queue_batches_claim_and_complete_together(store: Store) {
    let new = |i: usize| NewJob {
        inputs: vec![format!("batch-{i}")],
        ..NewJob::new(JobKind::Noop, serde_json::json!({}))
    };
    let jobs = store
        .enqueue_many("t", &(0..60).map(new).collect::<Vec<_>>())
        .await
        .unwrap();
    // One claim of five returns five jobs in claim order, each under its own lease.
    let five = store.claim_many("solo", 60_000, 5).await.unwrap();
    let ids: Vec<Uuid> = five.iter().map(|j| j.id).collect();
    assert_eq!(ids, jobs[..5].iter().map(|j| j.id).collect::<Vec<_>>());
    assert!(
        five.iter()
            .all(|j| j.state == JobState::Running && j.attempts == 1)
    );
    // A cancelled job loses its lease: renewal keeps only the others.
    store.cancel_job("t", ids[4]).await.unwrap();
    let mut kept = store.renew_leases("solo", 60_000, &ids).await.unwrap();
    kept.sort();
    assert_eq!(kept, ids[..4].to_vec());
    assert!(
        store
            .renew_leases("thief", 60_000, &ids)
            .await
            .unwrap()
            .is_empty()
    );
    // The two not started go back, runnable at once and their attempt not counted.
    assert_eq!(store.release_many("solo", &ids[2..4]).await.unwrap(), 2);
    assert_eq!(store.get_job(ids[2]).await.unwrap().attempts, 0);
    // A missing job fails the whole report: nothing written, nothing claimed.
    let missing = Uuid::now_v7();
    let err = store
        .complete_many_then_claim(
            "solo",
            &[
                (ids[0], serde_json::json!(0)),
                (missing, serde_json::json!(0)),
            ],
            Some((60_000, 3)),
        )
        .await
        .unwrap_err();
    assert!(matches!(err, StoreError::NotFound { .. }), "{err:?}");
    assert_eq!(
        store.get_job(ids[0]).await.unwrap().state,
        JobState::Running
    );
    assert_eq!(store.job_result(&jobs[0].result_key).await.unwrap(), None);
    // Success is per job: the cancelled one keeps its state but its result is stored.
    let done = store
        .complete_many_then_claim(
            "solo",
            &[
                (ids[0], serde_json::json!(0)),
                (ids[1], serde_json::json!(1)),
                (ids[4], serde_json::json!(4)),
            ],
            Some((60_000, 3)),
        )
        .await
        .unwrap();
    let mut succeeded = done.succeeded.clone();
    succeeded.sort();
    assert_eq!(succeeded, ids[..2].to_vec());
    assert_eq!(
        store.get_job(ids[4]).await.unwrap().state,
        JobState::Cancelled
    );
    assert_eq!(
        store.job_result(&jobs[4].result_key).await.unwrap(),
        Some(serde_json::json!(4))
    );
    // The next batch starts with the released jobs (they come first by id).
    let next: Vec<Uuid> = done.next.iter().map(|j| j.id).collect();
    assert_eq!(next, vec![ids[2], ids[3], jobs[5].id]);
    assert!(done.next.iter().all(|j| j.attempts == 1));
    let mut all: Vec<Uuid> = ids[..2].iter().chain(&ids[4..5]).copied().collect();
    let mut first = done.next;
    // 8 workers claiming in batches of 5 and then only through their reports: every job is
    // claimed exactly once, on its first attempt.
    let mut tasks = Vec::new();
    for w in 0..8 {
        let store = store.clone();
        let mut batch = if w == 0 {
            std::mem::take(&mut first)
        } else {
            Vec::new()
        };
        tasks.push(tokio::spawn(async move {
            let owner = if w == 0 {
                "solo".to_owned()
            } else {
                format!("w{w}")
            };
            if batch.is_empty() {
                batch = store.claim_many(&owner, 60_000, 5).await.unwrap();
            }
            let mut mine = Vec::new();
            while !batch.is_empty() {
                for j in &batch {
                    assert_eq!((j.state, j.attempts), (JobState::Running, 1));
                    assert_eq!(j.lease_owner.as_deref(), Some(owner.as_str()));
                }
                let report: Vec<(Uuid, serde_json::Value)> =
                    batch.iter().map(|j| (j.id, serde_json::json!(1))).collect();
                let done = store
                    .complete_many_then_claim(&owner, &report, Some((60_000, 5)))
                    .await
                    .unwrap();
                assert_eq!(done.succeeded.len(), batch.len());
                mine.extend(batch.iter().map(|j| j.id));
                batch = done.next;
            }
            mine
        }));
    }
    for t in tasks {
        all.extend(t.await.unwrap());
    }
    let n = all.len();
    all.sort();
    all.dedup();
    assert_eq!((n, all.len()), (60, 60), "no job claimed twice");
    let (states, results) = store.job_counts().await.unwrap();
    assert_eq!(
        (states, results),
        (
            vec![(JobState::Cancelled, 1), (JobState::Succeeded, 59)],
            60
        )
    );
    // Two jobs with one result key (a duplicate submission) in one report: one row.
    let twins = store
        .enqueue_many("t", &[new(1000), new(1000)])
        .await
        .unwrap();
    let both = store.claim_many("solo", 60_000, 5).await.unwrap();
    assert_eq!(both.len(), 2);
    let done = store
        .complete_many_then_claim(
            "solo",
            &[
                (twins[0].id, serde_json::json!("a")),
                (twins[1].id, serde_json::json!("a")),
            ],
            None,
        )
        .await
        .unwrap();
    assert_eq!(done.succeeded.len(), 2);
    assert!(done.next.is_empty());
    assert_eq!(store.job_counts().await.unwrap().1, 61);
}

async fn job_checkpoints_only_move_forward(store: Store) {
    let key = "k".repeat(64);
    let (a, b) = (Uuid::now_v7(), Uuid::now_v7());
    assert!(store.checkpoint(&key).await.unwrap().is_none());
    assert!(
        store
            .put_checkpoint(&key, a, 30, &serde_json::json!({"chunks": ["x"]}))
            .await
            .unwrap()
    );
    assert!(
        store
            .put_checkpoint(&key, b, 60, &serde_json::json!({"chunks": ["x", "y"]}))
            .await
            .unwrap()
    );
    // A late writer (a run that lost its lease) cannot take it back, nor write it again.
    for done in [30, 60] {
        assert!(
            !store
                .put_checkpoint(&key, a, done, &serde_json::json!({"late": true}))
                .await
                .unwrap()
        );
    }
    let c = store.checkpoint(&key).await.unwrap().unwrap();
    assert_eq!((c.job_id, c.done), (b, 60));
    assert_eq!(c.data, serde_json::json!({"chunks": ["x", "y"]}));
    assert!(store.checkpoint(&"o".repeat(64)).await.unwrap().is_none());
    assert!(store.delete_checkpoint(&key).await.unwrap());
    assert!(!store.delete_checkpoint(&key).await.unwrap());
    assert!(store.checkpoint(&key).await.unwrap().is_none());
    // After a delete the key starts again from anywhere.
    assert!(
        store
            .put_checkpoint(&key, a, 1, &serde_json::json!({}))
            .await
            .unwrap()
    );
}
