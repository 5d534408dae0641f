//! `GET /api/v1/audit`: the audit log, for admins.

use super::error::{ApiError, ApiResult};
use super::extract::ApiQuery;
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::domain::Page;
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use serde::Deserialize;
use utoipa::IntoParams;

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct AuditQuery {
    pub entity: Option<String>,
    pub entity_id: Option<String>,
    pub limit: Option<i64>,
    pub offset: Option<i64>,
}

pub use crate::db::audit::AuditEntry;

#[utoipa::path(get, path = "/api/v1/audit", tag = "audit", params(AuditQuery),
    responses((status = 200, body = [AuditEntry]), (status = 403, body = super::error::ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<AuditQuery>,
) -> ApiResult<Json<Vec<AuditEntry>>> {
    authorize(&actor, Action::ReadAudit)?;
    let page = Page::parse(q.limit, q.offset).map_err(|(f, e)| ApiError::invalid(f, e.0))?;
    let rows = crate::db::audit::list(&state.db, q.entity.as_deref(), q.entity_id.as_deref(), page)
        .await?;
    Ok(Json(rows))
}
