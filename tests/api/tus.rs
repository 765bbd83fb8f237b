//! tus 1.0.0 behaviour, one test per rule.

use std::time::Duration;

use reqwest::{Method, StatusCode};
use serde_json::Value;
use tokio::sync::mpsc;

use crate::helpers::{Backend, TestServer, random_bytes, sha256_hex, tus_metadata};

type Chunk = Result<Vec<u8>, std::io::Error>;

/// A request body fed by the test through a channel, so it can stall or break off.
fn channel_body() -> (mpsc::Sender<Chunk>, reqwest::Body) {
    let (tx, rx) = mpsc::channel::<Chunk>(4);
    let stream = futures_util::stream::unfold(rx, |mut rx| async move {
        rx.recv().await.map(|item| (item, rx))
    });
    (tx, reqwest::Body::wrap_stream(stream))
}

struct Tus<'a> {
    server: &'a TestServer,
    token: String,
}

impl Tus<'_> {
    fn req(&self, method: Method, path: &str) -> reqwest::RequestBuilder {
        self.server
            .client
            .request(method, self.server.url(path))
            .bearer_auth(&self.token)
            .header("tus-resumable", "1.0.0")
    }

    /// Creates an upload and returns its path.
    async fn create(&self, take: &str, len: usize, sha: Option<&str>) -> String {
        let mut meta = vec![
            ("take", take),
            ("filename", "cam01.mp4"),
            ("kind", "video"),
            ("filetype", "video/mp4"),
        ];
        if let Some(s) = sha {
            meta.push(("sha256", s));
        }
        let r = self
            .req(Method::POST, "/api/v1/uploads")
            .header("upload-length", len.to_string())
            .header("upload-metadata", tus_metadata(&meta))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201, "{:?}", r.text().await);
        assert!(r.headers().contains_key("upload-expires"));
        r.headers()["location"].to_str().unwrap().to_owned()
    }

    async fn patch(&self, path: &str, offset: usize, data: Vec<u8>) -> reqwest::Response {
        self.req(Method::PATCH, path)
            .header("content-type", "application/offset+octet-stream")
            .header("upload-offset", offset.to_string())
            .body(data)
            .send()
            .await
            .unwrap()
    }

    async fn offset(&self, path: &str) -> (StatusCode, Option<u64>) {
        let r = self.req(Method::HEAD, path).send().await.unwrap();
        let offset = r
            .headers()
            .get("upload-offset")
            .map(|v| v.to_str().unwrap().parse().unwrap());
        (r.status(), offset)
    }
}

