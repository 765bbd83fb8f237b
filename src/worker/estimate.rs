//! The `estimate` job: markerless 3D motion from a take's cameras, stored as a motion.
//!
//! What it reads is planned from the store alone ([`plan`], which the HTTP layer also runs to
//! refuse a take that is not ready before it enqueues anything): the take's cameras (their
//! calibration), per camera one video, one image-sequence archive (zip/tar) or image-sequence
//! frames (one asset per frame, in name order), optionally a clean plate and per-frame OpenPose
//! keypoints. The job fetches those blobs into a temporary directory (symlinks into a local blob
//! store, copies from S3), checks the take as `orchesis estimate` does before any compute
//! ([`estimate_cli::check_take`]), then tracks frame by frame, reporting each frame.
//!
//! Resume: frames are tracked in chunks (`chunk_frames`, default 30). After each chunk but the
//! last, the chunk's frame estimates go to a blob and a checkpoint row under the job's result key
//! names every chunk blob so far and the estimation's exact state between frames
//! ([`estimate_cli::EstimationState`]: the tracker's generator and temporal prior, the body's
//! height and position). A later run of the same key (a retry after a crash, in any process)
//! reads the checkpoint and continues at the next chunk. Because the state is the whole state,
//! the motion is the same, byte for byte, however often the job was interrupted, and whatever
//! the chunk size. On success the motion JSON (with each frame's per-joint confidence) is stored
//! and recorded under the result key, as an import's is, a `notate` job is enqueued for it and
//! the checkpoint is deleted (its chunk blobs stay, as every blob does).
//!
//! This module does not know HTTP; the job's parameters and the plan's refusals are typed here
//! and mapped to responses by `http::jobs`.

use std::path::Path;

use blob::Sha256Digest;
use pose::estimate::{FrameEstimate, TrackerOptions};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use store::jobs::Job;
use store::model::{AssetData, AssetKind, CameraData, MotionInfo, TakeData};
use store::{FieldError, ListFilter, Record, Store, StoreError};
use tokio::io::AsyncWriteExt;
use uuid::Uuid;

use super::import::{calibration_of, motion_info, store_error, store_motion_json};
use super::{JobContext, JobEnv, JobError};
use crate::estimate_cli::{self, CameraSource, Estimation, EstimationState, Settings};

/// Frames per checkpoint unless the parameters say otherwise: a crash loses at most this many
/// frames of work (about a second of tracking per frame on this machine), and a long take writes
/// one small blob and one row per chunk.
pub const DEFAULT_CHUNK_FRAMES: u32 = 30;

/// The parameters of an estimate job (`POST /api/v1/takes/{id}/estimate`'s body). Every
/// default is filled in when the job is made, so equal requests have equal result keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EstimateParams {
    /// Seed of every random draw (default 1): one seed, one take, one motion, byte for byte.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Cameras to use, by name, in this order (at least two); default: every camera of the take,
    /// by name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub views: Option<Vec<String>>,
    /// The classic annealed particle filter (every parameter at once, fixed particles and
    /// layers) instead of the adaptive one.
    #[serde(default)]
    pub no_adapt: bool,
    /// Only the first this many frames (default: all).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<u64>,
    /// Frames per checkpoint (1–10000, default 30). The motion does not depend on it.
    #[serde(default = "default_chunk_frames")]
    pub chunk_frames: u32,
    /// σ in frames of the smoothing over time applied to the finished motion (0–10, default
    /// 1.2; 0 keeps every frame as tracked).
    #[serde(default = "default_smoothing_frames")]
    pub smoothing_frames: f64,
    /// The performer's standing height in metres (0.5–2.5), when known; default: measured from
    /// the silhouettes of the first frames.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body_height_m: Option<f64>,
    /// The performer's build, when known: every girth of the body times this (0.5–2.0; 1 is an
    /// average build, the default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub girth: Option<f64>,
    /// For tests of resumption: the job's first attempt fails (retryably) after writing this
    /// many checkpoints, as a crash there would; the retry resumes from the last one. Left out
    /// of the OpenAPI document, and refused as an unknown field unless the server runs with
    /// `--test-hooks`: it is no feature for clients.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(ignore)]
    pub interrupt_after_chunks: Option<u32>,
}

