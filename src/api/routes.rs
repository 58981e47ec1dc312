//! The route table, and the router and middleware built from it.
//!
//! [`ROUTES`] is the one list of what the service serves: the router is built
//! by walking it, authentication exemptions are read from it, and
//! `tests/api_openapi.rs` checks it against `api/openapi.yaml` (paths,
//! methods, operation ids, which routes need no token). A route added here
//! but not documented there, or the reverse, fails that test.
//!
//! Paths are written as in OpenAPI. A parameter with a literal suffix in its
//! segment (`{name}.png`) is routed as the bare parameter (axum's matcher does
//! not support suffixes) and the handler checks the suffix.

use std::panic::AssertUnwindSafe;
use std::sync::Arc;

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{Method as HttpMethod, StatusCode, Uri, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{MethodFilter, MethodRouter, on};
use futures_util::FutureExt as _;
use subtle::ConstantTimeEq as _;

use super::error::ApiError;
use super::{AppState, dashboard, handlers, limits};

/// HTTP methods the API uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    Get,
    Post,
    Delete,
}

impl Method {
    /// Lowercase, as OpenAPI writes it.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Get => "get",
            Method::Post => "post",
            Method::Delete => "delete",
        }
    }

    fn filter(self) -> MethodFilter {
        match self {
            Method::Get => MethodFilter::GET,
            Method::Post => MethodFilter::POST,
            Method::Delete => MethodFilter::DELETE,
        }
    }
}

/// What a route does; one handler each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Operation {
    SubmitJob,
    ListJobs,
    GetJob,
    DeleteJob,
    JobEvents,
    CancelJob,
    JobResult,
    JobExport,
    JobHistory,
    JobPareto,
    JobPlot,
    ListObjectives,
    GetObjective,
    Evaluate,
    Healthz,
    Metrics,
    Dashboard,
    DashboardAsset,
}

/// One served route.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Route {
    pub method: Method,
    /// As in OpenAPI, e.g. `/v1/jobs/{id}`.
    pub path: &'static str,
    pub operation: Operation,
    /// The OpenAPI `operationId`.
    pub operation_id: &'static str,
    /// Needs the bearer token (when the server has one).
    pub auth: bool,
}

const fn route(
    method: Method,
    path: &'static str,
    operation: Operation,
    operation_id: &'static str,
    auth: bool,
) -> Route {
    Route {
        method,
        path,
        operation,
        operation_id,
        auth,
    }
}

use Method::{Delete, Get, Post};
use Operation as Op;

/// Every route the service serves.
pub const ROUTES: &[Route] = &[
    route(Post, "/v1/jobs", Op::SubmitJob, "submitJob", true),
    route(Get, "/v1/jobs", Op::ListJobs, "listJobs", true),
    route(Get, "/v1/jobs/{id}", Op::GetJob, "getJob", true),
    route(Delete, "/v1/jobs/{id}", Op::DeleteJob, "deleteJob", true),
    route(
        Get,
        "/v1/jobs/{id}/events",
        Op::JobEvents,
        "jobEvents",
        true,
    ),
    route(
        Post,
        "/v1/jobs/{id}/cancel",
        Op::CancelJob,
        "cancelJob",
        true,
    ),
    route(
        Get,
        "/v1/jobs/{id}/result",
        Op::JobResult,
        "getJobResult",
        true,
    ),
    route(
        Get,
        "/v1/jobs/{id}/export",
        Op::JobExport,
        "exportJob",
        true,
    ),
    route(
        Get,
        "/v1/jobs/{id}/history",
        Op::JobHistory,
        "getJobHistory",
        true,
    ),
    route(
        Get,
        "/v1/jobs/{id}/pareto",
        Op::JobPareto,
        "getJobPareto",
        true,
    ),
    route(
        Get,
        "/v1/jobs/{id}/plots/{name}.png",
        Op::JobPlot,
        "getJobPlot",
        true,
    ),
    route(
        Get,
        "/v1/objectives",
        Op::ListObjectives,
        "listObjectives",
        true,
    ),
    route(
        Get,
        "/v1/objectives/{name}",
        Op::GetObjective,
        "getObjective",
        true,
    ),
    route(Post, "/v1/evaluate", Op::Evaluate, "evaluate", true),
    route(Get, "/healthz", Op::Healthz, "healthz", false),
    route(Get, "/metrics", Op::Metrics, "metrics", true),
    // The page and its files hold no data: they load without a token, and
    // the page then sends one with every API call.
    route(Get, "/", Op::Dashboard, "getDashboard", false),
    route(
        Get,
        "/dashboard/{name}",
        Op::DashboardAsset,
        "getDashboardAsset",
        false,
    ),
];

