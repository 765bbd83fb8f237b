//! Jobs over HTTP: enqueue, inspect, cancel, read results, and follow progress (SSE); and
//! `POST /api/v1/takes/{id}/estimate`, which plans an estimate of the take and enqueues it.

use std::convert::Infallible;
use std::time::Duration;

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::Stream;
use serde::Deserialize;
use store::jobs::{Job, JobKind, JobState, NewJob};
use uuid::Uuid;

use super::auth::{Read, Upload};
use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery, OptionalJson, parse_json};
use crate::state::AppState;
use crate::worker::estimate::{EstimateParams, PlanError};

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateJob {
    pub kind: JobKind,
    #[serde(default)]
    #[schema(value_type = Object)]
    pub params: serde_json::Value,
    /// Content hashes of the inputs.
    #[serde(default)]
    pub inputs: Vec<String>,
    #[serde(default)]
    pub priority: i64,
    /// Attempts before the job is dead (default 5).
    pub max_attempts: Option<i64>,
    /// The take the job works on, if any (listed by `GET /api/v1/jobs?take=`).
    #[serde(default)]
    pub take: Option<Uuid>,
}

pub async fn create(
    State(state): State<AppState>,
    Upload(actor): Upload,
    ApiJson(body): ApiJson<CreateJob>,
) -> ApiResult<(StatusCode, Json<Job>)> {
    let params = if body.params.is_null() {
        serde_json::json!({})
    } else {
        body.params
    };
    if !params.is_object() {
        return Err(ApiError::invalid(vec![store::FieldError::new(
            "/params",
            "must be a JSON object",
        )]));
    }
    if body.kind == JobKind::Estimate {
        // The same job `POST /api/v1/takes/{id}/estimate` makes: its inputs are what the take holds.
        let Some(take) = body.take else {
            return Err(ApiError::invalid(vec![store::FieldError::new(
                "/take",
                "an estimate job needs the take it estimates",
            )]));
        };
        if !body.inputs.is_empty() {
            return Err(ApiError::invalid(vec![store::FieldError::new(
                "/inputs",
                "an estimate job's inputs are the take's cameras and media, found by the server: leave it out",
            )]));
        }
        let p: EstimateParams = parse_json(params.to_string().as_bytes()).map_err(|mut e| {
            for f in &mut e.errors {
                f.path = format!("/params{}", f.path);
            }
            e
        })?;
        let max_attempts = body.max_attempts.unwrap_or(5);
        let job = enqueue_estimate(&state, &actor.id, take, p, body.priority, max_attempts).await?;
        return Ok((StatusCode::CREATED, Json(job)));
    }
    let mut new = NewJob::new(body.kind, params);
    new.inputs = body.inputs;
    new.priority = body.priority;
    new.max_attempts = body.max_attempts.unwrap_or(5);
    new.take = body.take;
    if body.kind == JobKind::Import {
        new.algorithm_version = store::jobs::IMPORT_ALGORITHM_VERSION;
    }
    if let Some(take) = body.take {
        state.store.get::<store::model::TakeData>(take).await?;
    }
    let job = state.store.enqueue(&actor.id, new).await?;
    state.job_wake.notify_one();
    Ok((StatusCode::CREATED, Json(job)))
}

/// `POST /api/v1/takes/{id}/estimate` (scope upload): enqueues the `estimate` job of the take,
/// with the parameters of the optional JSON body. The take is checked first, from its records:
/// 404 if it does not exist, 409 if it cannot be estimated as it is (no fps, fewer than two
/// cameras, a camera without media or with more than one source of frames), 422 for bad
/// parameters. What needs the bytes (decoding, frame counts, image sizes) the job checks before
/// it computes anything, failing at once with the camera named.
pub async fn estimate(
    State(state): State<AppState>,
    Upload(actor): Upload,
    ApiPath(take): ApiPath<Uuid>,
    OptionalJson(body): OptionalJson<EstimateParams>,
) -> ApiResult<(StatusCode, Json<Job>)> {
    let params = body.unwrap_or_default();
    let job = enqueue_estimate(&state, &actor.id, take, params, 0, 5).await?;
    Ok((StatusCode::CREATED, Json(job)))
}

