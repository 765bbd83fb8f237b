//! The one API error type and its `application/problem+json` body (RFC 9457).
//!
//! Every failure a client can see goes through [`ApiError`]: one `match` maps it to a
//! status and a stable kebab-case `code`. Internal errors are logged once, with context,
//! and answered with a generic message that leaks nothing.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use store::{FieldError, StoreError};
use utoipa::ToSchema;

/// Body of every error response.
#[derive(Debug, Serialize, ToSchema)]
pub struct Problem {
    /// Stable machine-readable code, e.g. `invalid-body`, `not-found`.
    pub code: &'static str,
    /// Short summary of the kind of problem (the HTTP reason phrase).
    pub title: String,
    pub status: u16,
    /// What was wrong with this request, for a human.
    pub detail: String,
    /// For validation errors: each bad field by JSON pointer.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<FieldError>,
    /// For syntax errors (Laban queries): the byte offset where the text went wrong.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position: Option<usize>,
    /// For syntax errors: what the grammar allows at `position`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub expected: Option<String>,
}

#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub detail: String,
    pub errors: Vec<FieldError>,
    /// Where a syntax error is, and what was expected there.
    pub syntax: Option<Box<(usize, String)>>,
    /// Extra headers (e.g. `Tus-Resumable` on tus errors, `Retry-After`).
    pub headers: Vec<(header::HeaderName, HeaderValue)>,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, detail: impl Into<String>) -> Self {
        Self {
            status,
            code,
            detail: detail.into(),
            errors: Vec::new(),
            syntax: None,
            headers: Vec::new(),
        }
    }

    pub fn bad_request(code: &'static str, detail: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, code, detail)
    }

    pub fn not_found(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not-found", detail)
    }

    pub fn invalid(errors: Vec<FieldError>) -> Self {
        let detail = match errors.as_slice() {
            [one] => format!("{} {}", one.path, one.message),
            many => format!("{} fields are invalid", many.len()),
        };
        Self {
            errors,
            ..Self::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid-field", detail)
        }
    }

    pub fn conflict(code: &'static str, detail: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, code, detail)
    }

    /// A failure that is ours, not the client's: logged here, answered generically.
    pub fn internal(context: &str, err: impl std::fmt::Display) -> Self {
        tracing::error!(error = %err, "{context}");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "internal error; the server log has details",
        )
    }

    pub fn unavailable(detail: impl Into<String>) -> Self {
        let mut e = Self::new(StatusCode::SERVICE_UNAVAILABLE, "unavailable", detail);
        e.headers
            .push((header::RETRY_AFTER, HeaderValue::from_static("5")));
        e
    }

    /// Marks a syntax error at byte `position`, where `expected` was expected.
    pub fn with_syntax(mut self, position: usize, expected: impl Into<String>) -> Self {
        self.syntax = Some(Box::new((position, expected.into())));
        self
    }

    pub fn with_header(mut self, name: header::HeaderName, value: HeaderValue) -> Self {
        self.headers.push((name, value));
        self
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound { entity, id } => {
                Self::not_found(format!("{entity} {id} does not exist"))
            }
            StoreError::VersionMismatch {
                entity,
                id,
                current,
            } => Self::new(
                StatusCode::PRECONDITION_FAILED,
                "version-mismatch",
                format!(
                    "{entity} {id} has changed (now at version {current}); read it again and retry"
                ),
            ),
            StoreError::Conflict(detail) => Self::conflict("conflict", detail),
            StoreError::StillReferenced(detail) => Self::conflict("still-referenced", detail),
            StoreError::Invalid(errors) => Self::invalid(errors),
            e if e.is_busy() => {
                tracing::warn!(error = %e, "database busy past its timeout");
                Self::unavailable("the database is busy; retry shortly")
            }
            other => Self::internal("store error", other),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let problem = Problem {
            code: self.code,
            title: self.status.canonical_reason().unwrap_or("Error").to_owned(),
            status: self.status.as_u16(),
            detail: self.detail,
            errors: self.errors,
            position: self.syntax.as_ref().map(|s| s.0),
            expected: self.syntax.map(|s| s.1.clone()),
        };
        let body = serde_json::to_vec(&problem).unwrap_or_default();
        let mut response = (self.status, body).into_response();
        let headers = response.headers_mut();
        headers.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        for (name, value) in self.headers {
            headers.insert(name, value);
        }
        response
    }
}

pub type ApiResult<T> = Result<T, ApiError>;
