//! `/api/v1/cohorts`: instructors create cohorts at their site and manage their members.

use super::devices::PageQuery;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::db;
use crate::domain::{Role, Text};
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use protocol::api::{Cohort, CohortView};
use serde::Deserialize;
use utoipa::ToSchema;

impl From<db::cohorts::Cohort> for Cohort {
    fn from(c: db::cohorts::Cohort) -> Self {
        Cohort {
            id: c.id,
            site_id: c.site_id,
            name: c.name,
            instructor_id: c.instructor_id,
            members: c.members,
        }
    }
}

#[utoipa::path(get, path = "/api/v1/cohorts", tag = "cohorts", params(PageQuery), responses((status = 200, body = [Cohort])))]
pub async fn list(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> ApiResult<Json<Vec<Cohort>>> {
    let rows = db::cohorts::list(&state.db, &actor.scope(), q.page()?).await?;
    Ok(Json(rows.into_iter().map(Cohort::from).collect()))
}

#[utoipa::path(get, path = "/api/v1/cohorts/{id}", tag = "cohorts", params(("id" = i64, Path)),
    responses((status = 200, body = CohortView), (status = 404, body = super::error::ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<CohortView>> {
    let cohort = db::cohorts::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::not_found("cohort"))?;
    let member_ids = db::cohorts::members(&state.db, id).await?;
    Ok(Json(CohortView {
        cohort: cohort.into(),
        member_ids,
    }))
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateCohort {
    pub name: Text,
    /// Default: the actor's site.
    pub site_id: Option<i64>,
    /// Default: the actor (who must then be an instructor).
    pub instructor_id: Option<i64>,
}

#[utoipa::path(post, path = "/api/v1/cohorts", tag = "cohorts", request_body = CreateCohort,
    responses((status = 201, body = Cohort), (status = 403, body = super::error::ErrorBody), (status = 409, body = super::error::ErrorBody)))]
pub async fn create(
    State(state): State<AppState>,
    actor: Actor,
    ApiJson(req): ApiJson<CreateCohort>,
) -> ApiResult<(StatusCode, Json<Cohort>)> {
    let site_id = req.site_id.unwrap_or(actor.site_id);
    authorize(&actor, Action::CreateCohort { site_id })?;
    let instructor_id = req.instructor_id.unwrap_or(actor.user_id);
    let instructor = db::users::get(&state.db, &actor.scope(), instructor_id)
        .await?
        .ok_or_else(|| ApiError::not_found("instructor").with_field("instructor_id"))?;
    if instructor.role != Role::Instructor.as_str() || instructor.site_id != site_id {
        return Err(ApiError::invalid(
            "instructor_id",
            "the cohort's instructor must be an instructor of its site",
        ));
    }
    authorize(
        &actor,
        Action::ManageCohort {
            instructor_id,
            site_id,
        },
    )?;
    let mut tx = db::begin_write(&state.db).await?;
    let cohort = match db::cohorts::create(
        &mut tx,
        site_id,
        req.name.as_str(),
        instructor_id,
        actor.user_id,
    )
    .await
    {
        Err(e) if db::is_unique_violation(&e) => {
            return Err(ApiError::conflict(
                "name",
                "the site has a cohort of this name",
            ));
        }
        r => r?,
    };
    tx.commit().await?;
    Ok((StatusCode::CREATED, Json(cohort.into())))
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AddMember {
    pub user_id: i64,
}

async fn managed(state: &AppState, actor: &Actor, id: i64) -> ApiResult<db::cohorts::Cohort> {
    let cohort = db::cohorts::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::not_found("cohort"))?;
    authorize(
        actor,
        Action::ManageCohort {
            instructor_id: cohort.instructor_id,
            site_id: cohort.site_id,
        },
    )?;
    Ok(cohort)
}

#[utoipa::path(post, path = "/api/v1/cohorts/{id}/members", tag = "cohorts", params(("id" = i64, Path)), request_body = AddMember,
    responses((status = 204), (status = 404, body = super::error::ErrorBody), (status = 409, body = super::error::ErrorBody),
              (status = 422, body = super::error::ErrorBody)))]
pub async fn add_member(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<AddMember>,
) -> ApiResult<StatusCode> {
    let cohort = managed(&state, &actor, id).await?;
    let user = db::users::get(&state.db, &actor.scope(), req.user_id)
        .await?
        .ok_or_else(|| ApiError::not_found("user").with_field("user_id"))?;
    if user.site_id != cohort.site_id || user.role != Role::Student.as_str() {
        return Err(ApiError::invalid(
            "user_id",
            "cohort members are students of the cohort's site",
        ));
    }
    let mut tx = db::begin_write(&state.db).await?;
    match db::cohorts::add_member(&mut tx, id, req.user_id, actor.user_id).await {
        Err(e) if db::is_unique_violation(&e) => {
            return Err(ApiError::conflict("user_id", "already a member"));
        }
        r => r?,
    }
    tx.commit().await?;
    Ok(StatusCode::NO_CONTENT)
}

#[utoipa::path(delete, path = "/api/v1/cohorts/{id}/members/{user_id}", tag = "cohorts",
    params(("id" = i64, Path), ("user_id" = i64, Path)),
    responses((status = 204), (status = 404, body = super::error::ErrorBody)))]
pub async fn remove_member(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath((id, user_id)): ApiPath<(i64, i64)>,
) -> ApiResult<StatusCode> {
    managed(&state, &actor, id).await?;
    let mut tx = db::begin_write(&state.db).await?;
    if !db::cohorts::remove_member(&mut tx, id, user_id, actor.user_id).await? {
        return Err(ApiError::not_found("member"));
    }
    tx.commit().await?;
    Ok(StatusCode::NO_CONTENT)
}
