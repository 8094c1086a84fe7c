//! The HTTP API (SPEC §2): the route table, shared state, and request metrics. Handlers live one
//! file per resource; they parse, call [`crate::jobs::JobService`], and answer. Every error goes
//! through [`error::ApiError`].

pub mod artifacts;
pub mod assets;
pub mod auth;
pub mod demo;
pub mod error;
pub mod events;
pub mod jobs;
pub mod ops;
pub mod upload;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use axum::Router;
use axum::extract::{DefaultBodyLimit, MatchedPath, Request, State};
use axum::http::Method;
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::routing::{self, MethodRouter};

use crate::config::Config;
use crate::jobs::JobService;

/// What every handler can reach.
#[derive(Clone)]
pub struct AppState {
    pub service: Arc<JobService>,
    pub config: Arc<Config>,
    /// Where uploads are streamed while they are validated.
    pub upload_dir: PathBuf,
    /// One permit per upload being received (`max_concurrent_uploads`).
    pub uploads: Arc<tokio::sync::Semaphore>,
}

/// Every route the service serves: method, path (OpenAPI syntax) and handler. The router is built
/// from this table alone, so the OpenAPI coverage test sees exactly what is served.
fn route_table(config: &Config) -> Vec<(Method, &'static str, MethodRouter<AppState>)> {
    let upload_limit = usize::try_from(config.limits.max_upload_bytes).unwrap_or(usize::MAX);
    vec![
        (
            Method::POST,
            "/v1/jobs",
            routing::post(jobs::create).layer(DefaultBodyLimit::max(upload_limit)),
        ),
        (Method::GET, "/v1/jobs", routing::get(jobs::list)),
        (Method::GET, "/v1/jobs/{id}", routing::get(jobs::get)),
        (Method::DELETE, "/v1/jobs/{id}", routing::delete(jobs::delete)),
        (Method::POST, "/v1/jobs/{id}/cancel", routing::post(jobs::cancel)),
        (Method::GET, "/v1/jobs/{id}/events", routing::get(events::stream)),
        (Method::GET, "/v1/jobs/{id}/result", routing::get(artifacts::result)),
        (Method::GET, "/v1/jobs/{id}/model.glb", routing::get(artifacts::model)),
        (Method::GET, "/v1/jobs/{id}/artifacts", routing::get(artifacts::list)),
        (Method::GET, "/v1/jobs/{id}/artifacts/{name}", routing::get(artifacts::download)),
        (Method::GET, "/v1/info", routing::get(ops::info)),
        (Method::GET, "/healthz", routing::get(ops::healthz)),
        (Method::GET, "/readyz", routing::get(ops::readyz)),
        (Method::GET, "/metrics", routing::get(ops::metrics)),
        (Method::GET, "/openapi.yaml", routing::get(ops::openapi)),
        (Method::GET, "/", routing::get(ops::index)),
        (Method::GET, "/static/{*path}", routing::get(assets::serve)),
        (Method::GET, "/v1/examples", routing::get(demo::list)),
        (Method::GET, "/v1/examples/{name}/{file}", routing::get(demo::file)),
        (Method::POST, "/v1/examples/{name}/jobs", routing::post(demo::run)),
    ]
}

/// `(method, path)` of every served route, for the OpenAPI coverage test; a catch-all
/// `{*path}` is written `{path}` as in OpenAPI.
pub fn served_routes() -> Vec<(String, String)> {
    route_table(&Config::for_tests(".", 1))
        .into_iter()
        .map(|(m, p, _)| (m.as_str().to_owned(), p.replace("{*", "{")))
        .collect()
}

/// The application router.
pub fn router(state: AppState) -> Router {
    let mut router = Router::new();
    for (_, path, method_router) in route_table(&state.config) {
        router = router.route(path, method_router);
    }
    router = router
        .fallback(ops::not_found)
        .method_not_allowed_fallback(ops::method_not_allowed)
        .layer(middleware::from_fn_with_state(state.clone(), auth::authenticate));
    // Outside auth, so a browser's preflight (which carries no token) is answered.
    if let Some(cors) = cors(&state.config) {
        router = router.layer(cors);
    }
    router
        .layer(middleware::from_fn_with_state(state.clone(), record_latency))
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .with_state(state)
}

/// CORS for the configured origins; with none configured, no layer and no CORS headers at all
/// (browsers then refuse cross-origin calls).
fn cors(config: &Config) -> Option<tower_http::cors::CorsLayer> {
    use tower_http::cors::{AllowOrigin, CorsLayer};
    if config.cors_origins.is_empty() {
        return None;
    }
    let layer = CorsLayer::new()
        .allow_origin(AllowOrigin::list(config.cors_origins.iter().cloned()))
        .allow_methods([Method::GET, Method::POST, Method::DELETE])
        .allow_headers([
            axum::http::header::AUTHORIZATION,
            axum::http::header::CONTENT_TYPE,
            axum::http::HeaderName::from_static("idempotency-key"),
        ])
        .expose_headers([
            axum::http::header::LOCATION,
            axum::http::header::ETAG,
            axum::http::header::RETRY_AFTER,
            axum::http::HeaderName::from_static("idempotent-replayed"),
        ]);
    Some(layer)
}

async fn record_latency(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let start = Instant::now();
    let method = request.method().clone();
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_owned(), |p| p.as_str().to_owned());
    let response = next.run(request).await;
    state.service.metrics.observe_request(
        method.as_str(),
        &route,
        response.status().as_u16(),
        start.elapsed().as_secs_f64(),
    );
    response
}
