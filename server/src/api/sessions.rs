//! Practice sessions and the research's tests (`/api/v1/sessions`).
//!
//! A blind or classification test is a session whose hidden sequence the server draws at
//! creation. `POST …/next` stops the previous item's trial, drives the device to the next
//! condition and starts its trial;
//! `POST …/judgments` records the trainee's answer; `POST …/end` ends the test and only then
//! reveals the truth and the score. Until the end, nothing the trainee can read names the
//! condition (session view, trial list, trial filters).

use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use crate::assessment::{self, Scored};
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::db;
use crate::db::Scope;
use crate::db::sessions::{ItemRow, NewSession, SessionRow};
use crate::domain::{Configuration, Page, ParseWord, SessionMode, TestProtocol};
use crate::link::LinkError;
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use protocol::api::{
    CreateSession, ItemView, JudgmentRequest, NextRequest, Presented, Session, SessionStatus,
    SessionView,
};
use protocol::keys::DeviceKey;
use protocol::{Command, ConditionId};
use serde::Deserialize;
use utoipa::IntoParams;
use uuid::Uuid;

/// A word of a stored row. The row's words were written by this server from the same
/// vocabularies, so one that does not parse is a fault of the database, not the client.
fn word<T: ParseWord>(column: &str, raw: &str) -> ApiResult<T> {
    T::parse(raw).map_err(|e| ApiError::internal(anyhow::anyhow!("{column}: {}", e.0)))
}

/// A behaviour set's label as sessions name it: `name` or `name@version`, the name in
/// lower-case letters, digits and `-` (the gateway's own naming), at most 64 bytes. Whether
/// the device has such a set is the device's to say, at the first item.
fn check_set_label(set: &str) -> ApiResult<()> {
    let (name, version) = match set.split_once('@') {
        Some((n, v)) => (n, Some(v)),
        None => (set, None),
    };
    let name_ok = !name.is_empty()
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-');
    let version_ok = version
        .is_none_or(|v| !v.is_empty() && v.len() <= 9 && v.bytes().all(|b| b.is_ascii_digit()));
    if set.len() > 64 || !name_ok || !version_ok {
        return Err(ApiError::invalid(
            "parameter_set",
            "expected a set's name or name@version, e.g. ankle-day1@1",
        ));
    }
    Ok(())
}

/// The session as the API shows it.
/// Researchers read the trainee's pseudonym, never their user id.
fn session_body(row: SessionRow, scope: &Scope) -> ApiResult<Session> {
    let status = match row.status.as_str() {
        "open" => SessionStatus::Open,
        "ended" => SessionStatus::Ended,
        other => {
            return Err(ApiError::internal(anyhow::anyhow!(
                "practice_sessions.status: unknown value `{other}`"
            )));
        }
    };
    Ok(Session {
        mode: word("practice_sessions.mode", &row.mode)?,
        configuration: row
            .configuration
            .as_deref()
            .map(|c| word("practice_sessions.configuration", c))
            .transpose()?,
        protocol: row
            .protocol
            .as_deref()
            .map(|p| word("practice_sessions.protocol", p))
            .transpose()?,
        parameter_set: row.parameter_set,
        status,
        id: row.id,
        site_id: row.site_id,
        site: row.site,
        trainee_id: scope.identifies_trainees().then_some(row.trainee_id),
        participant: row.participant,
        instructor_id: row.instructor_id,
        device_id: row.device_id,
        device: row.device,
        study_id: row.study_id,
        started_at_ms: row.started_at_ms,
        ended_at_ms: row.ended_at_ms,
    })
}