fn offset_of(r: &reqwest::Response) -> u64 {
    r.headers()["upload-offset"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap()
}

async fn asset_sha(server: &TestServer, r: &reqwest::Response) -> String {
    let id = r.headers()["orchesis-asset-id"]
        .to_str()
        .unwrap()
        .to_owned();
    let (s, asset) = server
        .get_json(&format!("/api/v1/assets/{id}"), &server.admin)
        .await;
    assert_eq!(s, 200);
    assert_eq!(asset["original_name"], "cam01.mp4");
    asset["sha256"].as_str().unwrap().to_owned()
}

async fn resumable_upload_in_chunks(server: TestServer) {
    let tus = Tus {
        token: server.token(&["upload"]).await,
        server: &server,
    };
    let take = server.take().await;
    let data = random_bytes(5 << 20, 1);
    let sha = sha256_hex(&data);
    let path = tus.create(&take, data.len(), Some(&sha)).await;
    assert_eq!(tus.offset(&path).await, (StatusCode::OK, Some(0)));
    let mut offset = 0;
    let mut last = None;
    for chunk in data.chunks(1 << 20) {
        let r = tus.patch(&path, offset, chunk.to_vec()).await;
        assert_eq!(r.status(), 204);
        assert_eq!(r.headers()["tus-resumable"], "1.0.0");
        offset += chunk.len();
        assert_eq!(offset_of(&r), offset as u64);
        assert_eq!(tus.offset(&path).await.1, Some(offset as u64));
        last = Some(r);
    }
    let last = last.unwrap();
    assert_eq!(asset_sha(&server, &last).await, sha);
    // A finished upload reports its full length, and refuses more data.
    assert_eq!(tus.offset(&path).await.1, Some(data.len() as u64));
    assert_eq!(tus.patch(&path, data.len(), vec![1]).await.status(), 409);
    server.stop().await;
}

#[tokio::test]
async fn resumable_upload_sqlite() {
    resumable_upload_in_chunks(TestServer::start().await).await;
}

#[tokio::test]
async fn resumable_upload_postgres() {
    match TestServer::start_with(Backend::Postgres, &[]).await {
        Some(server) => resumable_upload_in_chunks(server).await,
        None => eprintln!("ORCHESIS_TEST_POSTGRES_URL not set: skipped"),
    }
}

#[tokio::test]
async fn protocol_rules() {
    let server = TestServer::start_with(Backend::Sqlite, &["--max-upload-bytes", "10000000"])
        .await
        .unwrap();
    let tus = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let take = server.take().await;

    // OPTIONS advertises the extensions.
    let r = server
        .client
        .request(Method::OPTIONS, server.url("/api/v1/uploads"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let ext = r.headers()["tus-extension"].to_str().unwrap().to_owned();
    for e in [
        "creation",
        "creation-with-upload",
        "termination",
        "expiration",
        "checksum",
    ] {
        assert!(ext.split(',').any(|x| x == e), "{ext} lacks {e}");
    }
    assert_eq!(r.headers()["tus-checksum-algorithm"], "sha256");

    // creation-with-upload: the POST body is the first chunk.
    let data = random_bytes(300_000, 2);
    let r = tus
        .req(Method::POST, "/api/v1/uploads")
        .header("upload-length", data.len().to_string())
        .header(
            "upload-metadata",
            tus_metadata(&[("take", &take), ("filename", "a.bin")]),
        )
        .header("content-type", "application/offset+octet-stream")
        .body(data[..100_000].to_vec())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    assert_eq!(offset_of(&r), 100_000);
    let path = r.headers()["location"].to_str().unwrap().to_owned();

    // Wrong offset → 409, and nothing changes.
    let r = tus.patch(&path, 50_000, data[50_000..].to_vec()).await;
    assert_eq!(r.status(), 409);
    assert_eq!(r.json::<Value>().await.unwrap()["code"], "offset-mismatch");
    assert_eq!(tus.offset(&path).await.1, Some(100_000));

    // Checksum mismatch → 460, the chunk is discarded.
    use base64::Engine;
    let b64 = |bytes: &[u8]| {
        base64::engine::general_purpose::STANDARD.encode(hex::decode(sha256_hex(bytes)).unwrap())
    };
    let r = tus
        .req(Method::PATCH, &path)
        .header("content-type", "application/offset+octet-stream")
        .header("upload-offset", "100000")
        .header(
            "upload-checksum",
            format!("sha256 {}", b64(b"something else")),
        )
        .body(data[100_000..200_000].to_vec())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 460);
    assert_eq!(tus.offset(&path).await.1, Some(100_000));
    // The right checksum is accepted.
    let r = tus
        .req(Method::PATCH, &path)
        .header("content-type", "application/offset+octet-stream")
        .header("upload-offset", "100000")
        .header(
            "upload-checksum",
            format!("sha256 {}", b64(&data[100_000..200_000])),
        )
        .body(data[100_000..200_000].to_vec())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    // Unknown checksum algorithm, non-base64 value.
    for value in ["md5 AAAA", "sha256 !!!!", "sha256 AAAA"] {
        let r = tus
            .req(Method::PATCH, &path)
            .header("content-type", "application/offset+octet-stream")
            .header("upload-offset", "200000")
            .header("upload-checksum", value)
            .body(vec![0u8; 10])
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 400, "{value}");
    }
    // A chunk past Upload-Length is refused.
    let r = tus.patch(&path, 200_000, vec![0u8; 100_001]).await;
    assert_eq!(r.status(), 400);
    assert_eq!(tus.offset(&path).await.1, Some(200_000));

    // Missing Tus-Resumable → 412; wrong content type → 415; missing offset → 400.
    let r = server
        .client
        .patch(server.url(&path))
        .bearer_auth(&server.admin)
        .header("content-type", "application/offset+octet-stream")
        .header("upload-offset", "200000")
        .body(vec![0u8; 10])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 412);
    let r = tus
        .req(Method::PATCH, &path)
        .header("content-type", "application/octet-stream")
        .header("upload-offset", "200000")
        .body("x")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 415);
    let r = tus
        .req(Method::PATCH, &path)
        .header("content-type", "application/offset+octet-stream")
        .body("x")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);

    // Upload-Length above the limit → 413; missing take → 422; bad declared sha → 422.
    let r = tus
        .req(Method::POST, "/api/v1/uploads")
        .header("upload-length", "10000001")
        .header(
            "upload-metadata",
            tus_metadata(&[("take", &take), ("filename", "big")]),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 413);
    let r = tus
        .req(Method::POST, "/api/v1/uploads")
        .header("upload-length", "10")
        .header("upload-metadata", tus_metadata(&[("filename", "x")]))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let r = tus
        .req(Method::POST, "/api/v1/uploads")
        .header("upload-length", "10")
        .header(
            "upload-metadata",
            tus_metadata(&[("take", &take), ("filename", "x"), ("sha256", "abc")]),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let r = tus
        .req(Method::POST, "/api/v1/uploads")
        .header("upload-length", "10")
        .header(
            "upload-metadata",
            tus_metadata(&[("take", &take), ("filename", "../../etc/passwd")]),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);

    // Termination.
    let r = tus.req(Method::DELETE, &path).send().await.unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(tus.offset(&path).await.0, StatusCode::NOT_FOUND);
    server.stop().await;
}

