//! Bearer-token authentication for mutating endpoints and the WebSocket.
//!
//! With a token configured, every `PUT`/`POST`/`DELETE` and the telemetry
//! WebSocket need `Authorization: Bearer <token>`; browsers, which cannot set
//! headers on a WebSocket, may pass `?token=<token>` instead. Reads stay open
//! so dashboards and Prometheus can scrape without secrets.

use super::error::ApiError;
use axum::extract::{Request, State};
use axum::http::{Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::Response;
use std::sync::Arc;

/// Constant-time comparison, so response timing does not leak the token.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// `?token=` from the query string, percent-decoded (the dashboard builds the
/// URL with `URLSearchParams`, which encodes `+ / =` and spaces).
fn query_token(req: &Request) -> Option<String> {
    let query = req.uri().query()?;
    form_urlencoded::parse(query.as_bytes())
        .find(|(k, _)| k == "token")
        .map(|(_, v)| v.into_owned())
}

/// The credentials of `Authorization: Bearer <token>`; the scheme is case-insensitive (RFC 9110 §11.1).
fn bearer(value: &str) -> Option<&str> {
    let (scheme, rest) = value.trim().split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim())
}

pub async fn require_token(
    State(token): State<Option<Arc<str>>>,
    req: Request,
    next: Next,
) -> Result<Response, ApiError> {
    let Some(token) = token else {
        return Ok(next.run(req).await);
    };
    let is_ws = req.uri().path().ends_with("/telemetry/ws");
    let mutating = matches!(
        *req.method(),
        Method::PUT | Method::POST | Method::DELETE | Method::PATCH
    );
    if !(mutating || is_ws) {
        return Ok(next.run(req).await);
    }
    let header_token = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(bearer)
        .map(str::to_owned);
    let given = header_token.or_else(|| if is_ws { query_token(&req) } else { None });
    match given {
        Some(t) if same(t.as_bytes(), token.as_bytes()) => Ok(next.run(req).await),
        Some(_) => Err(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "the API token is wrong",
        )),
        None => Err(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "this endpoint needs `Authorization: Bearer <token>`",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bearer_scheme_is_case_insensitive_and_query_tokens_are_decoded() {
        assert_eq!(bearer("Bearer abc"), Some("abc"));
        assert_eq!(bearer("bearer abc"), Some("abc"));
        assert_eq!(bearer("BEARER  abc "), Some("abc"));
        assert_eq!(bearer("Basic abc"), None);
        assert_eq!(bearer("Bearer"), None);
        let req = Request::builder()
            .uri("/api/v1/telemetry/ws?x=1&token=a%2Bb%2Fc%3D%3D")
            .body(axum::body::Body::empty())
            .unwrap();
        assert_eq!(query_token(&req).as_deref(), Some("a+b/c=="));
    }
}
