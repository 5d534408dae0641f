//! `GET /api/v1/devices`: the trainers of the actor's site (admins: all) and whether they are
//! online now.

use super::error::ApiResult;
use super::extract::ApiQuery;
use crate::auth::Actor;
use crate::db;
use crate::domain::Page;
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use protocol::DeviceInfo;
use serde::Deserialize;
use utoipa::{IntoParams, ToSchema};

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct PageQuery {
    /// 1–500, default 50.
    pub limit: Option<i64>,
    /// ≥ 0, default 0.
    pub offset: Option<i64>,
}

impl PageQuery {
    pub fn page(&self) -> ApiResult<Page> {
        Page::parse(self.limit, self.offset).map_err(|(f, e)| super::error::ApiError::invalid(f, e.0))
    }
}

/// `protocol::DeviceInfo` as documented in the OpenAPI document.
#[derive(ToSchema)]
#[allow(dead_code)]
pub struct DeviceInfoDoc {
    id: String,
    site: String,
    /// `ankle` or `arm`.
    trainer: String,
    online: bool,
    /// RFC 3339, the last time the device was seen online.
    last_seen_at: Option<String>,
}

#[utoipa::path(get, path = "/api/v1/devices", tag = "devices", params(PageQuery),
    responses((status = 200, body = [DeviceInfoDoc]), (status = 401, body = super::error::ErrorBody)))]
pub async fn list(State(state): State<AppState>, actor: Actor, ApiQuery(q): ApiQuery<PageQuery>) -> ApiResult<Json<Vec<DeviceInfo>>> {
    let page = q.page()?;
    let rows = db::devices::list(&state.db, &actor.scope(), page.limit, page.offset).await?;
    Ok(Json(rows.iter().map(|d| d.info(state.presence.is_online(&d.site, &d.code))).collect()))
}
