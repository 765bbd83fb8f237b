//! Uploads: tus 1.0.0 resumable uploads at `/api/v1/uploads`, and the small-file
//! `PUT /api/v1/takes/{id}/assets/{name}`; asset downloads.
//!
//! tus extensions: creation, creation-with-upload, termination, expiration, checksum
//! (`sha256`). The offset a `HEAD` reports is the number of bytes durably stored (fsynced);
//! a `PATCH` that breaks off keeps every byte it wrote. When the last byte arrives, the
//! upload is verified against the `sha256` it was declared with (if any), becomes a blob
//! and an asset of its take.

use std::time::{Duration, SystemTime};

use axum::Router;
use axum::body::Body;
use axum::extract::{FromRequestParts as _, Request, State};
use axum::http::{HeaderMap, HeaderName, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use base64::Engine;
use blob::{BlobError, Sha256Digest, UploadId};
use futures_util::StreamExt;
use sha2::{Digest, Sha256};
use store::model::{AssetData, AssetKind, check_file_name};
use store::{FieldError, NewUpload, Scope, StoreError};
use uuid::Uuid;

use super::auth::{Read, Upload, authorize_while};
use super::error::{ApiError, ApiResult};
use super::extract::{ApiPath, ApiQuery};
use crate::state::AppState;

const TUS_VERSION: &str = "1.0.0";
const TUS_EXTENSIONS: &str = "creation,creation-with-upload,termination,expiration,checksum";
const OFFSET_OCTET_STREAM: &str = "application/offset+octet-stream";

static TUS_RESUMABLE: HeaderName = HeaderName::from_static("tus-resumable");
static UPLOAD_OFFSET: HeaderName = HeaderName::from_static("upload-offset");
static UPLOAD_LENGTH: HeaderName = HeaderName::from_static("upload-length");
static UPLOAD_METADATA: HeaderName = HeaderName::from_static("upload-metadata");
static UPLOAD_EXPIRES: HeaderName = HeaderName::from_static("upload-expires");
static UPLOAD_CHECKSUM: HeaderName = HeaderName::from_static("upload-checksum");
static ASSET_ID: HeaderName = HeaderName::from_static("orchesis-asset-id");

/// tus's "checksum mismatch" status.
fn checksum_mismatch_status() -> StatusCode {
    StatusCode::from_u16(460).unwrap_or(StatusCode::BAD_REQUEST)
}

pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/api/v1/uploads", post(create).options(options))
        .route(
            "/api/v1/uploads/{id}",
            get(status).head(head).patch(append).delete(terminate),
        )
        .route("/api/v1/takes/{id}/assets/{name}", put(put_asset))
}

/// `GET /api/v1/assets/{id}/content` sits with the read routes (no upload body limit).
pub fn download_routes() -> Router<AppState> {
    Router::new().route("/api/v1/assets/{id}/content", get(download))
}

fn tus_headers(response: &mut Response) {
    response
        .headers_mut()
        .insert(TUS_RESUMABLE.clone(), HeaderValue::from_static(TUS_VERSION));
}

fn tus_error(e: ApiError) -> ApiError {
    e.with_header(TUS_RESUMABLE.clone(), HeaderValue::from_static(TUS_VERSION))
}

fn header_str<'a>(headers: &'a HeaderMap, name: &HeaderName) -> Option<&'a str> {
    headers.get(name).and_then(|v| v.to_str().ok())
}

fn require_tus(headers: &HeaderMap) -> ApiResult<()> {
    match header_str(headers, &TUS_RESUMABLE) {
        Some(TUS_VERSION) => Ok(()),
        Some(other) => Err(ApiError::new(
            StatusCode::PRECONDITION_FAILED,
            "tus-version",
            format!("Tus-Resumable {other} is not supported; this server speaks {TUS_VERSION}"),
        )
        .with_header(
            HeaderName::from_static("tus-version"),
            HeaderValue::from_static(TUS_VERSION),
        )),
        None => Err(ApiError::new(
            StatusCode::PRECONDITION_FAILED,
            "tus-version",
            format!("the Tus-Resumable: {TUS_VERSION} header is required"),
        )
        .with_header(
            HeaderName::from_static("tus-version"),
            HeaderValue::from_static(TUS_VERSION),
        )),
    }
}

/// Maps a blob store error to the API's answer.
pub fn blob_error(e: BlobError) -> ApiError {
    match e {
        BlobError::InsufficientStorage { .. } => ApiError::new(
            StatusCode::INSUFFICIENT_STORAGE,
            "insufficient-storage",
            "the server's disk is too full to store this upload",
        ),
        BlobError::OffsetMismatch { expected, actual } => ApiError::conflict(
            "offset-mismatch",
            format!(
                "Upload-Offset is {expected}, but {actual} bytes are stored; resume from {actual}"
            ),
        ),
        BlobError::Busy(_) => {
            ApiError::conflict("upload-busy", "another request is writing to this upload")
        }
        BlobError::UploadNotFound(id) => ApiError::not_found(format!("upload {id} does not exist")),
        BlobError::NotFound(d) => ApiError::not_found(format!("blob {d} does not exist")),
        BlobError::DigestMismatch { expected, actual } => ApiError::bad_request(
            "checksum-mismatch",
            format!(
                "the content's SHA-256 is {actual}, but {expected} was declared; nothing was stored"
            ),
        ),
        BlobError::LengthMismatch { expected, actual } => ApiError::bad_request(
            "length-mismatch",
            format!(
                "{actual} bytes were received, but {expected} were declared; nothing was stored"
            ),
        ),
        BlobError::RangeNotSatisfiable { start, end, len } => ApiError::new(
            StatusCode::RANGE_NOT_SATISFIABLE,
            "range-not-satisfiable",
            format!("bytes {start}..{end} are not within the blob's {len} bytes"),
        ),
        // The object store could not be reached or refused us: the client may retry later.
        e @ BlobError::ObjectStore { .. } => {
            tracing::error!(error = %e, "object store");
            ApiError::unavailable("the blob store is not answering; retry shortly")
        }
        other => ApiError::internal("blob store", other),
    }
}

