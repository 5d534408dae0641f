//! The HTTP edge: one module per resource, all routes assembled here.

pub mod auth;
pub mod devices;
pub mod error;
pub mod extract;
pub mod health;
pub mod openapi;

use crate::state::AppState;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{StatusCode, Uri};
use axum::routing::{get, post};
use error::ApiError;
use std::path::Path;
use tower_http::services::{ServeDir, ServeFile};
use tower_http::trace::TraceLayer;

/// The whole application: `/api/…` and the web bundle with SPA fallback.
pub fn router(state: AppState, web_dir: &Path, max_body_bytes: usize) -> Router {
    let v1 = Router::new()
        .route("/auth/login", post(auth::login))
        .route("/auth/logout", post(auth::logout))
        .route("/auth/me", get(auth::me))
        .route("/auth/accept-invite", post(auth::accept_invite))
        .route("/devices", get(devices::list))
        .route("/openapi.json", get(openapi::document));

    let api = Router::new()
        .route("/api/health", get(health::health))
        .nest("/api/v1", v1)
        .route("/api/v1", axum::routing::any(api_not_found))
        .route("/api/v1/{*rest}", axum::routing::any(api_not_found))
        .route("/api", axum::routing::any(api_not_found))
        .route("/api/{*rest}", axum::routing::any(api_not_found))
        .method_not_allowed_fallback(method_not_allowed)
        .layer(axum::middleware::from_fn_with_state(state.clone(), crate::auth::middleware::resolve_actor))
        .layer(DefaultBodyLimit::max(max_body_bytes));

    let index = web_dir.join("index.html");
    let web = ServeDir::new(web_dir)
        .precompressed_gzip()
        .fallback(ServeFile::new(index).precompressed_gzip());

    api.fallback_service(web).layer(TraceLayer::new_for_http()).with_state(state)
}

async fn api_not_found(uri: Uri) -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "not_found", format!("no API endpoint at {}", uri.path()))
}

async fn method_not_allowed(uri: Uri) -> ApiError {
    ApiError::new(StatusCode::METHOD_NOT_ALLOWED, "method_not_allowed", format!("{} does not take this method", uri.path()))
}
