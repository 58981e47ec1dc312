//! Extractors that answer in the API's error shape instead of axum's plain-text
//! rejections, and that name the offending field.
//!
//! JSON bodies are parsed here rather than with `axum::Json` so that the field
//! path of a type error (`serde_path_to_error`) reaches the client, and so that
//! syntax errors (`400`) are told apart from well-formed bodies of the wrong
//! shape (`422`). Query strings are taken as plain key/value pairs and parsed
//! by the handlers for the same reason.

use std::sync::Arc;

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Path, Query, Request};
use axum::http::{StatusCode, header, request::Parts};
use serde::de::DeserializeOwned;

use super::AppState;
use super::error::ApiError;
use super::words::api_words;

/// A JSON request body (`Content-Type: application/json`, at most
/// [`super::limits::MAX_BODY_BYTES`], all of it within the server's
/// `body_read_timeout`).
#[derive(Debug)]
pub struct ApiJson<T>(pub T);

impl<T> FromRequest<Arc<AppState>> for ApiJson<T>
where
    T: DeserializeOwned,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &Arc<AppState>) -> Result<Self, Self::Rejection> {
        if !is_json(req.headers().get(header::CONTENT_TYPE)) {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                "the body must be JSON, sent with Content-Type: application/json",
            ));
        }
        // A declared length over the limit is refused before the body is
        // read when the client waits for `100 Continue`: hyper answers
        // `Expect: 100-continue` only when the body is first polled, so the
        // client never sends it (not 100, then 408). A client that did not
        // ask is already sending its body: refusing it unread would close
        // the connection under its writes (a reset, not a 413), so that body
        // is read up to the limit below and refused there.
        let expects_continue = req
            .headers()
            .get(header::EXPECT)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.trim().eq_ignore_ascii_case("100-continue"));
        let declared = req
            .headers()
            .get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<u64>().ok());
        if expects_continue && declared.is_some_and(|n| n > super::limits::MAX_BODY_BYTES as u64) {
            return Err(too_large());
        }
        // A deadline for the whole body, here where it is read: hyper has
        // none, and tower-http's RequestBodyTimeout restarts with every frame
        // (a client sending a byte a second never trips it) and would reach
        // this point as an anonymous body error rather than a 408.
        let timeout = state.body_read_timeout;
        let read = tokio::time::timeout(timeout, Bytes::from_request(req, state))
            .await
            .map_err(|_| {
                ApiError::new(
                    StatusCode::REQUEST_TIMEOUT,
                    "request_timeout",
                    format!(
                        "the request body did not arrive within {} s",
                        timeout.as_secs_f64()
                    ),
                )
            })?;
        let bytes = read.map_err(|rejection| {
            if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
                too_large()
            } else {
                ApiError::bad_request("invalid_body", rejection.body_text())
            }
        })?;
        parse_json(&bytes).map(ApiJson)
    }
}

fn too_large() -> ApiError {
    ApiError::new(
        StatusCode::PAYLOAD_TOO_LARGE,
        "payload_too_large",
        format!(
            "the request body is larger than {} bytes",
            super::limits::MAX_BODY_BYTES
        ),
    )
}

fn is_json(value: Option<&axum::http::HeaderValue>) -> bool {
    let Some(v) = value.and_then(|v| v.to_str().ok()) else {
        return false;
    };
    let essence = v
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    essence == "application/json"
        || (essence.starts_with("application/") && essence.ends_with("+json"))
}

/// Parses a JSON body into `T`: syntax errors are `400 invalid_json`, errors of
/// shape (types, unknown or missing fields) `422 invalid_request` with the field.
/// Every body of the API is an object: another value is refused as such,
/// since serde would read a struct from an array too, positionally.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let value = crate::json::from_slice(bytes).map_err(|e| match e {
        crate::json::Error::Syntax(e) => json_error(".", &e),
        crate::json::Error::Value { path, problem } => {
            let message = problem.message();
            if path.is_empty() {
                ApiError::unprocessable("invalid_request", format!("the body {message}"))
            } else {
                ApiError::unprocessable("invalid_request", message).with_field(path)
            }
        }
    })?;
    if !value.is_object() {
        return Err(ApiError::unprocessable(
            "invalid_request",
            format!(
                "the body must be a JSON object, got {}",
                crate::tune::objective::json_kind(&value)
            ),
        ));
    }
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        json_error(&path, &inner)
    })
}

fn json_error(path: &str, e: &serde_json::Error) -> ApiError {
    use serde_json::error::Category;
    match e.classify() {
        Category::Syntax | Category::Eof | Category::Io => ApiError::bad_request(
            "invalid_json",
            format!("the body is not valid JSON: {}", api_words(&e.to_string())),
        ),
        Category::Data => {
            let raw = e.to_string();
            let field = error_field(path, &raw);
            let words = api_words(&raw);
            let msg = if field.is_none() {
                format!("the body {words}")
            } else {
                words
            };
            let mut err = ApiError::unprocessable("invalid_request", msg);
            if let Some(field) = field {
                err = err.with_field(field);
            }
            err
        }
    }
}

