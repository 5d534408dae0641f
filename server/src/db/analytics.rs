//! The SQL of cohort analytics: scoped like every other read ([`Scope`]), narrowed by the
//! analytics [`Filter`], and aggregated in the database where the statistic allows it (sums
//! and counts for Likert items, attempts to first success per session, per-session counts
//! for learning curves). The statistics themselves are in `crate::analytics`.

use super::Scope;
use crate::analytics::filter::Filter;
use crate::domain::Role;
use sqlx::{FromRow, QueryBuilder, Sqlite, SqlitePool};

/// Columns of the record being filtered.
pub struct Cols<'a> {
    /// The trainee or respondent (`ps.trainee_id`, `r.respondent_id`).
    pub person: &'a str,
    /// The record's site.
    pub site: &'a str,
    /// The record's time, for `from`/`to`.
    pub time: &'a str,
    /// The parameter set label, for `parameter_set` (None: the filter does not apply).
    pub parameter_set: Option<&'a str>,
    /// The instrument id column, when the record is a response (else `instrument` means
    /// "people who answered it").
    pub instrument: Option<&'a str>,
    /// The record's session, when it can belong to a test: rows of running tests are left
    /// out (`scope::OPEN_TEST_SESSIONS`), so no figure moves while a test is blind.
    pub session: Option<&'a str>,
}

/// `AND …` conditions: the actor's scope, then every filter.
pub fn push_scope_and_filter<'a>(
    q: &mut QueryBuilder<'a, Sqlite>,
    scope: &Scope,
    f: &'a Filter,
    c: &Cols<'_>,
) {
    q.push(" AND ");
    scope.push_own_records_filter(q, c.person);
    if let Some(session) = c.session {
        q.push(" AND ");
        super::push_not_open_test(q, session);
    }
    if scope.role == Role::Researcher {
        // Researchers see their participants only at the sites of their studies.
        q.push(" AND ").push(c.site).push(
            " IN (SELECT ss.site_id FROM study_sites ss JOIN study_researchers sr \
             ON sr.study_id = ss.study_id WHERE sr.user_id = ",
        );
        q.push_bind(scope.user_id).push(")");
    }
    if let Some(cohort) = f.cohort_id {
        q.push(" AND ")
            .push(c.person)
            .push(" IN (SELECT user_id FROM cohort_members WHERE cohort_id = ")
            .push_bind(cohort)
            .push(")");
    }
    if let Some(site) = f.site_id {
        q.push(" AND ").push(c.site).push(" = ").push_bind(site);
    }
    if let Some(study) = f.study_id {
        q.push(" AND ")
            .push(c.person)
            .push(" IN (SELECT user_id FROM study_participants WHERE withdrawn_at_ms IS NULL AND study_id = ")
            .push_bind(study)
            .push(") AND ")
            .push(c.site)
            .push(" IN (SELECT site_id FROM study_sites WHERE study_id = ")
            .push_bind(study)
            .push(")");
    }
    if let Some(from) = f.from_ms {
        q.push(" AND ").push(c.time).push(" >= ").push_bind(from);
    }
    if let Some(to) = f.to_ms {
        q.push(" AND ").push(c.time).push(" < ").push_bind(to);
    }
    if let (Some(col), Some(ps)) = (c.parameter_set, &f.parameter_set) {
        q.push(" AND ").push(col).push(" = ").push_bind(ps.as_str());
    }
    if let Some(instrument) = f.instrument_id {
        match c.instrument {
            Some(col) => {
                q.push(" AND ").push(col).push(" = ").push_bind(instrument);
            }
            None => {
                q.push(" AND ")
                    .push(c.person)
                    .push(" IN (SELECT respondent_id FROM questionnaire_responses WHERE instrument_id = ")
                    .push_bind(instrument)
                    .push(")");
            }
        }
    }
    push_exclude(q, scope, f, c.person);
}

