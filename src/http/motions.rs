//! Motions: `GET /api/v1/motions` lists them (filter `take`), `GET /api/v1/motions/{id}` returns
//! the record, and `GET /api/v1/motions/{id}.{json,bvh,trc,mcap}` (or the record's path with an
//! `Accept` naming one of those formats' media types) streams the motion in that format.
//! `DELETE` (admin) removes the record; the blobs stay, as every blob does.
//!
//! Exports other than the stored motion JSON are written to a temporary file on the blocking
//! pool and streamed from there: the server never holds a whole export in memory.

use std::io::{BufReader, Seek, SeekFrom};

use axum::Router;
use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use blob::Sha256Digest;
use store::Record;
use store::model::MotionInfo;
use uuid::Uuid;

use super::auth::{Admin, Read};
use super::error::{ApiError, ApiResult};
use super::uploads::blob_error;
use crate::export::ExportFormat;
use crate::state::AppState;

pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/api/v1/motions", get(super::resources::list::<MotionInfo>))
        .route("/api/v1/motions/{id}", get(read).delete(delete))
        .route("/api/v1/motions/{id}/{file}", get(score))
}

/// `GET /api/v1/motions/{id}/score.json` (or `/score`): the motion's Labanotation score JSON;
/// `…/score.svg`: the staff drawn as SVG. 404 until the motion's notate job has run.
async fn score(
    State(state): State<AppState>,
    _: Read,
    Path((id, file)): Path<(String, String)>,
) -> ApiResult<Response> {
    let id = Uuid::parse_str(&id).map_err(|_| {
        ApiError::bad_request(
            "invalid-path",
            format!("`{id}` is not a motion id (a UUID)"),
        )
    })?;
    let svg = match file.as_str() {
        "score" | "score.json" => false,
        "score.svg" => true,
        other => {
            return Err(ApiError::not_found(format!(
                "a motion has `score`, `score.json` and `score.svg`, not `{other}`"
            )));
        }
    };
    let record = state.store.get::<MotionInfo>(id).await?;
    let Some(sha) = record.data.score_sha256.clone() else {
        return Err(ApiError::not_found(format!(
            "motion {id} has no Labanotation score yet (its notate job has not finished)"
        )));
    };
    let digest = Sha256Digest::from_hex(&sha).map_err(|e| ApiError::internal("score digest", e))?;
    let (reader, len) = state.blobs.open(&digest).await.map_err(blob_error)?;
    let mut response = if svg {
        let mut text = String::new();
        tokio::io::AsyncReadExt::read_to_string(&mut { reader }, &mut text)
            .await
            .map_err(|e| ApiError::internal("reading a score", e))?;
        let score = laban::Score::from_json(&text)
            .map_err(|e| ApiError::internal("reading a stored score", e))?;
        let svg = tokio::task::spawn_blocking(move || laban::render_svg(&score))
            .await
            .map_err(|e| ApiError::internal("rendering a score", e))?;
        let mut r = svg.into_response();
        r.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("image/svg+xml"),
        );
        r
    } else {
        let mut r = Body::from_stream(tokio_util::io::ReaderStream::with_capacity(
            reader,
            256 * 1024,
        ))
        .into_response();
        let h = r.headers_mut();
        h.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
        h.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        );
        r
    };
    if let Ok(v) = HeaderValue::from_str(&format!("\"{sha}{}\"", if svg { "-svg" } else { "" })) {
        response.headers_mut().insert(header::ETAG, v);
    }
    Ok(response)
}

/// Splits `{id}` or `{id}.{suffix}` into the id and the export format the suffix names.
fn parse_target(raw: &str) -> ApiResult<(Uuid, Option<ExportFormat>)> {
    let (id, suffix) = match raw.split_once('.') {
        Some((id, suffix)) => (id, Some(suffix)),
        None => (raw, None),
    };
    let id = Uuid::parse_str(id).map_err(|_| {
        ApiError::bad_request(
            "invalid-path",
            format!("`{id}` is not a motion id (a UUID, optionally followed by .json, .bvh, .trc or .mcap)"),
        )
    })?;
    let format = suffix
        .map(|s| {
            s.parse::<ExportFormat>()
                .map_err(|e| ApiError::bad_request("unknown-format", e))
        })
        .transpose()?;
    Ok((id, format))
}

/// The export format an `Accept` header asks for; `None` for JSON records, `*/*` or nothing.
fn accepted_format(headers: &HeaderMap) -> Option<ExportFormat> {
    let accept = headers.get(header::ACCEPT)?.to_str().ok()?;
    accept.split(',').find_map(ExportFormat::from_media_type)
}

async fn read(
    State(state): State<AppState>,
    _: Read,
    Path(raw): Path<String>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let (id, suffix) = parse_target(&raw)?;
    let record = state.store.get::<MotionInfo>(id).await?;
    match suffix.or_else(|| accepted_format(&headers)) {
        None => {
            let mut response = axum::Json(&record).into_response();
            if let Ok(v) = HeaderValue::from_str(&format!("\"{}\"", record.version)) {
                response.headers_mut().insert(header::ETAG, v);
            }
            Ok(response)
        }
        Some(format) => export(&state, &record, format).await,
    }
}

