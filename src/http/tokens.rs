//! Token management over HTTP (admin scope). The secret appears only in the create response.

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use store::{Scope, Token};
use utoipa::ToSchema;
use uuid::Uuid;

use super::auth::Admin;
use super::error::ApiResult;
use super::extract::{ApiJson, ApiPath};
use crate::state::AppState;

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateToken {
    pub name: String,
    pub scopes: Vec<Scope>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct CreatedToken {
    #[serde(flatten)]
    pub token: Token,
    /// The bearer secret. Shown once; only its hash is stored.
    pub secret: String,
}

pub async fn create(
    State(state): State<AppState>,
    Admin(actor): Admin,
    ApiJson(body): ApiJson<CreateToken>,
) -> ApiResult<(StatusCode, Json<CreatedToken>)> {
    let new = state
        .store
        .create_token(&actor.id, &body.name, &body.scopes)
        .await?;
    Ok((
        StatusCode::CREATED,
        Json(CreatedToken {
            token: new.token,
            secret: new.secret.expose().to_owned(),
        }),
    ))
}

pub async fn list(State(state): State<AppState>, _: Admin) -> ApiResult<Json<Vec<Token>>> {
    Ok(Json(state.store.list_tokens().await?))
}

pub async fn revoke(
    State(state): State<AppState>,
    Admin(actor): Admin,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Json<Token>> {
    Ok(Json(state.store.revoke_token(&actor.id, id).await?))
}
