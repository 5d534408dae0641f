//! `GET /api/v1/analytics/…`: classification, reflex, clonus, Likert, t-test and learning
//! curves. Every endpoint takes the filters of [`AnalyticsParams`] and reads only what the
//! actor's scope allows (students their own records, instructors their cohorts', researchers
//! their studies' consenting participants by pseudonym, admins all).

use crate::analytics::breakdown::Demographics;
use crate::analytics::classification::{self, ClassificationReport, JudgedItem, ReflexReport};
use crate::analytics::clonus::{self, ClonusReport};
use crate::analytics::curves::{self, LearningCurves, SessionPoint};
use crate::analytics::filter::{AnalyticsParams, Filter, flag, parse_query};
use crate::analytics::likert::{self, LikertReport, RawRow, Sums};
use crate::analytics::stats::{Alternative, WelchOutcome, welch_from_summaries};
use crate::api::error::{ApiError, ApiResult};
use crate::auth::Actor;
use crate::db;
use crate::db::Scope;
use crate::state::AppState;
use axum::Json;
use axum::extract::{RawQuery, State};
use protocol::ConditionId;
use serde::Serialize;
use sqlx::SqlitePool;
use utoipa::ToSchema;

/// 400 `invalid_parameter` naming `field`.
pub fn bad_param(field: &str, message: impl Into<String>) -> ApiError {
    crate::analytics::filter::bad_param(field, message).into()
}

/// Parses the query and checks every id in it against the actor's scope.
pub async fn prepare(
    pool: &SqlitePool,
    actor: &Actor,
    raw: Option<String>,
) -> ApiResult<(AnalyticsParams, Filter, Scope)> {
    let params = parse_query(raw.as_deref())?;
    let mut f = Filter::parse(&params)?;
    let scope = actor.scope();
    if !scope.identifies_trainees() && f.exclude.iter().any(|p| p.parse::<i64>().is_ok()) {
        // Excluding by user id would tell a researcher which pseudonymous rows are whose.
        return Err(ApiError::invalid(
            "exclude",
            "researchers exclude participants by pseudonym, not by user id",
        ));
    }
    if let Some(c) = f.cohort_id
        && !db::analytics::visible_cohort(pool, &scope, c).await?
    {
        return Err(ApiError::not_found("cohort").with_field("cohort"));
    }
    if let Some(s) = f.study_id
        && !db::analytics::visible_study(pool, &scope, s).await?
    {
        return Err(ApiError::not_found("study").with_field("study"));
    }
    if let Some(code) = &f.site_code {
        f.site_id = Some(
            db::analytics::visible_site(pool, &scope, code)
                .await?
                .ok_or_else(|| ApiError::not_found("site").with_field("site"))?,
        );
    }
    if let Some(i) = f.instrument_id
        && db::analytics::visible_instrument(pool, &scope, i)
            .await?
            .is_none()
    {
        return Err(ApiError::not_found("instrument").with_field("instrument"));
    }
    Ok((params, f, scope))
}

fn judged_items(rows: Vec<db::analytics::TestItemRow>) -> Vec<JudgedItem> {
    rows.into_iter()
        .filter_map(|r| {
            Some(JudgedItem {
                participant: r.participant,
                truth: r.condition.parse::<ConditionId>().ok()?,
                judgment: r.judgment,
                count: 1,
            })
        })
        .collect()
}

#[utoipa::path(get, path = "/api/v1/analytics/classification", tag = "analytics", params(AnalyticsParams),
    description = "Arm classification tests (ended): 15 × 15 condition × judgment matrix, the 5 × 5 matrix per behaviour, % classified per behaviour, severity agreement. `exclude=` leaves participants out (the research's 87 % / 92 %).",
    responses((status = 200, body = ClassificationReport), (status = 400, body = crate::api::error::ErrorBody),
              (status = 401, body = crate::api::error::ErrorBody), (status = 404, body = crate::api::error::ErrorBody)))]
pub async fn classification(
    State(state): State<AppState>,
    actor: Actor,
    RawQuery(raw): RawQuery,
) -> ApiResult<Json<ClassificationReport>> {
    let (_, f, scope) = prepare(&state.db, &actor, raw).await?;
    let rows = db::analytics::test_items(&state.db, &scope, &f, "arm-classification").await?;
    Ok(Json(classification::classification(
        &judged_items(rows),
        &f.exclude,
    )))
}

#[utoipa::path(get, path = "/api/v1/analytics/reflex", tag = "analytics", params(AnalyticsParams),
    description = "DTR blind tests (ended): agreement % per DTR level and overall, pooled and as mean ± SD over participants.",
    responses((status = 200, body = ReflexReport), (status = 400, body = crate::api::error::ErrorBody),
              (status = 401, body = crate::api::error::ErrorBody), (status = 404, body = crate::api::error::ErrorBody)))]
