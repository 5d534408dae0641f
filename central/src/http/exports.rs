//! Pooled study exports: the site study exports' tidy CSVs over every site (a `site` column
//! added), and the xAPI statements of the study's trials and answers, written by the same code
//! as a site's (`export_format`). Filters as for analytics (`site=`, `parameter_set=`,
//! `exclude=`). The file is built in memory: central's exports are of de-identified rows of one
//! study, tens of MB at the research's scale (see ARCHITECTURE.md on what would stream).

use super::HttpState;
use super::analytics::readable;
use super::auth::Reader;
use super::error::{ApiError, ApiResult};
use super::query::Params;
use crate::reads::{self, Export};
use axum::extract::{Path, RawQuery, State};
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use export_format::csv::csv_record;
use export_format::xapi::{AnswerFacts, TrialFacts, answer_statement, trial_statement};

fn file_response(content_type: &'static str, filename: &str, body: String) -> ApiResult<Response> {
    let mut r = body.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    h.insert(
        header::CONTENT_DISPOSITION,
        HeaderValue::from_str(&format!("attachment; filename=\"{filename}\""))
            .map_err(ApiError::internal)?,
    );
    Ok(r)
}

fn ms_of(rfc3339: Option<&str>) -> Option<i64> {
    let t = time::OffsetDateTime::parse(rfc3339?, &time::format_description::well_known::Rfc3339)
        .ok()?;
    i64::try_from(t.unix_timestamp_nanos() / 1_000_000).ok()
}

pub async fn export(
    State(state): State<HttpState>,
    Reader(r): Reader,
    Path((id, file)): Path<(String, String)>,
    RawQuery(raw): RawQuery,
) -> ApiResult<Response> {
    let study = readable(&state, &r, &id).await?;
    let p = Params::parse(raw.as_deref())?;
    let sites = reads::study_sites(&state.pool, study).await?;
    let f = p.pool(study, &sites)?;
    let filename = format!("central-study-{study}-{file}");
    if file == "xapi.json" {
        return file_response("application/json", &filename, xapi(&state, &f).await?);
    }
    let what =
        Export::parse(&file).ok_or_else(|| ApiError::not_found("export").with_field("file"))?;
    let rows = reads::export(&state.pool, &f, what).await?;
    let mut out = String::new();
    csv_record(&mut out, what.columns().iter().map(|c| Some(*c)));
    for row in &rows {
        csv_record(&mut out, row.iter().map(Option::as_deref));
    }
    file_response("text/csv; charset=utf-8", &filename, out)
}

/// The statements of the pooled trials and questionnaire answers, as one JSON array. The
/// actor is the study pseudonym under the study's home page at central.
async fn xapi(state: &HttpState, f: &reads::Pool) -> ApiResult<String> {
    let home = format!(
        "{}/studies/{}",
        state.public_url.trim_end_matches('/'),
        f.study
    );
    let mut statements = Vec::new();
    let col = |name: &str, what: Export| what.columns().iter().position(|c| *c == name);
    let trials = reads::export(&state.pool, f, Export::Trials).await?;
    let judgments = reads::export(&state.pool, f, Export::Judgments).await?;
    let (jt, jj) = (
        col("trial_id", Export::Judgments),
        col("judgment", Export::Judgments),
    );
    let judged: std::collections::HashMap<&str, &str> = judgments
        .iter()
        .filter_map(|row| Some((row.get(jt?)?.as_deref()?, row.get(jj?)?.as_deref()?)))
        .collect();
    let t = |row: &Vec<Option<String>>, name: &str| -> Option<String> {
        row.get(col(name, Export::Trials)?)?.clone()
    };
    for row in &trials {
        let (Some(participant), Some(trial_id), Some(condition)) = (
            t(row, "participant"),
            t(row, "trial_id"),
            t(row, "condition"),
        ) else {
            continue;
        };
        let (session, mode, outcome) = (t(row, "session_id"), t(row, "mode"), t(row, "outcome"));
        let facts = TrialFacts {
            participant: &participant,
            trial_id: &trial_id,
            session_id: session.as_deref(),
            mode: mode.as_deref(),
            condition: &condition,
            judgment: judged.get(trial_id.as_str()).copied(),
            outcome: outcome.as_deref(),
            started_at_ms: ms_of(t(row, "started_at").as_deref()).unwrap_or(0),
            ended_at_ms: ms_of(t(row, "ended_at").as_deref()),
        };
        statements.push(trial_statement(&home, &facts));
    }
    let answers = reads::export(&state.pool, f, Export::Responses).await?;
    let a = |row: &Vec<Option<String>>, name: &str| -> Option<String> {
        row.get(col(name, Export::Responses)?)?.clone()
    };
    let scales = reads::scales(&state.pool, f.study).await?;
    for row in &answers {
        let (Some(participant), Some(site), Some(submission), Some(instrument), Some(item)) = (
            a(row, "participant"),
            a(row, "site"),
            a(row, "submission_id"),
            a(row, "instrument"),
            a(row, "item"),
        ) else {
            continue;
        };
        let version: i64 = a(row, "instrument_version")
            .and_then(|v| v.parse().ok())
            .unwrap_or(1);
        let (lo, hi) = scales
            .get(&(site.clone(), submission.clone()))
            .copied()
            .unwrap_or((1, 5));
        let session = a(row, "session_id");
        let facts = AnswerFacts {
            participant: &participant,
            answer_key: format!("{site}:{submission}:{item}"),
            instrument: &instrument,
            version,
            item: &item,
            // Central has the item's code, not its wording (the instrument stays at its site).
            prompt: &item,
            score: a(row, "score").and_then(|v| v.parse().ok()).unwrap_or(0),
            scale_min: lo,
            scale_max: hi,
            session_id: session.as_deref(),
            submitted_at_ms: ms_of(a(row, "submitted_at").as_deref()).unwrap_or(0),
        };
        statements.push(answer_statement(&home, &facts));
    }
    serde_json::to_string(&statements).map_err(ApiError::internal)
}