/// Leaves out `exclude=` participants: by user id, or for researchers by their pseudonym
/// (a non-numeric id from a non-researcher matches nobody).
fn push_exclude<'a>(q: &mut QueryBuilder<'a, Sqlite>, scope: &Scope, f: &'a Filter, person: &str) {
    if f.exclude.is_empty() {
        return;
    }
    if scope.role == Role::Researcher {
        q.push(" AND ").push(person).push(
            " NOT IN (SELECT sp.user_id FROM study_participants sp JOIN study_researchers sr \
             ON sr.study_id = sp.study_id WHERE sr.user_id = ",
        );
        q.push_bind(scope.user_id).push(" AND sp.pseudonym IN (");
        let mut sep = q.separated(", ");
        for p in &f.exclude {
            sep.push_bind(p.as_str());
        }
        q.push("))");
    } else {
        let ids: Vec<i64> = f.exclude.iter().filter_map(|s| s.parse().ok()).collect();
        if ids.is_empty() {
            return;
        }
        q.push(" AND ").push(person).push(" NOT IN (");
        let mut sep = q.separated(", ");
        for id in ids {
            sep.push_bind(id);
        }
        q.push(")");
    }
}

/// The participant as this reader may name them: the pseudonym for researchers, else the user
/// id as text.
pub fn push_participant_expr(q: &mut QueryBuilder<'_, Sqlite>, scope: &Scope, person: &str) {
    if scope.identifies_trainees() {
        q.push("CAST(").push(person).push(" AS TEXT)");
    } else {
        q.push("COALESCE(");
        scope.push_pseudonym_expr(q, person);
        q.push(", 'unknown')");
    }
}

/// Resolves a site code the actor may see (own site; researchers also their studies' sites).
pub async fn visible_site(
    pool: &SqlitePool,
    scope: &Scope,
    code: &str,
) -> Result<Option<i64>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new("SELECT s.id FROM sites s WHERE s.code = ");
    q.push_bind(code.to_owned()).push(" AND (");
    scope.push_site_filter(&mut q, "s.id");
    if scope.role == Role::Researcher {
        q.push(
            " OR s.id IN (SELECT ss.site_id FROM study_sites ss JOIN study_researchers sr \
             ON sr.study_id = ss.study_id WHERE sr.user_id = ",
        )
        .push_bind(scope.user_id)
        .push(")");
    }
    q.push(")");
    q.build_query_scalar().fetch_optional(pool).await
}

/// Whether the actor may see the cohort.
pub async fn visible_cohort(
    pool: &SqlitePool,
    scope: &Scope,
    id: i64,
) -> Result<bool, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new("SELECT EXISTS (SELECT 1 FROM cohorts c WHERE c.id = ");
    q.push_bind(id).push(" AND ");
    scope.push_cohort_filter(&mut q, "c");
    q.push(")");
    q.build_query_scalar().fetch_one(pool).await
}

/// Whether the actor may see the study.
pub async fn visible_study(pool: &SqlitePool, scope: &Scope, id: i64) -> Result<bool, sqlx::Error> {
    let mut q =
        QueryBuilder::<Sqlite>::new("SELECT EXISTS (SELECT 1 FROM studies st WHERE st.id = ");
    q.push_bind(id).push(" AND (");
    scope.push_study_filter(&mut q, "st");
    q.push("))");
    q.build_query_scalar().fetch_one(pool).await
}

/// The scale of a visible instrument: `(scale_min, scale_max)`.
pub async fn visible_instrument(
    pool: &SqlitePool,
    scope: &Scope,
    id: i64,
) -> Result<Option<(i64, i64)>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(
        "SELECT i.scale_min, i.scale_max FROM instruments i WHERE i.id = ",
    );
    q.push_bind(id).push(" AND (i.site_id IS NULL OR ");
    scope.push_site_filter(&mut q, "i.site_id");
    q.push(")");
    q.build_query_as().fetch_optional(pool).await
}

/// One item of an ended test, for classification and reflex analytics.
#[derive(Debug, serde::Deserialize)]
pub struct TestItemRow {
    pub participant: String,
    pub condition: String,
    pub judgment: Option<String>,
}

/// The items of ended tests of `protocol` the scope may see.
pub async fn test_items(
    pool: &SqlitePool,
    scope: &Scope,
    f: &Filter,
    protocol: &str,
) -> Result<Vec<TestItemRow>, sqlx::Error> {
    // All of the scope's items, so one JSON value rather than a row each (`db::push_json_rows`).
    let mut q = QueryBuilder::<Sqlite>::new("");
    super::push_json_rows(
        &mut q,
        &["participant", "condition", "judgment"],
        None,
        |q| {
            q.push("SELECT ");
            push_participant_expr(q, scope, "ps.trainee_id");
            q.push(
            " AS participant, i.condition, i.judgment FROM test_items i \
             JOIN practice_sessions ps ON ps.id = i.session_id LEFT JOIN trials t ON t.id = i.trial_id \
             WHERE ps.status = 'ended' AND ps.protocol = ",
        );
            q.push_bind(protocol.to_owned());
            push_scope_and_filter(
                q,
                scope,
                f,
                &Cols {
                    person: "ps.trainee_id",
                    site: "ps.site_id",
                    time: "ps.started_at_ms",
                    parameter_set: Some("t.parameter_set"),
                    session: Some("ps.id"),
                    instrument: None,
                },
            );
        },
    );
    let json: String = q.build_query_scalar().fetch_one(pool).await?;
    super::decode_json_rows(&json)
}

