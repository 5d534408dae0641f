//! `GET|HEAD /api/v1/exports/…`: tidy CSV per entity, a trial's trace, xAPI statements, and
//! a study's de-identified export. Every response carries `X-Total-Rows`; `HEAD` and
//! `?count_only=true` answer with the count only (see the module docs of `export`).

use super::analytics::{bad_param, prepare};
use crate::analytics::filter::flag;
use crate::api::error::{ApiError, ApiResult};
use crate::api::extract::ApiPath;
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::db;
use crate::db::export::{Entity, ExportQuery};
use crate::export::stream::{Sink, csv_record, spawn_body};
use crate::export::xapi::{AnswerFacts, TrialFacts, answer_statement, trial_statement};
use crate::state::AppState;
use axum::Json;
use axum::body::Body;
use axum::extract::{RawQuery, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::response::{IntoResponse, Response};
use futures::TryStreamExt;
use sqlx::{QueryBuilder, Row, Sqlite, SqlitePool};

/// The header carrying the row count of a streamed export.
pub const TOTAL_ROWS: &str = "x-total-rows";

fn headers(content_type: &'static str, filename: &str, rows: i64) -> HeaderMap {
    let mut h = HeaderMap::new();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{filename}\"")) {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    if let Ok(v) = HeaderValue::from_str(&rows.to_string()) {
        h.insert(TOTAL_ROWS, v);
    }
    h
}

fn entity_of(file: &str, study: bool) -> ApiResult<Entity> {
    file.strip_suffix(".csv")
        .and_then(Entity::parse)
        .filter(|e| study || *e != Entity::Participants)
        .ok_or_else(|| {
            let names = if study {
                "participants.csv, trials.csv, judgments.csv, responses.csv or sessions.csv"
            } else {
                "trials.csv, judgments.csv, responses.csv or sessions.csv"
            };
            ApiError::new(
                StatusCode::NOT_FOUND,
                "not_found",
                format!("no export `{file}`: choose {names}"),
            )
            .with_field("path")
        })
}

/// Streams an entity's CSV; with a study secret, the first column (a user id) is replaced by
/// the keyed pseudonym.
#[allow(clippy::too_many_arguments)]
async fn csv_response(
    pool: SqlitePool,
    stall: std::time::Duration,
    actor_id: i64,
    method: Method,
    count_only: bool,
    e: ExportQuery,
    secret: Option<Vec<u8>>,
    filename: String,
) -> ApiResult<Response> {
    let rows = db::export::count(&pool, &e).await?;
    if count_only {
        return Ok(Json(serde_json::json!({"rows": rows})).into_response());
    }
    let h = headers("text/csv; charset=utf-8", &filename, rows);
    if method == Method::HEAD {
        return Ok((h, Body::empty()).into_response());
    }
    // Who took which data, and how much of it.
    db::audit::event(
        &pool,
        Some(actor_id),
        "export",
        "export",
        &filename,
        Some(&serde_json::json!({"rows": rows, "study_export": e.study_export})),
    )
    .await?;
    let body = spawn_body(stall, move |mut sink: Sink| async move {
        let columns = e.entity.columns();
        csv_record(sink.buf(), columns.iter().map(|c| Some(*c)));
        let mut q = QueryBuilder::<Sqlite>::new("");
        db::export::push_query(&mut q, &e, false);
        let mut stream = q.build().fetch(&pool);
        let width = columns.len();
        loop {
            let row = match stream.try_next().await {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(err) => {
                    drop(stream);
                    sink.fail(anyhow::Error::new(err).context("failed to read an export row"))
                        .await;
                    return;
                }
            };
            let mut fields: Vec<Option<String>> = Vec::with_capacity(width);
            for i in 0..width {
                fields.push(row.try_get::<Option<String>, _>(i).unwrap_or(None));
            }
            if let (Some(secret), Some(Some(user))) = (&secret, fields.first()) {
                fields[0] = Some(crate::export::pseudonym::participant_id(secret, user));
            }
            csv_record(sink.buf(), fields.iter().map(|f| f.as_deref()));
            if !sink.maybe_flush().await {
                return;
            }
        }
        drop(stream);
        sink.flush().await;
    });
    Ok((h, body).into_response())
}

