//! `/api/v1/studies`: multi-site protocols, their sites, researchers and participants.

use super::devices::PageQuery;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::db;
use crate::db::studies::{Enrolment, Membership, ParticipantsReader, Study};
use crate::domain::{Code, Role, Text};
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use protocol::api::{StudyParticipantView, StudySiteView};
use serde::Deserialize;
use utoipa::ToSchema;

#[utoipa::path(get, path = "/api/v1/studies", tag = "studies", params(PageQuery), responses((status = 200, body = [Study])))]
pub async fn list(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> ApiResult<Json<Vec<Study>>> {
    Ok(Json(
        db::studies::list(&state.db, &actor.scope(), q.page()?).await?,
    ))
}

#[utoipa::path(get, path = "/api/v1/studies/{id}", tag = "studies", params(("id" = i64, Path)),
    responses((status = 200, body = Study), (status = 404, body = super::error::ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<Study>> {
    db::studies::get(&state.db, &actor.scope(), id)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("study"))
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateStudy {
    pub code: Code,
    pub title: Text,
    /// The study's global id when central knows the study already (it is made here
    /// otherwise).
    #[serde(default)]
    pub global_id: Option<uuid::Uuid>,
    /// Whether this site sends the study's consenting participants' records to central
    /// (default: true when `global_id` is given, false otherwise).
    #[serde(default)]
    pub federated: Option<bool>,
    /// Sample data (made by the demo's simulated trainees): labelled in the web app and never
    /// federated. Default false.
    #[serde(default)]
    pub sample: bool,
}

#[utoipa::path(post, path = "/api/v1/studies", tag = "studies", request_body = CreateStudy,
    responses((status = 201, body = Study), (status = 403, body = super::error::ErrorBody), (status = 409, body = super::error::ErrorBody)))]
pub async fn create(
    State(state): State<AppState>,
    actor: Actor,
    ApiJson(req): ApiJson<CreateStudy>,
) -> ApiResult<(StatusCode, Json<Study>)> {
    authorize(&actor, Action::CreateStudy)?;
    let federated = req.federated.unwrap_or(req.global_id.is_some());
    if req.sample && federated {
        return Err(ApiError::invalid(
            "sample",
            "a sample study stays at its site: it cannot be federated",
        ));
    }
    let mut tx = db::begin_write(&state.db).await?;
    let id = match db::studies::create(
        &mut tx,
        req.code.as_str(),
        req.title.as_str(),
        db::studies::Federation {
            global_id: req.global_id.unwrap_or_else(uuid::Uuid::now_v7),
            federated,
            sample: req.sample,
        },
        actor.site_id,
        actor.user_id,
        actor.role == Role::Researcher,
    )
    .await
    {
        Err(e) if db::is_unique_violation(&e) && e.to_string().contains("global_id") => {
            return Err(ApiError::conflict(
                "global_id",
                "a study with this global id exists",
            ));
        }
        Err(e) if db::is_unique_violation(&e) => {
            return Err(ApiError::conflict("code", "a study with this code exists"));
        }
        r => r?,
    };
    tx.commit().await?;
    let study = db::studies::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::internal(anyhow::anyhow!("a new study was not found")))?;
    Ok((StatusCode::CREATED, Json(study)))
}

async fn managed(state: &AppState, actor: &Actor, id: i64) -> ApiResult<Study> {
    let study = db::studies::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::not_found("study"))?;
    let is_researcher = db::studies::is_researcher(&state.db, id, actor.user_id).await?;
    authorize(actor, Action::ManageStudy { is_researcher })?;
    Ok(study)
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AddSite {
    pub site_id: i64,
}

#[utoipa::path(post, path = "/api/v1/studies/{id}/sites", tag = "studies", params(("id" = i64, Path)), request_body = AddSite,
    responses((status = 204), (status = 403, body = super::error::ErrorBody), (status = 409, body = super::error::ErrorBody)))]
