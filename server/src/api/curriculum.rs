//! `/api/v1/curriculum` and `/api/v1/cohorts/{id}/curriculum`: modules with prerequisites and
//! mastery criteria, progress per trainee and per cohort, and instructors' per-cohort edits of
//! the criteria.

use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::curriculum::{self, CriterionProgress, ModuleProgress, ModuleStatus, Rule};
use crate::db;
use crate::db::curriculum::{Criterion, DEFAULT_COHORT, Module};
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

#[derive(Debug, Serialize, ToSchema)]
pub struct Curriculum {
    pub modules: Vec<Module>,
    pub criteria: Vec<Criterion>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct CurriculumQuery {
    /// Show the criteria in effect for this cohort (default: the defaults).
    pub cohort: Option<i64>,
}

/// A cohort the actor may see (404 otherwise, naming `field`).
async fn visible_cohort(
    state: &AppState,
    actor: &Actor,
    id: i64,
    field: &str,
) -> ApiResult<db::cohorts::Cohort> {
    db::cohorts::get(&state.db, &actor.scope(), id)
        .await?
        .ok_or_else(|| ApiError::not_found("cohort").with_field(field))
}

/// A cohort the actor may manage (its instructor, or an admin).
async fn managed_cohort(
    state: &AppState,
    actor: &Actor,
    id: i64,
) -> ApiResult<db::cohorts::Cohort> {
    let cohort = visible_cohort(state, actor, id, "id").await?;
    authorize(
        actor,
        Action::ManageCohort {
            instructor_id: cohort.instructor_id,
            site_id: cohort.site_id,
        },
    )?;
    Ok(cohort)
}

#[utoipa::path(get, path = "/api/v1/curriculum", tag = "curriculum", params(CurriculumQuery),
    responses((status = 200, body = Curriculum), (status = 404, body = super::error::ErrorBody)))]
pub async fn modules(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<CurriculumQuery>,
) -> ApiResult<Json<Curriculum>> {
    let cohort = match q.cohort {
        Some(id) => visible_cohort(&state, &actor, id, "cohort").await?.id,
        None => DEFAULT_COHORT,
    };
    let (modules, criteria) = db::curriculum::catalog(&state.db, cohort).await?;
    Ok(Json(Curriculum { modules, criteria }))
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ProgressQuery {
    /// Whose progress (default: the actor's).
    pub user: Option<i64>,
    /// Under which cohort's criteria (default: the trainee's first cohort, else the defaults).
    pub cohort: Option<i64>,
}

/// One criterion's progress with its module's status.
#[derive(Debug, Serialize, ToSchema)]
pub struct ProgressRow {
    #[serde(flatten)]
    #[schema(inline)]
    pub progress: CriterionProgress,
    pub module_status: ModuleStatus,
}

fn rows(
    model: &[curriculum::Module],
    progress: Vec<CriterionProgress>,
) -> (Vec<ModuleProgress>, Vec<ProgressRow>) {
    let modules = curriculum::statuses(model, &progress);
    let rows = progress
        .into_iter()
        .map(|p| {
            let module_status = modules
                .iter()
                .find(|m| m.module == p.module)
                .map_or(ModuleStatus::InProgress, |m| m.status);
            ProgressRow {
                progress: p,
                module_status,
            }
        })
        .collect();
    (modules, rows)
}

#[utoipa::path(get, path = "/api/v1/curriculum/progress", tag = "curriculum", params(ProgressQuery),
    responses((status = 200, body = [ProgressRow]), (status = 404, body = super::error::ErrorBody)))]
pub async fn progress(
    State(state): State<AppState>,
    actor: Actor,
    ApiQuery(q): ApiQuery<ProgressQuery>,
) -> ApiResult<Json<Vec<ProgressRow>>> {
    let user = q.user.unwrap_or(actor.user_id);
    if user != actor.user_id && !db::users::trainee_visible(&state.db, &actor.scope(), user).await?
    {
        return Err(ApiError::not_found("user").with_field("user"));
    }
    let cohort = match q.cohort {
        Some(id) => visible_cohort(&state, &actor, id, "cohort").await?.id,
        None => db::curriculum::home_cohort(&state.db, user).await?,
    };
    let model = db::curriculum::model(&state.db, cohort).await?;
    let progress = db::curriculum::progress(&state.db, user, cohort).await?;
    Ok(Json(rows(&model, progress).1))
}

