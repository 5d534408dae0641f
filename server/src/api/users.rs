//! `/api/v1/users`: who the actor may see (policy), invitations by admins and instructors,
//! and each user's own research profile.

use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use crate::auth::policy::{Action, authorize};
use crate::auth::{Actor, token};
use crate::db;
use crate::db::users::{Profile, User};
use crate::domain::{Degree, Email, JobTitle, Page, ParseWord, Role, Text};
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

/// Invitations are valid for a week.
const INVITE_TTL_MS: i64 = 7 * 24 * 3600 * 1000;

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct UserQuery {
    /// student, instructor, researcher or admin.
    pub role: Option<String>,
    pub limit: Option<i64>,
    pub offset: Option<i64>,
}

#[utoipa::path(get, path = "/api/v1/users", tag = "users", params(UserQuery), responses((status = 200, body = [User])))]
pub async fn list(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<UserQuery>,
) -> ApiResult<Json<Vec<User>>> {
    let page = Page::parse(q.limit, q.offset).map_err(|(f, e)| ApiError::invalid(f, e.0))?;
    let role = q
        .role
        .as_deref()
        .map(Role::parse)
        .transpose()
        .map_err(|e| ApiError::invalid("role", e.0))?;
    Ok(Json(
        db::users::list(&state.db, &actor.scope(), role, page).await?,
    ))
}

#[utoipa::path(get, path = "/api/v1/users/{id}", tag = "users", params(("id" = i64, Path)),
    responses((status = 200, body = User), (status = 404, body = super::error::ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<User>> {
    db::users::get(&state.db, &actor.scope(), id)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("user"))
}

/// The research profile fields; all optional.
#[derive(Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ProfileFields {
    pub job_title: Option<JobTitle>,
    pub degree: Option<Degree>,
    /// Years of experience assessing patients, 0–80.
    pub experience_years: Option<u8>,
    /// Assessments per month, 0–10000.
    pub assessments_per_month: Option<u16>,
}

