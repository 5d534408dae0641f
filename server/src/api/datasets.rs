//! `/api/v1/studies/{id}/datasets` and `/api/v1/datasets/{id}`: recording datasets (pvrm,
//! issue 20) uploaded to a study as a zip, analysed in the background, their tables, plotting
//! series, and the parameter set made from them.
//!
//! An upload is the raw body with `Content-Type: application/zip` and `?file_name=`, at most
//! `datasets::MAX_UPLOAD_BYTES`. It is read and validated before anything is stored: a zip
//! the guard refuses (not a zip, a zip bomb, a path leaving the dataset) or a file the
//! recording format refuses answers 422 naming the entry (and the line), and leaves no row.

use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery, ZipBody};
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::datasets::{self, zip_guard};
use crate::db;
use crate::db::parameter_sets::ParameterSet;
use crate::domain::Code;
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use protocol::api::{
    CreateDatasetParameterSet, DatasetStatus, DatasetSummary, DatasetTrialSeries, DatasetView,
};
use serde::Deserialize;
use std::sync::atomic::{AtomicU64, Ordering};
use utoipa::IntoParams;

/// Uploads refused (zip guard or recording format), for the log's running count.
static REFUSED: AtomicU64 = AtomicU64::new(0);

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct UploadQuery {
    /// The uploaded file's name, as the researcher knows it (default `dataset.zip`).
    pub file_name: Option<String>,
}

/// The study, if the actor may use its datasets (404 outside the scope, 403 inside it).
async fn study_for_datasets(state: &AppState, actor: &Actor, study_id: i64) -> ApiResult<()> {
    db::studies::get(&state.db, &actor.scope(), study_id)
        .await?
        .ok_or_else(|| ApiError::not_found("study"))?;
    let is_researcher = db::studies::is_researcher(&state.db, study_id, actor.user_id).await?;
    authorize(actor, Action::UseDataset { is_researcher })?;
    Ok(())
}

/// The dataset, if the actor may use it.
async fn dataset_for(state: &AppState, actor: &Actor, id: i64) -> ApiResult<DatasetSummary> {
    let d = db::datasets::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::not_found("dataset"))?;
    study_for_datasets(state, actor, d.study_id).await?;
    Ok(d)
}

fn refused(file_name: &str, e: ApiError) -> ApiError {
    let n = REFUSED.fetch_add(1, Ordering::Relaxed) + 1;
    tracing::warn!(file_name, refused_total = n, reason = %e.message, "a dataset upload was refused");
    e
}

#[utoipa::path(post, path = "/api/v1/studies/{id}/datasets", tag = "datasets",
    params(("id" = i64, Path), UploadQuery),
    request_body(content = Vec<u8>, content_type = "application/zip", description = "A zip of the dataset directory (at most 256 MiB)"),
    responses((status = 202, body = DatasetSummary), (status = 403, body = super::error::ErrorBody),
        (status = 413, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn upload(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(study_id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<UploadQuery>,
    ZipBody(body): ZipBody,
) -> ApiResult<(StatusCode, Json<DatasetSummary>)> {
    study_for_datasets(&state, &actor, study_id).await?;
    let file_name = q.file_name.unwrap_or_else(|| "dataset.zip".to_owned());
    let file_name = file_name.trim();
    if file_name.is_empty() || file_name.len() > 200 || file_name.chars().any(char::is_control) {
        return Err(ApiError::invalid(
            "file_name",
            "1–200 characters without control characters",
        ));
    }
    let size_bytes = body.len() as i64;
    // Inflating and parsing take CPU time: off the async workers.
    let limits = state.datasets;
    let parsed = tokio::task::spawn_blocking(move || {
        let limits = limits.zip;
        let files = zip_guard::read_zip(&body, &limits).map_err(Refusal::Zip)?;
        pvrm::Dataset::from_files(files, &datasets::pvrm_limits(&limits)).map_err(Refusal::Input)
    })
    .await
    .map_err(|e| {
        ApiError::internal(anyhow::Error::new(e).context("the upload's parser panicked"))
    })?;
    let dataset = match parsed {
        Ok(d) => d,
        Err(Refusal::Zip(e)) => {
            let field = e.entry().map_or_else(|| "body".to_owned(), str::to_owned);
            return Err(refused(
                file_name,
                ApiError::new(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "invalid_dataset",
                    e.to_string(),
                )
                .with_field(field),
            ));
        }
        Err(Refusal::Input(e)) => {
            // The field names the file and, where known, the line: `S001/fast-biceps-1/ft.csv:412`.
            let field = match e.line {
                Some(l) => format!("{}:{l}", e.file),
                None => e.file.clone(),
            };
            return Err(refused(
                file_name,
                ApiError::new(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "invalid_dataset",
                    e.to_string(),
                )
                .with_field(field),
            ));
        }
    };
    let mut tx = db::begin_write(&state.db).await?;
    let id = db::datasets::create(
        &mut tx,
        study_id,
        actor.user_id,
        file_name,
        &dataset.sha256,
        size_bytes,
        dataset.subjects.len() as i64,
    )
    .await?;
    tx.commit().await?;
    tokio::spawn(datasets::job::run(
        state.db.clone(),
        id,
        dataset,
        limits.time_limit,
    ));
    let summary = db::datasets::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::internal(anyhow::anyhow!("a new dataset was not found")))?;
    Ok((StatusCode::ACCEPTED, Json(summary)))
}

enum Refusal {
    Zip(zip_guard::ZipRefusal),
    Input(pvrm::InputError),
}

#[utoipa::path(get, path = "/api/v1/studies/{id}/datasets", tag = "datasets", params(("id" = i64, Path)),
    responses((status = 200, body = [DatasetSummary]), (status = 403, body = super::error::ErrorBody), (status = 404, body = super::error::ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(study_id): ApiPath<i64>,
) -> ApiResult<Json<Vec<DatasetSummary>>> {
    study_for_datasets(&state, &actor, study_id).await?;
    Ok(Json(
        db::datasets::list(&state.db, &actor.scope(), study_id).await?,
    ))
}

#[utoipa::path(get, path = "/api/v1/datasets/{id}", tag = "datasets", params(("id" = i64, Path)),
    responses((status = 200, body = DatasetView), (status = 403, body = super::error::ErrorBody), (status = 404, body = super::error::ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<DatasetView>> {
    let dataset = dataset_for(&state, &actor, id).await?;
    let result = if dataset.status == DatasetStatus::Done {
        db::datasets::result(&state.db, id).await?
    } else {
        None
    };
    Ok(Json(DatasetView { dataset, result }))
}

#[utoipa::path(get, path = "/api/v1/datasets/{id}/trials/{n}/series", tag = "datasets", params(("id" = i64, Path), ("n" = i64, Path)),
    responses((status = 200, body = DatasetTrialSeries), (status = 404, body = super::error::ErrorBody)))]
pub async fn series(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath((id, n)): ApiPath<(i64, i64)>,
) -> ApiResult<Json<DatasetTrialSeries>> {
    dataset_for(&state, &actor, id).await?;
    db::datasets::series(&state.db, id, n)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("trial series").with_field("n"))
}

#[utoipa::path(post, path = "/api/v1/datasets/{id}/parameter-set", tag = "datasets", params(("id" = i64, Path)),
    request_body = CreateDatasetParameterSet,
    description = "The next version of the named arm behaviour set, made from the dataset's per-level result by `pvrm::parameter_set_version` on the gateway's `arm-default` (the spasticity arrays from the per-level means; provenance in its comments and description). Devices receive its text when it is selected.",
    responses((status = 201, body = ParameterSet), (status = 403, body = super::error::ErrorBody), (status = 404, body = super::error::ErrorBody),
        (status = 409, body = super::error::ErrorBody), (status = 422, body = super::error::ErrorBody)))]
