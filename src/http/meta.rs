//! Operational endpoints: health, readiness, metrics, the OpenAPI document and its page.

use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{Html, IntoResponse, Response};

use super::auth::Admin;
use super::error::{ApiError, ApiResult};
use crate::state::AppState;

/// `GET /healthz`: the process is up.
pub async fn healthz() -> &'static str {
    "ok\n"
}

/// `GET /readyz`: the database answers and the blob directory is writable.
pub async fn readyz(State(state): State<AppState>) -> Response {
    let db = state.store.ping().await;
    let blobs = state.blobs.check_space(0).await;
    let body = serde_json::json!({
        "database": if db.is_ok() { "ok" } else { "unavailable" },
        "blobs": if blobs.is_ok() { "ok" } else { "unavailable" },
    });
    if let Err(e) = &db {
        tracing::warn!(error = %e, "readiness: database check failed");
    }
    if let Err(e) = &blobs {
        tracing::warn!(error = %e, "readiness: blob store check failed");
    }
    let status = if db.is_ok() && blobs.is_ok() {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, Json(body)).into_response()
}

/// `GET /metrics`: Prometheus text format.
pub async fn metrics(State(state): State<AppState>) -> ApiResult<Response> {
    let (count, bytes) = state.store.blob_stats().await?;
    state.metrics.blobs.set(count);
    state.metrics.blob_bytes.set(bytes);
    state.metrics.set_job_depth(&state.store.job_depth().await?);
    Ok((
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        state.metrics.render(),
    )
        .into_response())
}

/// `GET /api/openapi.json`.
pub async fn openapi() -> Response {
    (
        [(header::CONTENT_TYPE, "application/json")],
        super::openapi::document_json(),
    )
        .into_response()
}

/// `GET /api/docs`: a self-contained page that renders the OpenAPI document (no CDN: the
/// server may run without internet access).
pub async fn docs() -> Html<&'static str> {
    Html(include_str!("../../static/api-docs.html"))
}

/// `GET /api/v1/audit`: the newest audit log entries.
pub async fn audit(
    State(state): State<AppState>,
    _: Admin,
) -> ApiResult<Json<Vec<store::model::AuditEntry>>> {
    Ok(Json(
        state.store.audit_log(500).await.map_err(ApiError::from)?,
    ))
}