fn http_date(t: SystemTime) -> HeaderValue {
    HeaderValue::from_str(&httpdate::fmt_http_date(t)).unwrap_or(HeaderValue::from_static(""))
}

fn expires_time(ms: i64) -> SystemTime {
    SystemTime::UNIX_EPOCH + Duration::from_millis(u64::try_from(ms).unwrap_or(0))
}

/// `OPTIONS /api/v1/uploads`: what this tus server supports.
async fn options(State(state): State<AppState>) -> Response {
    let mut response = StatusCode::NO_CONTENT.into_response();
    let h = response.headers_mut();
    h.insert(
        HeaderName::from_static("tus-version"),
        HeaderValue::from_static(TUS_VERSION),
    );
    h.insert(
        HeaderName::from_static("tus-extension"),
        HeaderValue::from_static(TUS_EXTENSIONS),
    );
    h.insert(
        HeaderName::from_static("tus-checksum-algorithm"),
        HeaderValue::from_static("sha256"),
    );
    h.insert(
        HeaderName::from_static("tus-max-size"),
        HeaderValue::from(state.settings.max_upload_bytes),
    );
    tus_headers(&mut response);
    response
}

/// Parses `Upload-Metadata`: comma-separated `key base64(value)` pairs (value optional).
fn parse_metadata(text: &str) -> ApiResult<serde_json::Map<String, serde_json::Value>> {
    let mut out = serde_json::Map::new();
    for pair in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let mut parts = pair.splitn(2, ' ');
        let key = parts.next().unwrap_or("");
        if key.is_empty() || !key.bytes().all(|b| b.is_ascii_graphic() && b != b',') {
            return Err(ApiError::bad_request(
                "invalid-metadata",
                format!("Upload-Metadata key `{key}` is not valid"),
            ));
        }
        let value = match parts.next().map(str::trim) {
            None | Some("") => String::new(),
            Some(encoded) => {
                let bytes = base64::engine::general_purpose::STANDARD
                    .decode(encoded)
                    .map_err(|_| {
                        ApiError::bad_request(
                            "invalid-metadata",
                            format!("Upload-Metadata value of `{key}` is not base64"),
                        )
                    })?;
                String::from_utf8(bytes).map_err(|_| {
                    ApiError::bad_request(
                        "invalid-metadata",
                        format!("Upload-Metadata value of `{key}` is not UTF-8"),
                    )
                })?
            }
        };
        if out.insert(key.to_owned(), value.into()).is_some() {
            return Err(ApiError::bad_request(
                "invalid-metadata",
                format!("Upload-Metadata key `{key}` appears twice"),
            ));
        }
    }
    Ok(out)
}

fn meta_str<'a>(
    meta: &'a serde_json::Map<String, serde_json::Value>,
    key: &str,
) -> Option<&'a str> {
    meta.get(key)
        .and_then(|v| v.as_str())
        .filter(|s| !s.is_empty())
}

