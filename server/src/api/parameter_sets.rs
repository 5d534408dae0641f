//! `/api/v1/parameter-sets`: named, versioned model parameters. A set never changes: a new
//! `POST` with the same name makes the next version.

use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::db;
use crate::db::parameter_sets::ParameterSet;
use crate::domain::{Code, Page, Text};
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use protocol::TrainerKind;
use serde::Deserialize;
use utoipa::{IntoParams, ToSchema};

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct SetQuery {
    pub name: Option<String>,
    pub limit: Option<i64>,
    pub offset: Option<i64>,
}

#[utoipa::path(get, path = "/api/v1/parameter-sets", tag = "parameter-sets", params(SetQuery), responses((status = 200, body = [ParameterSet])))]
pub async fn list(
    State(state): State<AppState>,
    _actor: Actor,
    ApiQuery(q): ApiQuery<SetQuery>,
) -> ApiResult<Json<Vec<ParameterSet>>> {
    let page = Page::parse(q.limit, q.offset).map_err(|(f, e)| ApiError::invalid(f, e.0))?;
    Ok(Json(
        db::parameter_sets::list(&state.db, q.name.as_deref(), page).await?,
    ))
}

#[utoipa::path(get, path = "/api/v1/parameter-sets/{id}", tag = "parameter-sets", params(("id" = i64, Path)),
    responses((status = 200, body = ParameterSet), (status = 404, body = super::error::ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    _actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<ParameterSet>> {
    let mut conn = state.db.acquire().await?;
    db::parameter_sets::get(&mut conn, id)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("parameter set"))
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateParameterSet {
    pub name: Code,
    /// `ankle` or `arm`.
    #[schema(value_type = String)]
    pub trainer: TrainerKind,
    /// The model parameters: an object of named numbers (units in the names).
    #[schema(value_type = Object)]
    pub params: serde_json::Map<String, serde_json::Value>,
    pub description: Option<Text>,
}

#[utoipa::path(post, path = "/api/v1/parameter-sets", tag = "parameter-sets", request_body = CreateParameterSet,
    responses((status = 201, body = ParameterSet), (status = 403, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn create(
    State(state): State<AppState>,
    actor: Actor,
    ApiJson(req): ApiJson<CreateParameterSet>,
) -> ApiResult<(StatusCode, Json<ParameterSet>)> {
    authorize(&actor, Action::CreateParameterSet)?;
    if req.params.is_empty() {
        return Err(ApiError::invalid(
            "params",
            "a parameter set has at least one parameter",
        ));
    }
    if let Some((k, _)) = req.params.iter().find(|(_, v)| !v.is_number()) {
        return Err(ApiError::invalid(
            format!("params.{k}"),
            "parameters are numbers",
        ));
    }
    let mut tx = db::begin_write(&state.db).await?;
    let set = db::parameter_sets::create_version(
        &mut tx,
        req.name.as_str(),
        req.trainer.as_str(),
        &serde_json::Value::Object(req.params),
        req.description.as_ref().map(Text::as_str),
        actor.user_id,
    )
    .await?;
    tx.commit().await?;
    Ok((StatusCode::CREATED, Json(set)))
}
