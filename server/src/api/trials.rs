//! `GET /api/v1/trials`: the trial history, scoped to what the actor may see, with filters;
//! `GET /api/v1/trials/{id}`; `GET /api/v1/trials/{id}/trace`, its full-rate trace.

use super::error::{ApiError, ApiResult};
use super::extract::{ApiPath, ApiQuery};
use crate::auth::Actor;
use crate::clock::rfc3339_to_ms;
use crate::db;
use crate::db::trials::{DeviceRef, Trial, TrialFilter};
use crate::domain::{Page, ParseWord, SessionMode};
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use protocol::ConditionId;
use serde::Deserialize;
use utoipa::IntoParams;

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct TrialQuery {
    /// Device code (as in `GET /devices`).
    pub device: Option<String>,
    /// Site code, to tell apart devices of the same code at two sites.
    pub site: Option<String>,
    /// Trainee user id.
    pub trainee: Option<i64>,
    /// Practice session id.
    pub session: Option<String>,
    /// Condition id (`lr-2`, `dtr-3`, ...).
    pub condition: Option<String>,
    /// Session mode: practice, blind, disclosed, classification.
    pub mode: Option<String>,
    /// RFC 3339; trials started at or after.
    pub from: Option<String>,
    /// RFC 3339; trials started before.
    pub to: Option<String>,
    /// 1–500, default 50.
    pub limit: Option<i64>,
    /// ≥ 0.
    pub offset: Option<i64>,
}

#[utoipa::path(get, path = "/api/v1/trials", tag = "trials", params(TrialQuery),
    responses((status = 200, body = [Trial]), (status = 401, body = super::error::ErrorBody),
              (status = 404, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<TrialQuery>,
) -> ApiResult<Json<Vec<Trial>>> {
    let page = Page::parse(q.limit, q.offset).map_err(|(f, e)| ApiError::invalid(f, e.0))?;
    let scope = actor.scope();
    if q.trainee.is_some() && !scope.identifies_trainees() {
        // A user id in, pseudonymous trials out, would join the two.
        return Err(ApiError::invalid(
            "trainee",
            "researchers read participants by pseudonym, not by user id",
        ));
    }
    let mut filter = TrialFilter {
        trainee_id: q.trainee,
        session_id: q.session.clone(),
        ..Default::default()
    };
    if let Some(code) = &q.device {
        filter.device = Some(DeviceRef {
            code: code.clone(),
            site: q.site.clone(),
        });
    } else if q.site.is_some() {
        return Err(ApiError::invalid(
            "site",
            "`site` narrows `device`; give `device` too",
        ));
    }
    if let Some(c) = &q.condition {
        filter.condition = Some(
            c.parse::<ConditionId>()
                .map_err(|e| ApiError::invalid("condition", e.0))?,
        );
    }
    if let Some(m) = &q.mode {
        filter.mode = Some(SessionMode::parse(m).map_err(|e| ApiError::invalid("mode", e.0))?);
    }
    let time = |field: &'static str, v: &Option<String>| -> ApiResult<Option<i64>> {
        v.as_deref()
            .map(|s| {
                rfc3339_to_ms(s).ok_or_else(|| {
                    ApiError::invalid(field, format!("`{s}` is not an RFC 3339 time"))
                })
            })
            .transpose()
    };
    filter.from_ms = time("from", &q.from)?;
    filter.to_ms = time("to", &q.to)?;
    let trials = db::trials::list(&state.db, &scope, &filter, page).await?;
    // An empty page for a device the actor cannot see (or that does not exist) is a 404, not
    // an empty history; only then is the device looked up on its own.
    if trials.is_empty()
        && let Some(code) = &q.device
        && db::devices::find_by_code(&state.db, &scope, code, q.site.as_deref())
            .await?
            .is_empty()
    {
        return Err(ApiError::not_found("device").with_field("device"));
    }
    Ok(Json(trials))
}

#[utoipa::path(get, path = "/api/v1/trials/{id}", tag = "trials", params(("id" = String, Path, description = "Trial id (UUID)")),
    responses((status = 200, body = Trial), (status = 404, body = super::error::ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<uuid::Uuid>,
) -> ApiResult<Json<Trial>> {
    db::trials::get(&state.db, &actor.scope(), &id.to_string())
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("trial"))
}

/// The stored full-rate trace as JSON columns, for replay. Scoped like the trial itself (a
/// trial outside the scope is a 404); withheld (409) while the trial is hidden from its
/// trainee in an open blind or classification test, since the torque gives the answer away.
#[utoipa::path(get, path = "/api/v1/trials/{id}/trace", tag = "trials", params(("id" = String, Path, description = "Trial id (UUID)")),
    responses((status = 200, description = "`protocol::TraceColumns` as JSON"),
              (status = 404, body = super::error::ErrorBody), (status = 409, body = super::error::ErrorBody)))]
pub async fn trace(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<uuid::Uuid>,
) -> ApiResult<Json<protocol::TraceColumns>> {
    Ok(Json(readable_trace(&state, &actor, &id.to_string()).await?))
}

/// A trial's stored trace as columns, for any reader of it (this endpoint and the CSV
/// export): a trial outside the actor's scope is a 404, one hidden from its trainee in an
/// open blind test a 409.
pub(crate) async fn readable_trace(
    state: &AppState,
    actor: &Actor,
    id: &str,
) -> ApiResult<protocol::TraceColumns> {
    let trial = db::trials::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::not_found("trial"))?;
    if trial.hidden {
        return Err(ApiError::conflict(
            "id",
            "the trace of a trial in an open blind test is shown once the test has ended",
        ));
    }
    let (encoding, data) = db::trials::trace_blob(&state.db, id)
        .await?
        .ok_or_else(|| ApiError::not_found("trace").with_field("id"))?;
    crate::export::trace::decode(&encoding, &data).map_err(|e| {
        ApiError::internal(
            anyhow::Error::new(e).context(format!("failed to decode the trace of trial {id}")),
        )
    })
}
