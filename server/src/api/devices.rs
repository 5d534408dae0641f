//! `GET /api/v1/devices`: the trainers of the actor's site (admins: all) and whether they are
//! online now.

use super::error::ApiResult;
use super::extract::ApiQuery;
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::db;
use crate::domain::Page;
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use protocol::DeviceInfo;
use protocol::api::CommandAck;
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
        Page::parse(self.limit, self.offset)
            .map_err(|(f, e)| super::error::ApiError::invalid(f, e.0))
    }
}

#[utoipa::path(get, path = "/api/v1/devices", tag = "devices", params(PageQuery),
    responses((status = 200, body = [DeviceInfo]), (status = 401, body = super::error::ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> ApiResult<Json<Vec<DeviceInfo>>> {
    let page = q.page()?;
    let rows = db::devices::list(&state.db, &actor.scope(), page.limit, page.offset).await?;
    Ok(Json(
        rows.iter()
            .map(|d| d.info(state.presence.is_online(&d.site, &d.code)))
            .collect(),
    ))
}

#[utoipa::path(get, path = "/api/v1/devices/enrolments", tag = "devices",
    description = "Administrators: every device enrolment, current and revoked, oldest first.",
    responses((status = 200, body = [protocol::api::DeviceEnrolment]), (status = 403, body = super::error::ErrorBody)))]
pub async fn enrolments(
    State(state): State<AppState>,
    actor: Actor,
) -> ApiResult<Json<Vec<protocol::api::DeviceEnrolment>>> {
    authorize(&actor, Action::ReadEnrolments)?;
    let rows = db::enrolments::list(&state.db).await?;
    Ok(Json(
        rows.into_iter()
            .map(|e| protocol::api::DeviceEnrolment {
                // A word the vocabulary does not know is shown as unknown, not refused: the
                // row is the server's own.
                trainer: e.trainer.as_deref().and_then(|t| t.parse().ok()),
                key_fingerprint: e.signing_key_hex.chars().take(16).collect(),
                enrolled_at: crate::clock::ms_to_rfc3339(e.enrolled_at_ms),
                revoked_at: e.revoked_at_ms.map(crate::clock::ms_to_rfc3339),
                revoked_reason: e.revoked_reason,
                site: e.site_code,
                device: e.device_code,
            })
            .collect(),
    ))
}

/// A command to a device, as `protocol::Command` in JSON (`{"cmd": "e_stop"}`,
/// `{"cmd": "select_condition", "condition": "lr-2", "parameter_set": null}`, ...).
#[derive(ToSchema)]
#[allow(dead_code)]
pub struct CommandDoc {
    /// select_condition, start_trial, stop_trial, set_jitter, e_stop, reset_e_stop.
    cmd: String,
}

#[utoipa::path(post, path = "/api/v1/devices/{site}/{device}/commands", tag = "devices",
    params(("site" = String, Path), ("device" = String, Path)), request_body = CommandDoc,
    responses((status = 200, body = CommandAck), (status = 403, body = super::error::ErrorBody), (status = 404, body = super::error::ErrorBody),
              (status = 409, body = super::error::ErrorBody), (status = 503, body = super::error::ErrorBody)))]
pub async fn command(
    State(state): State<AppState>,
    actor: Actor,
    super::extract::ApiPath((site, device)): super::extract::ApiPath<(String, String)>,
    super::extract::ApiJson(cmd): super::extract::ApiJson<protocol::Command>,
) -> ApiResult<Json<CommandAck>> {
    send_command(&state, &actor, &device, Some(&site), cmd).await
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct SiteQuery {
    /// The device's site, needed only when the actor sees two devices with the same id.
    pub site: Option<String>,
}

/// The contract's form: the device by its id, resolved within the actor's scope.
#[utoipa::path(post, path = "/api/v1/devices/{id}/commands", tag = "devices",
    params(("id" = String, Path), SiteQuery), request_body = CommandDoc,
    responses((status = 200, body = CommandAck), (status = 403, body = super::error::ErrorBody), (status = 404, body = super::error::ErrorBody),
              (status = 409, body = super::error::ErrorBody), (status = 503, body = super::error::ErrorBody)))]