fn view(session: SessionRow, items: Vec<ItemRow>, actor: &Actor) -> ApiResult<SessionView> {
    let protocol = session.protocol();
    let hide = session.is_open()
        && protocol.is_some_and(TestProtocol::is_blind)
        && session.trainee_id == actor.user_id;
    let reveal_results = !session.is_open() && protocol.is_some_and(TestProtocol::is_blind);
    let results = reveal_results.then(|| {
        let scored: Vec<Scored> = items
            .iter()
            .filter_map(|i| {
                Some(Scored {
                    truth: i.condition.parse().ok()?,
                    judgment: i.judgment.clone(),
                })
            })
            .collect();
        assessment::score(&scored)
    });
    let clonus = (protocol == Some(TestProtocol::ClonusInduction)).then(|| {
        let attempts: Vec<_> = items
            .iter()
            .filter(|i| i.presented_at_ms.is_some())
            .map(|i| {
                let c = i
                    .configuration
                    .as_deref()
                    .and_then(|c| Configuration::parse(c).ok())
                    .unwrap_or(Configuration::Seated);
                (c, i.outcome.clone())
            })
            .collect();
        assessment::clonus_progress(&attempts)
    });
    let items = items
        .into_iter()
        .map(|i| {
            let configuration = i
                .configuration
                .as_deref()
                .map(|c| word("test_items.configuration", c))
                .transpose()?;
            Ok(ItemView {
                position: i.position,
                presented: i.presented_at_ms.is_some(),
                trial_id: i.trial_id,
                configuration,
                correct: if hide {
                    None
                } else {
                    i.judgment.as_ref().map(|j| *j == i.condition)
                },
                judgment: i.judgment,
                condition: (!hide).then_some(i.condition),
                outcome: if hide { None } else { i.outcome },
            })
        })
        .collect::<ApiResult<_>>()?;
    Ok(SessionView {
        started_at: session.started_at(),
        session: session_body(session, &actor.scope())?,
        items,
        results,
        clonus,
    })
}

async fn load(state: &AppState, actor: &Actor, id: &Uuid) -> ApiResult<(SessionRow, Vec<ItemRow>)> {
    let s = db::sessions::get(&state.db, &actor.scope(), &id.to_string())
        .await?
        .ok_or_else(|| ApiError::not_found("session"))?;
    let mut conn = state.db.acquire().await?;
    let items = db::sessions::items(&mut conn, &s.id).await?;
    Ok((s, items))
}

/// Whether `actor` may run sessions for `trainee_id` (who is at `site_id`).
async fn authorize_run(
    state: &AppState,
    actor: &Actor,
    trainee_id: i64,
    site_id: i64,
) -> ApiResult<()> {
    let in_my_cohort = db::cohorts::is_instructed_by(&state.db, trainee_id, actor.user_id).await?;
    authorize(
        actor,
        Action::RunSession {
            trainee_id,
            trainee_site_id: site_id,
            in_my_cohort,
        },
    )?;
    Ok(())
}

