//! Search by Laban symbols: `GET /api/v1/search?q=QUERY` with the query text, or `POST
//! /api/v1/search` with the query's JSON form (`laban::query`). A query that does not parse is a 400
//! `invalid-laban-query` naming the byte offset and what was expected there; a hit names the motion,
//! its take, the window in milliseconds and beats, the similarity and the matched symbols.

use std::time::Instant;

use axum::Json;
use axum::extract::{Request, State};
use serde::{Deserialize, Serialize};
use store::FieldError;
use store::model::MotionInfo;
use uuid::Uuid;

use super::auth::Read;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiQuery, json_bytes};
use crate::search::SearchError;
use crate::state::AppState;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchParams {
    /// The query text, e.g. `right_arm: forward high 1, right middle 1 @mirror`.
    pub q: String,
}

/// One hit.
#[derive(Debug, Serialize)]
pub struct SearchHit {
    pub motion_id: Uuid,
    pub take_id: Uuid,
    /// The motion's name (the file it was imported from).
    pub motion_name: String,
    #[serde(flatten)]
    pub hit: laban::Hit,
}

/// The answer to a search.
#[derive(Debug, Serialize)]
pub struct SearchResponse {
    /// The query in canonical text form (every level and duration written out).
    pub query: String,
    /// Scores the index holds.
    pub scores: usize,
    /// Time spent searching, milliseconds.
    pub took_ms: f64,
    pub hits: Vec<SearchHit>,
}

/// `GET /api/v1/search?q=…`
pub async fn get(
    State(state): State<AppState>,
    _: Read,
    ApiQuery(p): ApiQuery<SearchParams>,
) -> ApiResult<Json<SearchResponse>> {
    let q = laban::query::parse(&p.q).map_err(parse_error)?;
    run(&state, q).await
}

/// `POST /api/v1/search` with the query as JSON.
pub async fn post(
    State(state): State<AppState>,
    _: Read,
    req: Request,
) -> ApiResult<Json<SearchResponse>> {
    let bytes = json_bytes(req, &state).await?;
    let text = std::str::from_utf8(&bytes)
        .map_err(|_| ApiError::bad_request("invalid-body", "the body is not UTF-8"))?;
    let q = laban::query::from_json(text).map_err(|e| match e {
        laban::query::QueryError::Parse(p) => parse_error(p),
        laban::query::QueryError::Json(m) => {
            ApiError::bad_request("invalid-laban-query", format!("not a Laban query: {m}"))
        }
        laban::query::QueryError::Invalid { path, reason } => {
            let mut e = ApiError::bad_request("invalid-laban-query", format!("{path}: {reason}"));
            e.errors.push(FieldError::new(path, reason));
            e
        }
    })?;
    run(&state, q).await
}

fn parse_error(e: laban::query::ParseError) -> ApiError {
    ApiError::bad_request("invalid-laban-query", e.to_string()).with_syntax(e.pos, e.expected)
}

async fn run(state: &AppState, q: laban::query::Query) -> ApiResult<Json<SearchResponse>> {
    let started = Instant::now();
    let query = laban::query::print(&q);
    let (hits, scores) = state
        .search
        .search(&state.store, q)
        .await
        .map_err(|e| match e {
            SearchError::Store(s) => ApiError::from(s),
            other => ApiError::internal("search", other),
        })?;
    let mut out = Vec::with_capacity(hits.len());
    for hit in hits {
        let id = Uuid::from_u128(hit.key);
        // A motion deleted since the index last looked is no hit.
        match state.store.get::<MotionInfo>(id).await {
            Ok(m) => out.push(SearchHit {
                motion_id: id,
                take_id: m.data.take_id,
                motion_name: m.data.name,
                hit,
            }),
            Err(store::StoreError::NotFound { .. }) => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(Json(SearchResponse {
        query,
        scores,
        took_ms: started.elapsed().as_secs_f64() * 1e3,
        hits: out,
    }))
}