pub async fn command_by_id(
    State(state): State<AppState>,
    actor: Actor,
    super::extract::ApiPath(id): super::extract::ApiPath<String>,
    ApiQuery(q): ApiQuery<SiteQuery>,
    super::extract::ApiJson(cmd): super::extract::ApiJson<protocol::Command>,
) -> ApiResult<Json<CommandAck>> {
    send_command(&state, &actor, &id, q.site.as_deref(), cmd).await
}

async fn send_command(
    state: &AppState,
    actor: &Actor,
    device: &str,
    site: Option<&str>,
    cmd: protocol::Command,
) -> ApiResult<Json<CommandAck>> {
    use super::error::ApiError;
    use protocol::Command;
    let rows = db::devices::find_by_code(&state.db, &actor.scope(), device, site).await?;
    let row = match rows.as_slice() {
        [] => return Err(ApiError::not_found("device")),
        [one] => one,
        _ => {
            return Err(ApiError::conflict(
                "site",
                format!("several sites have a device `{device}`: add ?site=CODE"),
            ));
        }
    };
    crate::auth::policy::authorize(
        actor,
        crate::auth::policy::Action::CommandDevice {
            site_id: row.site_id,
        },
    )?;
    let safety = matches!(
        cmd,
        Command::EStop | Command::ResetEStop | Command::StopTrial
    );
    if !safety && db::sessions::device_has_open_test(&state.db, row.id).await? {
        return Err(ApiError::conflict(
            "cmd",
            "a test runs on this device; only stop and e-stop are accepted",
        ));
    }
    let cmd = with_set_text(state, cmd).await?;
    let key = protocol::keys::DeviceKey::new(&row.site, &row.code)
        .map_err(|e| ApiError::internal(anyhow::anyhow!(e)))?;
    let sent = serde_json::to_value(&cmd).unwrap_or_default();
    let reply = state.link.send(&key, cmd).await;
    // Every command sent, with what the device answered.
    db::audit::event(
        &state.db,
        Some(actor.user_id),
        "device_command",
        "device",
        &format!("{}/{}", row.site, row.code),
        Some(&serde_json::json!({
            "cmd": sent,
            "ok": reply.as_ref().ok().map(|r| r.ok),
            "error": reply.as_ref().err().map(|e| e.to_string()),
        })),
    )
    .await?;
    let reply = reply.map_err(|e| match e {
        crate::link::LinkError::Refused { .. } | crate::link::LinkError::BadReply { .. } => {
            ApiError::new(
                axum::http::StatusCode::BAD_GATEWAY,
                "device_refused",
                e.to_string(),
            )
        }
        other => ApiError::unavailable("device_unavailable", other.to_string()),
    })?;
    Ok(Json(CommandAck {
        ok: reply.ok,
        trial_id: reply.trial_id.map(|t| t.to_string()),
    }))
}

/// A `SelectCondition` naming a set the server made (from a dataset) carries that set's text
/// to the gateway, which has no built-in file for it, and names it by its full label; any
/// text a client put there is replaced, so a device only ever loads a set the server stores.
pub(super) async fn with_set_text(
    state: &AppState,
    cmd: protocol::Command,
) -> ApiResult<protocol::Command> {
    let protocol::Command::SelectCondition {
        condition,
        parameter_set,
        ..
    } = cmd
    else {
        return Ok(cmd);
    };
    let stored = match parameter_set.as_deref() {
        Some(id) => db::parameter_sets::gateway_text(&state.db, id).await?,
        None => None,
    };
    Ok(match stored {
        Some((label, text)) => protocol::Command::SelectCondition {
            condition,
            parameter_set: Some(label),
            parameter_set_toml: Some(text),
        },
        None => protocol::Command::SelectCondition {
            condition,
            parameter_set,
            parameter_set_toml: None,
        },
    })
}