/// What an upload's metadata says it will become.
fn new_upload(state: &AppState, headers: &HeaderMap) -> ApiResult<NewUpload> {
    let length: i64 = header_str(headers, &UPLOAD_LENGTH)
        .ok_or_else(|| {
            ApiError::bad_request(
                "missing-upload-length",
                "Upload-Length is required (deferred length is not supported)",
            )
        })?
        .parse()
        .map_err(|_| {
            ApiError::bad_request(
                "invalid-upload-length",
                "Upload-Length must be a non-negative integer",
            )
        })?;
    if length < 0 {
        return Err(ApiError::bad_request(
            "invalid-upload-length",
            "Upload-Length must be a non-negative integer",
        ));
    }
    if length as u64 > state.settings.max_upload_bytes {
        return Err(ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "upload-too-large",
            format!(
                "Upload-Length {length} exceeds this server's limit of {} bytes",
                state.settings.max_upload_bytes
            ),
        ));
    }
    let meta = parse_metadata(header_str(headers, &UPLOAD_METADATA).unwrap_or(""))?;
    let mut problems = Vec::new();
    let uuid_field = |key: &str, problems: &mut Vec<FieldError>| -> Option<Uuid> {
        let v = meta_str(&meta, key)?;
        match Uuid::parse_str(v) {
            Ok(u) => Some(u),
            Err(_) => {
                problems.push(FieldError::new(
                    format!("/metadata/{key}"),
                    "must be a UUID",
                ));
                None
            }
        }
    };
    let take_id = uuid_field("take", &mut problems);
    if take_id.is_none() && meta_str(&meta, "take").is_none() {
        problems.push(FieldError::new(
            "/metadata/take",
            "is required: the id of the take this file belongs to",
        ));
    }
    let camera_id = uuid_field("camera", &mut problems);
    let kind = match meta_str(&meta, "kind").map(str::parse::<AssetKind>) {
        None => AssetKind::Other,
        Some(Ok(k)) => k,
        Some(Err(e)) => {
            problems.push(FieldError::new("/metadata/kind", e));
            AssetKind::Other
        }
    };
    let name = meta_str(&meta, "name")
        .or_else(|| meta_str(&meta, "filename"))
        .unwrap_or("");
    check_file_name(&mut problems, "/metadata/name", name);
    let sha256 = match meta_str(&meta, "sha256") {
        None => None,
        Some(v) => match Sha256Digest::from_hex(v) {
            Ok(d) => Some(d.to_hex()),
            Err(e) => {
                problems.push(FieldError::new("/metadata/sha256", e.to_string()));
                None
            }
        },
    };
    let media_type = meta_str(&meta, "media_type")
        .or_else(|| meta_str(&meta, "filetype"))
        .unwrap_or("application/octet-stream")
        .to_owned();
    if !problems.is_empty() {
        return Err(ApiError::invalid(problems));
    }
    let expires_ms = store::now_ms() + state.settings.upload_expiry.as_millis() as i64;
    Ok(NewUpload {
        take_id: take_id.unwrap_or_default(),
        camera_id,
        kind,
        name: name.to_owned(),
        media_type,
        length,
        sha256,
        metadata: serde_json::Value::Object(meta),
        expires_ms,
    })
}

/// `POST /api/v1/uploads`: creates an upload (tus creation), optionally with its first bytes.
async fn create(
    State(state): State<AppState>,
    Upload(actor): Upload,
    request: Request,
) -> ApiResult<Response> {
    let headers = request.headers().clone();
    require_tus(&headers).map_err(tus_error)?;
    let new = new_upload(&state, &headers).map_err(tus_error)?;
    let length = new.length as u64;
    let upload = state
        .store
        .create_upload(&actor.id, new)
        .await
        .map_err(|e| tus_error(e.into()))?;
    let id = UploadId::from_uuid(upload.id);
    state
        .blobs
        .uploads()
        .create(&id)
        .await
        .map_err(|e| tus_error(blob_error(e)))?;

    let mut response = StatusCode::CREATED.into_response();
    let location = format!("/api/v1/uploads/{}", upload.id);
    response.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&location).map_err(|e| ApiError::internal("location", e))?,
    );
    response.headers_mut().insert(
        UPLOAD_EXPIRES.clone(),
        http_date(expires_time(upload.expires_at.0)),
    );
    tus_headers(&mut response);

    // creation-with-upload: the body, if any, is the first chunk.
    let has_body = header_str(&headers, &header::CONTENT_TYPE)
        .is_some_and(|c| c.starts_with(OFFSET_OCTET_STREAM));
    if has_body {
        let outcome = receive(&state, &actor.id, &upload, 0, &headers, request.into_body()).await?;
        outcome.decorate(&mut response);
    } else if length == 0 {
        let outcome = finish_upload(&state, &actor.id, upload.id, 0).await?;
        outcome.decorate(&mut response);
    } else {
        response
            .headers_mut()
            .insert(UPLOAD_OFFSET.clone(), HeaderValue::from(0u64));
    }
    Ok(response)
}

async fn load_live(state: &AppState, id: Uuid) -> ApiResult<store::Upload> {
    let upload = known(id, state.store.get_upload(id).await)?;
    live(state, upload).await
}

/// The upload of a row read by `get_upload`; 404 for an unknown id.
fn known(id: Uuid, row: Result<store::Upload, StoreError>) -> ApiResult<store::Upload> {
    row.map_err(|e| match e {
        StoreError::NotFound { .. } => ApiError::not_found(format!("upload {id} does not exist")),
        other => other.into(),
    })
}

/// Whether `upload` is unfinished and past its expiry.
fn expired(upload: &store::Upload) -> bool {
    upload.asset_id.is_none() && upload.expires_at.0 < store::now_ms()
}

/// `upload` after recovering a publish an earlier run did not record; 410 once it expired.
async fn live(state: &AppState, upload: store::Upload) -> ApiResult<store::Upload> {
    let upload = recover_published(state, upload).await?;
    if expired(&upload) {
        return Err(ApiError::new(
            StatusCode::GONE,
            "upload-expired",
            format!("upload {} has expired; start a new one", upload.id),
        ));
    }
    Ok(upload)
}

