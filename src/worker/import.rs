//! The `import` job: reads a mocap asset's blob (BVH, C3D, TRC, Kinect CSV, motion JSON), stores
//! the motion as Orchesis motion JSON in the blob store and records it as a motion of the take.
//!
//! The motion is recorded under the job's result key, so a re-run after a crash, or a second
//! import of the same asset with the same parameters, replaces the motion instead of adding one.

use std::io::{BufReader, BufWriter, Cursor, Read, Seek, SeekFrom, Write};

use blob::Sha256Digest;
use formats::MocapFormat;
use motion::MotionData;
use serde::Deserialize;
use store::StoreError;
use store::jobs::Job;
use store::model::{AssetData, AssetKind, CameraData, DistortionModel, MotionInfo, RigidPose};
use tokio::io::AsyncReadExt;
use uuid::Uuid;

use super::{JobContext, JobEnv, JobError};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
    /// The asset to import.
    asset: Uuid,
    /// The format, when neither the asset's name nor its content tells it.
    #[serde(default)]
    format: Option<String>,
}

pub(super) fn store_error(e: StoreError) -> JobError {
    match e {
        StoreError::NotFound { .. } | StoreError::Invalid(_) => JobError::Permanent(e.to_string()),
        other => JobError::Retryable(other.to_string()),
    }
}

pub fn run(job: &Job, ctx: &JobContext, env: &JobEnv) -> Result<serde_json::Value, JobError> {
    let p: Params = serde_json::from_value(job.params.clone())
        .map_err(|e| JobError::Permanent(format!("invalid import parameters: {e}")))?;
    let explicit = p
        .format
        .as_deref()
        .map(str::parse::<MocapFormat>)
        .transpose()
        .map_err(JobError::Permanent)?;
    let blobs = env
        .blobs
        .as_ref()
        .ok_or_else(|| JobError::Permanent("this worker has no blob store".into()))?;
    let rt = &env.runtime;
    let asset: store::Record<AssetData> =
        rt.block_on(env.store.get(p.asset)).map_err(store_error)?;
    let digest = Sha256Digest::from_hex(&asset.data.sha256)
        .map_err(|e| JobError::Permanent(format!("asset {} has a bad hash: {e}", asset.id)))?;
    if asset.data.kind == AssetKind::Calibration {
        return calibration(job, env, blobs, &asset, &digest);
    }
    ctx.report(0, 3, "reading");

    // Read through a bridge from the async blob reader, so that large files stream.
    let (mut reader, _len) = rt
        .block_on(blobs.open(&digest))
        .map_err(|e| JobError::Retryable(format!("opening the asset's blob: {e}")))?;
    let mut head = Vec::with_capacity(4096);
    rt.block_on((&mut reader).take(4096).read_to_end(&mut head))
        .map_err(|e| JobError::Retryable(format!("reading the asset's blob: {e}")))?;
    let file_name = asset
        .data
        .original_name
        .as_deref()
        .unwrap_or(&asset.data.name);
    let format = MocapFormat::resolve(explicit, Some(file_name), &head)
        .or_else(|_| MocapFormat::resolve(explicit, Some(&asset.data.name), &head))
        .map_err(|e| JobError::Permanent(format!("{}: {e}", asset.data.name)))?;
    let rest = tokio_util::io::SyncIoBridge::new_with_handle(reader, rt.clone());
    let input = Read::chain(Cursor::new(head), BufReader::with_capacity(1 << 20, rest));
    let imported = format.read(input).map_err(|e| {
        // A file that does not parse will not parse on a retry either.
        JobError::Permanent(format!("{} is not valid {format}: {e}", asset.data.name))
    })?;
    if ctx.should_stop() {
        return Err(JobError::Retryable("stopped".into()));
    }
    ctx.report(1, 3, "writing");

    let m = &imported.motion;
    let info = store_motion_json(rt, blobs, m, None)?;
    ctx.report(2, 3, "recording");

    let record = rt
        .block_on(env.store.put_motion(
            &format!("job:{}", job.id),
            MotionInfo {
                asset_id: Some(asset.id),
                name: asset.data.name.clone(),
                format: format.name().to_owned(),
                warnings: imported.warnings.clone(),
                ..motion_info(m, &info, asset.data.take_id, &job.result_key)
            },
        ))
        .map_err(store_error)?;
    // Every stored motion is written down as a Labanotation score next.
    rt.block_on(env.store.enqueue(
        &format!("job:{}", job.id),
        store::jobs::notate_job(record.id, record.data.take_id, &record.data.sha256),
    ))
    .map_err(store_error)?;
    ctx.report(3, 3, "done");
    Ok(serde_json::json!({
        "motion_id": record.id,
        "format": format.name(),
        "frames": record.data.frame_count,
        "joints": record.data.joint_count,
        "warnings": record.data.warnings,
    }))
}

