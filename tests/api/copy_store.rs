//! `orchesis admin copy-store`, run as the binary: a SQLite archive with real rows and a blob
//! is copied into a scratch PostgreSQL database, which a server then serves (the copied token
//! works, the asset downloads); a second copy into the same target is refused; a corrupt blob
//! makes the command fail; and the copy goes back from PostgreSQL to SQLite as well.

use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::json;
use store::Store;
use store::testing::{POSTGRES_URL_VAR, ScratchDb};

use crate::helpers::{TestServer, sha256_hex};

fn orchesis(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_orchesis"))
        .args(args)
        .env_remove("ORCHESIS_DATABASE_URL")
        .env_remove("ORCHESIS_DATA_DIR")
        .env("ORCHESIS_LOG", "warn")
        .output()
        .expect("run orchesis");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sqlite_archive_moves_to_postgres_and_back() {
    let Ok(pg) = std::env::var(POSTGRES_URL_VAR) else {
        eprintln!("{POSTGRES_URL_VAR} not set: copy-store test skipped");
        return;
    };
    // A SQLite archive with a bit of everything: records, links, an asset and its blob, a
    // job with a result, a webhook with an event, tokens and audit lines.
    // One webhook attempt, so that the archive is quiet once it has failed.
    let server = TestServer::start_with(
        crate::helpers::Backend::Sqlite,
        &["--workers", "1", "--webhook-max-attempts", "1"],
    )
    .await
    .unwrap();
    let (_, performer) = server
        .post_json(
            "/api/v1/performers",
            &json!({"name": "Mei Lin"}),
            &server.admin,
        )
        .await;
    let (_, work) = server
        .post_json(
            "/api/v1/works",
            &json!({"title": "Nuo mask dance", "tradition": "nuo"}),
            &server.admin,
        )
        .await;
    let (s, session) = server
        .post_json(
            "/api/v1/sessions",
            &json!({"title": "Spring rehearsal", "work_id": work["id"], "performer_ids": [performer["id"]],
                    "performer_consent": true}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 201, "{session}");
    let (s, take) = server
        .post_json(
            "/api/v1/takes",
            &json!({"session_id": session["id"], "name": "take 1", "fps": 59.94}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 201, "{take}");
    let take_id = take["id"].as_str().unwrap();
    let content = crate::helpers::random_bytes(200_000, 7);
    let sha = sha256_hex(&content);
    let r = server
        .client
        .put(server.url(&format!(
            "/api/v1/takes/{take_id}/assets/cam01.mp4?kind=video"
        )))
        .bearer_auth(&server.admin)
        .header("x-checksum-sha256", &sha)
        .header("content-type", "video/mp4")
        .body(content.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let asset: serde_json::Value = r.json().await.unwrap();
    let (s, hook) = server
        .post_json(
            "/api/v1/webhooks",
            &json!({"url": "http://127.0.0.1:9/nobody-listens"}),
            &server.admin,
        )
        .await;
    assert_eq!(s, 201);
    let (_, job) = server
        .post_json("/api/v1/jobs", &json!({"kind": "noop"}), &server.admin)
        .await;
    for _ in 0..200 {
        let (_, j) = server
            .get_json(
                &format!("/api/v1/jobs/{}", job["id"].as_str().unwrap()),
                &server.admin,
            )
            .await;
        if j["state"] == "succeeded" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // Its event goes to a port where nobody listens: wait for the one attempt to be logged.
    let mut quiet = false;
    for _ in 0..200 {
        let (_, h) = server
            .get_json(
                &format!("/api/v1/webhooks/{}", hook["id"].as_str().unwrap()),
                &server.admin,
            )
            .await;
        if h["deliveries"]["failed"] == 1 {
            quiet = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(quiet, "the webhook's one attempt failed and was logged");

    let dir = server.data_path();
    let d = dir.to_str().unwrap();
    let sqlite_url = format!("sqlite://{d}/orchesis.db");
    let source = Store::connect(&sqlite_url).await.unwrap();
    let before = source.row_counts().await.unwrap();
    let count = |counts: &[(String, u64)], t: &str| {
        counts
            .iter()
            .find(|c| c.0 == t)
            .map(|c| c.1)
            .unwrap_or_else(|| panic!("no table {t}"))
    };
    for t in [
        "performers",
        "works",
        "sessions",
        "session_performers",
        "takes",
        "assets",
        "blobs",
        "jobs",
        "job_results",
        "tokens",
        "audit_log",
        "webhooks",
        "webhook_deliveries",
        "webhook_attempts",
    ] {
        assert!(count(&before, t) > 0, "the source has rows in {t}");
    }

    // Copy into an empty PostgreSQL database while the SQLite server still runs.
    let db = ScratchDb::create(&pg).await.unwrap();
    let (ok, out, err) = orchesis(&[
        "admin",
        "--data-dir",
        d,
        "copy-store",
        "--from",
        &sqlite_url,
        "--to",
        &db.url,
        "--batch-size",
        "2",
    ]);
    assert!(ok, "{out}\n{err}");
    let total: u64 = before.iter().map(|c| c.1).sum();
    assert!(
        out.contains(&format!("copied {total} rows in {} tables", before.len())),
        "{out}"
    );
    assert!(
        out.contains("blobs: 1 ok (200000 bytes), 0 missing, 0 corrupt"),
        "{out}"
    );
    let target = Store::connect(&db.url).await.unwrap();
    assert_eq!(target.row_counts().await.unwrap(), before, "same rows");
    // Records read back the same, field for field.
    let list = |s: Store| async move {
        s.list::<store::model::SessionData>(&store::ListFilter::default(), None, 100)
            .await
            .unwrap()
            .items
            .into_iter()
            .map(|r| serde_json::to_value(r).unwrap())
            .collect::<Vec<_>>()
    };
    assert_eq!(list(target.clone()).await, list(source.clone()).await);
    // The serial audit sequence was moved past the copied lines: new writes work.
    target
        .create_token("test", "after the move", &[store::Scope::Read])
        .await
        .expect("a write on the copy (audit line) does not collide");

    // A server on the copy: the token from SQLite works and the asset downloads, verified.
    let mut child = Command::new(env!("CARGO_BIN_EXE_orchesis"))
        .args([
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--data-dir",
            d,
            "--database-url",
            &db.url,
            "--workers",
            "0",
            "--min-free-bytes",
            "0",
        ])
        .env("ORCHESIS_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().unwrap()),
        &mut line,
    )
    .unwrap();
    let base = line
        .trim()
        .strip_prefix("orchesis listening on ")
        .unwrap()
        .to_owned();
    let r = server
        .client
        .get(format!(
            "{base}/api/v1/assets/{}/content",
            asset["id"].as_str().unwrap()
        ))
        .bearer_auth(&server.admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.bytes().await.unwrap().as_ref(), content.as_slice());
    let _ = child.kill();
    let _ = child.wait();

    // A second run into the now non-empty target is refused, and changes nothing.
    let after_first = target.row_counts().await.unwrap();
    let (ok, out, err) = orchesis(&[
        "admin",
        "--data-dir",
        d,
        "copy-store",
        "--from",
        &sqlite_url,
        "--to",
        &db.url,
    ]);
    assert!(!ok, "{out}");
    assert!(err.contains("the target is not empty"), "{err}");
    assert_eq!(target.row_counts().await.unwrap(), after_first);

    // Back from PostgreSQL into a new SQLite file.
    let back = tempfile::tempdir().unwrap();
    let back_url = format!("sqlite://{}/back.db", back.path().display());
    let (ok, out, err) = orchesis(&[
        "admin",
        "--data-dir",
        d,
        "copy-store",
        "--from",
        &db.url,
        "--to",
        &back_url,
    ]);
    assert!(ok, "{out}\n{err}");
    let back_store = Store::connect(&back_url).await.unwrap();
    assert_eq!(back_store.row_counts().await.unwrap(), after_first);
    back_store.close().await;

    // verify-blobs alone checks the archive in place.
    let (ok, out, err) = orchesis(&["admin", "--data-dir", d, "verify-blobs"]);
    assert!(ok, "{out}\n{err}");
    assert!(
        out.contains("blobs: 1 ok (200000 bytes), 0 missing, 0 corrupt"),
        "{out}"
    );

    // A blob whose bytes changed on disk fails the check (exit code non-zero), naming it.
    let blob_path = dir
        .join("blobs/sha256")
        .join(&sha[0..2])
        .join(&sha[2..4])
        .join(&sha);
    let mut bad = content.clone();
    bad[1000] ^= 0xff;
    std::fs::write(&blob_path, &bad).unwrap();
    let db2 = ScratchDb::create(&pg).await.unwrap();
    let (ok, out, err) = orchesis(&[
        "admin",
        "--data-dir",
        d,
        "copy-store",
        "--from",
        &sqlite_url,
        "--to",
        &db2.url,
    ]);
    assert!(!ok, "{out}");
    assert!(out.contains(&format!("corrupt  {sha}")), "{out}");
    assert!(out.contains("0 ok") && out.contains("1 corrupt"), "{out}");
    assert!(err.contains("1 blobs failed verification"), "{err}");
    let (ok, out, _) = orchesis(&["admin", "--data-dir", d, "verify-blobs"]);
    assert!(!ok && out.contains("1 corrupt"), "{out}");
    std::fs::remove_file(&blob_path).unwrap();
    let db3 = ScratchDb::create(&pg).await.unwrap();
    let (ok, out, _) = orchesis(&[
        "admin",
        "--data-dir",
        d,
        "copy-store",
        "--from",
        &sqlite_url,
        "--to",
        &db3.url,
    ]);
    assert!(!ok && out.contains(&format!("missing  {sha}")), "{out}");
    // A wrong --data-dir is named as such rather than reported as every blob missing.
    let empty = tempfile::tempdir().unwrap();
    let (ok, _, err) = orchesis(&[
        "admin",
        "--data-dir",
        empty.path().to_str().unwrap(),
        "copy-store",
        "--from",
        &sqlite_url,
        "--to",
        &db3.url,
    ]);
    assert!(!ok && err.contains("no blob store at"), "{err}");

    source.close().await;
    target.close().await;
    server.stop().await;
    for db in [db, db2, db3] {
        db.drop_database().await.unwrap();
    }
}
