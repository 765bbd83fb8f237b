//! The browser front end: `GET /` is the app's page, `GET /app/{*path}` its modules, styles and
//! vendored libraries (the files of `static/` listed in [`FILES`], compiled into the binary), and
//! two read-only endpoints the pages need: `GET /api/v1/takes/{id}/media` (a take's cameras,
//! motions and media per camera in one answer) and `GET /api/v1/access` (whether anonymous read is
//! on and what the presented token may do, answered 200 either way so the page can choose between
//! read-only and editing without provoking a 401). It serves no path that is not in the list, so a
//! request can never name a file on disk; it writes nothing.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Json;
use axum::Router;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use store::model::{AssetData, AssetKind, CameraData, MotionInfo, TakeData};
use store::{Entity, ListFilter, Record};
use uuid::Uuid;

use super::auth::Read;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiPath, ApiQuery};
use crate::state::AppState;

macro_rules! files {
    ($($path:literal => $media_type:expr),* $(,)?) => {
        &[$(StaticFile {
            path: $path,
            media_type: $media_type,
            bytes: include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/static/", $path)),
        }),*]
    };
}

/// One file of the front end.
struct StaticFile {
    /// Path under `static/` (and under `/app/`).
    path: &'static str,
    media_type: &'static str,
    bytes: &'static [u8],
}

const JS: &str = "text/javascript; charset=utf-8";

/// Every file the front end is made of. A new file under `static/` must be added here (the test
/// below fails otherwise).
static FILES: &[StaticFile] = files![
    "index.html" => "text/html; charset=utf-8",
    "css/app.css" => "text/css; charset=utf-8",
    "img/favicon.svg" => "image/svg+xml",
    "js/api.js" => JS,
    "js/app.js" => JS,
    "js/browser.js" => JS,
    "js/dom.js" => JS,
    "js/jobs.js" => JS,
    "js/player.js" => JS,
    "js/query.js" => JS,
    "js/router.js" => JS,
    "js/skeleton3d.js" => JS,
    "js/staff.js" => JS,
    "js/take.js" => JS,
    "js/tus.js" => JS,
    "js/upload.js" => JS,
    "js/views.js" => JS,
    "vendor/README.md" => "text/markdown; charset=utf-8",
    "vendor/three/LICENSE" => "text/plain; charset=utf-8",
    "vendor/three/three.core.js" => JS,
    "vendor/three/three.module.js" => JS,
    "vendor/three/addons/controls/OrbitControls.js" => JS,
    "vendor/tus-js-client/LICENSE" => "text/plain; charset=utf-8",
    "vendor/tus-js-client/tus.min.js" => JS,
];

pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/", get(index))
        .route("/app/{*path}", get(asset))
        .route("/api/v1/takes/{id}/media", get(media))
        .route("/api/v1/access", get(access))
}

/// `GET /api/v1/access`.
#[derive(Debug, Serialize)]
pub struct Access {
    /// Whether reads need no token (`--anonymous-read`).
    anonymous_read: bool,
    /// `none` (no `Authorization` header), `valid` or `invalid` (unknown, revoked or malformed).
    token: &'static str,
    /// The highest scope the token grants, if it is valid.
    scope: Option<store::Scope>,
}

async fn access(State(state): State<AppState>, headers: HeaderMap) -> ApiResult<Json<Access>> {
    let anonymous_read = state.settings.anonymous_read;
    let Some(value) = headers.get(header::AUTHORIZATION) else {
        return Ok(Json(Access {
            anonymous_read,
            token: "none",
            scope: None,
        }));
    };
    let secret = value
        .to_str()
        .ok()
        .and_then(|v| {
            v.strip_prefix("Bearer ")
                .or_else(|| v.strip_prefix("bearer "))
        })
        .map(str::trim);
    let token = match secret {
        Some(s) => state.store.authenticate(s).await?,
        None => None,
    };
    let scope = token
        .filter(|t| t.revoked_at.is_none())
        .and_then(|t| t.scopes.iter().max().copied());
    Ok(Json(Access {
        anonymous_read,
        token: if scope.is_some() { "valid" } else { "invalid" },
        scope,
    }))
}

/// The bytes of a listed file. Debug builds read it from the source tree on each request, so
/// that editing the front end needs no rebuild; release builds answer what was compiled in.
async fn file_bytes(file: &StaticFile) -> Vec<u8> {
    if cfg!(debug_assertions) {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/static/").to_owned() + file.path;
        if let Ok(bytes) = tokio::fs::read(path).await {
            return bytes;
        }
    }
    file.bytes.to_vec()
}

