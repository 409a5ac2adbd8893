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

fn query_token(req: &Request) -> Option<&str> {
    req.uri()
        .query()?
        .split('&')
        .find_map(|pair| pair.strip_prefix("token="))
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
        .and_then(|v| v.strip_prefix("Bearer "));
    let given = header_token.or(if is_ws { query_token(&req) } else { None });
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