/// Plans the estimate of `take` and enqueues it, its inputs the content hashes of what it reads.
async fn enqueue_estimate(
    state: &AppState,
    actor: &str,
    take: Uuid,
    params: EstimateParams,
    priority: i64,
    max_attempts: i64,
) -> ApiResult<Job> {
    if params.interrupt_after_chunks.is_some() && !state.settings.test_hooks {
        // A test hook, not a feature: refused as the unknown field it is to clients.
        let mut e = ApiError::invalid(vec![store::FieldError::new(
            "/interrupt_after_chunks",
            "unknown field `interrupt_after_chunks`",
        )]);
        e.code = "unknown-field";
        return Err(e);
    }
    let problems = params.problems();
    if !problems.is_empty() {
        return Err(ApiError::invalid(problems));
    }
    let plan = crate::worker::estimate::plan(&state.store, take, &params)
        .await
        .map_err(plan_error)?;
    let value = serde_json::to_value(&params)
        .map_err(|e| ApiError::internal("encoding estimate parameters", e))?;
    let mut new = store::jobs::estimate_job(take, value, plan.inputs());
    new.priority = priority;
    new.max_attempts = max_attempts;
    let job = state.store.enqueue(actor, new).await?;
    state.job_wake.notify_one();
    Ok(job)
}

/// Why a take cannot be estimated, as a response: 409 with a code per case; 422 for a view the
/// take does not have.
fn plan_error(e: PlanError) -> ApiError {
    let detail = e.to_string();
    match e {
        PlanError::Store(e) => e.into(),
        PlanError::UnknownView(i, message) => {
            ApiError::invalid(vec![store::FieldError::new(format!("/views/{i}"), message)])
        }
        PlanError::NoFps => ApiError::conflict("take-without-fps", detail),
        PlanError::NotEnoughCameras(_) => ApiError::conflict("not-enough-cameras", detail),
        PlanError::CameraWithoutMedia(_) => ApiError::conflict("camera-without-media", detail),
        PlanError::UnusableMedia(_) => ApiError::conflict("unusable-media", detail),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ListJobs {
    state: Option<JobState>,
    kind: Option<JobKind>,
    take: Option<Uuid>,
    cursor: Option<Uuid>,
    limit: Option<u32>,
}

pub async fn list(
    State(state): State<AppState>,
    _: Read,
    ApiQuery(q): ApiQuery<ListJobs>,
) -> ApiResult<Json<Vec<Job>>> {
    Ok(Json(
        state
            .store
            .list_jobs(
                &store::jobs::JobFilter {
                    state: q.state,
                    kind: q.kind,
                    take: q.take,
                },
                q.cursor,
                q.limit.unwrap_or(100),
            )
            .await?,
    ))
}

pub async fn get(
    State(state): State<AppState>,
    _: Read,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Json<Job>> {
    Ok(Json(state.store.get_job(id).await?))
}

pub async fn cancel(
    State(state): State<AppState>,
    Upload(actor): Upload,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Json<Job>> {
    Ok(Json(state.store.cancel_job(&actor.id, id).await?))
}

/// `POST /api/v1/jobs/{id}/retry`: a failed, dead or cancelled job runs again.
pub async fn retry(
    State(state): State<AppState>,
    Upload(actor): Upload,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Json<Job>> {
    let job = state.store.retry_job(&actor.id, id).await?;
    state.job_wake.notify_one();
    Ok(Json(job))
}

pub async fn result(
    State(state): State<AppState>,
    _: Read,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Json<serde_json::Value>> {
    let job = state.store.get_job(id).await?;
    match state.store.job_result(&job.result_key).await? {
        Some(value) if job.state == JobState::Succeeded => Ok(Json(value)),
        _ => Err(ApiError::conflict(
            "no-result",
            format!("job {id} has no result yet (it is {})", job.state),
        )),
    }
}

/// `GET /api/v1/jobs/{id}/events`: Server-Sent Events with the job each time its state or
/// progress changes; the stream ends when the job does.
pub async fn events(
    State(state): State<AppState>,
    _: Read,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Sse<impl Stream<Item = Result<Event, Infallible>>>> {
    let first = state.store.get_job(id).await?;
    let store = state.store.clone();
    let stream = futures_util::stream::unfold(
        (Some(first), None::<String>, false),
        move |(next, last, done)| {
            let store = store.clone();
            async move {
                if done {
                    return None;
                }
                let mut job = next;
                loop {
                    let current = match job.take() {
                        Some(j) => j,
                        None => {
                            tokio::time::sleep(Duration::from_millis(250)).await;
                            match store.get_job(id).await {
                                Ok(j) => j,
                                Err(e) => {
                                    tracing::warn!(error = %e, "job events: reading the job failed");
                                    return None;
                                }
                            }
                        }
                    };
                    let text = serde_json::to_string(&current).unwrap_or_default();
                    let finished = !matches!(current.state, JobState::Queued | JobState::Running);
                    if last.as_deref() != Some(text.as_str()) || finished {
                        let event = Event::default()
                            .event(if finished { "done" } else { "progress" })
                            .data(text.clone());
                        return Some((Ok(event), (None, Some(text), finished)));
                    }
                }
            }
        },
    );
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}