fn default_seed() -> u64 {
    1
}

fn default_chunk_frames() -> u32 {
    DEFAULT_CHUNK_FRAMES
}

fn default_smoothing_frames() -> f64 {
    pose::estimate::SMOOTHING_FRAMES
}

impl Default for EstimateParams {
    fn default() -> Self {
        EstimateParams {
            seed: default_seed(),
            views: None,
            no_adapt: false,
            frames: None,
            chunk_frames: DEFAULT_CHUNK_FRAMES,
            smoothing_frames: default_smoothing_frames(),
            body_height_m: None,
            girth: None,
            interrupt_after_chunks: None,
        }
    }
}

/// Most frames one job estimates (about a day of video at 60 fps).
const MAX_FRAMES: u64 = 5_000_000;

impl EstimateParams {
    /// What is wrong with the values (their types are checked by deserialising), by JSON pointer.
    pub fn problems(&self) -> Vec<FieldError> {
        let mut e = Vec::new();
        if let Some(v) = &self.views {
            if v.len() < 2 {
                e.push(FieldError::new(
                    "/views",
                    format!(
                        "pose estimation needs at least two cameras, `views` names {}",
                        v.len()
                    ),
                ));
            }
            for (i, name) in v.iter().enumerate() {
                if name.trim().is_empty() {
                    e.push(FieldError::new(format!("/views/{i}"), "must name a camera"));
                } else if v[..i].contains(name) {
                    e.push(FieldError::new(
                        format!("/views/{i}"),
                        format!("names camera `{name}` twice"),
                    ));
                }
            }
        }
        if let Some(n) = self.frames
            && !(1..=MAX_FRAMES).contains(&n)
        {
            e.push(FieldError::new(
                "/frames",
                format!("must be between 1 and {MAX_FRAMES}"),
            ));
        }
        if !(1..=10_000).contains(&self.chunk_frames) {
            e.push(FieldError::new(
                "/chunk_frames",
                "must be between 1 and 10000",
            ));
        }
        let most = pose::estimate::MAX_SMOOTHING_FRAMES;
        if !(0.0..=most).contains(&self.smoothing_frames) {
            e.push(FieldError::new(
                "/smoothing_frames",
                format!("must be between 0 and {most} (frames)"),
            ));
        }
        let given = [
            (
                "/body_height_m",
                self.body_height_m,
                estimate_cli::BODY_HEIGHT_M,
                "metres",
            ),
            (
                "/girth",
                self.girth,
                estimate_cli::GIRTH,
                "1 is an average build",
            ),
        ];
        for (pointer, value, range, unit) in given {
            if let Some(Err(m)) = value.map(|v| estimate_cli::within(v, &range, unit)) {
                e.push(FieldError::new(pointer, m));
            }
        }
        if self.interrupt_after_chunks == Some(0) {
            e.push(FieldError::new(
                "/interrupt_after_chunks",
                "must be at least 1",
            ));
        }
        e
    }
}

/// Where one camera's frames come from.
#[derive(Debug, Clone)]
pub enum Media {
    /// A video file (H.264 MP4, or another codec through ffmpeg).
    Video(Record<AssetData>),
    /// One zip or tar archive of images.
    Archive(Record<AssetData>),
    /// One image asset per frame, in name order (what the browser uploads from a camera folder).
    Frames(Vec<Record<AssetData>>),
}

/// One camera as the job reads it.
#[derive(Debug, Clone)]
pub struct PlannedCamera {
    pub camera: Record<CameraData>,
    pub media: Media,
    /// The clean plate: an asset of kind `other` of this camera whose name says `background`,
    /// or one without a camera named `<camera>_background.png` (or `.jpg`), as `orchesis synth`
    /// writes it.
    pub background: Option<Record<AssetData>>,
    /// OpenPose keypoint files of this camera (kind `keypoints`, one JSON per frame), in name
    /// order.
    pub keypoints: Vec<Record<AssetData>>,
}