#[utoipa::path(get, path = "/api/v1/exports/{file}", tag = "exports",
    params(("file" = String, Path, description = "`trials.csv`, `judgments.csv`, `responses.csv` or `sessions.csv`"),
           crate::analytics::filter::AnalyticsParams),
    description = "Tidy CSV of one entity, scoped to the actor (researchers: pseudonyms), filtered like analytics. Streamed: no Content-Length; `X-Total-Rows` gives the row count; HEAD or `count_only=true` gives only the count.",
    responses((status = 200, description = "text/csv", content_type = "text/csv"), (status = 400, body = crate::api::error::ErrorBody),
              (status = 401, body = crate::api::error::ErrorBody), (status = 404, body = crate::api::error::ErrorBody)))]
pub async fn entity_csv(
    State(state): State<AppState>,
    actor: Actor,
    method: Method,
    ApiPath(file): ApiPath<String>,
    RawQuery(raw): RawQuery,
) -> ApiResult<Response> {
    let entity = entity_of(&file, false)?;
    let (p, filter, scope) = prepare(&state.db, &actor, raw).await?;
    let count_only = flag("count_only", &p.count_only, false)?;
    let e = ExportQuery {
        entity,
        scope,
        filter,
        study_export: false,
    };
    csv_response(
        state.db.clone(),
        state.http.export_stall,
        actor.user_id,
        method,
        count_only,
        e,
        None,
        file,
    )
    .await
}

#[utoipa::path(get, path = "/api/v1/exports/studies/{id}/{file}", tag = "exports",
    params(("id" = i64, Path, description = "Study id"),
           ("file" = String, Path, description = "`participants.csv`, `trials.csv`, `judgments.csv`, `responses.csv` or `sessions.csv`"),
           crate::analytics::filter::AnalyticsParams),
    description = "De-identified study export (the study's researchers and admins): participant = `S-` + HMAC-SHA256 with the study's server-side secret; only participants with current consent, only the study's sites; no names, e-mails or user ids.",
    responses((status = 200, description = "text/csv", content_type = "text/csv"), (status = 400, body = crate::api::error::ErrorBody),
              (status = 403, body = crate::api::error::ErrorBody), (status = 404, body = crate::api::error::ErrorBody)))]
pub async fn study_csv(
    State(state): State<AppState>,
    actor: Actor,
    method: Method,
    ApiPath((study_id, file)): ApiPath<(i64, String)>,
    RawQuery(raw): RawQuery,
) -> ApiResult<Response> {
    let entity = entity_of(&file, true)?;
    let (p, mut filter, scope) = prepare(&state.db, &actor, raw).await?;
    if filter.study_id.is_some_and(|s| s != study_id) {
        return Err(bad_param("study", "the path names the study already"));
    }
    if !db::analytics::visible_study(&state.db, &scope, study_id).await? {
        return Err(ApiError::not_found("study"));
    }
    let is_researcher = db::studies::is_researcher(&state.db, study_id, actor.user_id).await?;
    authorize(&actor, Action::ExportStudy { is_researcher })?;
    let count_only = flag("count_only", &p.count_only, false)?;
    filter.study_id = Some(study_id);
    let secret = db::export::study_secret(&state.db, study_id).await?;
    let e = ExportQuery {
        entity,
        scope,
        filter,
        study_export: true,
    };
    let filename = format!("study-{study_id}-{file}");
    csv_response(
        state.db.clone(),
        state.http.export_stall,
        actor.user_id,
        method,
        count_only,
        e,
        Some(secret),
        filename,
    )
    .await
}

#[utoipa::path(get, path = "/api/v1/exports/trials/{id}/trace.csv", tag = "exports",
    params(("id" = String, Path, description = "Trial id (UUID)")),
    description = "The trial's full-rate trace as CSV (tick, t_s, angle_deg, velocity_dps, torque_desired_nm, torque_user_nm, torque_estimated_nm, motor_current_a, phase). 409 while the trial belongs to the reader's open blind test.",
    responses((status = 200, description = "text/csv", content_type = "text/csv"), (status = 404, body = crate::api::error::ErrorBody),
              (status = 409, body = crate::api::error::ErrorBody)))]