/// Clonus induction: per participant and configuration, the attempts to the first sustained
/// clonus in their first clonus-induction session with that configuration.
#[derive(Debug, FromRow)]
pub struct ClonusRow {
    pub participant: String,
    pub configuration: String,
    pub attempts: i64,
    /// Null when no attempt sustained clonus.
    pub attempts_to_first_sustained: Option<i64>,
    pub job_title: Option<String>,
    pub degree: Option<String>,
    pub experience_years: Option<f64>,
    pub assessments_per_month: Option<f64>,
}

pub async fn clonus(
    pool: &SqlitePool,
    scope: &Scope,
    f: &Filter,
) -> Result<Vec<ClonusRow>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(
        "WITH a AS (SELECT ps.trainee_id, ps.id AS sid, ps.started_at_ms, i.configuration AS cfg, t.outcome, \
         ROW_NUMBER() OVER (PARTITION BY i.session_id, i.configuration ORDER BY i.position) AS attempt \
         FROM test_items i JOIN practice_sessions ps ON ps.id = i.session_id LEFT JOIN trials t ON t.id = i.trial_id \
         WHERE ps.protocol = 'clonus-induction' AND i.configuration IS NOT NULL AND i.trial_id IS NOT NULL",
    );
    push_scope_and_filter(
        &mut q,
        scope,
        f,
        &Cols {
            person: "ps.trainee_id",
            site: "ps.site_id",
            time: "ps.started_at_ms",
            parameter_set: Some("t.parameter_set"),
            session: Some("ps.id"),
            instrument: None,
        },
    );
    q.push(
        "), per_session AS (SELECT trainee_id, sid, started_at_ms, cfg, COUNT(*) AS attempts, \
         MIN(CASE WHEN outcome = 'sustained' THEN attempt END) AS first_sustained FROM a GROUP BY sid, cfg), \
         firsts AS (SELECT *, ROW_NUMBER() OVER (PARTITION BY trainee_id, cfg ORDER BY started_at_ms, sid) AS k \
         FROM per_session) SELECT ",
    );
    push_participant_expr(&mut q, scope, "firsts.trainee_id");
    q.push(
        " AS participant, firsts.cfg AS configuration, firsts.attempts, firsts.first_sustained AS attempts_to_first_sustained, \
         u.job_title, u.degree, CAST(u.experience_years AS REAL) AS experience_years, \
         CAST(u.assessments_per_month AS REAL) AS assessments_per_month \
         FROM firsts JOIN users u ON u.id = firsts.trainee_id WHERE firsts.k = 1 ORDER BY firsts.trainee_id, firsts.cfg",
    );
    q.build_query_as().fetch_all(pool).await
}

/// Likert sums per item and group, as SQL aggregates them; groups are the raw values of the
/// `group_by` columns (binned and merged in Rust).
#[derive(Debug, FromRow)]
pub struct LikertSums {
    pub item: String,
    pub item_group: Option<String>,
    /// The group's raw key: the dimension values joined by `\u{1f}`.
    pub group_key: String,
    pub n: i64,
    pub sum: i64,
    pub sum_sq: i64,
    pub abs_dev_sum: i64,
    pub c1: i64,
    pub c2: i64,
    pub c3: i64,
    pub c4: i64,
    pub c5: i64,
}

/// The SQL expression of a `group_by` dimension over `r` (response) and `u` (respondent).
pub fn dimension_sql(dim: &str) -> Option<&'static str> {
    Some(match dim {
        "parameter_set" => "COALESCE(r.parameter_set, 'unknown')",
        "configuration" => "COALESCE(r.configuration, 'unknown')",
        "site" => "(SELECT code FROM sites WHERE id = r.site_id)",
        "job_title" => "COALESCE(u.job_title, 'unknown')",
        "degree" => "COALESCE(u.degree, 'unknown')",
        "experience_years" => "COALESCE(CAST(u.experience_years AS TEXT), 'unknown')",
        "assessments_per_month" => "COALESCE(CAST(u.assessments_per_month AS TEXT), 'unknown')",
        _ => return None,
    })
}

