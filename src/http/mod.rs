//! The HTTP layer: routes, middleware and the mapping of errors to responses. The only code
//! that knows HTTP.

pub mod auth;
pub mod error;
mod extract;
pub mod jobs;
mod meta;
mod motions;
pub mod openapi;
mod resources;
mod search;
mod tokens;
mod ui;
pub mod uploads;
pub mod webhooks;

use std::time::Instant;

use axum::Router;
use axum::extract::{DefaultBodyLimit, MatchedPath, Request, State};
use axum::http::{HeaderName, HeaderValue, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::routing::{get, post};
use store::model::{AssetData, CameraData, PerformerData, SessionData, TakeData, WorkData};
use tower_http::compression::CompressionLayer;
use tower_http::compression::predicate::{Predicate, SizeAbove};
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

use crate::metrics::{RequestLabels, RouteLabels};
use crate::state::AppState;
use error::ApiError;

/// The whole application as a router; the caller owns the socket and shutdown.
pub fn app(state: AppState) -> Router {
    let settings = state.settings.clone();

    // JSON API: small bodies, bounded time.
    let json_api = Router::new()
        .merge(resources::routes::<PerformerData>())
        .merge(resources::routes::<WorkData>())
        .merge(resources::routes::<SessionData>())
        .merge(resources::routes::<TakeData>())
        .merge(resources::routes::<CameraData>())
        .merge(resources::routes::<AssetData>())
        .route("/api/v1/tokens", get(tokens::list).post(tokens::create))
        .route("/api/v1/tokens/{id}/revoke", post(tokens::revoke))
        .route("/api/v1/audit", get(meta::audit))
        .route("/api/v1/jobs", get(jobs::list).post(jobs::create))
        .route("/api/v1/search", get(search::get).post(search::post))
        .route("/api/v1/jobs/{id}", get(jobs::get))
        .route("/api/v1/jobs/{id}/cancel", post(jobs::cancel))
        .route("/api/v1/jobs/{id}/retry", post(jobs::retry))
        .route("/api/v1/jobs/{id}/result", get(jobs::result))
        .route("/api/v1/takes/{id}/estimate", post(jobs::estimate))
        .merge(ui::routes())
        .route(
            "/api/v1/webhooks",
            get(webhooks::list).post(webhooks::create),
        )
        .route(
            "/api/v1/webhooks/{id}",
            get(webhooks::get).delete(webhooks::delete),
        )
        .route(
            "/api/v1/webhooks/{id}/deliveries",
            get(webhooks::deliveries),
        )
        .layer(DefaultBodyLimit::max(settings.json_body_limit))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            settings.request_timeout,
        ));

    // Uploads and downloads: large streamed bodies, no overall time limit (a slow link may
    // take hours for one file), but each request body is bounded.
    let media_api = uploads::routes()
        .merge(uploads::download_routes())
        .merge(motions::routes())
        .route("/api/v1/jobs/{id}/events", get(jobs::events))
        .layer(DefaultBodyLimit::disable())
        .layer(RequestBodyLimitLayer::new(settings.chunk_body_limit));

    let operations = Router::new()
        .route("/healthz", get(meta::healthz))
        .route("/readyz", get(meta::readyz))
        .route("/metrics", get(meta::metrics))
        .route("/api/openapi.json", get(meta::openapi))
        .route("/api/docs", get(meta::docs));

    let compress = SizeAbove::new(512).and(
        |_: StatusCode,
         _: axum::http::Version,
         headers: &axum::http::HeaderMap,
         _: &axum::http::Extensions| {
            headers
                .get(header::CONTENT_TYPE)
                .and_then(|v| v.to_str().ok())
                .is_some_and(|ct| {
                    ct.starts_with("application/json")
                        || ct.starts_with("application/problem+json")
                        || ct.starts_with("text/")
                        || ct.starts_with("image/svg+xml")
                        || ct.starts_with("application/openmetrics-text")
                })
        },
    );

    let request_id = HeaderName::from_static("x-request-id");
    Router::new()
        .merge(json_api)
        .merge(media_api)
        .merge(operations)
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(middleware::from_fn_with_state(state.clone(), track))
        .layer(CompressionLayer::new().gzip(true).br(true).compress_when(compress))
        // Only when configured: tower-http answers every OPTIONS as a CORS preflight,
        // which would hide tus's own OPTIONS.
        .layer(tower::util::option_layer(cors(&settings.cors_origins)))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        ))
        .layer(SetResponseHeaderLayer::if_not_present(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY")))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::REFERRER_POLICY,
            HeaderValue::from_static("no-referrer"),
        ))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(
                "default-src 'self'; img-src 'self' data: blob:; media-src 'self' blob:; \
                 style-src 'self' 'unsafe-inline'; script-src 'self' 'unsafe-inline'; frame-ancestors 'none'",
            ),
        ))
        .layer(PropagateRequestIdLayer::new(request_id.clone()))
        // Spans carry method, path and request id; never headers (tokens live there).
        .layer(TraceLayer::new_for_http().make_span_with(|req: &Request| {
            let id = req.headers().get("x-request-id").and_then(|v| v.to_str().ok()).unwrap_or("");
            tracing::info_span!("request", method = %req.method(), path = %req.uri().path(), request_id = %id)
        }))
        .layer(SetRequestIdLayer::new(request_id, MakeRequestUuid))
        .with_state(state)
}

fn cors(origins: &[String]) -> Option<CorsLayer> {
    if origins.is_empty() {
        return None;
    }
    let allow = if origins.iter().any(|o| o == "*") {
        AllowOrigin::any()
    } else {
        AllowOrigin::list(origins.iter().filter_map(|o| HeaderValue::from_str(o).ok()))
    };
    let tus: Vec<HeaderName> = [
        "tus-resumable",
        "upload-offset",
        "upload-length",
        "upload-metadata",
        "upload-expires",
        "upload-checksum",
        "tus-version",
        "tus-extension",
        "tus-max-size",
        "orchesis-asset-id",
        "content-digest",
        "x-checksum-sha256",
        "if-match",
        "etag",
        "location",
        "x-request-id",
    ]
    .into_iter()
    .map(HeaderName::from_static)
    .collect();
    let layer = CorsLayer::new()
        .allow_origin(allow)
        .allow_methods([
            Method::GET,
            Method::HEAD,
            Method::POST,
            Method::PUT,
            Method::PATCH,
            Method::DELETE,
            Method::OPTIONS,
        ])
        .allow_headers(
            tus.iter()
                .cloned()
                .chain([header::AUTHORIZATION, header::CONTENT_TYPE])
                .collect::<Vec<_>>(),
        )
        .expose_headers(tus);
    Some(layer)
}

/// Counts requests by route and status and observes latency.
async fn track(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_owned())
        .unwrap_or_else(|| "unmatched".to_owned());
    let method = request.method().to_string();
    let start = Instant::now();
    let response = next.run(request).await;
    let labels = RequestLabels {
        method,
        route: route.clone(),
        status: response.status().as_u16(),
    };
    state.metrics.requests.get_or_create(&labels).inc();
    state
        .metrics
        .latency
        .get_or_create(&RouteLabels { route })
        .observe(start.elapsed().as_secs_f64());
    response
}

async fn not_found(request: Request) -> ApiError {
    ApiError::not_found(format!(
        "no route for {} {}",
        request.method(),
        request.uri().path()
    ))
}

async fn method_not_allowed(request: Request) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method-not-allowed",
        format!(
            "{} is not allowed on {}",
            request.method(),
            request.uri().path()
        ),
    )
}