/// The field a serde data error is about: the path where it happened, plus the
/// field named in "unknown field `x`" / "missing field `x`".
fn error_field(path: &str, msg: &str) -> Option<String> {
    let base = if path == "." || path.is_empty() {
        None
    } else {
        Some(path.to_owned())
    };
    let named = ["unknown field `", "missing field `"]
        .iter()
        .find_map(|prefix| msg.strip_prefix(prefix))
        .and_then(|rest| rest.split('`').next())
        .map(str::to_owned);
    match (base, named) {
        // serde_path_to_error already ends the path with the unknown field.
        (Some(b), Some(n)) if b == n || b.ends_with(&format!(".{n}")) => Some(b),
        (Some(b), Some(n)) => Some(format!("{b}.{n}")),
        (b, None) => b,
        (None, n) => n,
    }
}

/// Path parameters, with rejections in the API's shape.
#[derive(Debug)]
pub struct ApiPath<T>(pub T);

impl<T, S> FromRequestParts<S> for ApiPath<T>
where
    T: DeserializeOwned + Send,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        Path::<T>::from_request_parts(parts, state)
            .await
            .map(|Path(v)| ApiPath(v))
            .map_err(|r| {
                if r.status().is_client_error() {
                    ApiError::new(r.status(), "invalid_path", r.body_text())
                } else {
                    ApiError::internal("path parameters", r.body_text())
                }
            })
    }
}

/// The query string as key/value pairs, with unknown keys refused.
#[derive(Debug, Default)]
pub struct QueryPairs(pub Vec<(String, String)>);

impl QueryPairs {
    pub fn from_parts(parts: &Parts, allowed: &[&str]) -> Result<Self, ApiError> {
        let Query(pairs) = Query::<Vec<(String, String)>>::try_from_uri(&parts.uri)
            .map_err(|r| ApiError::bad_request("invalid_query", r.body_text()))?;
        for (k, _) in &pairs {
            if !allowed.contains(&k.as_str()) {
                return Err(ApiError::bad_request(
                    "unknown_parameter",
                    format!(
                        "unknown query parameter {k:?}; allowed: {}",
                        allowed.join(", ")
                    ),
                )
                .with_field(k.clone()));
            }
        }
        let mut seen: Vec<&str> = Vec::new();
        for (k, _) in &pairs {
            if seen.contains(&k.as_str()) {
                return Err(ApiError::bad_request(
                    "duplicate_parameter",
                    format!("query parameter {k:?} is given more than once"),
                )
                .with_field(k.clone()));
            }
            seen.push(k);
        }
        Ok(QueryPairs(pairs))
    }

    pub fn get(&self, key: &str) -> Option<&str> {
        self.0
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// An extractor of the query string allowing only the given keys.
macro_rules! query_extractor {
    ($name:ident, [$($key:literal),*]) => {
        #[derive(Debug)]
        pub struct $name(pub QueryPairs);

        impl<S: Send + Sync> FromRequestParts<S> for $name {
            type Rejection = ApiError;

            async fn from_request_parts(
                parts: &mut Parts,
                _state: &S,
            ) -> Result<Self, Self::Rejection> {
                QueryPairs::from_parts(parts, &[$($key),*]).map($name)
            }
        }
    };
}

query_extractor!(ListQueryParams, ["status", "limit", "cursor"]);
query_extractor!(
    ExportQueryParams,
    ["format", "allow_unvalidated", "pick", "where"]
);
query_extractor!(PlotQueryParams, ["scenario"]);

/// Refuses any query parameter (on routes that take none).
#[derive(Debug)]
pub struct NoQueryParams;

impl<S: Send + Sync> FromRequestParts<S> for NoQueryParams {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        QueryPairs::from_parts(parts, &[]).map(|_| NoQueryParams)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        budget: Option<u64>,
        inner: Option<Inner>,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        x: u32,
    }

    fn err(body: &str) -> ApiError {
        parse_json::<Outer>(body.as_bytes()).unwrap_err()
    }

    #[test]
    fn classifies_and_names_fields() {
        let e = err("{");
        assert_eq!((e.status.as_u16(), e.code.as_str()), (400, "invalid_json"));
        let e = err("{} x");
        assert_eq!(e.status.as_u16(), 400);
        let e = err(r#"{"budget": "many"}"#);
        assert_eq!(
            (e.status.as_u16(), e.field.as_deref()),
            (422, Some("budget"))
        );
        let e = err(r#"{"budget": -1}"#);
        assert_eq!(e.field.as_deref(), Some("budget"));
        let e = err(r#"{"bogus": 1}"#);
        assert_eq!(
            (e.status.as_u16(), e.field.as_deref()),
            (422, Some("bogus"))
        );
        let e = err(r#"{"inner": {"y": 1}}"#);
        assert_eq!(e.field.as_deref(), Some("inner.y"));
        let e = err(r#"{"inner": {}}"#);
        assert_eq!(e.field.as_deref(), Some("inner.x"));
        let e = err("[1]");
        assert_eq!(e.status.as_u16(), 422);
    }

    #[test]
    fn json_content_types() {
        use axum::http::HeaderValue;
        let ok = |s: &'static str| is_json(Some(&HeaderValue::from_static(s)));
        assert!(ok("application/json"));
        assert!(ok("application/json; charset=utf-8"));
        assert!(ok("Application/JSON"));
        assert!(ok("application/merge-patch+json"));
        assert!(!ok("text/plain"));
        assert!(!ok("application/x-www-form-urlencoded"));
        assert!(!is_json(None));
    }
}
