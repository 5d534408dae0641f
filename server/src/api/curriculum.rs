//! `/api/v1/curriculum`: modules with their mastery criteria, and a trainee's progress.

use super::error::{ApiError, ApiResult};
use super::extract::ApiQuery;
use crate::auth::Actor;
use crate::db;
use crate::db::curriculum::{Criterion, Module, Progress};
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

#[derive(Debug, Serialize, ToSchema)]
pub struct Curriculum {
    pub modules: Vec<Module>,
    pub criteria: Vec<Criterion>,
}

#[utoipa::path(get, path = "/api/v1/curriculum", tag = "curriculum", responses((status = 200, body = Curriculum)))]
pub async fn modules(State(state): State<AppState>, _actor: Actor) -> ApiResult<Json<Curriculum>> {
    let (modules, criteria) = db::curriculum::modules(&state.db).await?;
    Ok(Json(Curriculum { modules, criteria }))
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ProgressQuery {
    /// Whose progress (default: the actor's).
    pub user: Option<i64>,
}

#[utoipa::path(get, path = "/api/v1/curriculum/progress", tag = "curriculum", params(ProgressQuery),
    responses((status = 200, body = [Progress]), (status = 404, body = super::error::ErrorBody)))]
pub async fn progress(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<ProgressQuery>,
) -> ApiResult<Json<Vec<Progress>>> {
    let user = q.user.unwrap_or(actor.user_id);
    if user != actor.user_id && !db::users::trainee_visible(&state.db, &actor.scope(), user).await?
    {
        return Err(ApiError::not_found("user").with_field("user"));
    }
    Ok(Json(db::curriculum::refresh_for(&state.db, user).await?))
}
