//! Webhooks over HTTP (admin scope): register, list, delete, and read the delivery log. The
//! secret appears only in the response that creates a webhook.

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use store::webhooks::{DeliveryAttempt, NewWebhook, Webhook};
use utoipa::ToSchema;
use uuid::Uuid;

use super::auth::Admin;
use super::error::ApiResult;
use super::extract::{ApiJson, ApiPath, ApiQuery};
use crate::state::AppState;

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateWebhook {
    /// http or https URL that receives a POST when a job ends.
    pub url: String,
    /// Shared secret for the signature (16–256 printable ASCII characters). Generated when
    /// absent; returned only in this response either way.
    pub secret: Option<String>,
    /// Only jobs enqueued with this token.
    pub token_id: Option<Uuid>,
    /// Only jobs whose inputs include a blob of an asset in this session.
    pub session_id: Option<Uuid>,
    pub description: Option<String>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct CreatedWebhook {
    #[serde(flatten)]
    pub webhook: Webhook,
    /// The signing secret. Shown once; store it with the receiver.
    pub secret: String,
}

pub async fn create(
    State(state): State<AppState>,
    Admin(actor): Admin,
    ApiJson(body): ApiJson<CreateWebhook>,
) -> ApiResult<(StatusCode, Json<CreatedWebhook>)> {
    let created = state
        .store
        .create_webhook(
            &actor.id,
            NewWebhook {
                url: body.url,
                secret: body.secret,
                token_id: body.token_id,
                session_id: body.session_id,
                description: body.description,
            },
        )
        .await?;
    Ok((
        StatusCode::CREATED,
        Json(CreatedWebhook {
            webhook: created.webhook,
            secret: created.secret.expose().to_owned(),
        }),
    ))
}

pub async fn list(State(state): State<AppState>, _: Admin) -> ApiResult<Json<Vec<Webhook>>> {
    Ok(Json(state.store.list_webhooks().await?))
}

pub async fn get(
    State(state): State<AppState>,
    _: Admin,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Json<Webhook>> {
    Ok(Json(state.store.get_webhook(id).await?))
}

pub async fn delete(
    State(state): State<AppState>,
    Admin(actor): Admin,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<StatusCode> {
    state.store.delete_webhook(&actor.id, id).await?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogQuery {
    cursor: Option<Uuid>,
    limit: Option<u32>,
}

/// A page of the delivery log.
#[derive(Debug, Serialize, ToSchema)]
pub struct DeliveryLog {
    pub items: Vec<DeliveryAttempt>,
    /// Pass as `cursor` for the next page; absent on the last page.
    pub next_cursor: Option<Uuid>,
}

pub async fn deliveries(
    State(state): State<AppState>,
    _: Admin,
    ApiPath(id): ApiPath<Uuid>,
    ApiQuery(q): ApiQuery<LogQuery>,
) -> ApiResult<Json<DeliveryLog>> {
    let limit = q.limit.unwrap_or(100).clamp(1, 1000);
    let items = state.store.webhook_attempts(id, q.cursor, limit).await?;
    let next_cursor = (items.len() == limit as usize)
        .then(|| items.last().map(|a| a.id))
        .flatten();
    Ok(Json(DeliveryLog { items, next_cursor }))
}