pub async fn trace_csv(
    State(state): State<AppState>,
    actor: Actor,
    method: Method,
    ApiPath(id): ApiPath<uuid::Uuid>,
) -> ApiResult<Response> {
    let id = id.to_string();
    let trace = crate::api::trials::readable_trace(&state, &actor, &id).await?;
    let h = headers(
        "text/csv; charset=utf-8",
        &format!("trace-{id}.csv"),
        trace.len() as i64,
    );
    if method == Method::HEAD {
        return Ok((h, Body::empty()).into_response());
    }
    let body = spawn_body(state.http.export_stall, move |mut sink: Sink| async move {
        csv_record(
            sink.buf(),
            crate::export::trace::HEADER.iter().map(|c| Some(*c)),
        );
        let mut i = 0;
        while i < trace.len() {
            let end = (i + 1000).min(trace.len());
            crate::export::trace::write_rows(sink.buf(), &trace, i..end);
            i = end;
            if !sink.maybe_flush().await {
                return;
            }
        }
        sink.flush().await;
    });
    Ok((h, body).into_response())
}

/// The `homePage` of actor accounts: this server as the client reached it.
fn home_page(headers: &HeaderMap) -> String {
    let host = headers
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .filter(|h| {
            !h.is_empty()
                && h.bytes().all(|b| {
                    b.is_ascii_alphanumeric() || matches!(b, b'.' | b'-' | b':' | b'[' | b']')
                })
        })
        .unwrap_or("localhost");
    let scheme = headers
        .get("x-forwarded-proto")
        .and_then(|v| v.to_str().ok())
        .filter(|p| *p == "https")
        .unwrap_or("http");
    format!("{scheme}://{host}")
}

#[utoipa::path(get, path = "/api/v1/exports/xapi.json", tag = "exports", params(crate::analytics::filter::AnalyticsParams),
    description = "xAPI 1.0.3 statements (a JSON array, streamed): trials as attempted/passed/failed, questionnaire answers as answered; actor = account {homePage, name} (user id, or pseudonym for researchers). `X-Total-Rows` = statements.",
    responses((status = 200, description = "application/json array of xAPI statements"), (status = 400, body = crate::api::error::ErrorBody),
              (status = 401, body = crate::api::error::ErrorBody), (status = 404, body = crate::api::error::ErrorBody)))]
