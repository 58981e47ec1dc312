//! The one error shape of the API: `{"error": {"code", "message", "field"}}`.
//!
//! Every failure a handler or an extractor can produce becomes an [`ApiError`],
//! including axum's own rejections (see `extract`), unknown routes and methods,
//! and a panic caught by the outermost middleware. Bad input is always a 4xx;
//! a 5xx means the service or the engine is broken, and its details go to the
//! log, not to the client.

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;

use super::engine::{EngineError, FieldError};
use crate::store::StoreError;

/// An error answer of the API.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: String,
    pub message: String,
    pub field: Option<String>,
    /// Seconds, sent as `Retry-After` (with `429`).
    pub retry_after: Option<u64>,
}

impl ApiError {
    pub fn new(status: StatusCode, code: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            status,
            code: code.into(),
            message: message.into(),
            field: None,
            retry_after: None,
        }
    }

    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }

    pub fn bad_request(code: &str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, code, message)
    }

    pub fn unprocessable(code: &str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, code, message)
    }

    pub fn not_found(code: &str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, code, message)
    }

    pub fn conflict(code: &str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, code, message)
    }

    pub fn job_not_found(id: &str) -> Self {
        Self::not_found("job_not_found", format!("no job with id {id:?}")).with_field("id")
    }

    /// A 500 whose details are logged, not sent.
    pub fn internal(context: &str, detail: impl std::fmt::Display) -> Self {
        tracing::error!("internal error: {context}: {detail}");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            format!("internal error ({context}); see the server log"),
        )
    }

    /// An engine's verdict on a request: `status` with the engine's code and field.
    fn from_field_error(status: StatusCode, e: FieldError) -> Self {
        Self {
            status,
            code: e.code,
            message: super::words::api_words(&e.message),
            field: e.field,
            retry_after: None,
        }
    }

    /// What the client is told of an engine's failure: the one place that
    /// maps an [`EngineError`] to a status. `job` is the job whose run
    /// directory was read, `context` what was being done (both for the log).
    pub fn engine(e: EngineError, job: Option<&str>, context: &str) -> Self {
        match e {
            EngineError::Invalid(f) => Self::from_field_error(StatusCode::UNPROCESSABLE_ENTITY, f),
            EngineError::Conflict(f) => Self::from_field_error(StatusCode::CONFLICT, f),
            // An artefact that exists but is not a regular file inside the
            // job's directory (a planted link, say): logged, and to the
            // client as absent.
            EngineError::NotServed(detail) => {
                let id = job.unwrap_or_default();
                tracing::warn!("job {id}: refused to serve an artefact: {detail}");
                Self::not_found("not_available", format!("job {id} has no such artefact"))
            }
            EngineError::Failed(detail) => Self::internal(context, detail),
        }
    }
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {}: {}",
            self.status.as_u16(),
            self.code,
            self.message
        )
    }
}

impl std::error::Error for ApiError {}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        ApiError::internal("job store", e)
    }
}

impl ApiError {
    /// The contract's body: `{"error": {"code", "message", "field"}}`.
    pub fn body(&self) -> serde_json::Value {
        json!({
            "error": {
                "code": self.code,
                "message": self.message,
                "field": self.field,
            }
        })
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut resp = (self.status, Json(self.body())).into_response();
        if self.status == StatusCode::UNAUTHORIZED {
            resp.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"quadtune\""),
            );
        }
        if self.status == StatusCode::REQUEST_TIMEOUT {
            // The rest of the body may still come: the connection cannot
            // carry another request, so say it ends here (RFC 9110, 15.5.9).
            resp.headers_mut()
                .insert(header::CONNECTION, HeaderValue::from_static("close"));
        }
        if let Some(secs) = self.retry_after {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(secs));
        }
        resp
    }
}