pub async fn add_site(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<AddSite>,
) -> ApiResult<StatusCode> {
    managed(&state, &actor, id).await?;
    let mut tx = db::begin_write(&state.db).await?;
    match db::studies::add_member(&mut tx, Membership::Site, id, req.site_id, actor.user_id).await {
        Err(e) if db::is_unique_violation(&e) => {
            return Err(ApiError::conflict("site_id", "the site takes part already"));
        }
        Err(e) if db::is_foreign_key_violation(&e) => {
            return Err(ApiError::invalid("site_id", "no such site"));
        }
        r => r?,
    }
    tx.commit().await?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AddResearcher {
    pub user_id: i64,
}

#[utoipa::path(post, path = "/api/v1/studies/{id}/researchers", tag = "studies", params(("id" = i64, Path)), request_body = AddResearcher,
    responses((status = 204), (status = 403, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn add_researcher(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<AddResearcher>,
) -> ApiResult<StatusCode> {
    managed(&state, &actor, id).await?;
    let role = db::users::role_of(&state.db, req.user_id).await?;
    if role.as_deref() != Some(Role::Researcher.as_str()) {
        return Err(ApiError::invalid("user_id", "not a researcher"));
    }
    let mut tx = db::begin_write(&state.db).await?;
    match db::studies::add_member(
        &mut tx,
        Membership::Researcher,
        id,
        req.user_id,
        actor.user_id,
    )
    .await
    {
        Err(e) if db::is_unique_violation(&e) => {
            return Err(ApiError::conflict(
                "user_id",
                "already a researcher of this study",
            ));
        }
        r => r?,
    }
    tx.commit().await?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Enrol {
    /// Default: the actor (self-enrolment with consent).
    pub user_id: Option<i64>,
    /// The consent form's version the participant agreed to.
    pub consent_version: Code,
}

#[utoipa::path(post, path = "/api/v1/studies/{id}/participants", tag = "studies", params(("id" = i64, Path)), request_body = Enrol,
    responses((status = 201, body = Enrolment), (status = 403, body = super::error::ErrorBody), (status = 409, body = super::error::ErrorBody)))]
pub async fn enrol(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<Enrol>,
) -> ApiResult<(StatusCode, Json<Enrolment>)> {
    db::studies::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::not_found("study"))?;
    let user_id = req.user_id.unwrap_or(actor.user_id);
    let user = db::users::get(&state.db, &actor.scope(), user_id)
        .await?
        .ok_or_else(|| ApiError::not_found("user").with_field("user_id"))?;
    let site_in_study = db::studies::has_site(&state.db, id, user.site_id).await?;
    authorize(
        &actor,
        Action::EnrolParticipant {
            user_id,
            user_site_id: user.site_id,
            site_in_study,
        },
    )?;
    let mut tx = db::begin_write(&state.db).await?;
    let e = match db::studies::enrol(
        &mut tx,
        id,
        user_id,
        req.consent_version.as_str(),
        actor.user_id,
    )
    .await
    {
        Err(e) if db::is_unique_violation(&e) => {
            return Err(ApiError::conflict("user_id", "already enrolled"));
        }
        r => r?,
    };
    tx.commit().await?;
    Ok((StatusCode::CREATED, Json(e)))
}

#[utoipa::path(delete, path = "/api/v1/studies/{id}/participants/me", tag = "studies", params(("id" = i64, Path)),
    responses((status = 204), (status = 404, body = super::error::ErrorBody)))]
pub async fn withdraw(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<StatusCode> {
    let mut tx = db::begin_write(&state.db).await?;
    if !db::studies::withdraw(&mut tx, id, actor.user_id).await? {
        return Err(ApiError::not_found("consent"));
    }
    tx.commit().await?;
    Ok(StatusCode::NO_CONTENT)
}

#[utoipa::path(get, path = "/api/v1/studies/{id}/sites", tag = "studies", params(("id" = i64, Path)),
    description = "The study's sites, lead site first, each with its participants enrolled, consenting and withdrawn.",
    responses((status = 200, body = [StudySiteView]), (status = 404, body = super::error::ErrorBody)))]
pub async fn sites(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<Vec<StudySiteView>>> {
    db::studies::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::not_found("study"))?;
    Ok(Json(db::studies::sites(&state.db, id).await?))
}

#[utoipa::path(get, path = "/api/v1/studies/{id}/participants", tag = "studies", params(("id" = i64, Path), PageQuery),
    description = "The study's enrolments with their consent. A researcher of the study reads every participant by pseudonym only (`user_id`, `name` null); an administrator reads everyone, an instructor the people of their own site, a participant only themselves.",
    responses((status = 200, body = [StudyParticipantView]), (status = 404, body = super::error::ErrorBody)))]
pub async fn participants(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> ApiResult<Json<Vec<StudyParticipantView>>> {
    let page = q.page()?;
    db::studies::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::not_found("study"))?;
    let reader = match actor.role {
        Role::Admin => ParticipantsReader::Everyone,
        // The study is visible to a researcher only when they are one of its researchers.
        Role::Researcher => ParticipantsReader::Pseudonymous,
        Role::Instructor => ParticipantsReader::Site(actor.site_id),
        Role::Student => ParticipantsReader::Own(actor.user_id),
    };
    Ok(Json(
        db::studies::participants(&state.db, id, reader, page).await?,
    ))
}
