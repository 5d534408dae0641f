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
use axum::extract::{ConnectInfo, FromRef, FromRequestParts, State};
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

/// The client's address, when the server was started with connect info: the socket's peer,
/// or what a trusted proxy says in `X-Forwarded-For` (`--trusted-proxy`).
pub struct ClientAddr(pub Option<IpAddr>);

impl<S: Send + Sync> FromRequestParts<S> for ClientAddr
where
    AppState: FromRef<S>,
{
    type Rejection = std::convert::Infallible;
    async fn from_request_parts(parts: &mut Parts, s: &S) -> Result<Self, Self::Rejection> {
        let peer = parts
            .extensions
            .get::<ConnectInfo<SocketAddr>>()
            .map(|c| c.0.ip());
        let state = AppState::from_ref(s);
        Ok(ClientAddr(state.http.client_ip(peer, &parts.headers)))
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
    // Counted now, before the slow verification: concurrent guesses each take a place.
    let attempt = state.limiter.begin(&keys).map_err(ApiError::rate_limited)?;

    let found = db::users::credentials(&state.db, &email).await?;
    let (user_id, stored) = match found {
        Some((id, hash)) => (Some(id), hash),
        None => (None, None),
    };
    let ok = password::verify(password.expose().to_owned(), stored, state.auth.hash_params).await?;
    let Some(user_id) = user_id.filter(|_| ok) else {
        // No actor: whoever tried is unknown. The account tried, if any, is in the details.
        db::audit::event(
            &state.db,
            None,
            "login_failed",
            "login",
            email.as_str(),
            Some(&serde_json::json!({
                "user_id": user_id,
                "client": ip.map(|ip| ip.to_string()),
            })),
        )
        .await?;
        return Err(ApiError::bad_credentials());
    };
    state
        .limiter
        .succeeded(&keys, attempt, Some(email_key.as_str()));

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
    db::audit::event(
        &state.db,
        Some(user_id),
        "login",
        "user",
        &user_id.to_string(),
        Some(&serde_json::json!({"client": ip.map(|ip| ip.to_string())})),
    )
    .await?;
    let actor = db::auth_sessions::lookup(
        &state.db,
        &token::digest(&session_token),
        state.auth.idle_ms(),
    )
    .await?
    .ok_or_else(|| ApiError::internal(anyhow::anyhow!("a session just created was not found")))?;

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
    db::audit::event(
        &state.db,
        Some(actor.user_id),
        "logout",
        "user",
        &actor.user_id.to_string(),
        db::audit::NONE,
    )
    .await?;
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
              (status = 422, body = super::error::ErrorBody), (status = 429, body = super::error::ErrorBody)))]
pub async fn accept_invite(
    State(state): State<AppState>,
    ClientAddr(ip): ClientAddr,
    ApiJson(req): ApiJson<AcceptInvitation>,
) -> ApiResult<Json<db::users::User>> {
    if req.token.len() != 64 {
        return Err(ApiError::invalid(
            "token",
            "an invitation token has 64 characters",
        ));
    }
    let not_found =
        || ApiError::not_found("invitation (it may have expired or been used)").with_field("token");
    // Guessing tokens is limited like guessing passwords, per client address; and the token is
    // looked up before the (deliberately slow) hash, so a wrong one costs almost nothing.
    let keys = vec![format!(
        "invite-ip:{}",
        ip.map_or("?".into(), |ip| ip.to_string())
    )];
    let attempt = state.limiter.begin(&keys).map_err(ApiError::rate_limited)?;
    let digest = token::digest(&req.token);
    if !db::users::invitation_open(&state.db, &digest, now_ms()).await? {
        return Err(not_found());
    }
    state.limiter.succeeded(&keys, attempt, None);
    let hash = password::hash(req.password.expose().to_owned(), state.auth.hash_params).await?;
    let mut tx = db::begin_write(&state.db).await?;
    let user = db::users::accept_invitation(&mut tx, &digest, &hash, now_ms())
        .await?
        .ok_or_else(not_found)?;
    tx.commit().await?;
    Ok(Json(user))
}

#[utoipa::path(post, path = "/api/v1/auth/password", tag = "auth", request_body = protocol::api::ChangePassword,
    description = "Change one's password; needs the current one. Every other session of the user ends.",
    responses((status = 204, description = "Changed"), (status = 401, body = super::error::ErrorBody),
              (status = 422, body = super::error::ErrorBody), (status = 429, body = super::error::ErrorBody)))]
pub async fn change_password(
    State(state): State<AppState>,
    actor: Actor,
    ApiJson(req): ApiJson<protocol::api::ChangePassword>,
) -> ApiResult<StatusCode> {
    let new = NewPassword::parse(&req.new_password)
        .map_err(|e| ApiError::invalid("new_password", e.0))?;
    let current = Password::parse(&req.current_password)
        .map_err(|e| ApiError::invalid("current_password", e.0))?;
    // Guessing the current password from a stolen session is limited like a login.
    let keys = vec![format!("email:{}", actor.email.to_lowercase())];
    let attempt = state.limiter.begin(&keys).map_err(ApiError::rate_limited)?;
    let stored = db::users::password_hash(&state.db, actor.user_id).await?;
    if !password::verify(current.expose().to_owned(), stored, state.auth.hash_params).await? {
        return Err(ApiError::bad_credentials().with_field("current_password"));
    }
    state.limiter.succeeded(&keys, attempt, None);
    let hash = password::hash(new.expose().to_owned(), state.auth.hash_params).await?;
    let mut tx = db::begin_write(&state.db).await?;
    db::users::set_password(&mut tx, actor.user_id, actor.user_id, &hash).await?;
    db::auth_sessions::revoke_user(&mut tx, actor.user_id, Some(&actor.session_digest)).await?;
    tx.commit().await?;
    state.sessions.evict_user(actor.user_id);
    Ok(StatusCode::NO_CONTENT)
}