pub async fn reflex(
    State(state): State<AppState>,
    actor: Actor,
    RawQuery(raw): RawQuery,
) -> ApiResult<Json<ReflexReport>> {
    let (_, f, scope) = prepare(&state.db, &actor, raw).await?;
    let rows = db::analytics::test_items(&state.db, &scope, &f, "dtr-blind").await?;
    Ok(Json(classification::reflex(
        &judged_items(rows),
        &f.exclude,
    )))
}

#[utoipa::path(get, path = "/api/v1/analytics/clonus", tag = "analytics", params(AnalyticsParams),
    description = "Clonus induction: attempts to the first sustained clonus per configuration (each participant's first test), mean ± SD, broken down by job title, years of experience (0-5, 5-10, 10-20), assessments per month (under-5, 5-10, over-10) and degree.",
    responses((status = 200, body = ClonusReport), (status = 400, body = crate::api::error::ErrorBody),
              (status = 401, body = crate::api::error::ErrorBody), (status = 404, body = crate::api::error::ErrorBody)))]
pub async fn clonus(
    State(state): State<AppState>,
    actor: Actor,
    RawQuery(raw): RawQuery,
) -> ApiResult<Json<ClonusReport>> {
    let (_, f, scope) = prepare(&state.db, &actor, raw).await?;
    let rows = db::analytics::clonus(&state.db, &scope, &f).await?;
    let people = clonus::participants(rows.into_iter().map(|r| clonus::ConfigurationRow {
        participant: r.participant,
        demographics: Demographics {
            job_title: r.job_title,
            degree: r.degree,
            experience_years: r.experience_years,
            assessments_per_month: r.assessments_per_month,
        },
        configuration: r.configuration,
        attempts: r.attempts,
        attempts_to_first_sustained: r.attempts_to_first_sustained,
    }));
    Ok(Json(clonus::report(&people)))
}

const DIMENSIONS: [&str; 7] = [
    "parameter_set",
    "configuration",
    "site",
    "job_title",
    "degree",
    "experience_years",
    "assessments_per_month",
];

fn group_by(p: &AnalyticsParams) -> ApiResult<Vec<&'static str>> {
    let mut out = Vec::new();
    if let Some(raw) = &p.group_by {
        for part in raw.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let d = DIMENSIONS.into_iter().find(|d| *d == part).ok_or_else(|| {
                bad_param(
                    "group_by",
                    format!(
                        "unknown dimension `{part}` (expected one of: {})",
                        DIMENSIONS.join(", ")
                    ),
                )
            })?;
            if !out.contains(&d) {
                out.push(d);
            }
        }
    }
    Ok(out)
}

async fn likert_rows(
    state: &AppState,
    scope: &Scope,
    f: &Filter,
    instrument: i64,
    ideal: i64,
    dims: &[&str],
    item: Option<&str>,
) -> ApiResult<Vec<likert::ItemReport>> {
    let rows = db::analytics::likert(&state.db, scope, f, instrument, ideal, dims, item).await?;
    let raw: Vec<RawRow> = rows
        .into_iter()
        .map(|r| RawRow {
            item: r.item,
            item_group: r.item_group,
            raw_group: r.group_key.split('\u{1f}').map(str::to_owned).collect(),
            sums: Sums {
                n: r.n,
                sum: r.sum,
                sum_sq: r.sum_sq,
                abs_dev_sum: r.abs_dev_sum,
                counts: [r.c1, r.c2, r.c3, r.c4, r.c5],
            },
        })
        .collect();
    Ok(likert::merge(raw, dims, ideal))
}

async fn required_instrument(state: &AppState, scope: &Scope, f: &Filter) -> ApiResult<(i64, i64)> {
    let id = f
        .instrument_id
        .ok_or_else(|| bad_param("instrument", "give the instrument (an id)"))?;
    let (lo, hi) = db::analytics::visible_instrument(&state.db, scope, id)
        .await?
        .ok_or_else(|| ApiError::not_found("instrument").with_field("instrument"))?;
    // "About right" is the middle of the scale (3 on 1–5).
    Ok((id, (lo + hi) / 2))
}

#[utoipa::path(get, path = "/api/v1/analytics/likert", tag = "analytics", params(AnalyticsParams),
    description = "Per item of `instrument`: n, mean, SD, standard error, distribution over the scale and distance from the ideal 3, per `group_by` group (e.g. `group_by=parameter_set,job_title`).",
    responses((status = 200, body = LikertReport), (status = 400, body = crate::api::error::ErrorBody),
              (status = 401, body = crate::api::error::ErrorBody), (status = 404, body = crate::api::error::ErrorBody)))]
pub async fn likert(
    State(state): State<AppState>,
    actor: Actor,
    RawQuery(raw): RawQuery,
) -> ApiResult<Json<LikertReport>> {
    let (p, f, scope) = prepare(&state.db, &actor, raw).await?;
    let dims = group_by(&p)?;
    let (instrument, ideal) = required_instrument(&state, &scope, &f).await?;
    let items = likert_rows(&state, &scope, &f, instrument, ideal, &dims, None).await?;
    Ok(Json(LikertReport {
        instrument,
        ideal,
        group_by: dims.iter().map(|d| (*d).to_owned()).collect(),
        items,
    }))
}

