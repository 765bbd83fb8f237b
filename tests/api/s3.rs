//! The server with `--blob-url s3://…` against the local S3 server: a tus upload and a PUT land
//! in S3 (not under the data directory) and download back byte for byte.

use reqwest::Method;

use crate::helpers::{Backend, TestServer, random_bytes, sha256_hex, tus_metadata};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tus_upload_lands_in_s3_and_downloads_intact() {
    let Ok(base) = std::env::var(blob::s3::TEST_S3_URL_VAR) else {
        eprintln!(
            "{} not set: S3 end-to-end test skipped",
            blob::s3::TEST_S3_URL_VAR
        );
        return;
    };
    let base: blob::S3Location = base.parse().expect("an s3:// URL");
    let location = base
        .child(&format!("api-{}", uuid::Uuid::new_v4().simple()))
        .unwrap();
    let url = location.to_string();
    let server = TestServer::start_with(Backend::Sqlite, &["--blob-url", &url])
        .await
        .expect("server starts");
    let take = server.take().await;
    let req = |method: Method, path: &str| {
        server
            .client
            .request(method, server.url(path))
            .bearer_auth(&server.admin)
    };

    // 20 MiB and a bit: past the single-PUT limit, so S3 receives a multipart upload.
    let bytes = random_bytes((20 << 20) + 3, 42);
    let sha = sha256_hex(&bytes);
    let r = req(Method::POST, "/api/v1/uploads")
        .header("tus-resumable", "1.0.0")
        .header("upload-length", bytes.len().to_string())
        .header(
            "upload-metadata",
            tus_metadata(&[("take", &take), ("filename", "cam01.mp4"), ("sha256", &sha)]),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let upload = r.headers()["location"].to_str().unwrap().to_owned();
    let mut asset = None;
    for (i, chunk) in bytes.chunks(8 << 20).enumerate() {
        let r = req(Method::PATCH, &upload)
            .header("tus-resumable", "1.0.0")
            .header("content-type", "application/offset+octet-stream")
            .header("upload-offset", (i * (8 << 20)).to_string())
            .body(chunk.to_vec())
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 204, "{:?}", r.text().await);
        asset = r
            .headers()
            .get("orchesis-asset-id")
            .map(|v| v.to_str().unwrap().to_owned());
    }
    let asset = asset.expect("the last PATCH names the asset");
    let r = req(Method::GET, &format!("/api/v1/assets/{asset}/content"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(
        r.headers()["content-length"].to_str().unwrap(),
        bytes.len().to_string()
    );
    let back = r.bytes().await.unwrap();
    assert!(back == bytes, "download differs from the upload");
    // Range requests are bounded GETs on S3.
    crate::download::check_ranges(&server, &asset, &bytes).await;

    // A small file by PUT: one conditional S3 PUT.
    let small = b"[cam_01]\nfocal = 1400\n".to_vec();
    let r = req(
        Method::PUT,
        &format!("/api/v1/takes/{take}/assets/calibration.toml?kind=calibration"),
    )
    .header("x-checksum-sha256", sha256_hex(&small))
    .body(small.clone())
    .send()
    .await
    .unwrap();
    assert_eq!(r.status(), 201);
    let id = r.json::<serde_json::Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let r = req(Method::GET, &format!("/api/v1/assets/{id}/content"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.bytes().await.unwrap(), small);

    // The blobs are in the bucket, and no verified copy stayed in the local staging area.
    let staging = tempfile::tempdir().unwrap();
    let s3 = blob::BlobStore::open_s3(
        location,
        blob::StoreConfig {
            root: staging.path().to_owned(),
            min_free_bytes: 0,
            direct_io: true,
        },
    )
    .await
    .unwrap();
    for (content, hex) in [(&bytes, &sha), (&small, &sha256_hex(&small))] {
        let digest = blob::Sha256Digest::from_hex(hex).unwrap();
        assert_eq!(s3.len(&digest).await.unwrap(), content.len() as u64);
    }
    let staged = server.data_path().join("blobs").join("sha256");
    let left: Vec<_> = walk(&staged);
    assert!(left.is_empty(), "staged copies left: {left:?}");
    server.stop().await;
}

/// Regular files below `dir`.
fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out
}
