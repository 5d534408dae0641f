//! Login, logout, "who am I", and accepting an invitation.
//!
//! A login sets the `nmt_session` cookie (HttpOnly, SameSite=Strict, Path=/) and returns the
//! session's `csrf_token`, which every later state-changing request sends back as the
//! `X-CSRF-Token` header (see `api::middleware`).

use super::error::{ApiError, ApiResult};
use super::extract::ApiJson;
use crate::auth::{Actor, SESSION_COOKIE, password, token};
use crate::clock::now_ms;
use crate::db;
use crate::domain::{Email, NewPassword, Password};
use crate::state::AppState;
use axum::Json;
use axum::extract::{ConnectInfo, FromRequestParts, State};
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use protocol::api::{LoginRequest, Me};
use serde::Deserialize;
use std::net::{IpAddr, SocketAddr};
use utoipa::ToSchema;

/// Who the actor is, as `GET /auth/me` and a login answer.
fn me_of(a: &Actor) -> Me {
    Me {
        id: a.user_id,
        email: a.email.clone(),
        name: a.name.clone(),
        role: a.role,
        site: a.site_code.clone(),
        site_id: a.site_id,
        csrf_token: a.csrf_token.clone(),
    }
}

/// The client's address, when the server was started with connect info.
pub struct ClientAddr(pub Option<IpAddr>);

impl<S: Send + Sync> FromRequestParts<S> for ClientAddr {
    type Rejection = std::convert::Infallible;
    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        Ok(ClientAddr(
            parts
                .extensions
                .get::<ConnectInfo<SocketAddr>>()
                .map(|c| c.0.ip()),
        ))
    }
}

#[utoipa::path(post, path = "/api/v1/auth/login", tag = "auth", request_body = LoginRequest,
    responses((status = 200, body = Me, description = "Logged in; sets the `nmt_session` cookie"),
              (status = 401, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody),
              (status = 429, body = super::error::ErrorBody)))]
pub async fn login(
    State(state): State<AppState>,
    ClientAddr(ip): ClientAddr,
    ApiJson(req): ApiJson<LoginRequest>,
) -> ApiResult<Response> {
    let email = Email::parse(&req.email).map_err(|e| ApiError::invalid("email", e.0))?;
    let password =
        Password::parse(&req.password).map_err(|e| ApiError::invalid("password", e.0))?;
    let email_key = format!("email:{email}");
    let mut keys = vec![email_key.clone()];
    if let Some(ip) = ip {
        keys.push(format!("ip:{ip}"));
    }
    state.limiter.check(&keys).map_err(ApiError::rate_limited)?;

    let found = db::users::credentials(&state.db, &email).await?;
    let (user_id, stored) = match found {
        Some((id, hash)) => (Some(id), hash),
        None => (None, None),
    };
    let ok = password::verify(password.expose().to_owned(), stored, state.auth.hash_params).await?;
    let Some(user_id) = user_id.filter(|_| ok) else {
        state.limiter.record_failure(&keys);
        return Err(ApiError::bad_credentials());
    };
    state.limiter.record_success(&email_key);

    let session_token = token::random_token();
    let csrf = token::random_token();
    let now = now_ms();
    let ttl_ms = i64::try_from(state.auth.session_ttl.as_millis()).unwrap_or(i64::MAX);
    db::auth_sessions::create(
        &state.db,
        &token::digest(&session_token),
        &csrf,
        user_id,
        now,
        now.saturating_add(ttl_ms),
    )
    .await?;
    let actor = db::auth_sessions::lookup(&state.db, &token::digest(&session_token))
        .await?
        .ok_or_else(|| {
            ApiError::internal(anyhow::anyhow!("a session just created was not found"))
        })?;

    let cookie = session_cookie(
        &session_token,
        state.auth.session_ttl.as_secs(),
        state.auth.secure_cookies,
    );
    let mut headers = HeaderMap::new();
    headers.insert(header::SET_COOKIE, cookie);
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    Ok((StatusCode::OK, headers, Json(me_of(&actor))).into_response())
}

fn session_cookie(value: &str, max_age_secs: u64, secure: bool) -> HeaderValue {
    let secure = if secure { "; Secure" } else { "" };
    let s = format!(
        "{SESSION_COOKIE}={value}; HttpOnly; SameSite=Strict; Path=/; Max-Age={max_age_secs}{secure}"
    );
    HeaderValue::from_str(&s)
        .unwrap_or_else(|_| HeaderValue::from_static("nmt_session=; Max-Age=0; Path=/"))
}

#[utoipa::path(post, path = "/api/v1/auth/logout", tag = "auth",
    responses((status = 204, description = "Logged out; the session is deleted and the cookie cleared"),
              (status = 401, body = super::error::ErrorBody), (status = 403, body = super::error::ErrorBody)))]
pub async fn logout(State(state): State<AppState>, actor: Actor) -> ApiResult<Response> {
    db::auth_sessions::delete(&state.db, &actor.session_digest).await?;
    state.sessions.evict(&actor.session_digest);
    let mut headers = HeaderMap::new();
    headers.insert(
        header::SET_COOKIE,
        session_cookie("", 0, state.auth.secure_cookies),
    );
    Ok((StatusCode::NO_CONTENT, headers).into_response())
}

#[utoipa::path(get, path = "/api/v1/auth/me", tag = "auth",
    responses((status = 200, body = Me), (status = 401, body = super::error::ErrorBody)))]
pub async fn me(actor: Actor) -> Json<Me> {
    Json(me_of(&actor))
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AcceptInvitation {
    /// The token from the invitation.
    pub token: String,
    pub password: NewPassword,
}

#[utoipa::path(post, path = "/api/v1/auth/accept-invite", tag = "auth", request_body = AcceptInvitation,
    responses((status = 200, body = db::users::User), (status = 404, body = super::error::ErrorBody),
              (status = 422, body = super::error::ErrorBody)))]
pub async fn accept_invite(
    State(state): State<AppState>,
    ApiJson(req): ApiJson<AcceptInvitation>,
) -> ApiResult<Json<db::users::User>> {
    if req.token.len() != 64 {
        return Err(ApiError::invalid(
            "token",
            "an invitation token has 64 characters",
        ));
    }
    let hash = password::hash(req.password.expose().to_owned(), state.auth.hash_params).await?;
    let mut tx = db::begin_write(&state.db).await?;
    let user = db::users::accept_invitation(&mut tx, &token::digest(&req.token), &hash, now_ms())
        .await?
        .ok_or_else(|| {
            ApiError::not_found("invitation (it may have expired or been used)").with_field("token")
        })?;
    tx.commit().await?;
    Ok(Json(user))
}
