//! The browser dashboard (`web/`, `docs/dashboard.md`), served at `/`.
//!
//! The bundle in `web/dist/` is committed and compiled into the binary with
//! `include_bytes!`: `cargo build` needs no node or npm, the container build
//! stays hermetic, and the page works offline (no CDN). CI rebuilds the bundle
//! and fails when it differs from the committed one.
//!
//! `web_dir` (`--web-dir DIR`, `SMAGRIP_WEB_DIR`) serves the same file names
//! from disk instead, re-read on every request, so the page can be iterated on
//! (`npm run watch` in web/) without recompiling the daemon. Only the listed
//! assets are ever served, from either source: no path from a request reaches
//! the file system.
//!
//! The assets are plain GETs, which the auth layer leaves open: the page loads
//! without the token and asks for it; the API keeps its protection.
//!
//! Caching: the file names carry no hash, so every asset is `no-cache` with a
//! strong ETag (a hash of the content): browsers revalidate, get a 304 while
//! the bundle is unchanged, and the new bundle right after an upgrade.

use super::AppState;
use super::error::ApiError;
use axum::Router;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use std::path::Path;
use std::sync::{Arc, LazyLock};

/// One file of the bundle.
struct Asset {
    /// File name in `web/dist/` (and in a `web_dir`).
    file: &'static str,
    /// Request paths it answers.
    paths: &'static [&'static str],
    content_type: &'static str,
    embedded: &'static [u8],
}

const ASSETS: [Asset; 3] = [
    Asset {
        file: "index.html",
        paths: &["/", "/index.html"],
        content_type: "text/html; charset=utf-8",
        embedded: include_bytes!("../../web/dist/index.html"),
    },
    Asset {
        file: "app.js",
        paths: &["/app.js"],
        content_type: "text/javascript; charset=utf-8",
        embedded: include_bytes!("../../web/dist/app.js"),
    },
    Asset {
        file: "app.css",
        paths: &["/app.css"],
        content_type: "text/css; charset=utf-8",
        embedded: include_bytes!("../../web/dist/app.css"),
    },
];

/// Everything the page loads is its own: scripts, styles and sockets from this
/// origin only (`'self'` covers the same-origin WebSocket), no framing.
const CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; \
     connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// ETags of the embedded assets, computed once.
static EMBEDDED_ETAGS: LazyLock<Vec<String>> =
    LazyLock::new(|| ASSETS.iter().map(|a| etag(a.embedded)).collect());

/// A strong ETag from a 64-bit FNV-1a hash of the content: not cryptographic,
/// only a cache validator (a collision costs a stale page until reload).
fn etag(bytes: &[u8]) -> String {
    let hash = bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    });
    format!("\"{hash:016x}-{:x}\"", bytes.len())
}

/// Whether `If-None-Match` names `tag` (or `*`); weak tags compare equal.
fn not_modified(headers: &HeaderMap, tag: &str) -> bool {
    headers
        .get_all(header::IF_NONE_MATCH)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .map(|t| t.trim().trim_start_matches("W/"))
        .any(|t| t == "*" || t == tag)
}

/// The dashboard's routes, merged into the daemon's router.
pub fn routes(config: &super::ServeConfig) -> Router<Arc<AppState>> {
    if let Some(dir) = &config.web_dir {
        tracing::info!(dir = %dir.display(), "serving the dashboard from disk (web_dir)");
    }
    let mut router = Router::new();
    for (i, asset) in ASSETS.iter().enumerate() {
        for &path in asset.paths {
            router = router.route(
                path,
                get(
                    move |State(s): State<Arc<AppState>>, headers: HeaderMap| async move {
                        serve(&s, &headers, i).await
                    },
                ),
            );
        }
    }
    router
}

async fn serve(state: &AppState, headers: &HeaderMap, i: usize) -> Response {
    let asset = &ASSETS[i];
    let (body, tag) = match &state.config.web_dir {
        None => (
            asset.embedded.to_vec(),
            EMBEDDED_ETAGS.get(i).cloned().unwrap_or_default(),
        ),
        Some(dir) => match read_from(dir, asset.file).await {
            Ok(bytes) => {
                let tag = etag(&bytes);
                (bytes, tag)
            }
            Err(e) => return e.into_response(),
        },
    };
    let mut response = if not_modified(headers, &tag) {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        body.into_response()
    };
    let h = response.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(asset.content_type),
    );
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    if let Ok(v) = HeaderValue::from_str(&tag) {
        h.insert(header::ETAG, v);
    }
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    if asset.file == "index.html" {
        h.insert(
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(CSP),
        );
        h.insert(
            header::REFERRER_POLICY,
            HeaderValue::from_static("no-referrer"),
        );
    }
    response
}

async fn read_from(dir: &Path, file: &str) -> Result<Vec<u8>, ApiError> {
    let path = dir.join(file);
    // Off the async workers (tokio's `fs` feature is not enabled; this is the dev path).
    let read = {
        let path = path.clone();
        tokio::task::spawn_blocking(move || std::fs::read(path)).await
    };
    read.unwrap_or_else(|e| Err(std::io::Error::other(e)))
        .map_err(|e| {
            tracing::warn!(path = %path.display(), "cannot read a dashboard asset: {e}");
            ApiError::not_found(format!(
                "web_dir has no readable {file} ({e}); build it with `npm run build` in web/"
            ))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn etags_follow_the_content_and_if_none_match_is_parsed() {
        assert_eq!(etag(b"abc"), etag(b"abc"));
        assert_ne!(etag(b"abc"), etag(b"abd"));
        let tag = etag(b"abc");
        let mut h = HeaderMap::new();
        assert!(!not_modified(&h, &tag));
        h.insert(
            header::IF_NONE_MATCH,
            HeaderValue::from_str(&format!("\"x\", W/{tag}")).unwrap(),
        );
        assert!(not_modified(&h, &tag));
        h.insert(header::IF_NONE_MATCH, HeaderValue::from_static("\"other\""));
        assert!(!not_modified(&h, &tag));
    }

    #[test]
    fn the_embedded_bundle_is_complete() {
        let index = std::str::from_utf8(ASSETS[0].embedded).unwrap();
        assert!(index.contains("app.js") && index.contains("app.css"));
        assert!(ASSETS.iter().all(|a| !a.embedded.is_empty()));
    }
}