async fn delete(
    state: State<AppState>,
    admin: Admin,
    Path(raw): Path<String>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let (id, suffix) = parse_target(&raw)?;
    if suffix.is_some() {
        return Err(ApiError::bad_request(
            "invalid-path",
            "delete the motion at its own path, without a format suffix",
        ));
    }
    super::resources::delete::<MotionInfo>(state, admin, super::extract::ApiPath(id), headers)
        .await
        .map(IntoResponse::into_response)
}

fn attachment_name(record: &Record<MotionInfo>, format: ExportFormat) -> String {
    let stem: String = record
        .data
        .name
        .rsplit_once('.')
        .map_or(record.data.name.as_str(), |(stem, _)| stem)
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_ ".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    let stem = if stem.trim().is_empty() {
        "motion".to_owned()
    } else {
        stem
    };
    format!("{stem}.{}", format.name())
}

async fn export(
    state: &AppState,
    record: &Record<MotionInfo>,
    format: ExportFormat,
) -> ApiResult<Response> {
    let digest = Sha256Digest::from_hex(&record.data.sha256)
        .map_err(|e| ApiError::internal("motion digest", e))?;
    let (reader, len, etag) = if format == ExportFormat::Json {
        // The stored motion is already the JSON export: stream the blob itself.
        let (reader, len) = state.blobs.open(&digest).await.map_err(blob_error)?;
        (
            Body::from_stream(tokio_util::io::ReaderStream::with_capacity(
                reader,
                256 * 1024,
            )),
            len,
            Some(record.data.sha256.clone()),
        )
    } else {
        // MCAP carries the motion's Laban score too, once there is one.
        let score = match (&record.data.score_sha256, format) {
            (Some(sha), ExportFormat::Mcap) => {
                let score_digest = Sha256Digest::from_hex(sha)
                    .map_err(|e| ApiError::internal("score digest", e))?;
                let (mut r, _) = state.blobs.open(&score_digest).await.map_err(blob_error)?;
                let mut text = String::new();
                tokio::io::AsyncReadExt::read_to_string(&mut r, &mut text)
                    .await
                    .map_err(|e| ApiError::internal("reading a score", e))?;
                Some(
                    serde_json::from_str::<serde_json::Value>(&text)
                        .map_err(|e| ApiError::internal("reading a stored score", e))?,
                )
            }
            _ => None,
        };
        let cameras: Vec<formats::calibration::Camera> = if format == ExportFormat::Mcap {
            let filter = store::ListFilter {
                take: Some(record.data.take_id),
                ..Default::default()
            };
            state
                .store
                .list::<store::model::CameraData>(&filter, None, 1000)
                .await?
                .items
                .iter()
                .map(|c| crate::export::camera_of(&c.data))
                .collect()
        } else {
            Vec::new()
        };
        let (reader, _) = state.blobs.open(&digest).await.map_err(blob_error)?;
        let name = attachment_name(record, format);
        let rt = tokio::runtime::Handle::current();
        let file = tokio::task::spawn_blocking(move || -> Result<std::fs::File, ApiError> {
            let bridge = tokio_util::io::SyncIoBridge::new_with_handle(reader, rt);
            let imported = formats::json::read(BufReader::with_capacity(1 << 20, bridge))
                .map_err(|e| ApiError::internal("reading a stored motion", e))?;
            let mut tmp =
                tempfile::tempfile().map_err(|e| ApiError::internal("export temp file", e))?;
            format
                .write_full(&mut tmp, &imported.motion, &name, score, cameras)
                .map_err(|e| match e {
                    formats::Error::Unsupported { .. } => ApiError::new(
                        axum::http::StatusCode::NOT_ACCEPTABLE,
                        "unsupported-export",
                        format!("this motion cannot be exported as {format}: {e}"),
                    ),
                    other => ApiError::internal("writing an export", other),
                })?;
            tmp.seek(SeekFrom::Start(0))
                .map_err(|e| ApiError::internal("export temp file", e))?;
            Ok(tmp)
        })
        .await
        .map_err(|e| ApiError::internal("export task", e))??;
        let len = file
            .metadata()
            .map_err(|e| ApiError::internal("export temp file", e))?
            .len();
        let file = tokio::fs::File::from_std(file);
        // The export is a pure function of the stored motion and the format.
        // The export is a pure function of the stored motion and the format, except that MCAP
        // also draws the take's current cameras and score: it gets no validator.
        let etag = (format != ExportFormat::Mcap)
            .then(|| format!("{}-{}", record.data.sha256, format.name()));
        (
            Body::from_stream(tokio_util::io::ReaderStream::with_capacity(
                file,
                256 * 1024,
            )),
            len,
            etag,
        )
    };
    let mut response = reader.into_response();
    let h = response.headers_mut();
    h.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(format.media_type()),
    );
    if let Some(Ok(v)) = etag.map(|e| HeaderValue::from_str(&format!("\"{e}\""))) {
        h.insert(header::ETAG, v);
    }
    if let Ok(v) = HeaderValue::from_str(&format!(
        "attachment; filename=\"{}\"",
        attachment_name(record, format)
    )) {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(response)
}
