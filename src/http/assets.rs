//! `GET /static/{path}`: the preview page's files from `static/`, embedded in the binary so the
//! service serves its page from any working directory and fetches nothing from elsewhere. The
//! page itself (`/`) is in [`super::ops::index`]; the vendored three.js lives under
//! `static/vendor/three/` with its licence.
//!
//! Every file is answered with its media type, a strong ETag (SHA-256 of its bytes, computed on
//! first use) honoured by `If-None-Match`, and `Cache-Control`: our own files are revalidated on
//! every load (`no-cache`), the vendored library may be reused for a day.

use std::sync::OnceLock;

use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};

use super::error::ApiError;
use crate::storage::hex;

/// One embedded file.
struct Asset {
    /// Path under `/static/`.
    path: &'static str,
    media_type: &'static str,
    bytes: &'static [u8],
}

const JS: &str = "text/javascript; charset=utf-8";
const CSS: &str = "text/css; charset=utf-8";
const TEXT: &str = "text/plain; charset=utf-8";

/// How long a browser may keep the vendored library without asking again.
const VENDOR_CACHE: &str = "public, max-age=86400";
/// Our own files change with every build: always revalidate (cheap, by ETag).
const APP_CACHE: &str = "no-cache";

macro_rules! asset {
    ($path:literal, $media_type:expr) => {
        Asset {
            path: $path,
            media_type: $media_type,
            bytes: include_bytes!(concat!("../../static/", $path)),
        }
    };
}

const ASSETS: &[Asset] = &[
    asset!("style.css", CSS),
    asset!("app.js", JS),
    asset!("api.js", JS),
    asset!("upload.js", JS),
    asset!("jobs.js", JS),
    asset!("jobview.js", JS),
    asset!("viewer.js", JS),
    asset!("vendor/three/LICENSE", TEXT),
    asset!("vendor/three/build/three.module.js", JS),
    asset!("vendor/three/build/three.core.js", JS),
    asset!("vendor/three/examples/jsm/loaders/GLTFLoader.js", JS),
    asset!("vendor/three/examples/jsm/controls/OrbitControls.js", JS),
    asset!("vendor/three/examples/jsm/utils/BufferGeometryUtils.js", JS),
    asset!("vendor/three/examples/jsm/utils/SkeletonUtils.js", JS),
];

/// The quoted ETag of each asset, in table order.
fn etags() -> &'static [String] {
    static ETAGS: OnceLock<Vec<String>> = OnceLock::new();
    ETAGS.get_or_init(|| {
        ASSETS.iter().map(|a| format!("\"{}\"", hex(&Sha256::digest(a.bytes)))).collect()
    })
}

/// The paths served under `/static/`, for tests.
pub fn paths() -> impl Iterator<Item = &'static str> {
    ASSETS.iter().map(|a| a.path)
}

pub async fn serve(Path(path): Path<String>, headers: HeaderMap) -> Result<Response, ApiError> {
    let Some(index) = ASSETS.iter().position(|a| a.path == path) else {
        return Err(ApiError::not_found(&format!("static file {path:?}")));
    };
    let asset = &ASSETS[index];
    let etag = &etags()[index];
    let cache = if asset.path.starts_with("vendor/") { VENDOR_CACHE } else { APP_CACHE };
    let matches = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag || t.trim() == "*"));
    let mut response = if matches {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        let mut response = asset.bytes.into_response();
        response
            .headers_mut()
            .insert(header::CONTENT_TYPE, HeaderValue::from_static(asset.media_type));
        response
    };
    let h = response.headers_mut();
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static(cache));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    if let Ok(value) = HeaderValue::from_str(etag) {
        h.insert(header::ETAG, value);
    }
    Ok(response)
}