#[tokio::test]
async fn whole_file_checksum_is_verified() {
    let server = TestServer::start().await;
    let tus = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let take = server.take().await;
    let data = random_bytes(200_000, 3);
    let path = tus
        .create(&take, data.len(), Some(&sha256_hex(b"not this")))
        .await;
    let r = tus.patch(&path, 0, data).await;
    assert_eq!(r.status().as_u16(), 460);
    assert_eq!(
        tus.offset(&path).await.0,
        StatusCode::NOT_FOUND,
        "a wrong file is discarded"
    );
    let (_, page) = server
        .get_json(&format!("/api/v1/assets?take={take}"), &server.admin)
        .await;
    assert!(page["items"].as_array().unwrap().is_empty());
    server.stop().await;
}

#[tokio::test]
async fn expired_uploads_are_gone() {
    let server = TestServer::start_with(Backend::Sqlite, &["--upload-expiry-secs", "1"])
        .await
        .unwrap();
    let tus = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let take = server.take().await;
    let path = tus.create(&take, 100, None).await;
    tokio::time::sleep(Duration::from_millis(1200)).await;
    assert_eq!(tus.offset(&path).await.0, StatusCode::GONE);
    let r = tus.patch(&path, 0, vec![0; 100]).await;
    assert_eq!(r.status(), 410);
    assert_eq!(r.json::<Value>().await.unwrap()["code"], "upload-expired");
    server.stop().await;
}