pub async fn create_parameter_set(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<CreateDatasetParameterSet>,
) -> ApiResult<(StatusCode, Json<ParameterSet>)> {
    let dataset = dataset_for(&state, &actor, id).await?;
    // A set is a code (a–z, 0–9, `-`, `_`) the gateway can carry: at most 40 characters.
    let name = Code::parse(req.name.trim()).map_err(|e| ApiError::invalid("name", e.0))?;
    if name.as_str().len() > 40 {
        return Err(ApiError::invalid("name", "must be at most 40 characters"));
    }
    if dataset.status != DatasetStatus::Done {
        return Err(ApiError::conflict(
            "status",
            format!(
                "the dataset's analysis is {}; a set is made from a finished one",
                dataset.status.as_str()
            ),
        ));
    }
    let levels = db::datasets::levels(&state.db, id)
        .await?
        .ok_or_else(|| ApiError::conflict("status", "the dataset has no stored result"))?;
    let input: pvrm::LevelsInput = serde_json::from_str(&levels).map_err(|e| {
        ApiError::internal(anyhow::Error::new(e).context("failed to read a dataset's levels"))
    })?;
    let mut tx = db::begin_write(&state.db).await?;
    let version = db::parameter_sets::next_version(&mut tx, name.as_str()).await?;
    let version = u32::try_from(version)
        .map_err(|_| ApiError::conflict("name", "the set has too many versions"))?;
    let text = pvrm::parameter_set_version(&input, name.as_str(), version, pvrm::ARM_DEFAULT)
        .map_err(|e| match e {
            pvrm::ParamsError::Name(_) => ApiError::invalid("name", e.to_string()),
            pvrm::ParamsError::NoLevels => ApiError::conflict("dataset", e.to_string()),
            other => ApiError::internal(
                anyhow::Error::new(other).context("failed to make a parameter set"),
            ),
        })?;
    let params = set_params(&text)
        .map_err(|e| ApiError::internal(e.context("the made parameter set does not read back")))?;
    let description = params
        .get("description")
        .and_then(|d| d.as_str())
        .map(str::to_owned);
    let set = db::parameter_sets::insert(
        &mut tx,
        db::parameter_sets::NewSet {
            name: name.as_str(),
            version: i64::from(version),
            trainer: protocol::TrainerKind::Arm.as_str(),
            params: &params,
            description: description.as_deref(),
            gateway_toml: Some(&text),
            source_dataset_id: Some(id),
        },
        actor.user_id,
    )
    .await?;
    tx.commit().await?;
    tracing::info!(dataset = id, set = %set.label, "parameter set made from a dataset");
    Ok((StatusCode::CREATED, Json(set)))
}

/// The set's text as the JSON the server stores for every set (its tables and numbers).
fn set_params(text: &str) -> anyhow::Result<serde_json::Value> {
    let table: toml::Table = toml::from_str(text)?;
    Ok(serde_json::to_value(table)?)
}
