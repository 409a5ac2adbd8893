//! API errors: every failure is a JSON body naming what went wrong, never a panic.
//!
//! `{"error": {"code": "out_of_range", "message": "…", "field": "temp_c"}}`

use axum::extract::FromRequest;
use axum::extract::Request;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use serde::de::DeserializeOwned;
use utoipa::ToSchema;

/// The error body.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ErrorBody {
    /// What was wrong.
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ErrorDetail {
    /// Machine-readable: `invalid_json`, `invalid_field`, `out_of_range`, `unauthorized`, …
    pub code: String,
    /// For a person: what was wrong and what is allowed.
    pub message: String,
    /// The request field at fault, when there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// An error answered to a client.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    pub status: StatusCode,
    pub body: ErrorBody,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &str, message: impl Into<String>) -> ApiError {
        ApiError {
            status,
            body: ErrorBody {
                error: ErrorDetail {
                    code: code.into(),
                    message: message.into(),
                    field: None,
                },
            },
        }
    }

    pub fn field(mut self, field: impl Into<String>) -> ApiError {
        self.body.error.field = Some(field.into());
        self
    }

    pub fn unprocessable(code: &str, field: &str, message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, code, message).field(field)
    }

    pub fn not_found(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::NOT_FOUND, "not_found", message)
    }

    pub fn conflict(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::CONFLICT, "conflict", message)
    }

    pub fn unavailable(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "unavailable", message)
    }

    pub fn internal(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", message)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.status, axum::Json(self.body)).into_response()
    }
}

impl From<crate::engine::EngineError> for ApiError {
    fn from(e: crate::engine::EngineError) -> ApiError {
        use crate::engine::EngineError;
        match e {
            EngineError::Setpoint(s) => {
                ApiError::unprocessable("out_of_range", "temp_c", s.to_string())
            }
            EngineError::Busy => ApiError::unavailable(e.to_string()),
            EngineError::ClearRefused(_) => ApiError::conflict(e.to_string()),
            EngineError::Stopped => ApiError::unavailable(e.to_string()),
            EngineError::NoSuchSpring(_) => ApiError::not_found(e.to_string()),
            EngineError::ExperimentRefused { field, message } => {
                ApiError::unprocessable("invalid_experiment", &field, message)
            }
            EngineError::ExperimentConflict(message) => ApiError::conflict(message),
        }
    }
}

/// A JSON body, strictly parsed: wrong content type → 415, oversized → 413,
/// broken JSON → 400, wrong types, missing or unknown fields → 422; each
/// with the JSON error body and, where known, the offending field's path.
pub struct ApiJson<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if !super::guard::is_json(req.headers()) {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                "expected `content-type: application/json`",
            ));
        }
        let bytes = axum::body::Bytes::from_request(req, state)
            .await
            .map_err(|rejection| {
                let status = rejection.status();
                if status == StatusCode::PAYLOAD_TOO_LARGE {
                    ApiError::new(
                        status,
                        "payload_too_large",
                        "request body exceeds the size limit",
                    )
                } else {
                    ApiError::new(status, "unreadable_body", rejection.body_text())
                }
            })?;
        parse_json(&bytes).map(ApiJson)
    }
}

/// A path parameter, parsed with a JSON 400 naming it (an id that is not a
/// number, or overflows `i64`).
pub struct ApiPath<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned + Send> axum::extract::FromRequestParts<S> for ApiPath<T> {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &S,
    ) -> Result<Self, Self::Rejection> {
        match axum::extract::Path::<T>::from_request_parts(parts, state).await {
            Ok(axum::extract::Path(v)) => Ok(ApiPath(v)),
            Err(rejection) => Err(ApiError::new(
                StatusCode::BAD_REQUEST,
                "invalid_path",
                rejection.body_text(),
            )
            .field("id")),
        }
    }
}