/// Stores `m` as motion JSON (with `confidence` per frame and joint, when given; see
/// [`formats::json::write_with_confidence`]). The JSON goes to a temporary file first (it can be
/// larger than memory should hold), then streams into the blob store, which hashes and verifies
/// it.
pub(super) fn store_motion_json(
    rt: &tokio::runtime::Handle,
    blobs: &blob::BlobStore,
    m: &motion::Motion,
    confidence: Option<&[f32]>,
) -> Result<blob::BlobInfo, JobError> {
    let mut tmp = tempfile::tempfile()
        .map_err(|e| JobError::Retryable(format!("creating a temporary file: {e}")))?;
    {
        let mut w = BufWriter::with_capacity(1 << 20, &mut tmp);
        formats::json::write_with_confidence(&mut w, m, confidence)
            .and_then(|()| w.flush().map_err(Into::into))
            .map_err(|e| JobError::Retryable(format!("writing the motion JSON: {e}")))?;
    }
    tmp.seek(SeekFrom::Start(0))
        .map_err(|e| JobError::Retryable(e.to_string()))?;
    let store_err =
        |e: blob::BlobError| JobError::Retryable(format!("storing the motion JSON: {e}"));
    let mut writer = rt.block_on(blobs.writer()).map_err(store_err)?;
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = tmp
            .read(&mut buf)
            .map_err(|e| JobError::Retryable(format!("reading the motion JSON back: {e}")))?;
        if n == 0 {
            break;
        }
        rt.block_on(writer.write(&buf[..n])).map_err(store_err)?;
    }
    rt.block_on(writer.finish(None, None)).map_err(store_err)
}

/// The motion record of `m`, stored as `info` by the job with `source_key`, for `take_id`: the
/// figures derived from the motion and its blob, with no asset, name, format or warnings (the
/// caller sets those).
pub(super) fn motion_info(
    m: &motion::Motion,
    info: &blob::BlobInfo,
    take_id: uuid::Uuid,
    source_key: &str,
) -> MotionInfo {
    MotionInfo {
        take_id,
        asset_id: None,
        name: String::new(),
        format: String::new(),
        data_kind: match m.data {
            MotionData::Channels { .. } => "channels",
            MotionData::Positions { .. } => "positions",
        }
        .to_owned(),
        fps: m.fps,
        frame_count: m.frame_count() as i64,
        joint_count: m.skeleton.joints().len() as i64,
        duration_ms: (m.duration_secs() * 1000.0).round() as i64,
        sha256: info.digest.to_hex(),
        size: info.len as i64,
        warnings: Vec::new(),
        source_key: source_key.to_owned(),
        score_sha256: None,
    }
}

/// Calibration files are small: larger ones are not calibrations.
const MAX_CALIBRATION_BYTES: u64 = 16 << 20;