impl PlannedCamera {
    /// A content hash of everything the job reads for this camera: its calibration and the
    /// digests of its media, clean plate and keypoints.
    fn fingerprint(&self) -> String {
        let digests = |v: &[Record<AssetData>]| -> Vec<String> {
            v.iter().map(|a| a.data.sha256.clone()).collect()
        };
        let media = match &self.media {
            Media::Video(a) => serde_json::json!(["video", a.data.sha256]),
            Media::Archive(a) => serde_json::json!(["archive", a.data.sha256]),
            Media::Frames(f) => serde_json::json!(["frames", digests(f)]),
        };
        let doc = serde_json::json!({
            "camera": self.camera.data,
            "media": media,
            "background": self.background.as_ref().map(|a| &a.data.sha256),
            "keypoints": digests(&self.keypoints),
        });
        hex::encode(Sha256::digest(doc.to_string().as_bytes()))
    }
}

/// What an estimate job of a take reads.
#[derive(Debug, Clone)]
pub struct Plan {
    pub take: Record<TakeData>,
    /// The take's frame rate.
    pub fps: f64,
    /// The cameras used, in the order the job uses them.
    pub cameras: Vec<PlannedCamera>,
}

impl Plan {
    /// The job's inputs: one content hash per camera, in order.
    pub fn inputs(&self) -> Vec<String> {
        self.cameras
            .iter()
            .map(PlannedCamera::fingerprint)
            .collect()
    }
}

/// Why a take cannot be estimated as asked (each a stable case the HTTP layer maps to a code).
#[derive(Debug)]
pub enum PlanError {
    /// Reading the store failed (or the take does not exist: `NotFound`).
    Store(StoreError),
    /// The take has no `fps`.
    NoFps,
    /// Fewer than two cameras.
    NotEnoughCameras(String),
    /// `views` names a camera the take does not have: (index in `views`, message).
    UnknownView(usize, String),
    /// A camera has no video or image sequence.
    CameraWithoutMedia(String),
    /// A camera's media cannot be used as it is (two videos, a video and frames, …).
    UnusableMedia(String),
}

impl std::fmt::Display for PlanError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlanError::Store(e) => write!(f, "{e}"),
            PlanError::NoFps => f.write_str(
                "the take has no fps: set the take's frame rate (PATCH its `fps`) before estimating",
            ),
            PlanError::NotEnoughCameras(m)
            | PlanError::UnknownView(_, m)
            | PlanError::CameraWithoutMedia(m)
            | PlanError::UnusableMedia(m) => f.write_str(m),
        }
    }
}

impl From<StoreError> for PlanError {
    fn from(e: StoreError) -> Self {
        PlanError::Store(e)
    }
}

/// Every record of a take's collection.
async fn all_of_take<T: store::Entity>(
    store: &Store,
    take: Uuid,
) -> Result<Vec<Record<T>>, StoreError> {
    let filter = ListFilter {
        take: Some(take),
        ..Default::default()
    };
    store.list_all::<T>(&filter).await
}

fn is_archive(name: &str) -> bool {
    let n = name.to_ascii_lowercase();
    [".zip", ".tar", ".tar.gz", ".tgz"]
        .iter()
        .any(|e| n.ends_with(e))
}

fn is_image(name: &str) -> bool {
    let n = name.to_ascii_lowercase();
    [".png", ".jpg", ".jpeg"].iter().any(|e| n.ends_with(e))
}