/// Finishes the bookkeeping of an upload whose blob was published by a server that died
/// before it recorded the asset: `finalize` removes the upload file after linking the blob,
/// and `complete_upload` runs after that, so a crash in between leaves a row without an
/// asset and without a file, which would otherwise answer 404 forever. If the upload
/// declared its SHA-256 and that blob exists with the declared length, the upload is done;
/// recording it is idempotent, so a concurrent finalize in this process is harmless.
async fn recover_published(state: &AppState, upload: store::Upload) -> ApiResult<store::Upload> {
    if upload.asset_id.is_some() {
        return Ok(upload);
    }
    match state
        .blobs
        .uploads()
        .offset(&UploadId::from_uuid(upload.id))
        .await
    {
        Err(BlobError::UploadNotFound(_)) => {}
        _ => return Ok(upload),
    }
    let blob_id = UploadId::from_uuid(upload.id);
    // The note `finalize` leaves names the blob; an upload that declared its digest can also
    // be matched by that.
    let noted = state
        .blobs
        .uploads()
        .published(&blob_id)
        .await
        .map_err(blob_error)?;
    let declared = upload
        .sha256
        .as_deref()
        .and_then(|d| Sha256Digest::from_hex(d).ok());
    let Some(digest) = noted.map(|(d, _)| d).or(declared) else {
        return Ok(upload);
    };
    match state.blobs.recover(&digest).await {
        Ok(Some(len)) if len == upload.length as u64 => {}
        // S3 is not answering: say so (503) rather than let the upload look gone.
        Err(e @ BlobError::ObjectStore { .. }) => return Err(blob_error(e)),
        _ => return Ok(upload),
    }
    tracing::info!(upload = %upload.id, "recording an upload whose blob an earlier run published");
    state
        .store
        .complete_upload("recovery", upload.id, &digest.to_hex(), upload.length)
        .await?;
    state
        .blobs
        .uploads()
        .forget(&blob_id)
        .await
        .map_err(blob_error)?;
    Ok(state.store.get_upload(upload.id).await?)
}

/// The durable offset of an upload: its full length once it became an asset.
async fn durable_offset(state: &AppState, upload: &store::Upload) -> ApiResult<u64> {
    if upload.asset_id.is_some() {
        return Ok(upload.length as u64);
    }
    state
        .blobs
        .uploads()
        .offset(&UploadId::from_uuid(upload.id))
        .await
        .map_err(blob_error)
}

