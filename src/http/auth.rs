//! Bearer-token authentication and scope checks, as extractors.
//!
//! A handler states the scope it needs by its argument type: [`Read`], [`Upload`] or
//! [`Admin`]; one on the upload path, where every round trip delays the bytes, checks it with
//! [`authorize_while`] alongside its first read instead. The secret is hashed and looked up
//! by the store; it never reaches a log.

use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use axum::http::{HeaderValue, StatusCode, header};
use store::Scope;

use super::error::ApiError;
use crate::state::AppState;

/// Who is acting: a token's id, or `anonymous` for public reads.
#[derive(Debug, Clone)]
pub struct Actor {
    pub id: String,
}

async fn authorize(parts: &Parts, state: &AppState, required: Scope) -> Result<Actor, ApiError> {
    let Some(value) = parts.headers.get(header::AUTHORIZATION) else {
        if required == Scope::Read && state.settings.anonymous_read {
            return Ok(Actor {
                id: "anonymous".into(),
            });
        }
        return Err(unauthorized(
            "this request needs a bearer token (Authorization: Bearer orc_…)",
        ));
    };
    let secret = value
        .to_str()
        .ok()
        .and_then(|v| {
            v.strip_prefix("Bearer ")
                .or_else(|| v.strip_prefix("bearer "))
        })
        .map(str::trim)
        .ok_or_else(|| unauthorized("the Authorization header must be `Bearer <token>`"))?;
    let token = state
        .store
        .authenticate(secret)
        .await?
        .ok_or_else(|| unauthorized("the token is unknown or revoked"))?;
    if !token.grants(required) {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "insufficient-scope",
            format!(
                "this request needs the `{required}` scope; the token has {:?}",
                token.scopes
            ),
        ));
    }
    Ok(Actor {
        id: token.id.to_string(),
    })
}

/// Checks that the request's token grants `required` while `lookup` runs, for a handler
/// whose first step is a read that does not depend on who asks: the two database round trips
/// then overlap instead of queueing (measured on a tus PATCH, where they precede every
/// chunk's first byte). `lookup` must have no side effects, since it also runs for requests
/// that turn out to be refused; its result is then dropped and the answer is the refusal.
pub async fn authorize_while<T>(
    parts: &Parts,
    state: &AppState,
    required: Scope,
    lookup: impl Future<Output = T>,
) -> Result<(Actor, T), ApiError> {
    let (actor, found) = tokio::join!(authorize(parts, state, required), lookup);
    Ok((actor?, found))
}

fn unauthorized(detail: &str) -> ApiError {
    ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", detail).with_header(
        header::WWW_AUTHENTICATE,
        HeaderValue::from_static("Bearer realm=\"orchesis\""),
    )
}

macro_rules! scope_extractor {
    ($($(#[$doc:meta])* $name:ident => $scope:expr),* $(,)?) => {$(
        $(#[$doc])*
        #[derive(Debug, Clone)]
        pub struct $name(pub Actor);

        impl FromRequestParts<AppState> for $name {
            type Rejection = ApiError;

            async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
                authorize(parts, state, $scope).await.map($name)
            }
        }
    )*};
}

scope_extractor!(
    /// Needs `read` (or anonymous read enabled).
    Read => Scope::Read,
    /// Needs `upload`.
    Upload => Scope::Upload,
    /// Needs `admin`.
    Admin => Scope::Admin,
);
