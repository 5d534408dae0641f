//! `/api/v1/instruments` (questionnaires, versioned not edited) and `/api/v1/responses`.

use super::devices::PageQuery;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::db;
use crate::db::instruments::{
    Instrument, InstrumentRow, ItemSummary, NewItem, NewResponse, Response,
};
use crate::domain::{Code, Configuration, LikertScore, Page, Text};
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::Deserialize;
use std::collections::HashSet;
use utoipa::{IntoParams, ToSchema};
use uuid::Uuid;

#[utoipa::path(get, path = "/api/v1/instruments", tag = "instruments", params(PageQuery), responses((status = 200, body = [InstrumentRow])))]
pub async fn list(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> ApiResult<Json<Vec<InstrumentRow>>> {
    Ok(Json(
        db::instruments::list(&state.db, &actor.scope(), q.page()?).await?,
    ))
}

#[utoipa::path(get, path = "/api/v1/instruments/{id}", tag = "instruments", params(("id" = i64, Path)),
    responses((status = 200, body = Instrument), (status = 404, body = super::error::ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<Instrument>> {
    let mut conn = state.db.acquire().await?;
    db::instruments::get(&mut conn, &actor.scope(), id)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("instrument"))
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewItemBody {
    pub code: Code,
    pub prompt: Text,
    pub group: Option<Code>,
    #[serde(default = "yes")]
    pub required: bool,
}

fn yes() -> bool {
    true
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ScaleLabelBody {
    pub value: LikertScore,
    pub label: Text,
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateInstrument {
    pub code: Code,
    pub title: Text,
    pub description: Option<Text>,
    pub items: Vec<NewItemBody>,
    /// One label for each of 1–5.
    pub scale_labels: Vec<ScaleLabelBody>,
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewVersion {
    pub title: Option<Text>,
    pub description: Option<Text>,
    pub items: Vec<NewItemBody>,
    pub scale_labels: Vec<ScaleLabelBody>,
}

fn check_items(items: &[NewItemBody], labels: &[ScaleLabelBody]) -> ApiResult<()> {
    if items.is_empty() {
        return Err(ApiError::invalid(
            "items",
            "an instrument has at least one item",
        ));
    }
    let mut seen = HashSet::new();
    for (i, it) in items.iter().enumerate() {
        if !seen.insert(it.code.as_str()) {
            return Err(ApiError::invalid(
                format!("items[{i}].code"),
                "item codes are unique within an instrument",
            ));
        }
    }
    let values: HashSet<u8> = labels.iter().map(|l| l.value.get()).collect();
    if labels.len() != 5 || values.len() != 5 {
        return Err(ApiError::invalid(
            "scale_labels",
            "give exactly one label for each of 1, 2, 3, 4 and 5",
        ));
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
async fn store(
    state: &AppState,
    actor: &Actor,
    code: &str,
    version: Option<i64>,
    title: &str,
    description: Option<&str>,
    items: &[NewItemBody],
    labels: &[ScaleLabelBody],
) -> ApiResult<Instrument> {
    let new_items: Vec<NewItem> = items
        .iter()
        .map(|i| NewItem {
            code: i.code.as_str(),
            prompt: i.prompt.as_str(),
            group: i.group.as_ref().map(Code::as_str),
            required: i.required,
        })
        .collect();
    let labels: Vec<(i64, &str)> = labels
        .iter()
        .map(|l| (i64::from(l.value.get()), l.label.as_str()))
        .collect();
    let mut tx = db::begin_write(&state.db).await?;
    let version = match version {
        Some(v) => v,
        None => {
            if db::instruments::next_version(&mut tx, code).await? > 1 {
                return Err(ApiError::conflict(
                    "code",
                    "an instrument with this code exists; post a new version to it",
                ));
            }
            1
        }
    };
    let created = db::instruments::create(
        &mut tx,
        &actor.scope(),
        code,
        version,
        title,
        description,
        actor.site_id,
        &new_items,
        &labels,
        actor.user_id,
    )
    .await;
    let instrument = match created {
        Err(e) if db::is_unique_violation(&e) => {
            return Err(ApiError::conflict("code", "this version exists already"));
        }
        r => r?,
    };
    tx.commit().await?;
    Ok(instrument)
}

#[utoipa::path(post, path = "/api/v1/instruments", tag = "instruments", request_body = CreateInstrument,
    responses((status = 201, body = Instrument), (status = 403, body = super::error::ErrorBody),
              (status = 409, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn create(
    State(state): State<AppState>,
    actor: Actor,
    ApiJson(req): ApiJson<CreateInstrument>,
) -> ApiResult<(StatusCode, Json<Instrument>)> {
    authorize(&actor, Action::CreateInstrument)?;
    check_items(&req.items, &req.scale_labels)?;
    let i = store(
        &state,
        &actor,
        req.code.as_str(),
        None,
        req.title.as_str(),
        req.description.as_ref().map(Text::as_str),
        &req.items,
        &req.scale_labels,
    )
    .await?;
    Ok((StatusCode::CREATED, Json(i)))
}

#[utoipa::path(post, path = "/api/v1/instruments/{id}/versions", tag = "instruments", params(("id" = i64, Path)), request_body = NewVersion,
    responses((status = 201, body = Instrument), (status = 403, body = super::error::ErrorBody), (status = 404, body = super::error::ErrorBody)))]
pub async fn new_version(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<NewVersion>,
) -> ApiResult<(StatusCode, Json<Instrument>)> {
    authorize(&actor, Action::CreateInstrument)?;
    let base = {
        let mut conn = state.db.acquire().await?;
        db::instruments::get(&mut conn, &actor.scope(), id)
            .await?
            .ok_or_else(|| ApiError::not_found("instrument"))?
    };
    check_items(&req.items, &req.scale_labels)?;
    let code = base.instrument.code.clone();
    let version = {
        let mut conn = state.db.acquire().await?;
        db::instruments::next_version(&mut conn, &code).await?
    };
    let title = req
        .title
        .as_ref()
        .map_or(base.instrument.title.as_str(), Text::as_str);
    let description = req
        .description
        .as_ref()
        .map(Text::as_str)
        .or(base.instrument.description.as_deref());
    let i = store(
        &state,
        &actor,
        &code,
        Some(version),
        title,
        description,
        &req.items,
        &req.scale_labels,
    )
    .await?;
    Ok((StatusCode::CREATED, Json(i)))
}

#[utoipa::path(get, path = "/api/v1/instruments/{id}/summary", tag = "instruments", params(("id" = i64, Path)),
    responses((status = 200, body = [ItemSummary]), (status = 404, body = super::error::ErrorBody)))]
pub async fn summary(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<Vec<ItemSummary>>> {
    {
        let mut conn = state.db.acquire().await?;
        db::instruments::get(&mut conn, &actor.scope(), id)
            .await?
            .ok_or_else(|| ApiError::not_found("instrument"))?;
    }
    Ok(Json(
        db::instruments::summary(&state.db, &actor.scope(), id).await?,
    ))
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AnswerBody {
    /// The item's code.
    pub item: String,
    pub score: LikertScore,
}

#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SubmitResponse {
    /// Made by the client once per filled-in form; a retry with the same id is refused (409).
    pub submission_id: Uuid,
    pub instrument_id: i64,
    pub session_id: Option<Uuid>,
    pub configuration: Option<Configuration>,
    /// The parameter set the answers are about (e.g. Day 1 vs Day 2), `name@version`.
    pub parameter_set: Option<String>,
    pub answers: Vec<AnswerBody>,
}

#[utoipa::path(post, path = "/api/v1/responses", tag = "responses", request_body = SubmitResponse,
    responses((status = 201, body = Response), (status = 404, body = super::error::ErrorBody),
              (status = 409, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn submit(
    State(state): State<AppState>,
    actor: Actor,
    ApiJson(req): ApiJson<SubmitResponse>,
) -> ApiResult<(StatusCode, Json<Response>)> {
    let instrument = {
        let mut conn = state.db.acquire().await?;
        db::instruments::get(&mut conn, &actor.scope(), req.instrument_id)
            .await?
            .ok_or_else(|| ApiError::not_found("instrument").with_field("instrument_id"))?
    };
    let mut answers = Vec::with_capacity(req.answers.len());
    let mut seen = HashSet::new();
    for (i, a) in req.answers.iter().enumerate() {
        let item = instrument
            .items
            .iter()
            .find(|it| it.code == a.item)
            .ok_or_else(|| {
                ApiError::invalid(
                    format!("answers[{i}].item"),
                    format!("`{}` is not an item of this instrument", a.item),
                )
            })?;
        if !seen.insert(item.id) {
            return Err(ApiError::invalid(
                format!("answers[{i}].item"),
                format!("`{}` is answered twice", a.item),
            ));
        }
        answers.push((item.id, i64::from(a.score.get())));
    }
    if let Some(missing) = instrument
        .items
        .iter()
        .find(|it| it.required && !seen.contains(&it.id))
    {
        return Err(ApiError::invalid(
            format!("answers.{}", missing.code),
            format!("the required item `{}` is not answered", missing.code),
        ));
    }
    if let Some(p) = &req.parameter_set
        && (p.is_empty() || p.len() > 130)
    {
        return Err(ApiError::invalid(
            "parameter_set",
            "a parameter set label is `name@version`",
        ));
    }
    let session_id = req.session_id.map(|s| s.to_string());
    if let Some(s) = &session_id {
        let session = db::sessions::get(&state.db, &actor.scope(), s).await?;
        if session.is_none_or(|s| s.trainee_id != actor.user_id) {
            return Err(ApiError::invalid("session_id", "not a session of yours"));
        }
    }
    let submission_id = req.submission_id.to_string();
    let new = NewResponse {
        submission_id: &submission_id,
        instrument_id: req.instrument_id,
        respondent_id: actor.user_id,
        site_id: actor.site_id,
        session_id: session_id.as_deref(),
        configuration: req.configuration.map(|c| c.as_str()),
        parameter_set: req.parameter_set.as_deref(),
        answers: &answers,
    };
    let mut tx = db::begin_write(&state.db).await?;
    let id = match db::instruments::insert_response(&mut tx, &new).await {
        Err(e) if db::is_unique_violation(&e) => {
            return Err(ApiError::conflict(
                "submission_id",
                "this submission was received already",
            ));
        }
        r => r?,
    };
    tx.commit().await?;
    // The respondent reads back their own response whatever their role's read scope is.
    let own = actor.scope().own_records_only();
    let stored = db::instruments::get_response(&state.db, &own, id)
        .await?
        .ok_or_else(|| ApiError::internal(anyhow::anyhow!("a stored response was not found")))?;
    Ok((StatusCode::CREATED, Json(stored)))
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ResponseQuery {
    pub instrument: Option<i64>,
    pub respondent: Option<i64>,
    pub limit: Option<i64>,
    pub offset: Option<i64>,
}

#[utoipa::path(get, path = "/api/v1/responses", tag = "responses", params(ResponseQuery), responses((status = 200, body = [Response])))]
pub async fn list_responses(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<ResponseQuery>,
) -> ApiResult<Json<Vec<Response>>> {
    let page = Page::parse(q.limit, q.offset).map_err(|(f, e)| ApiError::invalid(f, e.0))?;
    Ok(Json(
        db::instruments::list_responses(
            &state.db,
            &actor.scope(),
            q.instrument,
            q.respondent,
            page,
        )
        .await?,
    ))
}

#[utoipa::path(get, path = "/api/v1/responses/{id}", tag = "responses", params(("id" = i64, Path)),
    responses((status = 200, body = Response), (status = 404, body = super::error::ErrorBody)))]
pub async fn get_response(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<Response>> {
    db::instruments::get_response(&state.db, &actor.scope(), id)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("response"))
}
