//! Who may drive the heater from a browser: Host, Origin and content-type checks.
//!
//! A daemon on loopback without a token is reachable by every web page the
//! lab's browser opens. Two attacks need nothing but that:
//!
//! - **DNS rebinding**: a page on `attacker.example` re-points its own name at
//!   127.0.0.1 and is then "same-origin" with the daemon. Its requests still
//!   carry `Host: attacker.example`, so the daemon answers only to Host names
//!   that are its own: IP literals (a rebinding name is never one), loopback
//!   names (`localhost`, `*.localhost`) and the configured `allowed_hosts`.
//! - **Cross-site requests** (CSRF): any page can post a form or a
//!   `no-cors` fetch to 127.0.0.1. Every mutating request (and the WebSocket
//!   upgrade) is refused when its `Origin` is neither this daemon's own nor
//!   one of `cors_origins`, and every mutating request must say
//!   `content-type: application/json` — which a form or a simple cross-site
//!   fetch cannot send without a CORS preflight the daemon does not grant.
//!
//! Requests without `Origin` (curl, scripts, Prometheus) pass the Origin check:
//! browsers always send it on the requests that matter here. `/healthz`,
//! `/readyz` and `/metrics` skip the Host check so probes and scrapers can use
//! whatever name their network gives the daemon; they change nothing.

use super::error::ApiError;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::Response;
use std::net::IpAddr;
use std::sync::Arc;

/// The allow-lists, normalised once at start.
#[derive(Debug, Clone, PartialEq)]
pub struct Guard {
    /// Lower-case host names without port; `None` = any Host (`allowed_hosts = ["*"]`).
    hosts: Option<Vec<String>>,
    /// Lower-case origins (`scheme://host[:port]`); `None` = any (`cors_origins = ["*"]`).
    origins: Option<Vec<String>>,
}

use super::listener::PROBES;

impl Guard {
    pub fn new(allowed_hosts: &[String], cors_origins: &[String]) -> Guard {
        let list = |items: &[String], f: fn(&str) -> String| {
            if items.iter().any(|h| h.trim() == "*") {
                None
            } else {
                Some(items.iter().map(|h| f(h.trim())).collect())
            }
        };
        Guard {
            hosts: list(allowed_hosts, |h| strip_port(h).to_ascii_lowercase()),
            origins: list(cors_origins, |o| {
                o.trim_end_matches('/').to_ascii_lowercase()
            }),
        }
    }

    /// Whether the daemon answers to this `Host` value.
    pub fn host_allowed(&self, host: &str) -> bool {
        let name = strip_port(host).to_ascii_lowercase();
        let bare = name.trim_start_matches('[').trim_end_matches(']');
        bare.parse::<IpAddr>().is_ok()
            || name == "localhost"
            || name.ends_with(".localhost")
            || self
                .hosts
                .as_ref()
                .is_none_or(|hosts| hosts.contains(&name))
    }

    /// Whether a request with this `Origin`, sent to `host`, may change anything.
    pub fn origin_allowed(&self, origin: &str, host: Option<&str>) -> bool {
        let origin = origin.trim_end_matches('/').to_ascii_lowercase();
        if self
            .origins
            .as_ref()
            .is_none_or(|list| list.contains(&origin))
        {
            return true;
        }
        // Same origin: the page was served by this daemon under the same authority.
        let authority = origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"));
        matches!((authority, host), (Some(a), Some(h)) if a.eq_ignore_ascii_case(h))
    }

    fn check(&self, method: &Method, path: &str, headers: &HeaderMap) -> Result<(), ApiError> {
        let host = headers.get(header::HOST).and_then(|v| v.to_str().ok());
        if !PROBES.contains(&path)
            && let Some(h) = host
            && !self.host_allowed(h)
        {
            return Err(ApiError::new(
                StatusCode::FORBIDDEN,
                "forbidden_host",
                format!(
                    "this daemon does not answer to Host `{h}`; add the name to `allowed_hosts` if it is really this daemon's (docs/api.md, Security)"
                ),
            )
            .field("Host"));
        }
        let mutating = matches!(
            *method,
            Method::POST | Method::PUT | Method::DELETE | Method::PATCH
        );
        let upgrade = headers
            .get(header::UPGRADE)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.eq_ignore_ascii_case("websocket"));
        if !(mutating || upgrade) {
            return Ok(());
        }
        if let Some(origin) = headers.get(header::ORIGIN) {
            let text = origin.to_str().unwrap_or("");
            if !self.origin_allowed(text, host) {
                return Err(ApiError::new(
                    StatusCode::FORBIDDEN,
                    "forbidden_origin",
                    format!(
                        "requests from the page at `{text}` may not change anything here; list it in `cors_origins` to allow it"
                    ),
                )
                .field("Origin"));
            }
        }
        if mutating && !is_json(headers) {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                "every request that changes something needs `content-type: application/json`, even without a body",
            )
            .field("content-type"));
        }
        Ok(())
    }
}