/// Imports a calibration asset into the take's cameras (by name; a camera the take already has
/// gets the new calibration).
fn calibration(
    job: &Job,
    env: &JobEnv,
    blobs: &blob::BlobStore,
    asset: &store::Record<AssetData>,
    digest: &Sha256Digest,
) -> Result<serde_json::Value, JobError> {
    let rt = &env.runtime;
    let name = asset
        .data
        .original_name
        .as_deref()
        .unwrap_or(&asset.data.name);
    let (mut reader, len) = rt
        .block_on(blobs.open(digest))
        .map_err(|e| JobError::Retryable(format!("opening the asset's blob: {e}")))?;
    if len > MAX_CALIBRATION_BYTES {
        return Err(JobError::Permanent(format!(
            "{}: {len} bytes is too large for a calibration file (at most {MAX_CALIBRATION_BYTES})",
            asset.data.name
        )));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    rt.block_on(reader.read_to_end(&mut bytes))
        .map_err(|e| JobError::Retryable(format!("reading the asset's blob: {e}")))?;
    let cams = formats::calibration::read_any(&bytes[..], name)
        .or_else(|_| formats::calibration::read_any(&bytes[..], &asset.data.name))
        .map_err(|e| JobError::Permanent(format!("{}: {e}", asset.data.name)))?;
    if cams.is_empty() {
        return Err(JobError::Permanent(format!(
            "{}: no camera in this calibration file",
            asset.data.name
        )));
    }
    let records: Vec<CameraData> = cams
        .iter()
        .map(|c| camera_data(asset.data.take_id, c))
        .collect::<Result<_, _>>()
        .map_err(|e| JobError::Permanent(format!("{}: {e}", asset.data.name)))?;
    let stored = rt
        .block_on(env.store.put_cameras(&format!("job:{}", job.id), records))
        .map_err(store_error)?;
    Ok(serde_json::json!({
        "cameras": stored.iter().map(|r| serde_json::json!({ "id": r.id, "name": r.data.name })).collect::<Vec<_>>(),
    }))
}

/// The calibration-file camera of a stored camera: the inverse of [`camera_data`] (the pose in
/// the world becomes world→camera extrinsics; Brown–Conrady's coefficients stay as they are).
pub(super) fn calibration_of(c: &CameraData) -> formats::calibration::Camera {
    let r = c.world_from_camera.rotation;
    let world_from_camera = nalgebra::Matrix3::from_row_slice(&r);
    let camera_from_world =
        nalgebra::Rotation3::from_matrix_unchecked(world_from_camera.transpose());
    let centre = nalgebra::Vector3::from(c.world_from_camera.translation);
    formats::calibration::Camera {
        name: c.name.clone(),
        size: [c.width, c.height],
        k: nalgebra::Matrix3::from_row_slice(&c.intrinsics),
        distortion: c.distortion.clone(),
        fisheye: false,
        translation_m: -(camera_from_world * centre),
        camera_from_world,
    }
}

/// Maps a calibration file's camera onto the take's camera model (world→camera extrinsics become
/// the camera's pose in the world; OpenCV distortion becomes Brown–Conrady's five coefficients).
fn camera_data(take_id: Uuid, c: &formats::calibration::Camera) -> Result<CameraData, String> {
    if c.fisheye {
        return Err(format!(
            "camera `{}` uses the fisheye model, which the camera model does not hold yet",
            c.name
        ));
    }
    let mut d = c.distortion.clone();
    if d.len() > 5 {
        if d[5..].iter().any(|v| *v != 0.0) {
            return Err(format!(
                "camera `{}` has {} distortion coefficients; the camera model holds Brown–Conrady's 5",
                c.name,
                d.len()
            ));
        }
        d.truncate(5);
    }
    d.resize(5, 0.0);
    let (distortion_model, distortion) = if d.iter().all(|v| *v == 0.0) {
        (DistortionModel::None, Vec::new())
    } else {
        (DistortionModel::BrownConrady, d)
    };
    let world_from_camera = c.camera_from_world.inverse();
    let m = world_from_camera.matrix();
    let centre = c.centre_world();
    if c.size[0] == 0 || c.size[1] == 0 {
        return Err(format!("camera `{}` has no image size", c.name));
    }
    Ok(CameraData {
        take_id,
        name: c.name.clone(),
        width: c.size[0],
        height: c.size[1],
        intrinsics: std::array::from_fn(|i| c.k[(i / 3, i % 3)]),
        distortion_model,
        distortion,
        world_from_camera: RigidPose {
            rotation: std::array::from_fn(|i| m[(i / 3, i % 3)]),
            translation: [centre.x, centre.y, centre.z],
        },
    })
}