impl ProfileFields {
    fn parse(&self) -> ApiResult<Profile> {
        if self.experience_years.is_some_and(|y| y > 80) {
            return Err(ApiError::invalid(
                "experience_years",
                "years of experience are 0–80",
            ));
        }
        if self.assessments_per_month.is_some_and(|n| n > 10_000) {
            return Err(ApiError::invalid(
                "assessments_per_month",
                "assessments per month are 0–10000",
            ));
        }
        Ok(Profile {
            job_title: self.job_title,
            degree: self.degree,
            experience_years: self.experience_years,
            assessments_per_month: self.assessments_per_month,
        })
    }
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InviteUser {
    pub email: Email,
    pub name: Text,
    pub role: Role,
    /// Default: the actor's site.
    pub site_id: Option<i64>,
    #[serde(default)]
    pub job_title: Option<JobTitle>,
    #[serde(default)]
    pub degree: Option<Degree>,
    #[serde(default)]
    pub experience_years: Option<u8>,
    #[serde(default)]
    pub assessments_per_month: Option<u16>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Invitation {
    pub user: User,
    /// Shown once: the invitee sets a password with it at `POST /api/v1/auth/accept-invite`.
    pub invite_token: String,
    pub expires_at: String,
}

#[utoipa::path(post, path = "/api/v1/users", tag = "users", request_body = InviteUser,
    responses((status = 201, body = Invitation), (status = 403, body = super::error::ErrorBody),
              (status = 409, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn invite(
    State(state): State<AppState>,
    actor: Actor,
    ApiJson(req): ApiJson<InviteUser>,
) -> ApiResult<(StatusCode, Json<Invitation>)> {
    let site_id = req.site_id.unwrap_or(actor.site_id);
    authorize(
        &actor,
        Action::InviteUser {
            role: req.role,
            site_id,
        },
    )?;
    let profile = ProfileFields {
        job_title: req.job_title,
        degree: req.degree,
        experience_years: req.experience_years,
        assessments_per_month: req.assessments_per_month,
    }
    .parse()?;
    let invite_token = token::random_token();
    let expires = crate::clock::now_ms() + INVITE_TTL_MS;
    let mut tx = db::begin_write(&state.db).await?;
    let created = db::users::create(
        &mut tx,
        &req.email,
        req.name.as_str(),
        req.role,
        site_id,
        None,
        &profile,
        Some(actor.user_id),
        Some((&token::digest(&invite_token), expires)),
    )
    .await;
    let user = match created {
        Err(e) if db::is_unique_violation(&e) => {
            return Err(ApiError::conflict(
                "email",
                "a user with this e-mail address exists",
            ));
        }
        Err(e) if db::is_foreign_key_violation(&e) => {
            return Err(ApiError::invalid("site_id", "no such site"));
        }
        r => r?,
    };
    tx.commit().await?;
    Ok((
        StatusCode::CREATED,
        Json(Invitation {
            user,
            invite_token,
            expires_at: crate::clock::ms_to_rfc3339(expires),
        }),
    ))
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UpdateMe {
    pub name: Option<Text>,
    pub job_title: Option<JobTitle>,
    pub degree: Option<Degree>,
    pub experience_years: Option<u8>,
    pub assessments_per_month: Option<u16>,
}

#[utoipa::path(patch, path = "/api/v1/users/me", tag = "users", request_body = UpdateMe,
    responses((status = 200, body = User), (status = 422, body = super::error::ErrorBody)))]
pub async fn update_me(
    State(state): State<AppState>,
    actor: Actor,
    ApiJson(req): ApiJson<UpdateMe>,
) -> ApiResult<Json<User>> {
    let profile = ProfileFields {
        job_title: req.job_title,
        degree: req.degree,
        experience_years: req.experience_years,
        assessments_per_month: req.assessments_per_month,
    }
    .parse()?;
    let mut tx = db::begin_write(&state.db).await?;
    let user = db::users::update_profile(
        &mut tx,
        actor.user_id,
        req.name.as_ref().map(Text::as_str),
        &profile,
        actor.user_id,
    )
    .await?;
    tx.commit().await?;
    state.sessions.evict_user(actor.user_id);
    Ok(Json(user))
}

#[utoipa::path(patch, path = "/api/v1/users/{id}/account", tag = "users", params(("id" = i64, Path)),
    request_body = protocol::api::AccountChange,
    description = "Administrators: disable or re-enable a user, change their role. Either ends all of the user's sessions.",
    responses((status = 200, body = protocol::api::AccountState), (status = 403, body = super::error::ErrorBody),
              (status = 404, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn change_account(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
    ApiJson(change): ApiJson<protocol::api::AccountChange>,
) -> ApiResult<Json<protocol::api::AccountState>> {
    authorize(&actor, Action::ManageAccount)?;
    if id == actor.user_id && (change.disabled == Some(true) || change.role.is_some()) {
        // The last administrator must not lock everyone out by a slip.
        return Err(ApiError::conflict(
            "id",
            "an administrator cannot disable themselves or change their own role",
        ));
    }
    let mut tx = db::begin_write(&state.db).await?;
    let (role, disabled) = db::users::change_account(
        &mut tx,
        actor.user_id,
        id,
        change.disabled,
        change.role,
        crate::clock::now_ms(),
    )
    .await?
    .ok_or_else(|| ApiError::not_found("user"))?;
    let revoked = if change.disabled == Some(true) || change.role.is_some() {
        db::auth_sessions::revoke_user(&mut tx, id, None).await?
    } else {
        0
    };
    tx.commit().await?;
    state.sessions.evict_user(id);
    Ok(Json(protocol::api::AccountState {
        user_id: id,
        role: Role::parse(&role).map_err(|e| ApiError::internal(anyhow::anyhow!(e.0)))?,
        disabled,
        sessions_revoked: revoked,
    }))
}

#[utoipa::path(delete, path = "/api/v1/users/{id}/sessions", tag = "users", params(("id" = i64, Path)),
    description = "Ends every session of the user (administrators; or the user, for their own).",
    responses((status = 200, body = protocol::api::AccountState), (status = 403, body = super::error::ErrorBody),
              (status = 404, body = super::error::ErrorBody)))]
pub async fn revoke_sessions(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<protocol::api::AccountState>> {
    authorize(&actor, Action::RevokeSessions { user_id: id })?;
    let mut tx = db::begin_write(&state.db).await?;
    let (role, disabled) = db::users::account(&mut tx, id)
        .await?
        .ok_or_else(|| ApiError::not_found("user"))?;
    let revoked = db::auth_sessions::revoke_user(&mut tx, id, None).await?;
    db::audit::record(
        &mut tx,
        Some(actor.user_id),
        "revoke_sessions",
        "user",
        &id.to_string(),
        db::audit::NONE,
        Some(&serde_json::json!({"sessions": revoked})),
    )
    .await?;
    tx.commit().await?;
    state.sessions.evict_user(id);
    Ok(Json(protocol::api::AccountState {
        user_id: id,
        role: Role::parse(&role).map_err(|e| ApiError::internal(anyhow::anyhow!(e.0)))?,
        disabled,
        sessions_revoked: revoked,
    }))
}

#[utoipa::path(post, path = "/api/v1/users/{id}/password-reset", tag = "users", params(("id" = i64, Path)),
    description = "Administrators: the user's password stops working and all their sessions end; the one-time token answered (valid a week) sets a new one at `POST /api/v1/auth/accept-invite`.",
    responses((status = 200, body = Invitation), (status = 403, body = super::error::ErrorBody),
              (status = 404, body = super::error::ErrorBody), (status = 409, body = super::error::ErrorBody)))]
pub async fn reset_password(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<Invitation>> {
    authorize(&actor, Action::ManageAccount)?;
    if id == actor.user_id {
        return Err(ApiError::conflict(
            "id",
            "change your own password with POST /api/v1/auth/password",
        ));
    }
    let reset_token = token::random_token();
    let expires = crate::clock::now_ms() + INVITE_TTL_MS;
    let mut tx = db::begin_write(&state.db).await?;
    let user = db::users::start_reset(
        &mut tx,
        actor.user_id,
        id,
        &token::digest(&reset_token),
        expires,
    )
    .await?
    .ok_or_else(|| ApiError::not_found("user"))?;
    db::auth_sessions::revoke_user(&mut tx, id, None).await?;
    tx.commit().await?;
    state.sessions.evict_user(id);
    Ok(Json(Invitation {
        user,
        invite_token: reset_token,
        expires_at: crate::clock::ms_to_rfc3339(expires),
    }))
}
