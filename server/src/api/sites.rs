//! `/api/v1/sites`: everyone sees their own site, admins all; admins create sites.

use super::devices::PageQuery;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::db;
use crate::db::sites::Site;
use crate::domain::{SiteCode, Text};
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::Deserialize;
use utoipa::ToSchema;

#[utoipa::path(get, path = "/api/v1/sites", tag = "sites", params(PageQuery), responses((status = 200, body = [Site])))]
pub async fn list(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> ApiResult<Json<Vec<Site>>> {
    Ok(Json(
        db::sites::list(&state.db, &actor.scope(), q.page()?).await?,
    ))
}

#[utoipa::path(get, path = "/api/v1/sites/{id}", tag = "sites", params(("id" = i64, Path)),
    responses((status = 200, body = Site), (status = 404, body = super::error::ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<Site>> {
    db::sites::get(&state.db, &actor.scope(), id)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("site"))
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateSite {
    pub code: SiteCode,
    pub name: Text,
}

#[utoipa::path(post, path = "/api/v1/sites", tag = "sites", request_body = CreateSite,
    responses((status = 201, body = Site), (status = 403, body = super::error::ErrorBody), (status = 409, body = super::error::ErrorBody)))]
pub async fn create(
    State(state): State<AppState>,
    actor: Actor,
    ApiJson(req): ApiJson<CreateSite>,
) -> ApiResult<(StatusCode, Json<Site>)> {
    authorize(&actor, Action::CreateSite)?;
    let mut tx = db::begin_write(&state.db).await?;
    let site = match db::sites::create(&mut tx, req.code.as_str(), req.name.as_str(), actor.user_id)
        .await
    {
        Err(e) if db::is_unique_violation(&e) => {
            return Err(ApiError::conflict("code", "a site with this code exists"));
        }
        r => r?,
    };
    tx.commit().await?;
    Ok((StatusCode::CREATED, Json(site)))
}