/// The axum path of an OpenAPI path: `{name}.png` → `{name}`.
pub fn axum_path(openapi_path: &str) -> String {
    openapi_path
        .split('/')
        .map(|seg| match (seg.starts_with('{'), seg.find('}')) {
            (true, Some(end)) => &seg[..=end],
            _ => seg,
        })
        .collect::<Vec<_>>()
        .join("/")
}

fn method_router(r: &Route) -> MethodRouter<Arc<AppState>> {
    let f = r.method.filter();
    match r.operation {
        Op::SubmitJob => on(f, handlers::submit_job),
        Op::ListJobs => on(f, handlers::list_jobs),
        Op::GetJob => on(f, handlers::get_job),
        Op::DeleteJob => on(f, handlers::delete_job),
        Op::JobEvents => on(f, handlers::job_events),
        Op::CancelJob => on(f, handlers::cancel_job),
        Op::JobResult => on(f, handlers::job_result),
        Op::JobExport => on(f, handlers::job_export),
        Op::JobHistory => on(f, handlers::job_history),
        Op::JobPareto => on(f, handlers::job_pareto),
        Op::JobPlot => on(f, handlers::job_plot),
        Op::ListObjectives => on(f, handlers::list_objectives),
        Op::GetObjective => on(f, handlers::get_objective),
        Op::Evaluate => on(f, handlers::evaluate),
        Op::Healthz => on(f, handlers::healthz),
        Op::Metrics => on(f, handlers::metrics),
        Op::Dashboard => on(f, dashboard::page),
        Op::DashboardAsset => on(f, dashboard::asset),
    }
}

pub(crate) fn router(state: Arc<AppState>) -> Router {
    let mut router = Router::new();
    for r in ROUTES {
        router = router.route(&axum_path(r.path), method_router(r));
    }
    router
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(middleware::from_fn_with_state(state.clone(), authenticate))
        .layer(DefaultBodyLimit::max(limits::MAX_BODY_BYTES))
        .layer(middleware::from_fn(catch_panic))
        .layer(middleware::from_fn(limit_url))
        .layer(middleware::from_fn(trace_request))
        .with_state(state)
}

/// A URL over [`limits::MAX_URL_BYTES`] is `414`, whatever its route: hyper
/// lets through any URL that fits in its head buffer.
async fn limit_url(req: axum::extract::Request, next: middleware::Next) -> Response {
    let len = req.uri().path_and_query().map_or(0, |p| p.as_str().len());
    if len > limits::MAX_URL_BYTES {
        return ApiError::new(
            StatusCode::URI_TOO_LONG,
            "uri_too_long",
            format!(
                "the URL is {len} bytes long; at most {} are allowed",
                limits::MAX_URL_BYTES
            ),
        )
        .into_response();
    }
    next.run(req).await
}

/// One span per request, so that whatever is logged while answering it
/// (an internal error, say) says which request it belongs to.
async fn trace_request(req: axum::extract::Request, next: middleware::Next) -> Response {
    use tracing::Instrument as _;
    let span = tracing::info_span!("request", method = %req.method(), path = %req.uri().path());
    async move {
        let response = next.run(req).await;
        tracing::debug!(status = response.status().as_u16(), "answered");
        response
    }
    .instrument(span)
    .await
}

