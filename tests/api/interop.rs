//! Interoperability with an independent tus client: Python's `tuspy` uploads to the real
//! server. Ignored by default because it needs `tuspy` installed; `scripts/ci-tuspy.sh` makes
//! a virtualenv with it and runs this with `--ignored`.

use std::path::Path;
use std::process::Command;

use crate::helpers::{TestServer, random_bytes, sha256_hex};

const FILE_BYTES: usize = 64 << 20;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the Python tuspy package; run scripts/ci-tuspy.sh"]
async fn tuspy_uploads_64mib() {
    let server = TestServer::start().await;
    let take = server.take().await;
    let data = random_bytes(FILE_BYTES, 64);
    let expected = sha256_hex(&data);
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("tuspy-64mib.bin");
    std::fs::write(&file, &data).expect("write source file");

    let python = std::env::var("ORCHESIS_TEST_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/tuspy-interop.py");
    let (base, token) = (server.base.clone(), server.admin.clone());
    // The Python client blocks; run it off the runtime that serves its requests.
    let out = tokio::task::spawn_blocking(move || {
        Command::new(&python)
            .arg(&script)
            .args([&base, &token, &take])
            .arg(&file)
            .output()
            .unwrap_or_else(|e| panic!("running {python}: {e}"))
    })
    .await
    .expect("python task");
    let stdout = String::from_utf8_lossy(&out.stdout);
    print!("{stdout}");
    assert!(
        out.status.success(),
        "tuspy-interop.py failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let url = stdout
        .lines()
        .find_map(|l| l.strip_prefix("upload-url: "))
        .expect("the script prints the upload URL");

    // HEAD on a completed upload names the asset it became.
    let r = server
        .client
        .head(url)
        .bearer_auth(&server.admin)
        .header("Tus-Resumable", "1.0.0")
        .send()
        .await
        .expect("HEAD");
    assert_eq!(r.status(), 200);
    let offset = r.headers()["upload-offset"].to_str().expect("ascii");
    assert_eq!(offset, FILE_BYTES.to_string());
    let asset = r.headers()["orchesis-asset-id"]
        .to_str()
        .expect("asset id")
        .to_owned();

    let (status, meta) = server
        .get_json(&format!("/api/v1/assets/{asset}"), &server.admin)
        .await;
    assert_eq!(status, 200, "{meta}");
    assert_eq!(meta["sha256"], expected.as_str(), "{meta}");
    assert_eq!(meta["size"], FILE_BYTES as u64, "{meta}");
    let content = server
        .client
        .get(server.url(&format!("/api/v1/assets/{asset}/content")))
        .bearer_auth(&server.admin)
        .send()
        .await
        .expect("download")
        .bytes()
        .await
        .expect("content");
    assert_eq!(sha256_hex(&content), expected);
    println!("tuspy interop: 64 MiB in 5 MiB chunks, sha256 {expected} matches");
    server.stop().await;
}
