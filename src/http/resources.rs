//! REST handlers for the archive's records, written once over [`store::Entity`].
//!
//! `GET /api/v1/{collection}` lists with filters and a cursor; `POST` creates; `GET`,
//! `PATCH` (JSON merge patch, RFC 7396) and `DELETE` act on `/{collection}/{id}`. Every
//! record carries an `ETag` (its version); `If-Match` makes an update or delete conditional.

use axum::Json;
use axum::Router;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde::Deserialize;
use store::{Entity, ListFilter, Record, StoreError};
use uuid::Uuid;

use super::auth::{Admin, Read, Upload};
use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery, json_bytes, parse_json};
use crate::state::AppState;

/// Query parameters of list requests. Which filters apply depends on the collection.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    /// Page size, 1–1000 (default 100).
    pub limit: Option<u32>,
    /// `next_cursor` of the previous page.
    pub cursor: Option<Uuid>,
    /// Takes of this session.
    pub session: Option<Uuid>,
    /// Cameras or assets of this take.
    pub take: Option<Uuid>,
    /// Sessions (or takes of sessions) with this performer.
    pub performer: Option<Uuid>,
    /// Sessions (or takes of sessions) of this work.
    pub work: Option<Uuid>,
    /// Sessions (or takes) whose work's tradition contains this text.
    pub tradition: Option<String>,
    /// Sessions (or takes) on or after this date, `YYYY-MM-DD`.
    pub date_from: Option<String>,
    /// Sessions (or takes) on or before this date, `YYYY-MM-DD`.
    pub date_to: Option<String>,
    /// Free text, matched case-insensitively against names, titles and notes.
    pub q: Option<String>,
}

fn check_date_param(name: &str, value: &Option<String>) -> ApiResult<()> {
    let format = time::macros::format_description!("[year]-[month]-[day]");
    match value {
        Some(v) if time::Date::parse(v, &format).is_err() => Err(ApiError::bad_request(
            "invalid-query",
            format!("`{name}` must be a date written YYYY-MM-DD"),
        )),
        _ => Ok(()),
    }
}

/// The routes of one collection, named by its table (`/api/v1/takes`, …).
pub fn routes<T: Entity>() -> Router<AppState> {
    let collection = format!("/api/v1/{}", T::TABLE);
    Router::new()
        .route(&collection, get(list::<T>).post(create::<T>))
        .route(
            &format!("{collection}/{{id}}"),
            get(read::<T>).patch(patch::<T>).delete(delete::<T>),
        )
}

fn etag(version: i64) -> HeaderValue {
    HeaderValue::from_str(&format!("\"{version}\"")).unwrap_or(HeaderValue::from_static("\"0\""))
}

/// The version an `If-Match` header asks for: `None` for no header or `*`. A value that
/// is not one of our ETags can never match, which is a 412 like any other mismatch.
pub fn if_match(headers: &HeaderMap) -> ApiResult<Option<i64>> {
    let Some(value) = headers.get(header::IF_MATCH) else {
        return Ok(None);
    };
    let text = value.to_str().unwrap_or("").trim();
    if text == "*" {
        return Ok(None);
    }
    let tag = text.strip_prefix("W/").unwrap_or(text);
    tag.strip_prefix('"')
        .and_then(|t| t.strip_suffix('"'))
        .and_then(|t| t.parse::<i64>().ok())
        .map(Some)
        .ok_or_else(|| {
            ApiError::new(
                StatusCode::PRECONDITION_FAILED,
                "version-mismatch",
                format!("If-Match {text} matches no version"),
            )
        })
}

fn record_response<T: Entity>(status: StatusCode, record: &Record<T>) -> Response {
    let mut response = (status, Json(record)).into_response();
    response
        .headers_mut()
        .insert(header::ETAG, etag(record.version));
    if status == StatusCode::CREATED
        && let Ok(location) = HeaderValue::from_str(&format!("/api/v1/{}/{}", T::TABLE, record.id))
    {
        response.headers_mut().insert(header::LOCATION, location);
    }
    response
}