/// A query string, parsed with a JSON 400 naming the parameter at fault.
pub struct ApiQuery<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> axum::extract::FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        _state: &S,
    ) -> Result<Self, Self::Rejection> {
        let query = parts.uri.query().unwrap_or("");
        let de = serde_urlencoded::Deserializer::new(form_urlencoded::parse(query.as_bytes()));
        serde_path_to_error::deserialize::<_, T>(de)
            .map(ApiQuery)
            .map_err(|e| {
                let field = e.path().to_string();
                let mut err = ApiError::new(
                    StatusCode::BAD_REQUEST,
                    "invalid_query",
                    format!("query string: {}", e.inner()),
                );
                if field != "." {
                    err = err.field(field);
                } else if let Some(f) = unknown_field(&e.inner().to_string()) {
                    err = err.field(f);
                }
                err
            })
    }
}

/// Fallback for a known path asked with a method it does not have.
pub async fn method_not_allowed(method: axum::http::Method) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        format!("{method} is not allowed here (docs/api.md lists each endpoint's methods)"),
    )
}

/// Middleware: a request that takes longer than `timeout` is answered with a JSON 408.
pub async fn time_limit(
    axum::extract::State(timeout): axum::extract::State<std::time::Duration>,
    req: Request,
    next: axum::middleware::Next,
) -> Response {
    match tokio::time::timeout(timeout, next.run(req)).await {
        Ok(response) => response,
        Err(_) => ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            "timeout",
            format!(
                "the request did not complete within {} s",
                timeout.as_secs_f64()
            ),
        )
        .into_response(),
    }
}

/// Parse bytes into `T`, classifying failures as the API reports them.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let parsed = serde_path_to_error::deserialize::<_, T>(&mut de);
    if parsed.is_ok()
        && let Err(e) = de.end()
    {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "invalid_json",
            format!("body is not valid JSON: {e}"),
        ));
    }
    match parsed {
        Ok(v) => Ok(v),
        Err(err) => {
            let path = err.path().to_string();
            let inner = err.into_inner();
            use serde_json::error::Category;
            match inner.classify() {
                Category::Syntax | Category::Eof | Category::Io => Err(ApiError::new(
                    StatusCode::BAD_REQUEST,
                    "invalid_json",
                    format!("body is not valid JSON: {inner}"),
                )),
                Category::Data => {
                    let message = inner.to_string();
                    // serde_path_to_error reports an unknown field at its own path
                    // (`fan`); only at the top level is the path empty (`.`).
                    let field = match unknown_field(&message) {
                        Some(f) if path == "." => f,
                        _ => path.clone(),
                    };
                    let field = if field == "." { String::new() } else { field };
                    let mut e =
                        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_field", message);
                    if !field.is_empty() {
                        e = e.field(field);
                    } else if let Some(missing) = missing_field(&e.body.error.message) {
                        e = e.field(missing);
                    }
                    Err(e)
                }
            }
        }
    }
}

fn between_backticks(message: &str, prefix: &str) -> Option<String> {
    let rest = message.split(prefix).nth(1)?;
    let start = rest.find('`')? + 1;
    let end = rest[start..].find('`')? + start;
    Some(rest[start..end].to_owned())
}

fn unknown_field(message: &str) -> Option<String> {
    between_backticks(message, "unknown field")
}

fn missing_field(message: &str) -> Option<String> {
    between_backticks(message, "missing field")
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Body {
        temp_c: f64,
    }

    fn err(text: &str) -> ApiError {
        parse_json::<Body>(text.as_bytes()).unwrap_err()
    }

    #[test]
    fn classifies_and_names_fields() {
        assert_eq!(
            parse_json::<Body>(br#"{"temp_c": 45}"#).unwrap().temp_c,
            45.0
        );
        let e = err(r#"{"temp_c": "hot"}"#);
        assert_eq!(
            (e.status, e.body.error.field.as_deref()),
            (StatusCode::UNPROCESSABLE_ENTITY, Some("temp_c"))
        );
        let e = err(r#"{"temp_c": 45, "extra": 1}"#);
        assert_eq!(e.body.error.field.as_deref(), Some("extra"));
        let e = err(r#"{}"#);
        assert_eq!(e.body.error.field.as_deref(), Some("temp_c"));
        let e = err(r#"{"temp_c": 4"#);
        assert_eq!(e.status, StatusCode::BAD_REQUEST);
        let e = err(r#"{"temp_c": 45} trailing"#);
        assert_eq!(e.status, StatusCode::BAD_REQUEST);
    }
}
