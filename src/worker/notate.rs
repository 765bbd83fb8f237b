//! The `notate` job: writes a stored motion down as a Labanotation score (`crates/laban`),
//! stores the score JSON as a blob and records it on the motion.

use std::io::BufReader;

use blob::Sha256Digest;
use serde::Deserialize;
use store::jobs::Job;
use store::model::MotionInfo;
use uuid::Uuid;

use super::import::store_error;
use super::{JobContext, JobEnv, JobError};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
    /// The motion to notate.
    motion: Uuid,
    /// Tempo in beats per minute; estimated from the movement when absent.
    #[serde(default)]
    tempo_bpm: Option<f64>,
}

pub fn run(job: &Job, ctx: &JobContext, env: &JobEnv) -> Result<serde_json::Value, JobError> {
    let p: Params = serde_json::from_value(job.params.clone())
        .map_err(|e| JobError::Permanent(format!("invalid notate parameters: {e}")))?;
    if let Some(t) = p.tempo_bpm
        && !(t.is_finite() && (20.0..=400.0).contains(&t))
    {
        return Err(JobError::Permanent(format!(
            "tempo_bpm must be between 20 and 400, got {t}"
        )));
    }
    let blobs = env
        .blobs
        .as_ref()
        .ok_or_else(|| JobError::Permanent("this worker has no blob store".into()))?;
    let rt = &env.runtime;
    let record: store::Record<MotionInfo> =
        rt.block_on(env.store.get(p.motion)).map_err(store_error)?;
    let digest = Sha256Digest::from_hex(&record.data.sha256)
        .map_err(|e| JobError::Permanent(format!("motion {} has a bad hash: {e}", record.id)))?;
    ctx.report(0, 3, "reading");
    let (reader, _) = rt
        .block_on(blobs.open(&digest))
        .map_err(|e| JobError::Retryable(format!("opening the motion's blob: {e}")))?;
    let bridge = tokio_util::io::SyncIoBridge::new_with_handle(reader, rt.clone());
    let motion = formats::json::read(BufReader::with_capacity(1 << 20, bridge))
        .map_err(|e| JobError::Retryable(format!("reading the stored motion: {e}")))?
        .motion;
    ctx.report(1, 3, "notating");
    let options = laban::NotateOptions {
        tempo_bpm: p.tempo_bpm,
        ..Default::default()
    };
    let score = laban::notate(&motion, &options)
        .map_err(|e| JobError::Permanent(format!("{}: {e}", record.data.name)))?;
    if ctx.should_stop() {
        return Err(JobError::Retryable("stopped".into()));
    }
    ctx.report(2, 3, "storing");
    let json = score.to_json();
    // The search index's view of the score, stored with it in one transaction.
    let tokens = laban::Tokens::from_score(&score).encode();
    let store_err = |e: blob::BlobError| JobError::Retryable(format!("storing the score: {e}"));
    let info = rt
        .block_on(async {
            let mut w = blobs.writer().await?;
            for chunk in json.as_bytes().chunks(1 << 20) {
                w.write(chunk).await?;
            }
            w.finish(None, None).await
        })
        .map_err(store_err)?;
    rt.block_on(env.store.set_motion_score(
        &format!("job:{}", job.id),
        record.id,
        &info.digest.to_hex(),
        info.len as i64,
        &tokens,
    ))
    .map_err(store_error)?;
    ctx.report(3, 3, "done");
    Ok(serde_json::json!({
        "motion_id": record.id,
        "score_sha256": info.digest.to_hex(),
        "symbols": score.symbols.len(),
        "frames": score.frames.len(),
    }))
}