async fn serve_file(file: &StaticFile, headers: &HeaderMap) -> Response {
    let bytes = file_bytes(file).await;
    // A validator, so that a reload costs a 304 (and the browser keeps its compiled modules).
    let digest = Sha256::digest(&bytes);
    let etag = format!("\"{}\"", hex16(&digest));
    let fresh = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag));
    let mut response = if fresh {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        bytes.into_response()
    };
    let h = response.headers_mut();
    if let Ok(v) = HeaderValue::from_str(&etag) {
        h.insert(header::ETAG, v);
    }
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(file.media_type),
    );
    // Revalidate every time: the files change with the binary, and loopback is cheap.
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    response
}

fn hex16(digest: &[u8]) -> String {
    digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
}

/// `GET /`: the app's page; every route of the app is a `#/…` fragment of it.
async fn index(headers: HeaderMap) -> Response {
    match FILES.iter().find(|f| f.path == "index.html") {
        Some(f) => serve_file(f, &headers).await,
        None => ApiError::not_found("the front end is not built into this server").into_response(),
    }
}

/// `GET /app/{*path}`: a file of the front end, or a 404 problem.
async fn asset(
    axum::extract::Path(path): axum::extract::Path<String>,
    headers: HeaderMap,
) -> Response {
    match FILES.iter().find(|f| f.path == path) {
        Some(f) => serve_file(f, &headers).await,
        None => ApiError::not_found(format!("the front end has no file `{path}`")).into_response(),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MediaQuery {
    /// Include the frame asset ids of image sequences (default true); cards ask for counts only.
    frames: Option<bool>,
}

/// The media of one view of a take: a camera's video, or its image sequence.
#[derive(Debug, Serialize)]
pub struct View {
    /// The camera, or none for media not tied to one.
    camera_id: Option<Uuid>,
    /// The camera's name (or the media's name).
    name: String,
    /// The video asset, if the view is a video.
    video: Option<Uuid>,
    /// Frames of the image sequence (assets of kind `image-sequence`), in name order.
    frame_count: usize,
    /// Their asset ids, in name order (absent with `frames=false`).
    #[serde(skip_serializing_if = "Option::is_none")]
    frames: Option<Vec<Uuid>>,
    /// Media type of the frames or the video.
    media_type: Option<String>,
}

/// `GET /api/v1/takes/{id}/media`.
#[derive(Debug, Serialize)]
pub struct TakeMedia {
    take: Record<TakeData>,
    cameras: Vec<Record<CameraData>>,
    motions: Vec<Record<MotionInfo>>,
    /// One view per camera that has media, then media without a camera, by name.
    views: Vec<View>,
    /// Every asset that is not a frame of an image sequence (videos, mocap, calibration, …).
    assets: Vec<Record<AssetData>>,
    /// An image to show for the take: the first frame of the first image sequence.
    thumbnail: Option<Uuid>,
}

/// The asset lists of takes shown recently, so that opening a take again (or its card) does not
/// list its thousands of frame assets again. An entry is used only while the audit log's newest
/// entry is the one seen before it was listed: every write of an asset (a PUT, a finished upload,
/// a patch, a delete, a deleted camera or take) adds an audit entry in its own transaction, in any
/// process. On PostgreSQL two transactions may commit out of sequence order, so entries also
/// expire after [`CACHE_TTL`]. Listing a debug build's 7,200 frame records takes 0.2–0.4 s.
static ASSET_CACHE: Mutex<Vec<CachedAssets>> = Mutex::new(Vec::new());
const CACHE_TAKES: usize = 8;
const CACHE_TTL: Duration = Duration::from_secs(30);

struct CachedAssets {
    /// The server (state) it belongs to: tests run several in one process.
    server: usize,
    take: Uuid,
    audit_seq: i64,
    at: Instant,
    assets: Arc<Vec<Record<AssetData>>>,
}

async fn take_assets(state: &AppState, take: Uuid) -> ApiResult<Arc<Vec<Record<AssetData>>>> {
    let server = Arc::as_ptr(&state.settings) as usize;
    let seq = state.store.audit_log(1).await?.first().map_or(0, |e| e.seq);
    let lock = || ASSET_CACHE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(hit) = lock().iter().find(|c| {
        c.server == server && c.take == take && c.audit_seq == seq && c.at.elapsed() < CACHE_TTL
    }) {
        return Ok(hit.assets.clone());
    }
    let assets = Arc::new(all_of_take::<AssetData>(state, take).await?);
    let mut cache = lock();
    cache.retain(|c| !(c.server == server && c.take == take) && c.at.elapsed() < CACHE_TTL);
    if cache.len() >= CACHE_TAKES {
        cache.remove(0);
    }
    cache.push(CachedAssets {
        server,
        take,
        audit_seq: seq,
        at: Instant::now(),
        assets: assets.clone(),
    });
    Ok(assets)
}

/// Every record of a take's collection.
async fn all_of_take<T: Entity>(state: &AppState, take: Uuid) -> ApiResult<Vec<Record<T>>> {
    let filter = ListFilter {
        take: Some(take),
        ..Default::default()
    };
    Ok(state.store.list_all::<T>(&filter).await?)
}

async fn media(
    State(state): State<AppState>,
    _: Read,
    ApiPath(id): ApiPath<Uuid>,
    ApiQuery(q): ApiQuery<MediaQuery>,
) -> ApiResult<Json<TakeMedia>> {
    let take = state.store.get::<TakeData>(id).await?;
    let cameras = all_of_take::<CameraData>(&state, id).await?;
    let motions = all_of_take::<MotionInfo>(&state, id).await?;
    let assets = take_assets(&state, id).await?;
    Ok(Json(take_media(
        take,
        cameras,
        motions,
        &assets,
        q.frames.unwrap_or(true),
    )))
}

/// Groups a take's assets into views: per camera its video or its frames in name order.
fn take_media(
    take: Record<TakeData>,
    mut cameras: Vec<Record<CameraData>>,
    motions: Vec<Record<MotionInfo>>,
    assets: &[Record<AssetData>],
    with_frames: bool,
) -> TakeMedia {
    cameras.sort_by(|a, b| a.data.name.cmp(&b.data.name));
    let mut frames: Vec<&Record<AssetData>> = assets
        .iter()
        .filter(|a| a.data.kind == AssetKind::ImageSequence)
        .collect();
    frames.sort_by(|a, b| a.data.name.cmp(&b.data.name));
    let mut views = Vec::new();
    let camera_ids: Vec<Option<Uuid>> = cameras
        .iter()
        .map(|c| Some(c.id))
        .chain(std::iter::once(None))
        .collect();
    for camera in camera_ids {
        let name = camera
            .and_then(|id| cameras.iter().find(|c| c.id == id))
            .map(|c| c.data.name.clone());
        let own: Vec<&&Record<AssetData>> = frames
            .iter()
            .filter(|a| a.data.camera_id == camera)
            .collect();
        let videos = assets
            .iter()
            .filter(|a| a.data.kind == AssetKind::Video && a.data.camera_id == camera);
        for v in videos {
            views.push(View {
                camera_id: camera,
                name: name.clone().unwrap_or_else(|| v.data.name.clone()),
                video: Some(v.id),
                frame_count: 0,
                frames: None,
                media_type: Some(v.data.media_type.clone()),
            });
        }
        if !own.is_empty() {
            views.push(View {
                camera_id: camera,
                name: name.unwrap_or_else(|| "images".to_owned()),
                video: None,
                frame_count: own.len(),
                frames: with_frames.then(|| own.iter().map(|a| a.id).collect()),
                media_type: own.first().map(|a| a.data.media_type.clone()),
            });
        }
    }
    let thumbnail = views.iter().find(|v| v.frame_count > 0).and_then(|v| {
        frames
            .iter()
            .find(|a| a.data.camera_id == v.camera_id)
            .map(|a| a.id)
    });
    let assets = assets
        .iter()
        .filter(|a| a.data.kind != AssetKind::ImageSequence)
        .cloned()
        .collect();
    TakeMedia {
        take,
        cameras,
        motions,
        views,
        assets,
        thumbnail,
    }
}

#[cfg(test)]
mod tests {
    use super::FILES;

    /// Every file under `static/` (but the API docs page, served by `meta.rs`) is listed, so a new
    /// module cannot be forgotten and answer 404 in production.
    #[test]
    fn every_static_file_is_listed() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("static");
        let mut on_disk = Vec::new();
        let mut stack = vec![root.clone()];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    stack.push(path);
                } else {
                    let rel = path
                        .strip_prefix(&root)
                        .unwrap()
                        .to_str()
                        .unwrap()
                        .to_owned();
                    if rel != "api-docs.html" {
                        on_disk.push(rel);
                    }
                }
            }
        }
        on_disk.sort();
        let mut listed: Vec<String> = FILES.iter().map(|f| f.path.to_owned()).collect();
        listed.sort();
        assert_eq!(listed, on_disk);
    }
}