/// `content-type: application/json` (any parameters, any case).
pub fn is_json(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|m| m.trim().eq_ignore_ascii_case("application/json"))
}

/// `host:port`, `[v6]:port`, `host` → the host part.
fn strip_port(host: &str) -> &str {
    if let Some(end) = host.find(']') {
        return &host[..=end];
    }
    match host.rsplit_once(':') {
        // One colon: a port. More: a bare IPv6 address.
        Some((name, port)) if !name.contains(':') && port.bytes().all(|b| b.is_ascii_digit()) => {
            name
        }
        _ => host,
    }
}

pub async fn check_request(
    State(guard): State<Arc<Guard>>,
    req: Request,
    next: Next,
) -> Result<Response, ApiError> {
    guard.check(req.method(), req.uri().path(), req.headers())?;
    Ok(next.run(req).await)
}

#[cfg(test)]
#[allow(clippy::cloned_ref_to_slice_refs)] // header lists written out, one per case
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(pairs: &[(header::HeaderName, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(k.clone(), HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn own_names_pass_and_rebinding_names_do_not() {
        let g = Guard::new(&["gripper.lab".into()], &[]);
        for ok in [
            "127.0.0.1:8080",
            "localhost:8080",
            "LOCALHOST",
            "app.localhost:1",
            "[::1]:8080",
            "::1",
            "10.0.0.7",
            "gripper.lab:8080",
            "Gripper.Lab",
        ] {
            assert!(g.host_allowed(ok), "{ok}");
        }
        for bad in [
            "attacker.example:8080",
            "localhost.attacker.example",
            "gripper.lab.evil",
            "",
        ] {
            assert!(!g.host_allowed(bad), "{bad}");
        }
        assert!(Guard::new(&["*".into()], &[]).host_allowed("anything.example"));
    }

    #[test]
    fn cross_site_mutations_are_refused_and_same_origin_ones_pass() {
        let g = Guard::new(&[], &["http://dash.lab:3000".into()]);
        let post = Method::POST;
        let json = (header::CONTENT_TYPE, "application/json");
        let host = (header::HOST, "127.0.0.1:8080");
        let check = |m: &Method, path: &str, h: &[(header::HeaderName, &str)]| {
            g.check(m, path, &headers(h)).map_err(|e| e.body.error.code)
        };
        assert_eq!(
            check(&post, "/api/v1/faults/clear", &[json.clone(), host.clone()]),
            Ok(())
        );
        assert_eq!(
            check(
                &post,
                "/api/v1/faults/clear",
                &[
                    json.clone(),
                    host.clone(),
                    (header::ORIGIN, "http://127.0.0.1:8080")
                ]
            ),
            Ok(())
        );
        assert_eq!(
            check(
                &post,
                "/api/v1/faults/clear",
                &[
                    json.clone(),
                    host.clone(),
                    (header::ORIGIN, "http://dash.lab:3000/")
                ]
            ),
            Ok(())
        );
        for origin in ["http://evil.example", "null", "http://127.0.0.1:9999"] {
            assert_eq!(
                check(
                    &post,
                    "/api/v1/faults/clear",
                    &[json.clone(), host.clone(), (header::ORIGIN, origin)]
                ),
                Err("forbidden_origin".into()),
                "{origin}"
            );
        }
        // A form post: no JSON content type.
        assert_eq!(
            check(
                &post,
                "/api/v1/faults/clear",
                &[host.clone(), (header::CONTENT_TYPE, "text/plain")]
            ),
            Err("unsupported_media_type".into())
        );
        assert_eq!(
            check(&Method::DELETE, "/api/v1/setpoint", &[host.clone()]),
            Err("unsupported_media_type".into())
        );
        // Reads need no content type; a foreign Host is refused everywhere but the probes.
        assert_eq!(
            check(&Method::GET, "/api/v1/status", &[host.clone()]),
            Ok(())
        );
        let evil = (header::HOST, "attacker.example:8080");
        assert_eq!(
            check(&Method::GET, "/api/v1/status", &[evil.clone()]),
            Err("forbidden_host".into())
        );
        assert_eq!(check(&Method::GET, "/healthz", &[evil.clone()]), Ok(()));
        // The WebSocket upgrade is a GET and still checks Origin.
        assert_eq!(
            check(
                &Method::GET,
                "/api/v1/telemetry/ws",
                &[
                    host,
                    (header::UPGRADE, "websocket"),
                    (header::ORIGIN, "http://evil.example")
                ]
            ),
            Err("forbidden_origin".into())
        );
    }
}
