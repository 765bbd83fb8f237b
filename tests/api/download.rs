//! Asset downloads: the whole blob, one byte range (`206`), `416` outside it, `If-Range`.

use reqwest::Method;

use crate::helpers::{TestServer, random_bytes, sha256_hex};

/// Stores `bytes` as an asset of a new take by PUT and returns the asset id.
pub async fn put_asset(server: &TestServer, bytes: &[u8]) -> String {
    let take = server.take().await;
    let r = server
        .client
        .put(server.url(&format!("/api/v1/takes/{take}/assets/clip.bin")))
        .bearer_auth(&server.admin)
        .header("x-checksum-sha256", sha256_hex(bytes))
        .body(bytes.to_vec())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    r.json::<serde_json::Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned()
}

/// Checks range requests on asset `asset`, whose content is `bytes`, on any blob backend.
pub async fn check_ranges(server: &TestServer, asset: &str, bytes: &[u8]) {
    let len = bytes.len();
    let get = |range: Option<&str>, if_range: Option<&str>| {
        let mut r = server
            .client
            .request(
                Method::GET,
                server.url(&format!("/api/v1/assets/{asset}/content")),
            )
            .bearer_auth(&server.admin);
        if let Some(v) = range {
            r = r.header("range", v);
        }
        if let Some(v) = if_range {
            r = r.header("if-range", v);
        }
        r.send()
    };
    let r = get(None, None).await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["accept-ranges"], "bytes");
    let etag = r.headers()["etag"].to_str().unwrap().to_owned();
    assert!(r.bytes().await.unwrap() == bytes);

    for (header, range) in [
        ("bytes=0-0".to_owned(), 0..1),
        ("bytes=1000-1999".to_owned(), 1000..2000),
        (format!("bytes={}-", len - 7), len - 7..len),
        ("bytes=-5".to_owned(), len - 5..len),
        (format!("bytes=10-{}", len * 2), 10..len),
    ] {
        let r = get(Some(&header), None).await.unwrap();
        assert_eq!(r.status(), 206, "{header}");
        assert_eq!(
            r.headers()["content-range"],
            format!("bytes {}-{}/{len}", range.start, range.end - 1).as_str(),
            "{header}"
        );
        assert_eq!(
            r.headers()["content-length"],
            (range.end - range.start).to_string().as_str()
        );
        assert!(r.bytes().await.unwrap() == bytes[range], "{header}");
    }
    let r = get(Some(&format!("bytes={len}-")), None).await.unwrap();
    assert_eq!(r.status(), 416);
    assert_eq!(
        r.headers()["content-range"],
        format!("bytes */{len}").as_str()
    );
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["code"], "range-not-satisfiable");
    // Several ranges are not served as multipart: the whole blob comes back.
    let r = get(Some("bytes=0-1,5-6"), None).await.unwrap();
    assert_eq!(r.status(), 200);
    // If-Range with the current ETag honours the range; with another one it does not.
    let r = get(Some("bytes=0-9"), Some(&etag)).await.unwrap();
    assert_eq!(r.status(), 206);
    let r = get(Some("bytes=0-9"), Some("\"something-else\""))
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.bytes().await.unwrap() == bytes);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn range_requests_on_local_blobs() {
    let server = TestServer::start().await;
    let bytes = random_bytes(300_000, 7);
    let asset = put_asset(&server, &bytes).await;
    check_ranges(&server, &asset, &bytes).await;
    server.stop().await;
}