async fn not_found(method: HttpMethod, uri: Uri) -> ApiError {
    ApiError::not_found(
        "not_found",
        format!("no such endpoint: {method} {}", uri.path()),
    )
}

async fn method_not_allowed(method: HttpMethod, uri: Uri) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        format!("{method} is not allowed on {}", uri.path()),
    )
}

/// True when `path` is a route that needs no token.
fn is_public(path: &str) -> bool {
    ROUTES
        .iter()
        .any(|r| !r.auth && path_matches(&axum_path(r.path), path))
}

/// True when `path` fits the axum path `template`, a `{param}` segment
/// standing for any one non-empty segment.
fn path_matches(template: &str, path: &str) -> bool {
    let (mut t, mut p) = (template.split('/'), path.split('/'));
    loop {
        match (t.next(), p.next()) {
            (None, None) => return true,
            (Some(ts), Some(ps)) if ts.starts_with('{') => {
                if ps.is_empty() {
                    return false;
                }
            }
            (Some(ts), Some(ps)) if ts == ps => {}
            _ => return false,
        }
    }
}

/// `Authorization: Bearer <token>` on every route but the public ones
/// (and on unknown paths, so they reveal nothing either).
async fn authenticate(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    // Proxies and servers disagree on which of two credentials counts
    // (hyper's `get` takes the first): refuse to guess, token or not.
    if req
        .headers()
        .get_all(header::AUTHORIZATION)
        .iter()
        .nth(1)
        .is_some()
    {
        return ApiError::bad_request(
            "ambiguous_credentials",
            "the request has more than one Authorization header; send one",
        )
        .with_field("Authorization")
        .into_response();
    }
    let Some(token) = state.token.as_deref() else {
        return next.run(req).await;
    };
    if is_public(req.uri().path()) {
        return next.run(req).await;
    }
    let given = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| {
            let (scheme, rest) = v.split_once(' ')?;
            scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim())
        });
    match given {
        // ct_eq compares in time independent of where the bytes differ
        // (a length mismatch is answered at once: the length is not secret).
        Some(t) if bool::from(t.as_bytes().ct_eq(token)) => next.run(req).await,
        Some(_) => {
            ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", "invalid token").into_response()
        }
        None => ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "this endpoint needs Authorization: Bearer <token>",
        )
        .into_response(),
    }
}

/// A panicking handler answers 500 in the API's shape instead of dropping the
/// connection.
async fn catch_panic(req: Request, next: Next) -> Response {
    match AssertUnwindSafe(next.run(req)).catch_unwind().await {
        Ok(resp) => resp,
        Err(_) => ApiError::internal("handler", "a handler panicked").into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axum_paths() {
        assert_eq!(axum_path("/v1/jobs/{id}"), "/v1/jobs/{id}");
        assert_eq!(
            axum_path("/v1/jobs/{id}/plots/{name}.png"),
            "/v1/jobs/{id}/plots/{name}"
        );
        assert_eq!(axum_path("/healthz"), "/healthz");
    }

    #[test]
    fn table_is_consistent() {
        for (i, a) in ROUTES.iter().enumerate() {
            for b in &ROUTES[i + 1..] {
                assert!(
                    (a.method, a.path) != (b.method, b.path),
                    "{} {} twice",
                    a.method.as_str(),
                    a.path
                );
                assert_ne!(a.operation_id, b.operation_id);
                assert_ne!(a.operation, b.operation);
            }
        }
        assert!(is_public("/healthz"));
        assert!(!is_public("/metrics"));
        assert!(is_public("/"));
        assert!(is_public("/dashboard/app.js"));
        assert!(!is_public("/dashboard/"));
        assert!(!is_public("/dashboard/a/b"));
        assert!(!is_public("/v1/jobs"));
        assert!(!is_public("/v1/jobs/x"));
    }
}