pub(super) async fn list<T: Entity>(
    State(state): State<AppState>,
    _: Read,
    ApiQuery(q): ApiQuery<ListQuery>,
) -> ApiResult<Json<store::Page<T>>> {
    check_date_param("date_from", &q.date_from)?;
    check_date_param("date_to", &q.date_to)?;
    let filter = ListFilter {
        session: q.session,
        take: q.take,
        performer: q.performer,
        work: q.work,
        tradition: q.tradition,
        date_from: q.date_from,
        date_to: q.date_to,
        q: q.q,
    };
    let page = state
        .store
        .list::<T>(&filter, q.cursor, q.limit.unwrap_or(100))
        .await
        .map_err(|e| match e {
            // An inapplicable filter is a bad query parameter, not a bad body field.
            StoreError::Invalid(errors) => ApiError {
                code: "invalid-query",
                status: StatusCode::BAD_REQUEST,
                ..ApiError::invalid(errors)
            },
            other => other.into(),
        })?;
    Ok(Json(page))
}

pub(super) async fn read<T: Entity>(
    State(state): State<AppState>,
    _: Read,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Response> {
    let record = state.store.get::<T>(id).await?;
    Ok(record_response(StatusCode::OK, &record))
}

async fn create<T: Entity>(
    State(state): State<AppState>,
    Upload(actor): Upload,
    ApiJson(data): ApiJson<T>,
) -> ApiResult<Response> {
    let record = state.store.create(&actor.id, data).await?;
    Ok(record_response(StatusCode::CREATED, &record))
}

/// Applies a JSON merge patch (RFC 7396): objects merge, `null` removes, anything else
/// replaces.
pub fn merge_patch(target: &mut serde_json::Value, patch: serde_json::Value) {
    use serde_json::Value;
    match patch {
        Value::Object(fields) => {
            if !target.is_object() {
                *target = Value::Object(Default::default());
            }
            if let Value::Object(map) = target {
                for (key, value) in fields {
                    if value.is_null() {
                        map.remove(&key);
                    } else {
                        merge_patch(map.entry(key).or_insert(Value::Null), value);
                    }
                }
            }
        }
        other => *target = other,
    }
}

async fn patch<T: Entity>(
    State(state): State<AppState>,
    Upload(actor): Upload,
    ApiPath(id): ApiPath<Uuid>,
    request: Request,
) -> ApiResult<Response> {
    let wanted = if_match(request.headers())?;
    let body = json_bytes(request, &state).await?;
    let patch: serde_json::Value = parse_json(&body)?;
    if !patch.is_object() {
        return Err(ApiError::bad_request(
            "invalid-patch",
            "a merge patch must be a JSON object",
        ));
    }
    // Read, merge and validate outside the write transaction; the update then applies only
    // if nobody changed the record meanwhile. Without If-Match, a lost race is retried.
    for _ in 0..3 {
        let current = state.store.get::<T>(id).await?;
        if let Some(v) = wanted
            && v != current.version
        {
            return Err(StoreError::VersionMismatch {
                entity: T::NAME,
                id: id.to_string(),
                current: current.version,
            }
            .into());
        }
        let mut merged = serde_json::to_value(&current.data)
            .map_err(|e| ApiError::internal("serialising a record", e))?;
        merge_patch(&mut merged, patch.clone());
        let bytes = serde_json::to_vec(&merged)
            .map_err(|e| ApiError::internal("serialising a patch", e))?;
        let data: T = parse_json(&bytes)?;
        match state
            .store
            .update::<T>(&actor.id, id, Some(current.version), move |_| Ok(data))
            .await
        {
            Ok(record) => return Ok(record_response(StatusCode::OK, &record)),
            Err(StoreError::VersionMismatch { .. }) if wanted.is_none() => continue,
            Err(e) => return Err(e.into()),
        }
    }
    Err(ApiError::conflict(
        "busy-record",
        format!("{} {id} is being changed by others; retry", T::NAME),
    ))
}

pub(super) async fn delete<T: Entity>(
    State(state): State<AppState>,
    Admin(actor): Admin,
    ApiPath(id): ApiPath<Uuid>,
    headers: HeaderMap,
) -> ApiResult<StatusCode> {
    state
        .store
        .delete::<T>(&actor.id, id, if_match(&headers)?)
        .await?;
    Ok(StatusCode::NO_CONTENT)
}

#[cfg(test)]
mod tests {
    use super::merge_patch;
    use serde_json::json;

    #[test]
    fn merge_patch_follows_rfc7396() {
        let mut doc = json!({"a": "b", "c": {"d": "e", "f": "g"}});
        merge_patch(&mut doc, json!({"a": "z", "c": {"f": null}}));
        assert_eq!(doc, json!({"a": "z", "c": {"d": "e"}}));
        let mut doc = json!({"a": [1, 2]});
        merge_patch(&mut doc, json!({"a": [3], "n": null}));
        assert_eq!(doc, json!({"a": [3]}));
    }
}