pub async fn xapi(
    State(state): State<AppState>,
    actor: Actor,
    method: Method,
    req_headers: HeaderMap,
    RawQuery(raw): RawQuery,
) -> ApiResult<Response> {
    let (p, filter, scope) = prepare(&state.db, &actor, raw).await?;
    let count_only = flag("count_only", &p.count_only, false)?;
    let count = |answers: bool| {
        let mut q = QueryBuilder::<Sqlite>::new("SELECT COUNT(*) FROM (");
        if answers {
            db::export::push_xapi_answers(&mut q, &scope, &filter);
        } else {
            db::export::push_xapi_trials(&mut q, &scope, &filter);
        }
        q.push(")");
        q
    };
    let trials: i64 = count(false)
        .build_query_scalar()
        .fetch_one(&state.db)
        .await?;
    let answers: i64 = count(true)
        .build_query_scalar()
        .fetch_one(&state.db)
        .await?;
    let rows = trials + answers;
    if count_only {
        return Ok(Json(serde_json::json!({"rows": rows})).into_response());
    }
    let h = headers("application/json", "xapi-statements.json", rows);
    if method == Method::HEAD {
        return Ok((h, Body::empty()).into_response());
    }
    let home = home_page(&req_headers);
    let pool = state.db.clone();
    let body = spawn_body(state.http.export_stall, move |mut sink: Sink| async move {
        sink.buf().push('[');
        let mut first = true;
        let mut emit = |sink: &mut Sink, v: serde_json::Value| {
            if !first {
                sink.buf().push(',');
            }
            first = false;
            sink.buf().push('\n');
            sink.buf().push_str(&v.to_string());
        };
        let mut q = QueryBuilder::<Sqlite>::new("");
        db::export::push_xapi_trials(&mut q, &scope, &filter);
        q.push(" ORDER BY t.started_at_ms, t.id");
        let mut stream = q.build().fetch(&pool);
        loop {
            match stream.try_next().await {
                Ok(Some(r)) => {
                    let participant: String = r.try_get(0).unwrap_or_default();
                    let trial_id: String = r.try_get(1).unwrap_or_default();
                    let session: Option<String> = r.try_get(2).unwrap_or(None);
                    let mode: Option<String> = r.try_get(3).unwrap_or(None);
                    let condition: String = r.try_get(4).unwrap_or_default();
                    let judgment: Option<String> = r.try_get(5).unwrap_or(None);
                    let outcome: Option<String> = r.try_get(6).unwrap_or(None);
                    let started: i64 = r.try_get(7).unwrap_or(0);
                    let ended: Option<i64> = r.try_get(8).unwrap_or(None);
                    emit(
                        &mut sink,
                        trial_statement(
                            &home,
                            &TrialFacts {
                                participant: &participant,
                                trial_id: &trial_id,
                                session_id: session.as_deref(),
                                mode: mode.as_deref(),
                                condition: &condition,
                                judgment: judgment.as_deref(),
                                outcome: outcome.as_deref(),
                                started_at_ms: started,
                                ended_at_ms: ended,
                            },
                        ),
                    );
                    if !sink.maybe_flush().await {
                        return;
                    }
                }
                Ok(None) => break,
                Err(err) => {
                    drop(stream);
                    sink.fail(anyhow::Error::new(err).context("failed to read a trial for xAPI"))
                        .await;
                    return;
                }
            }
        }
        drop(stream);
        let mut q = QueryBuilder::<Sqlite>::new("");
        db::export::push_xapi_answers(&mut q, &scope, &filter);
        q.push(" ORDER BY r.id, it.position");
        let mut stream = q.build().fetch(&pool);
        loop {
            match stream.try_next().await {
                Ok(Some(r)) => {
                    let participant: String = r.try_get(0).unwrap_or_default();
                    let instrument: String = r.try_get(3).unwrap_or_default();
                    let item: String = r.try_get(5).unwrap_or_default();
                    let prompt: String = r.try_get(6).unwrap_or_default();
                    let session: Option<String> = r.try_get(10).unwrap_or(None);
                    let facts = AnswerFacts {
                        participant: &participant,
                        answer_key: format!(
                            "{}:{}",
                            r.try_get::<i64, _>(1).unwrap_or(0),
                            r.try_get::<i64, _>(2).unwrap_or(0)
                        ),
                        instrument: &instrument,
                        version: r.try_get(4).unwrap_or(1),
                        item: &item,
                        prompt: &prompt,
                        score: r.try_get(7).unwrap_or(0),
                        scale_min: r.try_get(8).unwrap_or(1),
                        scale_max: r.try_get(9).unwrap_or(5),
                        session_id: session.as_deref(),
                        submitted_at_ms: r.try_get(11).unwrap_or(0),
                    };
                    emit(&mut sink, answer_statement(&home, &facts));
                    if !sink.maybe_flush().await {
                        return;
                    }
                }
                Ok(None) => break,
                Err(err) => {
                    drop(stream);
                    sink.fail(anyhow::Error::new(err).context("failed to read an answer for xAPI"))
                        .await;
                    return;
                }
            }
        }
        drop(stream);
        sink.buf().push_str("\n]\n");
        sink.flush().await;
    });
    Ok((h, body).into_response())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The web app lists `protocol::api::STUDY_EXPORT_FILES`; each must be served, and
    /// together they must be every entity a study export has.
    #[test]
    fn the_study_files_the_web_app_lists_are_the_ones_served() {
        let listed: Vec<Entity> = protocol::api::STUDY_EXPORT_FILES
            .iter()
            .map(|f| entity_of(f, true).unwrap_or_else(|_| panic!("{f} is not served")))
            .collect();
        for e in [
            Entity::Participants,
            Entity::Trials,
            Entity::Judgments,
            Entity::Responses,
            Entity::Sessions,
        ] {
            assert!(listed.contains(&e), "{e:?} is not listed");
        }
        assert_eq!(listed.len(), 5);
        assert!(entity_of("participants.csv", false).is_err());
    }
}