#[tokio::test]
async fn interrupted_patch_keeps_what_arrived() {
    let server = TestServer::start().await;
    let tus = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let take = server.take().await;
    let data = random_bytes(4 << 20, 4);
    let sha = sha256_hex(&data);
    let path = tus.create(&take, data.len(), Some(&sha)).await;
    let (tx, body) = channel_body();
    let request = tus
        .req(Method::PATCH, &path)
        .header("content-type", "application/offset+octet-stream")
        .header("upload-offset", "0")
        .body(body)
        .send();
    let feeder = {
        let part = data[..(3 << 20)].to_vec();
        tokio::spawn(async move {
            for c in part.chunks(256 << 10) {
                tx.send(Ok(c.to_vec())).await.unwrap();
            }
            tokio::time::sleep(Duration::from_millis(300)).await;
            let _ = tx.send(Err(std::io::Error::other("link dropped"))).await;
        })
    };
    assert!(request.await.is_err(), "the client saw its request fail");
    feeder.await.unwrap();
    // The server needs a moment to notice the broken body and sync.
    let mut offset = 0;
    for _ in 0..50 {
        match tus.offset(&path).await {
            (StatusCode::OK, Some(o)) if o > 0 => {
                offset = o;
                break;
            }
            _ => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    }
    assert!(offset > 0 && offset <= 3 << 20, "kept {offset} bytes");
    // Resume from what the server kept; the result is intact.
    let mut r = None;
    for _ in 0..20 {
        let resp = tus
            .patch(&path, offset as usize, data[offset as usize..].to_vec())
            .await;
        if resp.status() == 409 {
            // The broken request may still hold the upload for a moment.
            tokio::time::sleep(Duration::from_millis(100)).await;
            offset = tus.offset(&path).await.1.unwrap();
            continue;
        }
        r = Some(resp);
        break;
    }
    let r = r.expect("resumed");
    assert_eq!(r.status(), 204);
    assert_eq!(asset_sha(&server, &r).await, sha);
    server.stop().await;
}

#[tokio::test]
async fn concurrent_patches_one_wins() {
    let server = TestServer::start().await;
    let tus = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let take = server.take().await;
    let data = random_bytes(1 << 20, 5);
    let path = tus.create(&take, data.len(), None).await;
    let (tx, body) = channel_body();
    let first = tokio::spawn(
        tus.req(Method::PATCH, &path)
            .header("content-type", "application/offset+octet-stream")
            .header("upload-offset", "0")
            .header("content-length", data.len().to_string())
            .body(body)
            .send(),
    );
    tx.send(Ok(data[..1000].to_vec())).await.unwrap();
    // While the first holds the upload, a second PATCH is refused at once.
    let mut second = None;
    for _ in 0..50 {
        tokio::time::sleep(Duration::from_millis(50)).await;
        let r = tus.patch(&path, 0, data.clone()).await;
        if r.status() == 409 {
            second = Some(r);
            break;
        }
    }
    let second = second.expect("second PATCH got 409");
    let code = second.json::<Value>().await.unwrap()["code"]
        .as_str()
        .unwrap()
        .to_owned();
    assert!(code == "upload-busy" || code == "offset-mismatch", "{code}");
    tx.send(Ok(data[1000..].to_vec())).await.unwrap();
    drop(tx);
    let r = first.await.unwrap().unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(offset_of(&r), data.len() as u64);
    server.stop().await;
}

#[tokio::test]
async fn limits_concurrency_and_disk_headroom() {
    // One upload slot: a second upload receiving data at the same time gets 503.
    let server = TestServer::start_with(Backend::Sqlite, &["--max-concurrent-uploads", "1"])
        .await
        .unwrap();
    let tus = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let take = server.take().await;
    let a = tus.create(&take, 1000, None).await;
    let r = tus
        .req(Method::POST, "/api/v1/uploads")
        .header("upload-length", "1000")
        .header(
            "upload-metadata",
            tus_metadata(&[("take", &take), ("filename", "b.bin")]),
        )
        .send()
        .await
        .unwrap();
    let b = r.headers()["location"].to_str().unwrap().to_owned();
    let (tx, body) = channel_body();
    let first = tokio::spawn(
        tus.req(Method::PATCH, &a)
            .header("content-type", "application/offset+octet-stream")
            .header("upload-offset", "0")
            .header("content-length", "1000")
            .body(body)
            .send(),
    );
    tx.send(Ok(vec![0; 10])).await.unwrap();
    let mut saw_503 = false;
    for _ in 0..50 {
        tokio::time::sleep(Duration::from_millis(50)).await;
        let r = tus.patch(&b, 0, vec![0; 1000]).await;
        if r.status() == 503 {
            assert!(r.headers().contains_key("retry-after"));
            saw_503 = true;
            break;
        }
    }
    assert!(saw_503);
    tx.send(Ok(vec![0; 990])).await.unwrap();
    drop(tx);
    assert_eq!(first.await.unwrap().unwrap().status(), 204);
    assert_eq!(
        tus.patch(&b, 0, vec![0; 1000]).await.status(),
        204,
        "the slot is free again"
    );
    server.stop().await;

    // A disk that is "full" (headroom larger than any disk): 507, and no blob appears.
    let server = TestServer::start_with(
        Backend::Sqlite,
        &["--min-free-bytes", "1000000000000000000"],
    )
    .await
    .unwrap();
    let tus = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let take = server.take().await;
    let r = tus
        .req(Method::POST, "/api/v1/uploads")
        .header("upload-length", "1000")
        .header(
            "upload-metadata",
            tus_metadata(&[("take", &take), ("filename", "c.bin")]),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 507);
    assert_eq!(
        r.json::<Value>().await.unwrap()["code"],
        "insufficient-storage"
    );
    let r = server
        .client
        .put(server.url(&format!("/api/v1/takes/{take}/assets/d.bin")))
        .bearer_auth(&server.admin)
        .header("x-checksum-sha256", sha256_hex(b"data"))
        .body("data")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 507);
    let (_, page) = server
        .get_json(&format!("/api/v1/assets?take={take}"), &server.admin)
        .await;
    assert!(page["items"].as_array().unwrap().is_empty());
    let blobs = std::fs::read_dir(server.data_path().join("blobs").join("sha256"))
        .map(|d| d.count())
        .unwrap_or(0);
    assert_eq!(blobs, 0, "no blob became visible");
    server.stop().await;
}

