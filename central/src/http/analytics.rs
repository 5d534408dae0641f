//! The studies a reader belongs to, and their pooled reports. Each report is the `analytics`
//! crate's function over the pooled rows (the same function a site server runs over its own),
//! pooled over the study's sites (or the `site=` ones) and, with `by_site=true`, per site too.
//! Likert and t-test take `site` as a `group_by` dimension like any other.

use super::HttpState;
use super::auth::Reader;
use super::error::{ApiError, ApiResult};
use super::query::Params;
use crate::people;
use crate::reads::{self, Pool};
use analytics::breakdown::Demographics;
use analytics::classification::{self, JudgedItem};
use analytics::clonus::{self, ParticipantClonus};
use analytics::likert::{self, RawRow, Sums};
use analytics::stats::{Alternative, Summary, WelchOutcome, welch_from_summaries};
use axum::Json;
use axum::extract::{Path, RawQuery, State};
use axum::response::{IntoResponse, Response};
use protocol::ConditionId;
use protocol::api::central::CentralStudy;
use serde::Serialize;
use std::collections::BTreeMap;
use uuid::Uuid;

/// The study named in a path, if the reader may read it; otherwise a 404 as for no study.
pub async fn readable(state: &HttpState, reader: &people::Actor, raw: &str) -> ApiResult<Uuid> {
    let id: Uuid = raw
        .parse()
        .map_err(|_| ApiError::not_found("study").with_field("id"))?;
    if !people::can_read_study(&state.pool, reader, id).await? {
        return Err(ApiError::not_found("study").with_field("id"));
    }
    Ok(id)
}

pub async fn studies(
    State(state): State<HttpState>,
    Reader(r): Reader,
) -> ApiResult<Json<Vec<CentralStudy>>> {
    let mut out = Vec::new();
    for id in people::readable_studies(&state.pool, &r).await? {
        if let Some(s) = reads::study(&state.pool, id).await? {
            out.push(s);
        }
    }
    Ok(Json(out))
}

pub async fn study(
    State(state): State<HttpState>,
    Reader(r): Reader,
    Path(id): Path<String>,
) -> ApiResult<Json<CentralStudy>> {
    let id = readable(&state, &r, &id).await?;
    reads::study(&state.pool, id)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("study"))
}

/// A report pooled over the sites read, and per site when asked.
#[derive(Debug, Serialize)]
pub struct Pooled<T> {
    pub study: Uuid,
    /// The sites pooled.
    pub sites: Vec<String>,
    pub pooled: T,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub by_site: Option<BTreeMap<String, T>>,
}

#[derive(Debug, Serialize)]
pub struct PooledLikert {
    pub study: Uuid,
    pub sites: Vec<String>,
    pub instrument: String,
    pub instrument_version: i32,
    pub ideal: i64,
    pub group_by: Vec<String>,
    pub items: Vec<likert::ItemReport>,
}

#[derive(Debug, Serialize)]
pub struct PooledTTest {
    pub study: Uuid,
    pub sites: Vec<String>,
    pub instrument: String,
    pub instrument_version: i32,
    pub item: String,
    pub group_by: String,
    pub a: String,
    pub b: String,
    pub result: WelchOutcome,
}

fn pooled<R, T: Serialize>(
    study: Uuid,
    sites: Vec<String>,
    rows: Vec<R>,
    by_site: bool,
    site_of: impl Fn(&R) -> &str,
    report: impl Fn(Vec<R>) -> T,
) -> Pooled<T>
where
    R: Clone,
{
    let per_site = by_site.then(|| {
        let mut groups: BTreeMap<String, Vec<R>> =
            sites.iter().map(|s| (s.clone(), Vec::new())).collect();
        for r in &rows {
            groups
                .entry(site_of(r).to_owned())
                .or_default()
                .push(r.clone());
        }
        groups.into_iter().map(|(s, rs)| (s, report(rs))).collect()
    });
    Pooled {
        study,
        sites,
        pooled: report(rows),
        by_site: per_site,
    }
}

fn judged(rows: Vec<reads::ItemRow>) -> Vec<JudgedItem> {
    rows.into_iter()
        .filter_map(|r| {
            Some(JudgedItem {
                participant: r.participant,
                truth: r.condition.parse::<ConditionId>().ok()?,
                judgment: r.judgment,
                count: u64::try_from(r.items).unwrap_or(0),
            })
        })
        .collect()
}

/// The clonus rows as the analysis takes them: one participant, both configurations.
pub fn clonus_people(rows: Vec<reads::ClonusRow>) -> Vec<ParticipantClonus> {
    clonus::participants(rows.into_iter().map(|r| clonus::ConfigurationRow {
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
    }))
}

fn group_by(p: &Params) -> ApiResult<Vec<&'static str>> {
    let mut out = Vec::new();
    for part in p.list("group_by") {
        let (d, _) = reads::DIMENSIONS
            .iter()
            .find(|(d, _)| *d == part)
            .ok_or_else(|| {
                let names: Vec<&str> = reads::DIMENSIONS.iter().map(|(d, _)| *d).collect();
                ApiError::bad_param(
                    "group_by",
                    format!(
                        "unknown dimension `{part}` (expected one of: {})",
                        names.join(", ")
                    ),
                )
            })?;
        if !out.contains(d) {
            out.push(*d);
        }
    }
    Ok(out)
}