#[derive(Debug, Serialize, ToSchema)]
pub struct TraineeProgress {
    pub user_id: i64,
    pub modules: Vec<ModuleProgress>,
    pub criteria: Vec<CriterionProgress>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct ModuleSummary {
    pub module: String,
    /// Members who mastered the module.
    pub mastered: usize,
    pub members: usize,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct CohortProgress {
    pub cohort_id: i64,
    pub criteria: Vec<Criterion>,
    pub modules: Vec<ModuleSummary>,
    pub trainees: Vec<TraineeProgress>,
}

#[utoipa::path(get, path = "/api/v1/cohorts/{id}/curriculum/progress", tag = "curriculum", params(("id" = i64, Path)),
    responses((status = 200, body = CohortProgress), (status = 403, body = super::error::ErrorBody), (status = 404, body = super::error::ErrorBody)))]
pub async fn cohort_progress(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<CohortProgress>> {
    let cohort = managed_cohort(&state, &actor, id).await?;
    let model = db::curriculum::model(&state.db, cohort.id).await?;
    let (_, criteria) = db::curriculum::catalog(&state.db, cohort.id).await?;
    let all = db::curriculum::cohort_progress(&state.db, cohort.id).await?;
    let trainees: Vec<TraineeProgress> = all
        .into_iter()
        .map(|(user_id, progress)| {
            let modules = curriculum::statuses(&model, &progress);
            TraineeProgress {
                user_id,
                modules,
                criteria: progress,
            }
        })
        .collect();
    let modules = model
        .iter()
        .map(|m| ModuleSummary {
            module: m.code.clone(),
            mastered: trainees
                .iter()
                .filter(|t| {
                    t.modules
                        .iter()
                        .any(|x| x.module == m.code && x.status == ModuleStatus::Mastered)
                })
                .count(),
            members: trainees.len(),
        })
        .collect();
    Ok(Json(CohortProgress {
        cohort_id: cohort.id,
        criteria,
        modules,
        trainees,
    }))
}

/// 400 naming the field, the editor's answer to parameters it cannot accept.
fn invalid(field: &str, message: impl Into<String>) -> ApiError {
    ApiError::new(StatusCode::BAD_REQUEST, "invalid_field", message).with_field(field)
}

#[utoipa::path(put, path = "/api/v1/cohorts/{id}/curriculum/criteria/{criterion}", tag = "curriculum",
    params(("id" = i64, Path), ("criterion" = String, Path, description = "the criterion's code, e.g. `dtr-blind`")),
    request_body(content = Object, description = "the rule's parameters, every one required: \
        sustained_clonus {configurations, max_attempts, sessions}; blind_test {items, min_correct}; \
        classification {items, min_accuracy_pct}; severity_separation {window, min_pct}"),
    responses((status = 200, body = Criterion), (status = 400, body = super::error::ErrorBody),
              (status = 403, body = super::error::ErrorBody), (status = 404, body = super::error::ErrorBody)))]
pub async fn set_criterion(
    State(state): State<AppState>,
    actor: Actor,
    ApiPath((id, code)): ApiPath<(i64, String)>,
    ApiJson(body): ApiJson<serde_json::Value>,
) -> ApiResult<Json<Criterion>> {
    let cohort = managed_cohort(&state, &actor, id).await?;
    let (criterion_id, kind) = db::curriculum::criterion_kind(&state.db, &code)
        .await?
        .ok_or_else(|| ApiError::not_found("criterion").with_field("criterion"))?;
    let rule = Rule::parse(&kind, &body).map_err(|e| invalid(&e.field, e.message))?;
    let mut tx = db::begin_write(&state.db).await?;
    db::curriculum::set_cohort_rule(&mut tx, cohort.id, criterion_id, &rule, actor.user_id).await?;
    tx.commit().await?;
    db::curriculum::recompute_cohort(&state.db, cohort.id).await?;
    let (_, criteria) = db::curriculum::catalog(&state.db, cohort.id).await?;
    criteria
        .into_iter()
        .find(|c| c.id == criterion_id)
        .map(Json)
        .ok_or_else(|| ApiError::not_found("criterion").with_field("criterion"))
}