pub async fn likert(
    pool: &SqlitePool,
    scope: &Scope,
    f: &Filter,
    instrument_id: i64,
    ideal: i64,
    group_by: &[&str],
    item: Option<&str>,
) -> Result<Vec<LikertSums>, sqlx::Error> {
    let mut key = String::from("''");
    for d in group_by {
        if let Some(expr) = dimension_sql(d) {
            key = format!("{key} || {expr} || char(31)");
        }
    }
    let mut q = QueryBuilder::<Sqlite>::new(format!(
        "SELECT it.code AS item, it.item_group, it.position, {key} AS group_key, COUNT(*) AS n, \
         SUM(a.score) AS sum, SUM(a.score * a.score) AS sum_sq, SUM(ABS(a.score - "
    ));
    q.push_bind(ideal);
    q.push(
        ")) AS abs_dev_sum, SUM(a.score = 1) AS c1, SUM(a.score = 2) AS c2, SUM(a.score = 3) AS c3, \
         SUM(a.score = 4) AS c4, SUM(a.score = 5) AS c5 \
         FROM response_answers a JOIN questionnaire_responses r ON r.id = a.response_id \
         JOIN instrument_items it ON it.id = a.item_id JOIN users u ON u.id = r.respondent_id \
         WHERE r.instrument_id = ",
    );
    q.push_bind(instrument_id);
    if let Some(item) = item {
        q.push(" AND it.code = ").push_bind(item.to_owned());
    }
    push_scope_and_filter(
        &mut q,
        scope,
        f,
        &Cols {
            person: "r.respondent_id",
            site: "r.site_id",
            time: "r.submitted_at_ms",
            parameter_set: Some("r.parameter_set"),
            session: None,
            instrument: Some("r.instrument_id"),
        },
    );
    q.push(" GROUP BY it.id, group_key ORDER BY it.position, group_key");
    q.build_query_as().fetch_all(pool).await
}

/// One session of a trainee, with its trial counts.
#[derive(Debug, FromRow)]
pub struct SessionCounts {
    pub participant: String,
    pub session_id: String,
    pub started_at_ms: i64,
    pub mode: String,
    pub protocol: Option<String>,
    pub attempts: i64,
    pub judged: i64,
    pub correct: i64,
    pub sustained: i64,
}

/// Every visible session with trials, in order per trainee, for learning curves.
pub async fn session_counts(
    pool: &SqlitePool,
    scope: &Scope,
    f: &Filter,
    trainee: Option<&str>,
) -> Result<Vec<SessionCounts>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new("SELECT ");
    push_participant_expr(&mut q, scope, "ps.trainee_id");
    // A test's judgment is its item's: the trial of an item is usually stored after it was
    // judged (the device delivers it when the next item stops it), so the trial row missed the
    // judgment. Only an ended test's items are read, so nothing moves while it is open.
    q.push(
        " AS participant, ps.id AS session_id, ps.started_at_ms, ps.mode, ps.protocol, COUNT(t.id) AS attempts, \
         COALESCE(SUM(COALESCE(i.judgment, t.judgment) IS NOT NULL), 0) AS judged, \
         COALESCE(SUM(COALESCE(i.judgment, t.judgment) = COALESCE(i.condition, t.condition)), 0) AS correct, \
         COALESCE(SUM(t.outcome = 'sustained'), 0) AS sustained \
         FROM practice_sessions ps JOIN trials t ON t.session_id = ps.id \
         LEFT JOIN test_items i ON i.session_id = ps.id AND i.trial_id = t.id AND ps.status = 'ended' \
         WHERE 1 = 1",
    );
    if let Some(tr) = trainee {
        q.push(" AND participant = ").push_bind(tr.to_owned());
    }
    push_scope_and_filter(
        &mut q,
        scope,
        f,
        &Cols {
            person: "ps.trainee_id",
            site: "ps.site_id",
            time: "ps.started_at_ms",
            parameter_set: Some("t.parameter_set"),
            session: Some("ps.id"),
            instrument: None,
        },
    );
    q.push(" GROUP BY ps.id ORDER BY ps.trainee_id, ps.started_at_ms, ps.id");
    q.build_query_as().fetch_all(pool).await
}