async fn instrument(state: &HttpState, f: &Pool, p: &Params) -> ApiResult<(String, i32, i64)> {
    let code = p
        .get("instrument")
        .ok_or_else(|| ApiError::bad_param("instrument", "give the instrument's code"))?
        .to_owned();
    let version = match p.get("instrument_version") {
        None => None,
        Some(v) => Some(v.parse::<i32>().ok().filter(|v| *v >= 1).ok_or_else(|| {
            ApiError::bad_param(
                "instrument_version",
                format!("`{v}` is not a version number"),
            )
        })?),
    };
    let (version, lo, hi) = reads::instrument(&state.pool, f.study, &code, version)
        .await?
        .ok_or_else(|| ApiError::not_found("instrument").with_field("instrument"))?;
    // "About right" is the middle of the scale (3 on 1–5), as at a site.
    Ok((code, version, (i64::from(lo) + i64::from(hi)) / 2))
}

async fn likert_items(
    state: &HttpState,
    f: &Pool,
    inst: (&str, i32),
    ideal: i64,
    dims: &[&str],
    item: Option<&str>,
) -> ApiResult<Vec<likert::ItemReport>> {
    let rows = reads::likert(&state.pool, f, inst, ideal, dims, item).await?;
    let raw = rows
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

pub async fn report(
    State(state): State<HttpState>,
    Reader(r): Reader,
    Path((id, name)): Path<(String, String)>,
    RawQuery(raw): RawQuery,
) -> ApiResult<Response> {
    let study = readable(&state, &r, &id).await?;
    let p = Params::parse(raw.as_deref())?;
    let all_sites = reads::study_sites(&state.pool, study).await?;
    let f = p.pool(study, &all_sites)?;
    let sites = f.sites.clone().unwrap_or(all_sites);
    let by_site = p.flag("by_site")?;
    let ex = f.exclude.clone();
    Ok(match name.as_str() {
        "classification" | "reflex" => {
            let protocol = if name == "reflex" {
                "dtr-blind"
            } else {
                "arm-classification"
            };
            let rows = reads::test_items(&state.pool, &f, protocol).await?;
            if name == "reflex" {
                Json(pooled(
                    study,
                    sites,
                    rows,
                    by_site,
                    |r| &r.site,
                    |rs| classification::reflex(&judged(rs), &ex),
                ))
                .into_response()
            } else {
                Json(pooled(
                    study,
                    sites,
                    rows,
                    by_site,
                    |r| &r.site,
                    |rs| classification::classification(&judged(rs), &ex),
                ))
                .into_response()
            }
        }
        "clonus" => {
            let rows = reads::clonus(&state.pool, &f).await?;
            Json(pooled(
                study,
                sites,
                rows,
                by_site,
                |r| &r.site,
                |rs| clonus::report(&clonus_people(rs)),
            ))
            .into_response()
        }
        "likert" => {
            let dims = group_by(&p)?;
            let (code, version, ideal) = instrument(&state, &f, &p).await?;
            let items = likert_items(&state, &f, (&code, version), ideal, &dims, None).await?;
            Json(PooledLikert {
                study,
                sites,
                instrument: code,
                instrument_version: version,
                ideal,
                group_by: dims.iter().map(|d| (*d).to_owned()).collect(),
                items,
            })
            .into_response()
        }
        "ttest" => {
            let mut dims = group_by(&p)?;
            if dims.is_empty() {
                dims.push("parameter_set");
            }
            if dims.len() != 1 {
                return Err(ApiError::bad_param(
                    "group_by",
                    "a t-test compares along one dimension",
                ));
            }
            let item = p
                .get("item")
                .ok_or_else(|| ApiError::bad_param("item", "give the item code"))?;
            let a = p
                .get("a")
                .ok_or_else(|| ApiError::bad_param("a", "give group a's value"))?;
            let b = p
                .get("b")
                .ok_or_else(|| ApiError::bad_param("b", "give group b's value"))?;
            let alternative = match p.get("alternative") {
                None => Alternative::TwoSided,
                Some(s) => Alternative::parse(s).ok_or_else(|| {
                    ApiError::bad_param(
                        "alternative",
                        format!("`{s}` is not two-sided, greater or less"),
                    )
                })?,
            };
            let alpha = match p.get("alpha") {
                None => 0.05,
                Some(s) => s
                    .parse::<f64>()
                    .ok()
                    .filter(|a| *a > 0.0 && *a < 1.0)
                    .ok_or_else(|| {
                        ApiError::bad_param(
                            "alpha",
                            format!("`{s}` is not a level between 0 and 1"),
                        )
                    })?,
            };
            let (code, version, ideal) = instrument(&state, &f, &p).await?;
            let items =
                likert_items(&state, &f, (&code, version), ideal, &dims, Some(item)).await?;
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
                    .unwrap_or(Summary::EMPTY)
            };
            let result = welch_from_summaries(summary_of(a), summary_of(b), alternative, alpha);
            Json(PooledTTest {
                study,
                sites,
                instrument: code,
                instrument_version: version,
                item: item.to_owned(),
                group_by: dims[0].to_owned(),
                a: a.to_owned(),
                b: b.to_owned(),
                result,
            })
            .into_response()
        }
        _ => {
            return Err(ApiError::not_found("report").with_field("report"));
        }
    })
}
