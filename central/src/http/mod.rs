//! Central's HTTP edge for researchers and admins (`central serve --http ADDR`): login with the
//! site server's rules (argon2id through `webauth`, a server-side session whose token only the
//! cookie holds, a CSRF token on every write, failed logins limited per address and client),
//! and the pooled reads of the studies the reader belongs to.
//!
//! - `GET /` (with `/central.js` and `/central.css`): the researchers' page (`page`)
//! - `GET /api/v1/health`
//! - `POST /api/v1/auth/login`, `POST /api/v1/auth/logout`, `GET /api/v1/auth/me`
//! - `GET /api/v1/studies`, `GET /api/v1/studies/{id}`
//! - `GET /api/v1/studies/{id}/analytics/{classification|reflex|clonus|likert|ttest}`
//! - `GET /api/v1/studies/{id}/export/{participants|trials|judgments|responses}.csv`,
//!   `GET /api/v1/studies/{id}/export/xapi.json`
//!
//! A study the reader may not read is a 404, as if it did not exist. Every error is
//! `{"error": {"code", "message", "field"}}`.

mod analytics;
mod auth;
mod error;
mod exports;
mod page;
mod query;

use axum::Router;
use axum::routing::{get, post};
use sqlx::PgPool;
use std::sync::Arc;
use std::time::Duration;
use webauth::limiter::LoginLimiter;
use webauth::password::HashParams;

pub use error::ApiError;

/// What the handlers share.
#[derive(Clone)]
pub struct HttpState {
    pub pool: PgPool,
    pub hash: HashParams,
    pub limiter: Arc<LoginLimiter>,
    /// Mark the session cookie `Secure` (behind TLS; off only for loopback tests and the demo).
    pub secure_cookie: bool,
    /// Where researchers reach central (`--public-url`); the xAPI statements' home page.
    pub public_url: String,
}

/// Argon2id's cost at central: the site server's defaults (`server --argon2-memory-kib 19456
/// --argon2-iterations 2`). A stored hash carries its own parameters, so raising these later
/// still verifies the old ones.
pub const HASH_PARAMS: HashParams = HashParams {
    memory_kib: 19_456,
    iterations: 2,
};

impl HttpState {
    pub fn new(pool: PgPool, public_url: String) -> Self {
        let secure_cookie = public_url.starts_with("https://");
        HttpState {
            pool,
            hash: HASH_PARAMS,
            limiter: Arc::new(LoginLimiter::new(5, Duration::from_secs(15 * 60))),
            secure_cookie,
            public_url,
        }
    }
}

/// Request bodies are small JSON (a login); anything larger is refused before it is read.
const BODY_LIMIT_BYTES: usize = 16 * 1024;

pub fn router(state: HttpState) -> Router {
    let api = Router::new()
        .route("/health", get(|| async { "ok" }))
        .route("/auth/login", post(auth::login))
        .route("/auth/logout", post(auth::logout))
        .route("/auth/me", get(auth::me))
        .route("/studies", get(analytics::studies))
        .route("/studies/{id}", get(analytics::study))
        .route("/studies/{id}/analytics/{report}", get(analytics::report))
        .route("/studies/{id}/export/{file}", get(exports::export))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::resolve,
        ))
        .layer(tower_http::limit::RequestBodyLimitLayer::new(
            BODY_LIMIT_BYTES,
        ))
        .layer(tower_http::set_header::SetResponseHeaderLayer::overriding(
            axum::http::header::CACHE_CONTROL,
            axum::http::HeaderValue::from_static("no-store"),
        ))
        .layer(tower_http::set_header::SetResponseHeaderLayer::overriding(
            axum::http::header::X_CONTENT_TYPE_OPTIONS,
            axum::http::HeaderValue::from_static("nosniff"),
        ));
    Router::new()
        .merge(page::routes())
        .nest("/api/v1", api)
        .fallback(|| async { ApiError::not_found("page") })
        .with_state(state)
}

/// Serves `router(state)` on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: HttpState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(
        listener,
        router(state).into_make_service_with_connect_info::<std::net::SocketAddr>(),
    )
    .with_graceful_shutdown(shutdown)
    .await
}