#[utoipa::path(post, path = "/api/v1/sessions", tag = "sessions", request_body = CreateSession,
    responses((status = 201, body = SessionView), (status = 403, body = super::error::ErrorBody),
              (status = 404, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn create(
    State(state): State<AppState>,
    actor: Actor,
    ApiJson(req): ApiJson<CreateSession>,
) -> ApiResult<(StatusCode, Json<SessionView>)> {
    // Mode and protocol must agree.
    let protocol = req.protocol;
    match (req.mode, protocol) {
        (SessionMode::Classification, Some(TestProtocol::ArmClassification))
        | (SessionMode::Blind, Some(TestProtocol::DtrBlind))
        | (
            SessionMode::Practice | SessionMode::Disclosed,
            Some(TestProtocol::ClonusInduction) | None,
        ) => {}
        (SessionMode::Blind | SessionMode::Classification, None) => {
            return Err(ApiError::invalid(
                "protocol",
                "a blind or classification session needs a protocol",
            ));
        }
        (mode, Some(p)) => {
            return Err(ApiError::invalid(
                "protocol",
                format!("protocol {p} does not run in {mode} mode"),
            ));
        }
    }
    if let Some(set) = req.parameter_set.as_deref() {
        check_set_label(set)?;
    }
    let trainee_id = req.trainee_id.unwrap_or(actor.user_id);
    let trainee_site = db::users::site_of(&state.db, trainee_id).await?;
    // Someone the actor cannot see is "not found", not "forbidden".
    let visible = db::users::get(&state.db, &actor.scope(), trainee_id)
        .await?
        .is_some();
    let trainee_site = match trainee_site {
        Some(s) if visible || trainee_id == actor.user_id => s,
        _ => return Err(ApiError::not_found("trainee").with_field("trainee_id")),
    };
    authorize_run(&state, &actor, trainee_id, trainee_site).await?;

    let devices = db::devices::find_by_code(&state.db, &actor.scope(), &req.device, None).await?;
    let device = devices
        .into_iter()
        .find(|d| d.site_id == trainee_site)
        .ok_or_else(|| ApiError::not_found("device at the trainee's site").with_field("device"))?;
    if let Some(p) = protocol
        && device.trainer() != p.trainer()
    {
        return Err(ApiError::invalid(
            "device",
            format!(
                "protocol {p} runs on an {} trainer; {} is an {}",
                p.trainer(),
                device.code,
                device.trainer
            ),
        ));
    }
    if let Some(study_id) = req.study_id
        && !db::studies::has_consent(&state.db, study_id, trainee_id).await?
    {
        return Err(ApiError::invalid(
            "study_id",
            "the trainee is not a consenting participant of this study",
        ));
    }
    let sequence = protocol
        .map(|p| assessment::draw_sequence(p, &mut rand::thread_rng()))
        .unwrap_or_default();
    let id = Uuid::now_v7().to_string();
    let mut tx = db::begin_write(&state.db).await?;
    if db::sessions::open_on_device(&mut tx, device.id).await? > 0 {
        return Err(ApiError::conflict(
            "device",
            "the device already has an open session; end it first",
        ));
    }
    let instructor_id = (actor.user_id != trainee_id).then_some(actor.user_id);
    let new = NewSession {
        id: &id,
        site_id: trainee_site,
        trainee_id,
        instructor_id,
        device_id: Some(device.id),
        study_id: req.study_id,
        mode: req.mode,
        configuration: req.configuration,
        protocol,
        parameter_set: req.parameter_set.as_deref(),
        sequence: &sequence,
    };
    let row = db::sessions::create(&mut tx, &new, actor.user_id).await?;
    let items = db::sessions::items(&mut tx, &id).await?;
    tx.commit().await?;
    Ok((StatusCode::CREATED, Json(view(row, items, &actor)?)))
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct SessionQuery {
    pub trainee: Option<i64>,
    pub limit: Option<i64>,
    pub offset: Option<i64>,
}

#[utoipa::path(get, path = "/api/v1/sessions", tag = "sessions", params(SessionQuery),
    responses((status = 200, body = [Session]), (status = 401, body = super::error::ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<SessionQuery>,
) -> ApiResult<Json<Vec<Session>>> {
    let page = Page::parse(q.limit, q.offset).map_err(|(f, e)| ApiError::invalid(f, e.0))?;
    let scope = actor.scope();
    if q.trainee.is_some() && !scope.identifies_trainees() {
        // A user id in, a pseudonymous session out, would join the two.
        return Err(ApiError::invalid(
            "trainee",
            "researchers read participants by pseudonym, not by user id",
        ));
    }
    let rows = db::sessions::list(&state.db, &scope, q.trainee, page).await?;
    Ok(Json(
        rows.into_iter()
            .map(|r| session_body(r, &scope))
            .collect::<ApiResult<_>>()?,
    ))
}

#[utoipa::path(get, path = "/api/v1/sessions/{id}", tag = "sessions", params(("id" = String, Path)),
    responses((status = 200, body = SessionView), (status = 404, body = super::error::ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Json<SessionView>> {
    let (s, items) = load(&state, &actor, &id).await?;
    Ok(Json(view(s, items, &actor)?))
}

#[utoipa::path(post, path = "/api/v1/sessions/{id}/next", tag = "sessions", params(("id" = String, Path)), request_body = NextRequest,
    responses((status = 200, body = Presented), (status = 409, body = super::error::ErrorBody),
              (status = 503, body = super::error::ErrorBody)))]
pub async fn next(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<Uuid>,
    ApiJson(req): ApiJson<NextRequest>,
) -> ApiResult<Json<Presented>> {
    let (s, items) = load(&state, &actor, &id).await?;
    authorize_run(&state, &actor, s.trainee_id, s.site_id).await?;
    let protocol = s
        .protocol()
        .ok_or_else(|| ApiError::conflict("id", "this session is not a test"))?;
    if !s.is_open() {
        return Err(ApiError::conflict("id", "the test has ended"));
    }
    let device_code = s
        .device
        .clone()
        .ok_or_else(|| ApiError::conflict("device", "the session has no device"))?;
    let key = DeviceKey::new(&s.site, &device_code)
        .map_err(|e| ApiError::internal(anyhow::anyhow!(e)))?;
    // One item at a time: the last one presented must be judged (blind tests) first.
    if protocol.is_blind()
        && let Some(open) = items
            .iter()
            .find(|i| i.presented_at_ms.is_some() && i.judgment.is_none())
    {
        return Err(ApiError::conflict(
            "position",
            format!("judge item {} first", open.position),
        ));
    }
    let (position, condition, configuration, new_item) = if protocol.is_blind() {
        let item = items
            .iter()
            .find(|i| i.presented_at_ms.is_none())
            .ok_or_else(|| {
                ApiError::conflict("id", "every item has been presented; end the test")
            })?;
        let c: ConditionId = item
            .condition
            .parse()
            .map_err(|e: protocol::ParseConditionError| ApiError::internal(anyhow::anyhow!(e)))?;
        (item.position, c, None, false)
    } else {
        let configuration = req
            .configuration
            .or_else(|| {
                s.configuration
                    .as_deref()
                    .and_then(|c| Configuration::parse(c).ok())
            })
            .unwrap_or(Configuration::Seated);
        let attempts = items
            .iter()
            .filter(|i| i.configuration.as_deref() == Some(configuration.as_str()))
            .count();
        if attempts >= assessment::MAX_CLONUS_ATTEMPTS {
            return Err(ApiError::conflict(
                "configuration",
                "the attempt limit for this configuration is reached",
            ));
        }
        (0, ConditionId::Clonus, Some(configuration), true)
    };

    if let Some(m) = req.maneuver
        && !m.is_for(protocol.trainer())
    {
        return Err(ApiError::invalid(
            "maneuver",
            format!(
                "{m} is not a maneuver of the {} trainer",
                protocol.trainer()
            ),
        ));
    }
    let trial_id = Uuid::now_v7();
    let send = |command| state.link.send(&key, command);
    let link_err = |e: LinkError| match e {
        LinkError::Disabled | LinkError::NoReply(_) | LinkError::Zenoh(_) => {
            ApiError::unavailable("device_unavailable", e.to_string())
        }
        LinkError::Refused { .. } | LinkError::BadReply { .. } => {
            ApiError::new(StatusCode::BAD_GATEWAY, "device_refused", e.to_string())
        }
    };
    // Trainees' live views go dark before the device learns the hidden condition.
    state.live.set_under_test(&key, true);
    // The previous item's trial runs until it is stopped, and before the first item a
    // practice or autopilot trial may run: end it here, so that a client need not know to
    // send the device a stop first (the device refuses a new condition while a trial runs).
    // A refusal only says that no trial was running.
    match send(Command::StopTrial).await {
        Ok(_) | Err(LinkError::Refused { .. }) => {}
        Err(e) => return Err(link_err(e)),
    }
    // A set made on this server travels with its text (the device loads nothing else).
    let select = super::devices::with_set_text(
        &state,
        Command::SelectCondition {
            condition,
            parameter_set: s.parameter_set.clone(),
            parameter_set_toml: None,
        },
    )
    .await?;
    send(select).await.map_err(link_err)?;
    let reply = send(Command::StartTrial {
        trial_id: Some(trial_id),
        maneuver: req.maneuver.map(|m| m.as_str().to_owned()),
    })
    .await
    .map_err(link_err)?;
    let trial_id = reply.trial_id.unwrap_or(trial_id).to_string();

    let mut tx = db::begin_write(&state.db).await?;
    let position = if new_item {
        db::sessions::append_item(&mut tx, &s.id, condition, configuration).await?
    } else {
        position
    };
    if !db::sessions::mark_presented(&mut tx, &s.id, position, &trial_id, actor.user_id).await? {
        // Another request presented this item meanwhile.
        return Err(ApiError::conflict(
            "position",
            "this item was presented already",
        ));
    }
    tx.commit().await?;
    let total = protocol
        .is_blind()
        .then(|| i64::try_from(items.len()).unwrap_or(i64::MAX));
    Ok(Json(Presented {
        position,
        total,
        trial_id,
    }))
}

#[utoipa::path(post, path = "/api/v1/sessions/{id}/judgments", tag = "sessions", params(("id" = String, Path)), request_body = JudgmentRequest,
    responses((status = 204), (status = 409, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn judge(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<Uuid>,
    ApiJson(req): ApiJson<JudgmentRequest>,
) -> ApiResult<StatusCode> {
    let (s, items) = load(&state, &actor, &id).await?;
    authorize_run(&state, &actor, s.trainee_id, s.site_id).await?;
    let protocol = s
        .protocol()
        .filter(|p| p.is_blind())
        .ok_or_else(|| ApiError::conflict("id", "this session takes no judgments"))?;
    if !s.is_open() {
        return Err(ApiError::conflict("id", "the test has ended"));
    }
    let allowed = match protocol {
        TestProtocol::DtrBlind => matches!(req.judgment, ConditionId::Dtr(_)),
        _ => req.judgment.trainer() == protocol.trainer(),
    };
    if !allowed {
        return Err(ApiError::invalid(
            "judgment",
            format!("{} is not an answer in a {protocol} test", req.judgment),
        ));
    }
    let item = items
        .iter()
        .find(|i| i.position == req.position)
        .ok_or_else(|| ApiError::invalid("position", "no such item"))?;
    if item.presented_at_ms.is_none() {
        return Err(ApiError::conflict(
            "position",
            "this item has not been presented yet",
        ));
    }
    if item.judgment.is_some() {
        return Err(ApiError::conflict(
            "position",
            "this item has been judged already",
        ));
    }
    let mut tx = db::begin_write(&state.db).await?;
    db::sessions::record_judgment(
        &mut tx,
        &s.id,
        req.position,
        &req.judgment.to_string(),
        actor.user_id,
    )
    .await?;
    tx.commit().await?;
    db::curriculum::recompute_user(&state.db, s.trainee_id).await?;
    Ok(StatusCode::NO_CONTENT)
}

#[utoipa::path(post, path = "/api/v1/sessions/{id}/end", tag = "sessions", params(("id" = String, Path)),
    responses((status = 200, body = SessionView), (status = 409, body = super::error::ErrorBody)))]
pub async fn end(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<Uuid>,
) -> ApiResult<Json<SessionView>> {
    let (s, _) = load(&state, &actor, &id).await?;
    authorize_run(&state, &actor, s.trainee_id, s.site_id).await?;
    let mut tx = db::begin_write(&state.db).await?;
    if !db::sessions::end(&mut tx, &s.id, actor.user_id).await? {
        return Err(ApiError::conflict("id", "the session has ended already"));
    }
    tx.commit().await?;
    if let (Some(code), true) = (&s.device, s.protocol().is_some())
        && let Ok(key) = DeviceKey::new(&s.site, code)
    {
        state.live.set_under_test(&key, false);
    }
    // Stop the device's trial if one runs; the test is over either way.
    if let (Some(code), true) = (&s.device, s.protocol().is_some())
        && let Ok(key) = DeviceKey::new(&s.site, code)
        && let Err(e) = state.link.send(&key, Command::StopTrial).await
    {
        tracing::info!(error = %e, "could not stop the trial at the end of a test");
    }
    db::curriculum::recompute_user(&state.db, s.trainee_id).await?;
    let (s, items) = load(&state, &actor, &id).await?;
    Ok(Json(view(s, items, &actor)?))
}