/// Plans an estimate of take `take` with `params` from the store's records alone (no blob is
/// read): which cameras, in which order, and which assets of each.
pub async fn plan(store: &Store, take: Uuid, params: &EstimateParams) -> Result<Plan, PlanError> {
    let take = store.get::<TakeData>(take).await?;
    let Some(fps) = take.data.fps else {
        return Err(PlanError::NoFps);
    };
    let mut cameras = all_of_take::<CameraData>(store, take.id).await?;
    cameras.sort_by(|a, b| a.data.name.cmp(&b.data.name));
    let names = || {
        if cameras.is_empty() {
            "none".to_owned()
        } else {
            cameras
                .iter()
                .map(|c| c.data.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let chosen: Vec<Record<CameraData>> = match &params.views {
        None => cameras.clone(),
        Some(views) => {
            let mut out = Vec::new();
            for (i, v) in views.iter().enumerate() {
                let Some(c) = cameras.iter().find(|c| &c.data.name == v) else {
                    return Err(PlanError::UnknownView(
                        i,
                        format!("the take has no camera `{v}` (it has {})", names()),
                    ));
                };
                out.push(c.clone());
            }
            out
        }
    };
    if chosen.len() < 2 {
        return Err(PlanError::NotEnoughCameras(format!(
            "pose estimation needs at least two calibrated cameras; the take has {} ({}). Upload a \
             calibration (its import job creates the cameras) or create the cameras",
            cameras.len(),
            names()
        )));
    }
    let mut assets = all_of_take::<AssetData>(store, take.id).await?;
    assets.sort_by(|a, b| a.data.name.cmp(&b.data.name));
    let mut planned = Vec::new();
    for camera in chosen {
        let name = &camera.data.name;
        let own: Vec<&Record<AssetData>> = assets
            .iter()
            .filter(|a| a.data.camera_id == Some(camera.id))
            .collect();
        let of_kind = |k: AssetKind| -> Vec<Record<AssetData>> {
            own.iter()
                .filter(|a| a.data.kind == k)
                .map(|a| (*a).clone())
                .collect()
        };
        let videos = of_kind(AssetKind::Video);
        let (archives, frames): (Vec<_>, Vec<_>) = of_kind(AssetKind::ImageSequence)
            .into_iter()
            .partition(|a| is_archive(&a.data.name));
        let mut sources: Vec<String> = videos
            .iter()
            .chain(&archives)
            .map(|a| format!("`{}`", a.data.name))
            .collect();
        if !frames.is_empty() {
            sources.push(format!("{} image-sequence frames", frames.len()));
        }
        let media = match (videos.len(), archives.len(), frames.is_empty()) {
            (0, 0, true) => {
                return Err(PlanError::CameraWithoutMedia(format!(
                    "camera `{name}` has no video or image sequence: upload one (an asset of kind \
                     `video` or `image-sequence` with this camera), or leave the camera out with \
                     `views`"
                )));
            }
            (1, 0, true) => Media::Video(videos[0].clone()),
            (0, 1, true) => Media::Archive(archives[0].clone()),
            (0, 0, false) => Media::Frames(frames),
            _ => {
                return Err(PlanError::UnusableMedia(format!(
                    "camera `{name}` has more than one source of frames ({}): keep one",
                    sources.join(", ")
                )));
            }
        };
        let prefix = format!("{}_background.", name.to_ascii_lowercase());
        let backgrounds: Vec<Record<AssetData>> = assets
            .iter()
            .filter(|a| a.data.kind == AssetKind::Other && is_image(&a.data.name))
            .filter(|a| match a.data.camera_id {
                Some(id) => {
                    id == camera.id && a.data.name.to_ascii_lowercase().contains("background")
                }
                None => a.data.name.to_ascii_lowercase().starts_with(&prefix),
            })
            .cloned()
            .collect();
        if backgrounds.len() > 1 {
            return Err(PlanError::UnusableMedia(format!(
                "camera `{name}` has {} clean plates ({}): keep one",
                backgrounds.len(),
                backgrounds
                    .iter()
                    .map(|a| format!("`{}`", a.data.name))
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let keypoints = of_kind(AssetKind::Keypoints);
        if let Some(bad) = keypoints
            .iter()
            .find(|a| !a.data.name.to_ascii_lowercase().ends_with(".json"))
        {
            return Err(PlanError::UnusableMedia(format!(
                "camera `{name}`: keypoints `{}` is not an OpenPose JSON file (keypoints are one \
                 `.json` file per frame)",
                bad.data.name
            )));
        }
        planned.push(PlannedCamera {
            camera,
            media,
            background: backgrounds.into_iter().next(),
            keypoints,
        });
    }
    Ok(Plan {
        take,
        fps,
        cameras: planned,
    })
}

/// A checkpoint's `data`: the chunk blobs so far and the state after the last of them.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointData {
    /// [`CHECKPOINT_VERSION`].
    version: u32,
    /// Frames the job estimates in all.
    frames: usize,
    chunk_frames: usize,
    /// SHA-256 of each chunk's blob (a JSON array of its frames' estimates), in order.
    chunks: Vec<String>,
    /// The estimation after the last chunk.
    state: EstimationState,
}

/// Version of the checkpoint layout; a checkpoint of another version is not read.
const CHECKPOINT_VERSION: u32 = 1;

fn blob_error(what: &str) -> impl Fn(blob::BlobError) -> JobError + '_ {
    move |e| match e {
        blob::BlobError::NotFound(d) => {
            JobError::Permanent(format!("{what}: blob {} is missing", d.to_hex()))
        }
        other => JobError::Retryable(format!("{what}: {other}")),
    }
}

fn io_error(what: &str) -> impl Fn(std::io::Error) -> JobError + '_ {
    move |e| JobError::Retryable(format!("{what}: {e}"))
}

/// Makes asset `asset`'s bytes readable at `dest`: a symlink to the blob file in a local store,
/// otherwise a copy read through the blob store (S3).
fn fetch(
    rt: &tokio::runtime::Handle,
    blobs: &blob::BlobStore,
    asset: &Record<AssetData>,
    dest: &Path,
) -> Result<(), JobError> {
    let what = format!("reading asset `{}`", asset.data.name);
    let digest = Sha256Digest::from_hex(&asset.data.sha256)
        .map_err(|e| JobError::Permanent(format!("asset {} has a bad hash: {e}", asset.id)))?;
    #[cfg(unix)]
    if let blob::BlobStore::Local(local) = blobs {
        let path = local.path_of(&digest);
        if path.is_file() {
            return std::os::unix::fs::symlink(&path, dest).map_err(io_error(&what));
        }
    }
    rt.block_on(async {
        let (mut reader, _) = blobs.open(&digest).await.map_err(blob_error(&what))?;
        let mut file = tokio::fs::File::create(dest)
            .await
            .map_err(io_error(&what))?;
        tokio::io::copy(&mut reader, &mut file)
            .await
            .map_err(io_error(&what))?;
        file.flush().await.map_err(io_error(&what))
    })
}

/// The directory of the `i`-th camera's files under the job's temporary directory `root`.
fn camera_dir(root: &Path, i: usize) -> std::path::PathBuf {
    root.join(format!("cam{i:03}"))
}

/// Fetches every camera's assets under `root` and describes them as the estimator's cameras.
/// Files keep their asset names (plain file names, checked by the store), so the frame readers
/// see their extensions and order image frames by the numbers in their names; each role has its
/// own directory (`media/` for a video or archive, `frames/`, `plate/`, `keypoints/`), so no
/// two names meet.
fn materialise(
    rt: &tokio::runtime::Handle,
    blobs: &blob::BlobStore,
    plan: &Plan,
    root: &Path,
) -> Result<Vec<CameraSource>, JobError> {
    let mut out = Vec::new();
    for (i, c) in plan.cameras.iter().enumerate() {
        let name = &c.camera.data.name;
        let camera = vision::Camera::try_from(&calibration_of(&c.camera.data))
            .map_err(|e| JobError::Permanent(format!("camera `{name}`: {e}")))?;
        let dir = camera_dir(root, i);
        let mkdir =
            |d: &Path| std::fs::create_dir_all(d).map_err(io_error("a temporary directory"));
        mkdir(&dir)?;
        let fetch_into =
            |d: &Path, a: &Record<AssetData>| -> Result<std::path::PathBuf, JobError> {
                let p = d.join(&a.data.name);
                fetch(rt, blobs, a, &p)?;
                Ok(p)
            };
        let frames = match &c.media {
            Media::Video(a) | Media::Archive(a) => {
                let d = dir.join("media");
                mkdir(&d)?;
                fetch_into(&d, a)?
            }
            Media::Frames(list) => {
                let d = dir.join("frames");
                mkdir(&d)?;
                for a in list {
                    fetch_into(&d, a)?;
                }
                d
            }
        };
        let background = match &c.background {
            None => None,
            Some(a) => {
                let d = dir.join("plate");
                mkdir(&d)?;
                Some(fetch_into(&d, a)?)
            }
        };
        let keypoints = if c.keypoints.is_empty() {
            None
        } else {
            let d = dir.join("keypoints");
            mkdir(&d)?;
            for a in &c.keypoints {
                fetch_into(&d, a)?;
            }
            Some(d)
        };
        out.push(CameraSource {
            name: name.clone(),
            camera,
            frames,
            background,
            keypoints,
            keypoint_format: None,
            // The store keeps no per-camera time offset yet: the views are taken as in sync.
            offset_s: 0.0,
        });
    }
    Ok(out)
}

/// An estimator's error as the job reports it: the job's temporary directory left out of the
/// paths it names, which then read as the assets' names (`frames/…` for a camera's image frames,
/// `keypoints/…` for its keypoint files).
fn tidy(e: &anyhow::Error, root: &Path, cameras: usize) -> String {
    let mut text = format!("{e:#}");
    for i in 0..cameras {
        let dir = camera_dir(root, i).display().to_string();
        for role in ["media/", "plate/", ""] {
            text = text.replace(&format!("{dir}/{role}"), "");
        }
    }
    text.replace(&root.display().to_string(), "")
}

/// Stores `bytes` as a blob.
fn put_bytes(
    rt: &tokio::runtime::Handle,
    blobs: &blob::BlobStore,
    bytes: &[u8],
    what: &str,
) -> Result<blob::BlobInfo, JobError> {
    rt.block_on(async {
        let mut w = blobs.writer().await?;
        for chunk in bytes.chunks(1 << 20) {
            w.write(chunk).await?;
        }
        w.finish(None, None).await
    })
    .map_err(|e| JobError::Retryable(format!("storing {what}: {e}")))
}

/// Reads a blob whole (chunk blobs are small).
fn get_bytes(
    rt: &tokio::runtime::Handle,
    blobs: &blob::BlobStore,
    hex: &str,
    what: &str,
) -> Result<Vec<u8>, JobError> {
    let digest = Sha256Digest::from_hex(hex)
        .map_err(|e| JobError::Permanent(format!("{what}: bad digest: {e}")))?;
    rt.block_on(async {
        let (mut r, len) = blobs.open(&digest).await.map_err(blob_error(what))?;
        let mut out = Vec::with_capacity(len as usize);
        tokio::io::AsyncReadExt::read_to_end(&mut r, &mut out)
            .await
            .map_err(io_error(what))?;
        Ok(out)
    })
}

/// A checkpoint to continue from: its data and the frames of its chunks.
struct Resume {
    data: CheckpointData,
    frames: Vec<FrameEstimate>,
}

/// Reads the checkpoint of `job`'s result key, if there is one that fits an estimation of
/// `total` frames in chunks of `chunk_frames`. One that does not fit (another layout, a chunk
/// that does not parse) is deleted, and the estimation starts from the beginning.
fn load_checkpoint(
    env: &JobEnv,
    blobs: &blob::BlobStore,
    job: &Job,
    total: usize,
    chunk_frames: usize,
) -> Result<Option<Resume>, JobError> {
    let rt = &env.runtime;
    let Some(c) = rt
        .block_on(env.store.checkpoint(&job.result_key))
        .map_err(store_error)?
    else {
        return Ok(None);
    };
    let unusable = |why: String| -> Result<Option<Resume>, JobError> {
        tracing::warn!(job = %job.id, "estimate checkpoint not used: {why}; starting again");
        rt.block_on(env.store.delete_checkpoint(&job.result_key))
            .map_err(store_error)?;
        Ok(None)
    };
    let data: CheckpointData = match serde_json::from_value(c.data) {
        Ok(d) => d,
        Err(e) => return unusable(format!("it does not parse: {e}")),
    };
    if data.version != CHECKPOINT_VERSION
        || data.frames != total
        || data.chunk_frames != chunk_frames
        || data.state.next_frame != data.chunks.len() * chunk_frames
        || c.done != data.state.next_frame as i64
    {
        return unusable(format!(
            "it is of another estimation (version {}, {} frames in chunks of {}, {} chunks, next frame {})",
            data.version,
            data.frames,
            data.chunk_frames,
            data.chunks.len(),
            data.state.next_frame
        ));
    }
    let mut frames = Vec::with_capacity(data.state.next_frame);
    for (i, hex) in data.chunks.iter().enumerate() {
        let bytes = get_bytes(rt, blobs, hex, "reading a checkpoint chunk")?;
        match serde_json::from_slice::<Vec<FrameEstimate>>(&bytes) {
            Ok(f) if f.len() == chunk_frames => frames.extend(f),
            Ok(f) => {
                return unusable(format!(
                    "chunk {i} holds {} frames, not {chunk_frames}",
                    f.len()
                ));
            }
            Err(e) => return unusable(format!("chunk {i} does not parse: {e}")),
        }
    }
    Ok(Some(Resume { data, frames }))
}

pub fn run(job: &Job, ctx: &JobContext, env: &JobEnv) -> Result<serde_json::Value, JobError> {
    let params: EstimateParams = serde_json::from_value(job.params.clone())
        .map_err(|e| JobError::Permanent(format!("invalid estimate parameters: {e}")))?;
    if let Some(p) = params.problems().first() {
        return Err(JobError::Permanent(format!(
            "invalid estimate parameters: {} {}",
            p.path, p.message
        )));
    }
    let take_id = job
        .take_id
        .ok_or_else(|| JobError::Permanent("an estimate job names its take".into()))?;
    let blobs = env
        .blobs
        .as_ref()
        .ok_or_else(|| JobError::Permanent("this worker has no blob store".into()))?;
    let rt = &env.runtime;
    ctx.report(0, 0, "reading");
    let plan = rt
        .block_on(plan(&env.store, take_id, &params))
        .map_err(|e| match e {
            PlanError::Store(e) => store_error(e),
            other => JobError::Permanent(other.to_string()),
        })?;
    if plan.inputs() != job.inputs {
        return Err(JobError::Permanent(
            "the take's cameras or media have changed since this job was enqueued: start a new \
             estimate (POST /api/v1/takes/{id}/estimate)"
                .into(),
        ));
    }
    let dir = tempfile::Builder::new()
        .prefix("orchesis-estimate-")
        .tempdir()
        .map_err(io_error("creating a temporary directory"))?;
    let sources = materialise(rt, blobs, &plan, dir.path())?;
    // A take that fails here would fail on every retry: checked before any compute, as the CLI.
    let n = plan.cameras.len();
    let failed = |e: anyhow::Error| JobError::Permanent(tidy(&e, dir.path(), n));
    let take = estimate_cli::check_take(dir.path(), plan.fps, None, sources).map_err(failed)?;
    let settings = Settings {
        tracker: TrackerOptions {
            seed: params.seed,
            adaptive: !params.no_adapt,
            ..TrackerOptions::default()
        },
        downscale: None,
        body_height: params.body_height_m,
        girth: params.girth,
        max_frames: params.frames.map(|n| n as usize),
        smoothing_frames: params.smoothing_frames,
        progress: false,
        debug_dir: None,
    };
    let total = estimate_cli::frames_to_estimate(&take, &settings);
    let chunk = params.chunk_frames as usize;
    let (mut estimation, mut frames, mut chunks) =
        match load_checkpoint(env, blobs, job, total, chunk)? {
            Some(r) => {
                tracing::info!(job = %job.id, frame = r.data.state.next_frame, total,
                    "estimate: resuming from its checkpoint");
                let e = Estimation::resume(&take, &settings, &r.data.state).map_err(failed)?;
                (e, r.frames, r.data.chunks)
            }
            None => {
                let e = Estimation::start(&take, &settings).map_err(failed)?;
                (e, Vec::with_capacity(total), Vec::new())
            }
        };
    let resumed_from = estimation.next_frame();
    let mut written = 0;
    ctx.report(resumed_from as i64, total as i64, "tracking");
    while !estimation.is_done() {
        if ctx.should_stop() {
            return Err(JobError::Retryable("stopped".into()));
        }
        let est = estimation.step().map_err(failed)?;
        frames.push(est);
        let done = estimation.next_frame();
        ctx.report(done as i64, total as i64, "tracking");
        // A checkpoint after every chunk but the last (after the last, the motion is stored).
        if done.is_multiple_of(chunk) && !estimation.is_done() {
            let bytes = serde_json::to_vec(&frames[done - chunk..done])
                .map_err(|e| JobError::Permanent(format!("encoding a checkpoint: {e}")))?;
            let info = put_bytes(rt, blobs, &bytes, "a checkpoint chunk")?;
            chunks.push(info.digest.to_hex());
            let data = CheckpointData {
                version: CHECKPOINT_VERSION,
                frames: total,
                chunk_frames: chunk,
                chunks: chunks.clone(),
                state: estimation.state(),
            };
            let data = serde_json::to_value(&data)
                .map_err(|e| JobError::Permanent(format!("encoding a checkpoint: {e}")))?;
            rt.block_on(
                env.store
                    .put_checkpoint(&job.result_key, job.id, done as i64, &data),
            )
            .map_err(store_error)?;
            written += 1;
            if job.attempts == 1 && params.interrupt_after_chunks == Some(written) {
                return Err(JobError::Retryable(format!(
                    "interrupted after checkpoint {written} (frames 0–{} kept), as \
                     `interrupt_after_chunks` asks",
                    done - 1
                )));
            }
        }
    }
    if ctx.should_stop() {
        return Err(JobError::Retryable("stopped".into()));
    }
    ctx.report(total as i64, total as i64, "storing");
    let estimated = estimation.finish(frames).map_err(failed)?;
    let m = &estimated.motion;
    let confidence: Vec<f32> = estimated
        .frames
        .iter()
        .flat_map(|f| f.confidence.iter().map(|&c| c as f32))
        .collect();
    let info = store_motion_json(rt, blobs, m, Some(&confidence))?;
    let evaluations: usize = estimated.frames.iter().map(|f| f.evaluations).sum();
    let mean_confidence = estimated
        .frames
        .iter()
        .flat_map(|f| f.confidence.iter())
        .sum::<f64>()
        / confidence.len().max(1) as f64;
    let reinitialised: Vec<String> = estimated
        .frames
        .iter()
        .enumerate()
        .skip(1)
        .filter(|(_, f)| f.initialised)
        .map(|(i, _)| i.to_string())
        .collect();
    let mut warnings = Vec::new();
    if !reinitialised.is_empty() {
        warnings.push(format!(
            "tracking was lost and the body found again at frames {}",
            reinitialised.join(", ")
        ));
    }
    let names: Vec<&str> = plan
        .cameras
        .iter()
        .map(|c| c.camera.data.name.as_str())
        .collect();
    let actor = format!("job:{}", job.id);
    let record = rt
        .block_on(env.store.put_motion(
            &actor,
            MotionInfo {
                name: format!(
                    "estimate from {} (seed {}{})",
                    names.join(", "),
                    params.seed,
                    if params.no_adapt { ", classic APF" } else { "" }
                ),
                format: "estimate".to_owned(),
                warnings,
                ..motion_info(m, &info, take_id, &job.result_key)
            },
        ))
        .map_err(store_error)?;
    // The motion is stored under the result key: what the checkpoint was for is done. (Should
    // this job die before reporting, its re-run estimates again and stores the same motion.)
    rt.block_on(env.store.delete_checkpoint(&job.result_key))
        .map_err(store_error)?;
    rt.block_on(env.store.enqueue(
        &actor,
        store::jobs::notate_job(record.id, take_id, &record.data.sha256),
    ))
    .map_err(store_error)?;
    ctx.report(total as i64, total as i64, "done");
    Ok(serde_json::json!({
        "motion_id": record.id,
        "motion_sha256": record.data.sha256,
        "frames": record.data.frame_count,
        "joints": record.data.joint_count,
        "cameras": names,
        "mean_confidence": mean_confidence,
        "evaluations": evaluations,
        "evaluations_per_frame": evaluations as f64 / estimated.frames.len().max(1) as f64,
        "body_height_m": estimated.body_height_m.0,
        "body_height_estimated": estimated.body_height_m.1,
        "girth": estimated.girth,
        "reinitialised_frames": reinitialised.len(),
        "checkpoints": chunks.len(),
        // How this run got there, not part of the motion: frames taken from the checkpoint.
        "resumed_from_frame": resumed_from,
    }))
}