/// `HEAD /api/v1/uploads/{id}`: the durable offset.
async fn head(
    State(state): State<AppState>,
    Upload(actor): Upload,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Response> {
    let mut upload = load_live(&state, id).await.map_err(tus_error)?;
    let offset = durable_offset(&state, &upload).await.map_err(tus_error)?;
    // Every byte is stored but no asset was made: the server died between the last chunk's
    // fsync and finishing the upload. A client seeing offset == length would stop here, so
    // finish it now.
    if upload.asset_id.is_none() && offset == upload.length as u64 {
        let done = finish_upload(&state, &actor.id, id, offset).await?;
        upload.asset_id = done.asset;
    }
    let mut response = StatusCode::OK.into_response();
    let h = response.headers_mut();
    h.insert(UPLOAD_OFFSET.clone(), HeaderValue::from(offset));
    h.insert(UPLOAD_LENGTH.clone(), HeaderValue::from(upload.length));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    if upload.asset_id.is_none() {
        h.insert(
            UPLOAD_EXPIRES.clone(),
            http_date(expires_time(upload.expires_at.0)),
        );
    }
    if let Some(asset) = upload.asset_id
        && let Ok(v) = HeaderValue::from_str(&asset.to_string())
    {
        h.insert(ASSET_ID.clone(), v);
    }
    tus_headers(&mut response);
    Ok(response)
}

/// `GET /api/v1/uploads/{id}`: the upload as JSON (for browsers and scripts).
async fn status(
    State(state): State<AppState>,
    _: Read,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Response> {
    let upload = load_live(&state, id).await?;
    let offset = durable_offset(&state, &upload).await?;
    Ok(axum::Json(serde_json::json!({ "upload": upload, "offset": offset })).into_response())
}

/// `PATCH /api/v1/uploads/{id}`: appends the body at `Upload-Offset`. Needs `upload`; the
/// token check runs alongside the read of the upload's row (see [`authorize_while`]).
async fn append(State(state): State<AppState>, request: Request) -> ApiResult<Response> {
    let (mut parts, body) = request.into_parts();
    let id = ApiPath::<Uuid>::from_request_parts(&mut parts, &state).await;
    let db = &state.store;
    let lookup = async move {
        let ApiPath(id) = id?;
        Ok::<_, ApiError>((id, db.get_upload(id).await))
    };
    // A refused token answers before a malformed id does, as with the extractors.
    let (actor, found) = authorize_while(&parts, &state, Scope::Upload, lookup).await?;
    let (id, row) = found?;
    let headers = parts.headers;
    require_tus(&headers).map_err(tus_error)?;
    let content_type = header_str(&headers, &header::CONTENT_TYPE).unwrap_or("");
    if !content_type.starts_with(OFFSET_OCTET_STREAM) {
        return Err(tus_error(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-media-type",
            format!("a tus PATCH must have Content-Type: {OFFSET_OCTET_STREAM}"),
        )));
    }
    let offset: u64 = header_str(&headers, &UPLOAD_OFFSET)
        .ok_or_else(|| {
            tus_error(ApiError::bad_request(
                "missing-upload-offset",
                "Upload-Offset is required",
            ))
        })?
        .parse()
        .map_err(|_| {
            tus_error(ApiError::bad_request(
                "invalid-upload-offset",
                "Upload-Offset must be a non-negative integer",
            ))
        })?;
    let mut upload = known(id, row).map_err(tus_error)?;
    // A missing upload file is what shows a publish an earlier run did not record; the
    // append's open notices it (see `receive`) without a file lookup of its own here, so only
    // an expired upload takes the long way first.
    if expired(&upload) {
        upload = live(&state, upload).await.map_err(tus_error)?;
    }
    if upload.asset_id.is_some() {
        return Err(tus_error(complete(&upload)));
    }
    let outcome = receive(&state, &actor.id, &upload, offset, &headers, body).await?;
    let mut response = StatusCode::NO_CONTENT.into_response();
    outcome.decorate(&mut response);
    response.headers_mut().insert(
        UPLOAD_EXPIRES.clone(),
        http_date(expires_time(upload.expires_at.0)),
    );
    tus_headers(&mut response);
    Ok(response)
}

/// The answer to a PATCH on an upload that is already complete.
fn complete(upload: &store::Upload) -> ApiError {
    ApiError::conflict(
        "offset-mismatch",
        format!(
            "upload {} is complete; {} bytes are stored",
            upload.id, upload.length
        ),
    )
}

/// The result of receiving a chunk.
struct Received {
    offset: u64,
    asset: Option<Uuid>,
}

impl Received {
    fn decorate(&self, response: &mut Response) {
        response
            .headers_mut()
            .insert(UPLOAD_OFFSET.clone(), HeaderValue::from(self.offset));
        if let Some(asset) = self.asset
            && let Ok(v) = HeaderValue::from_str(&asset.to_string())
        {
            response.headers_mut().insert(ASSET_ID.clone(), v);
        }
    }
}

/// Parses `Upload-Checksum: sha256 <base64>`.
fn chunk_checksum(headers: &HeaderMap) -> ApiResult<Option<[u8; 32]>> {
    let Some(text) = header_str(headers, &UPLOAD_CHECKSUM) else {
        return Ok(None);
    };
    let (algorithm, value) = text.trim().split_once(' ').unwrap_or((text, ""));
    if !algorithm.eq_ignore_ascii_case("sha256") {
        return Err(ApiError::bad_request(
            "unsupported-checksum",
            format!("checksum algorithm `{algorithm}` is not supported; use sha256"),
        ));
    }
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(value.trim())
        .map_err(|_| {
            ApiError::bad_request("invalid-checksum", "Upload-Checksum value must be base64")
        })?;
    let digest: [u8; 32] = bytes.try_into().map_err(|_| {
        ApiError::bad_request(
            "invalid-checksum",
            "Upload-Checksum sha256 value must be 32 bytes",
        )
    })?;
    Ok(Some(digest))
}

/// Streams `body` into the upload at `offset`, verifying the chunk checksum if given, and
/// completes the upload when its last byte arrives.
async fn receive(
    state: &AppState,
    actor: &str,
    upload: &store::Upload,
    offset: u64,
    headers: &HeaderMap,
    body: Body,
) -> ApiResult<Received> {
    let (id, length) = (upload.id, upload.length as u64);
    let expected_chunk = chunk_checksum(headers).map_err(tus_error)?;
    let remaining = length.saturating_sub(offset);
    if let Some(declared) =
        header_str(headers, &header::CONTENT_LENGTH).and_then(|v| v.parse::<u64>().ok())
        && declared > remaining
    {
        return Err(tus_error(ApiError::bad_request(
            "exceeds-upload-length",
            format!(
                "the chunk of {declared} bytes at offset {offset} goes past Upload-Length {length}"
            ),
        )));
    }
    let Ok(_slot) = state.upload_slots.clone().try_acquire_owned() else {
        return Err(tus_error(ApiError::unavailable(
            "too many uploads are receiving data; retry shortly",
        )));
    };
    let blob_id = UploadId::from_uuid(id);
    let mut file = match state.blobs.uploads().open(&blob_id, offset).await {
        Ok(file) => file,
        // The file is gone: either the upload was published by a run that died before it
        // recorded the asset (then it is complete), or it was removed.
        Err(e @ BlobError::UploadNotFound(_)) => {
            let recovered = recover_published(state, upload.clone())
                .await
                .map_err(tus_error)?;
            return Err(tus_error(match recovered.asset_id {
                Some(_) => complete(&recovered),
                None => blob_error(e),
            }));
        }
        Err(e) => return Err(tus_error(blob_error(e))),
    };
    let mut chunk_hasher = expected_chunk.map(|_| Sha256::new());
    let mut stream = body.into_data_stream();
    let mut received: u64 = 0;
    while let Some(frame) = stream.next().await {
        let data = match frame {
            Ok(d) => d,
            Err(e) => {
                // The client went away (or the body limit hit): keep what arrived, it is a
                // valid resume point. The client will not read this answer anyway.
                tracing::info!(upload = %id, error = %e, "upload body broke off");
                let kept = file.commit_partial().await.map_err(blob_error)?;
                state
                    .metrics
                    .upload_bytes
                    .inc_by(kept.saturating_sub(offset));
                return Err(tus_error(ApiError::bad_request(
                    "body-interrupted",
                    "the request body broke off",
                )));
            }
        };
        received += data.len() as u64;
        if received > remaining {
            file.rollback().await.map_err(blob_error)?;
            return Err(tus_error(ApiError::bad_request(
                "exceeds-upload-length",
                format!("the chunk goes past Upload-Length {length}; it was discarded"),
            )));
        }
        if let Some(h) = chunk_hasher.as_mut() {
            h.update(&data);
        }
        if let Err(e) = file.write(&data).await {
            let _ = file.commit_partial().await;
            return Err(tus_error(blob_error(e)));
        }
    }
    if let (Some(h), Some(expected)) = (chunk_hasher, expected_chunk)
        && h.finalize().as_slice() != expected
    {
        file.rollback().await.map_err(blob_error)?;
        return Err(tus_error(ApiError::new(
            checksum_mismatch_status(),
            "checksum-mismatch",
            "the chunk's SHA-256 differs from Upload-Checksum; it was discarded",
        )));
    }
    let new_offset = file.commit().await.map_err(|e| tus_error(blob_error(e)))?;
    state.metrics.upload_bytes.inc_by(new_offset - offset);
    if new_offset == length {
        return finish_upload(state, actor, id, new_offset).await;
    }
    Ok(Received {
        offset: new_offset,
        asset: None,
    })
}

/// Verifies a complete upload, publishes its blob and creates its asset.
async fn finish_upload(
    state: &AppState,
    actor: &str,
    id: Uuid,
    length: u64,
) -> ApiResult<Received> {
    let upload = state
        .store
        .get_upload(id)
        .await
        .map_err(|e| tus_error(e.into()))?;
    let expected = match upload.sha256.as_deref().map(Sha256Digest::from_hex) {
        Some(Ok(d)) => Some(d),
        Some(Err(e)) => return Err(ApiError::internal("stored upload checksum", e)),
        None => None,
    };
    let blob_id = UploadId::from_uuid(id);
    let info = match state
        .blobs
        .finalize_upload(&blob_id, expected, Some(length))
        .await
    {
        Ok(info) => info,
        Err(BlobError::DigestMismatch { expected, actual }) => {
            // The whole file is wrong; keeping it would only invite resuming a broken upload.
            let _ = state.blobs.uploads().remove(&blob_id).await;
            let _ = state.store.delete_upload(actor, id).await;
            return Err(tus_error(ApiError::new(
                checksum_mismatch_status(),
                "checksum-mismatch",
                format!(
                    "the uploaded file's SHA-256 is {actual}, but {expected} was declared; the upload was discarded"
                ),
            )));
        }
        Err(e) => return Err(tus_error(blob_error(e))),
    };
    let asset = state
        .store
        .complete_upload(actor, id, &info.digest.to_hex(), info.len as i64)
        .await
        .map_err(|e| tus_error(e.into()))?;
    state
        .blobs
        .uploads()
        .forget(&blob_id)
        .await
        .map_err(|e| tus_error(blob_error(e)))?;
    Ok(Received {
        offset: length,
        asset: Some(asset.id),
    })
}

/// `DELETE /api/v1/uploads/{id}`: tus termination.
async fn terminate(
    State(state): State<AppState>,
    Upload(actor): Upload,
    ApiPath(id): ApiPath<Uuid>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    require_tus(&headers).map_err(tus_error)?;
    let upload = state
        .store
        .get_upload(id)
        .await
        .map_err(|e| tus_error(e.into()))?;
    if upload.asset_id.is_none() {
        match state.blobs.uploads().remove(&UploadId::from_uuid(id)).await {
            Ok(()) | Err(BlobError::UploadNotFound(_)) => {}
            Err(e) => return Err(tus_error(blob_error(e))),
        }
    }
    state
        .store
        .delete_upload(&actor.id, id)
        .await
        .map_err(|e| tus_error(e.into()))?;
    let mut response = StatusCode::NO_CONTENT.into_response();
    tus_headers(&mut response);
    Ok(response)
}

/// Removes expired uploads (rows and files). Run periodically by the server.
pub async fn expire_uploads(state: &AppState) -> Result<usize, ApiError> {
    let ids = state.store.expired_uploads(store::now_ms()).await?;
    let mut removed = 0;
    for id in ids {
        match state.blobs.uploads().remove(&UploadId::from_uuid(id)).await {
            Ok(()) | Err(BlobError::UploadNotFound(_)) => {}
            Err(BlobError::Busy(_)) => continue,
            Err(e) => return Err(blob_error(e)),
        }
        state.store.delete_upload("expiry", id).await?;
        removed += 1;
    }
    Ok(removed)
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PutQuery {
    /// Kind of asset (default `other`).
    kind: Option<String>,
    /// Camera of the take this file belongs to.
    camera: Option<Uuid>,
}

/// The SHA-256 a small-file PUT declares, from `Content-Digest` or `X-Checksum-Sha256`.
fn declared_digest(headers: &HeaderMap) -> ApiResult<Sha256Digest> {
    if let Some(v) = header_str(headers, &HeaderName::from_static("content-digest")) {
        return Sha256Digest::from_rfc9530(v).map_err(|e| {
            ApiError::bad_request(
                "invalid-checksum",
                format!("Content-Digest must be `sha-256=:<base64>:` ({e})"),
            )
        });
    }
    if let Some(v) = header_str(headers, &HeaderName::from_static("x-checksum-sha256")) {
        return Sha256Digest::from_hex(v.trim()).map_err(|e| {
            ApiError::bad_request(
                "invalid-checksum",
                format!("X-Checksum-Sha256 must be 64 hex digits ({e})"),
            )
        });
    }
    Err(ApiError::bad_request(
        "missing-checksum",
        "a PUT needs Content-Digest: sha-256=:<base64>: or X-Checksum-Sha256: <hex>, so the server can verify it",
    ))
}

/// `PUT /api/v1/takes/{id}/assets/{name}`: stores a small file, verified by its SHA-256.
async fn put_asset(
    State(state): State<AppState>,
    Upload(actor): Upload,
    ApiPath((take_id, name)): ApiPath<(Uuid, String)>,
    ApiQuery(query): ApiQuery<PutQuery>,
    request: Request,
) -> ApiResult<Response> {
    let mut problems = Vec::new();
    check_file_name(&mut problems, "/name", &name);
    let kind = match query.kind.as_deref().map(str::parse::<AssetKind>) {
        None => AssetKind::Other,
        Some(Ok(k)) => k,
        Some(Err(e)) => {
            problems.push(FieldError::new("/kind", e));
            AssetKind::Other
        }
    };
    if !problems.is_empty() {
        return Err(ApiError::invalid(problems));
    }
    let headers = request.headers().clone();
    let expected = declared_digest(&headers)?;
    let media_type = header_str(&headers, &header::CONTENT_TYPE)
        .unwrap_or("application/octet-stream")
        .to_owned();
    let declared_len =
        header_str(&headers, &header::CONTENT_LENGTH).and_then(|v| v.parse::<u64>().ok());
    // Refuse early what cannot become an asset, before reading a byte.
    state.store.get::<store::model::TakeData>(take_id).await?;
    let Ok(_slot) = state.upload_slots.clone().try_acquire_owned() else {
        return Err(ApiError::unavailable(
            "too many uploads are receiving data; retry shortly",
        ));
    };
    if let Some(n) = declared_len {
        state.blobs.check_space(n).await.map_err(blob_error)?;
    }
    let mut writer = state.blobs.writer().await.map_err(blob_error)?;
    let mut stream = request.into_body().into_data_stream();
    while let Some(frame) = stream.next().await {
        let data = frame.map_err(|e| {
            if e.to_string().contains("length limit") {
                ApiError::new(
                    StatusCode::PAYLOAD_TOO_LARGE,
                    "body-too-large",
                    "the file is larger than a PUT accepts; use tus",
                )
            } else {
                ApiError::bad_request(
                    "body-interrupted",
                    "the request body broke off; nothing was stored",
                )
            }
        })?;
        writer.write(&data).await.map_err(blob_error)?;
    }
    let info = writer
        .finish(Some(expected), declared_len)
        .await
        .map_err(blob_error)?;
    state.metrics.upload_bytes.inc_by(info.len);
    let data = AssetData {
        take_id,
        camera_id: query.camera,
        kind,
        name: name.clone(),
        sha256: info.digest.to_hex(),
        media_type,
        size: info.len as i64,
        original_name: Some(name),
    };
    let (record, created) = state.store.put_asset(&actor.id, data).await?;
    let status = if created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    let mut response = (status, axum::Json(&record)).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("\"{}\"", record.version)) {
        response.headers_mut().insert(header::ETAG, v);
    }
    if let Ok(v) = HeaderValue::from_str(&format!("/api/v1/assets/{}", record.id)) {
        response.headers_mut().insert(header::LOCATION, v);
    }
    Ok(response)
}

/// What a `Range` request asks of a blob of known length.
#[derive(Debug, PartialEq, Eq)]
enum RangeAsk {
    Whole,
    Part(std::ops::Range<u64>),
    Unsatisfiable,
}

/// Resolves `Range: bytes=A-B | A- | -N` (one range) against `len`. Anything else (another
/// unit, several ranges, bad syntax) is ignored and the whole blob served, as RFC 9110 §14.2
/// allows a server to do.
fn byte_range(headers: &HeaderMap, len: u64) -> RangeAsk {
    let Some(spec) = header_str(headers, &header::RANGE)
        .and_then(|v| v.trim().strip_prefix("bytes="))
        .filter(|s| !s.contains(','))
    else {
        return RangeAsk::Whole;
    };
    let Some((first, last)) = spec.split_once('-') else {
        return RangeAsk::Whole;
    };
    let (first, last) = (first.trim(), last.trim());
    match (first.parse::<u64>(), last.parse::<u64>()) {
        (Ok(start), Ok(end)) if start <= end => {
            if start >= len {
                RangeAsk::Unsatisfiable
            } else {
                RangeAsk::Part(start..end.min(len - 1) + 1)
            }
        }
        (Ok(start), Err(_)) if last.is_empty() => {
            if start >= len {
                RangeAsk::Unsatisfiable
            } else {
                RangeAsk::Part(start..len)
            }
        }
        (Err(_), Ok(suffix)) if first.is_empty() => {
            if suffix == 0 || len == 0 {
                RangeAsk::Unsatisfiable
            } else {
                RangeAsk::Part(len.saturating_sub(suffix)..len)
            }
        }
        _ => RangeAsk::Whole,
    }
}

fn stream_body(reader: impl tokio::io::AsyncRead + Send + 'static) -> Body {
    Body::from_stream(tokio_util::io::ReaderStream::with_capacity(
        reader,
        256 * 1024,
    ))
}

/// `GET /api/v1/assets/{id}/content`: the asset's bytes, or one byte range of them
/// (`Range`, honoured unless `If-Range` names another version).
async fn download(
    State(state): State<AppState>,
    _: Read,
    ApiPath(id): ApiPath<Uuid>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let asset = state.store.get::<AssetData>(id).await?;
    let digest = Sha256Digest::from_hex(&asset.data.sha256)
        .map_err(|e| ApiError::internal("asset digest", e))?;
    let etag = format!("\"{}\"", asset.data.sha256);
    let size = u64::try_from(asset.data.size).unwrap_or(0);
    let ask = match header_str(&headers, &header::IF_RANGE) {
        Some(v) if v.trim() != etag => RangeAsk::Whole,
        _ => byte_range(&headers, size),
    };
    let mut response = match ask {
        RangeAsk::Unsatisfiable => {
            return Err(ApiError::new(
                StatusCode::RANGE_NOT_SATISFIABLE,
                "range-not-satisfiable",
                format!("the asset has {size} bytes; the requested range is outside them"),
            )
            .with_header(
                header::CONTENT_RANGE,
                HeaderValue::from_str(&format!("bytes */{size}"))
                    .map_err(|e| ApiError::internal("content-range", e))?,
            ));
        }
        RangeAsk::Part(range) => {
            let (reader, total) = state
                .blobs
                .open_range(&digest, range.clone())
                .await
                .map_err(blob_error)?;
            let mut response = stream_body(reader).into_response();
            *response.status_mut() = StatusCode::PARTIAL_CONTENT;
            let h = response.headers_mut();
            h.insert(
                header::CONTENT_LENGTH,
                HeaderValue::from(range.end - range.start),
            );
            h.insert(
                header::CONTENT_RANGE,
                HeaderValue::from_str(&format!("bytes {}-{}/{total}", range.start, range.end - 1))
                    .map_err(|e| ApiError::internal("content-range", e))?,
            );
            response
        }
        RangeAsk::Whole => {
            let (reader, len) = state.blobs.open(&digest).await.map_err(blob_error)?;
            let mut response = stream_body(reader).into_response();
            response
                .headers_mut()
                .insert(header::CONTENT_LENGTH, HeaderValue::from(len));
            response
        }
    };
    let h = response.headers_mut();
    h.insert(header::ACCEPT_RANGES, HeaderValue::from_static("bytes"));
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_str(&asset.data.media_type)
            .unwrap_or(HeaderValue::from_static("application/octet-stream")),
    );
    if let Ok(v) = HeaderValue::from_str(&etag) {
        h.insert(header::ETAG, v);
    }
    if let Ok(v) = HeaderValue::from_str(&format!("sha-256=:{}:", digest.to_base64())) {
        h.insert(HeaderName::from_static("repr-digest"), v);
    }
    Ok(response)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_ranges_resolve_against_the_length() {
        let ask = |range: &str, len: u64| {
            let mut h = HeaderMap::new();
            h.insert(header::RANGE, HeaderValue::from_str(range).unwrap());
            byte_range(&h, len)
        };
        assert_eq!(ask("bytes=0-9", 100), RangeAsk::Part(0..10));
        assert_eq!(ask("bytes=90-200", 100), RangeAsk::Part(90..100));
        assert_eq!(ask("bytes=95-", 100), RangeAsk::Part(95..100));
        assert_eq!(ask("bytes=-10", 100), RangeAsk::Part(90..100));
        assert_eq!(ask("bytes=-500", 100), RangeAsk::Part(0..100));
        assert_eq!(ask("bytes=100-", 100), RangeAsk::Unsatisfiable);
        assert_eq!(ask("bytes=100-120", 100), RangeAsk::Unsatisfiable);
        assert_eq!(ask("bytes=-0", 100), RangeAsk::Unsatisfiable);
        assert_eq!(ask("bytes=0-", 0), RangeAsk::Unsatisfiable);
        // Ignored, so the whole blob is served.
        for ignored in [
            "bytes=9-3",
            "bytes=0-1,5-6",
            "items=0-1",
            "bytes=a-b",
            "bytes=5",
        ] {
            assert_eq!(ask(ignored, 100), RangeAsk::Whole, "{ignored}");
        }
        assert_eq!(byte_range(&HeaderMap::new(), 100), RangeAsk::Whole);
    }

    #[test]
    fn metadata_parses_tus_pairs() {
        let m = parse_metadata(
            "filename d29ybGRfZG9taW5hdGlvbl9wbGFuLnBkZg==,is_confidential,take MTIz",
        )
        .unwrap();
        assert_eq!(m["filename"], "world_domination_plan.pdf");
        assert_eq!(m["is_confidential"], "");
        assert_eq!(m["take"], "123");
        assert!(parse_metadata("a !!!").is_err());
        assert!(parse_metadata("a YQ==,a YQ==").is_err());
    }
}