#[derive(Debug, Serialize, ToSchema)]
pub struct TTestReport {
    pub instrument: i64,
    pub item: String,
    /// The dimension the two groups are values of.
    pub group_by: String,
    pub a: String,
    pub b: String,
    pub result: WelchOutcome,
}

#[utoipa::path(get, path = "/api/v1/analytics/ttest", tag = "analytics", params(AnalyticsParams),
    description = "Welch's two-sample t-test on one Likert item between two groups of responses: `group_by` (one dimension, default `parameter_set`) = `a` vs = `b`, e.g. Day-1 vs Day-2 parameter sets; `alternative` two-sided|greater|less, `alpha`. `result.status` is `computed` (t, Welch–Satterthwaite df, p, decision) or `insufficient_data` with the reason.",
    responses((status = 200, body = TTestReport), (status = 400, body = crate::api::error::ErrorBody),
              (status = 401, body = crate::api::error::ErrorBody), (status = 404, body = crate::api::error::ErrorBody)))]
pub async fn ttest(
    State(state): State<AppState>,
    actor: Actor,
    RawQuery(raw): RawQuery,
) -> ApiResult<Json<TTestReport>> {
    let (p, f, scope) = prepare(&state.db, &actor, raw).await?;
    let mut dims = group_by(&p)?;
    if dims.is_empty() {
        dims.push("parameter_set");
    }
    if dims.len() != 1 {
        return Err(bad_param(
            "group_by",
            "a t-test compares along one dimension",
        ));
    }
    let item = p
        .item
        .clone()
        .ok_or_else(|| bad_param("item", "give the item code"))?;
    let a =
        p.a.clone()
            .ok_or_else(|| bad_param("a", "give group a's value"))?;
    let b =
        p.b.clone()
            .ok_or_else(|| bad_param("b", "give group b's value"))?;
    let alternative = match p.alternative.as_deref() {
        None => Alternative::TwoSided,
        Some(s) => Alternative::parse(s).ok_or_else(|| {
            bad_param(
                "alternative",
                format!("`{s}` is not two-sided, greater or less"),
            )
        })?,
    };
    let alpha = match p.alpha.as_deref() {
        None => 0.05,
        Some(s) => s
            .parse::<f64>()
            .ok()
            .filter(|a| *a > 0.0 && *a < 1.0)
            .ok_or_else(|| bad_param("alpha", format!("`{s}` is not a level between 0 and 1")))?,
    };
    let (instrument, ideal) = required_instrument(&state, &scope, &f).await?;
    let items = likert_rows(&state, &scope, &f, instrument, ideal, &dims, Some(&item)).await?;
    let groups = items
        .into_iter()
        .next()
        .map(|i| i.groups)
        .unwrap_or_default();
    let summary_of = |value: &str| {
        groups
            .iter()
            .find(|g| g.group.get(dims[0]).map(String::as_str) == Some(value))
            .map(|g| g.summary)
            .unwrap_or(crate::analytics::stats::Summary::EMPTY)
    };
    let result = welch_from_summaries(summary_of(&a), summary_of(&b), alternative, alpha);
    Ok(Json(TTestReport {
        instrument,
        item,
        group_by: dims[0].to_owned(),
        a,
        b,
        result,
    }))
}

#[utoipa::path(get, path = "/api/v1/analytics/learning-curves", tag = "analytics", params(AnalyticsParams),
    description = "Per trainee (`trainee=` for one; a trainee outside the scope gives an empty answer, like one with no sessions) and per cohort: attempts and accuracy session by session. `per_trainee=false` returns the cohort curve only.",
    responses((status = 200, body = LearningCurves), (status = 400, body = crate::api::error::ErrorBody),
              (status = 401, body = crate::api::error::ErrorBody), (status = 404, body = crate::api::error::ErrorBody)))]
pub async fn learning_curves(
    State(state): State<AppState>,
    actor: Actor,
    RawQuery(raw): RawQuery,
) -> ApiResult<Json<LearningCurves>> {
    let (p, f, scope) = prepare(&state.db, &actor, raw).await?;
    let per_trainee = flag("per_trainee", &p.per_trainee, true)?;
    if let Some(t) = &p.trainee
        && (t.is_empty() || t.len() > 64)
    {
        return Err(bad_param("trainee", "give a user id or a pseudonym"));
    }
    let rows = db::analytics::session_counts(&state.db, &scope, &f, p.trainee.as_deref()).await?;
    let points = rows
        .into_iter()
        .map(|r| SessionPoint {
            participant: r.participant,
            session_id: r.session_id,
            started_at: crate::clock::ms_to_rfc3339(r.started_at_ms),
            mode: r.mode,
            protocol: r.protocol,
            attempts: u64::try_from(r.attempts).unwrap_or(0),
            judged: u64::try_from(r.judged).unwrap_or(0),
            correct: u64::try_from(r.correct).unwrap_or(0),
            sustained: u64::try_from(r.sustained).unwrap_or(0),
        })
        .collect();
    Ok(Json(curves::curves(points, per_trainee)))
}
