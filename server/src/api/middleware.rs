//! Resolves the session cookie into an [`Actor`] for every API request and enforces CSRF:
//! a state-changing request (anything but GET, HEAD, OPTIONS) made with a session must carry
//! `X-CSRF-Token` equal to that session's token. The session cookie is SameSite=Strict as
//! well; the header is the second, independent defence. Login and accepting an invitation
//! have no session yet and are exempt (they take JSON only, which a cross-site form cannot
//! send without a CORS preflight this server never grants).

use crate::api::error::ApiError;
use crate::auth::cache::SessionCache;
use crate::auth::{Actor, CSRF_HEADER, SESSION_COOKIE, token};
use axum::extract::FromRequestParts;
use axum::extract::{Request, State};
use axum::http::request::Parts;
use axum::http::{Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sqlx::SqlitePool;
use std::sync::Arc;

const CSRF_EXEMPT: &[&str] = &["/api/v1/auth/login", "/api/v1/auth/accept-invite"];

pub async fn resolve_actor(
    State(db): State<SqlitePool>,
    State(sessions): State<Arc<SessionCache>>,
    State(auth): State<Arc<crate::state::AuthConfig>>,
    mut req: Request,
    next: Next,
) -> Response {
    let Some(cookie_token) = session_cookie(&req) else {
        return next.run(req).await;
    };
    let digest = token::digest(&cookie_token);
    let actor = match sessions.get(&digest) {
        Some(a) => Some(a),
        None => match crate::db::auth_sessions::lookup(&db, &digest, auth.idle_ms()).await {
            Ok(a) => {
                if let Some(a) = &a {
                    sessions.put(&digest, a);
                }
                a
            }
            Err(e) => {
                return ApiError::internal(
                    anyhow::Error::new(e).context("failed to look up a session"),
                )
                .into_response();
            }
        },
    };
    if let Some(actor) = actor {
        let safe = matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS);
        if !safe && !CSRF_EXEMPT.contains(&req.uri().path()) {
            let presented = req
                .headers()
                .get(CSRF_HEADER)
                .and_then(|v| v.to_str().ok())
                .unwrap_or("");
            if !token::constant_time_eq(presented, &actor.csrf_token) {
                return ApiError::csrf().into_response();
            }
        }
        req.extensions_mut().insert::<Actor>(actor);
    }
    next.run(req).await
}

/// The value of the session cookie, if the request has one.
pub fn session_cookie(req: &Request) -> Option<String> {
    req.headers()
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|pair| pair.trim().split_once('='))
        .find(|(name, _)| *name == SESSION_COOKIE)
        .map(|(_, value)| value.trim().to_owned())
        .filter(|v| !v.is_empty())
}

/// Handlers take the actor the middleware resolved; without one the request is 401.
impl<S: Send + Sync> FromRequestParts<S> for Actor {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        parts
            .extensions
            .get::<Actor>()
            .cloned()
            .ok_or_else(ApiError::unauthenticated)
    }
}