/// A server that died after fsyncing the last chunk but before finishing the upload left
/// every byte and no asset; the next HEAD finishes it rather than leaving the client, which
/// sees offset == length, with nothing.
#[tokio::test]
async fn complete_upload_without_asset_is_finished_on_head() {
    let server = TestServer::start().await;
    let tus = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let take = server.take().await;
    let data = random_bytes(300_000, 6);
    let path = tus.create(&take, data.len(), None).await;
    let id = path.rsplit('/').next().unwrap();
    std::fs::write(server.data_path().join("blobs/uploads").join(id), &data).unwrap();
    let r = tus.req(Method::HEAD, &path).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(offset_of(&r), data.len() as u64);
    assert_eq!(asset_sha(&server, &r).await, sha256_hex(&data));
    server.stop().await;
}

/// Does what a server that died after publishing an upload's blob, but before recording
/// its asset, left behind: the blob, the note `finalize` leaves, no upload file. Returns the
/// upload's path and its bytes.
async fn publish_behind_the_servers_back(server: &TestServer, tus: &Tus<'_>) -> (String, Vec<u8>) {
    let take = server.take().await;
    let data = random_bytes(200_000, 7);
    let path = tus.create(&take, data.len(), None).await;
    let id: uuid::Uuid = path.rsplit('/').next().unwrap().parse().unwrap();
    std::fs::write(
        server
            .data_path()
            .join("blobs/uploads")
            .join(id.to_string()),
        &data,
    )
    .unwrap();
    let other = blob::BlobStore::open_local(blob::StoreConfig {
        root: server.data_path().join("blobs"),
        min_free_bytes: 0,
        direct_io: true,
    })
    .await
    .unwrap();
    other
        .uploads()
        .finalize(&blob::UploadId::from_uuid(id), None, None)
        .await
        .unwrap();
    (path, data)
}

/// The note `finalize` leaves names the blob even when the upload declared no digest, so a
/// HEAD finds the upload complete and records its asset.
#[tokio::test]
async fn published_but_unrecorded_upload_without_digest_is_recovered() {
    let server = TestServer::start().await;
    let tus = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let (path, data) = publish_behind_the_servers_back(&server, &tus).await;
    let id = path.rsplit('/').next().unwrap();
    let r = tus.req(Method::HEAD, &path).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(offset_of(&r), data.len() as u64);
    assert_eq!(asset_sha(&server, &r).await, sha256_hex(&data));
    assert!(
        !server
            .data_path()
            .join(format!("blobs/uploads/{id}.published"))
            .exists(),
        "the note is removed"
    );
    server.stop().await;
}

/// A PATCH that finds the upload file gone recovers the same way (it does not look for the
/// file before opening it): the upload is complete, so the chunk is refused with 409, and the
/// asset is recorded.
#[tokio::test]
async fn patch_on_a_published_but_unrecorded_upload_finds_it_complete() {
    let server = TestServer::start().await;
    let tus = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let (path, data) = publish_behind_the_servers_back(&server, &tus).await;
    let r = tus.patch(&path, 0, data[..1000].to_vec()).await;
    assert_eq!(r.status(), StatusCode::CONFLICT);
    let problem: Value = r.json().await.unwrap();
    assert_eq!(problem["code"], "offset-mismatch", "{problem}");
    assert!(
        problem["detail"].as_str().unwrap().contains("is complete"),
        "{problem}"
    );
    let r = tus.req(Method::HEAD, &path).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(offset_of(&r), data.len() as u64);
    assert_eq!(asset_sha(&server, &r).await, sha256_hex(&data));
    server.stop().await;
}

/// A PATCH checks its token while it reads the upload (not before), yet answers as every
/// other route does: a refused token first, then a malformed id, then an unknown one.
#[tokio::test]
async fn patch_answers_a_refused_token_before_a_malformed_id() {
    let server = TestServer::start().await;
    let anonymous = Tus {
        token: "orc_not-a-token".into(),
        server: &server,
    };
    let admin = Tus {
        token: server.admin.clone(),
        server: &server,
    };
    let code = |r: Value| r["code"].as_str().unwrap_or_default().to_owned();
    let r = anonymous
        .patch("/api/v1/uploads/not-a-uuid", 0, vec![1])
        .await;
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    let r = admin.patch("/api/v1/uploads/not-a-uuid", 0, vec![1]).await;
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    assert_eq!(code(r.json().await.unwrap()), "invalid-path");
    let missing = format!("/api/v1/uploads/{}", uuid::Uuid::now_v7());
    let r = anonymous.patch(&missing, 0, vec![1]).await;
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    let r = admin.patch(&missing, 0, vec![1]).await;
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    server.stop().await;
}
