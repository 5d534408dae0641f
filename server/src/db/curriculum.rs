//! Curriculum modules, their criteria (with per-cohort overrides), and stored progress.
//!
//! The rules themselves live in [`crate::curriculum`] (pure); this module loads the
//! history they read, runs them, and stores what they return. Progress is derived data: it is
//! recomputed when a trial lands, a test item is judged, a session ends or an instructor
//! edits a criterion, and on a read that finds none stored.

use crate::curriculum::{self, CriterionProgress, History, JudgmentFact, Rule, TrialFact};
use serde::Serialize;
use sqlx::{FromRow, QueryBuilder, Sqlite, SqliteConnection, SqlitePool};
use std::collections::BTreeMap;
use utoipa::ToSchema;

/// `cohort_id` of progress computed with the default criteria.
pub const DEFAULT_COHORT: i64 = 0;

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct Module {
    pub id: i64,
    pub code: String,
    pub title: String,
    pub trainer: String,
    pub position: i64,
    pub description: String,
    /// Codes of the modules to master first.
    #[sqlx(skip)]
    pub prerequisites: Vec<String>,
}

/// A criterion as the API shows it: `metric` is the rule's kind, `threshold` the number its
/// value is compared with, `params` the rule's parameters in effect.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Criterion {
    pub id: i64,
    pub module_id: i64,
    pub code: String,
    pub description: String,
    pub metric: String,
    pub protocol: Option<String>,
    pub threshold: f64,
    #[schema(value_type = Object)]
    pub params: serde_json::Value,
    /// Whether a cohort override is in effect (always false for the defaults).
    pub overridden: bool,
}

#[derive(Debug, FromRow)]
struct CriterionRow {
    id: i64,
    module_id: i64,
    code: String,
    description: String,
    kind: String,
    protocol: Option<String>,
    params_json: String,
    override_json: Option<String>,
}

/// Why stored curriculum data cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CurriculumError {
    #[error(transparent)]
    Sql(#[from] sqlx::Error),
    #[error("criterion {code} has unusable parameters: {source}")]
    Params {
        code: String,
        source: curriculum::RuleError,
    },
}

struct Loaded {
    modules: Vec<Module>,
    criteria: Vec<(Criterion, Rule)>,
}

async fn load(conn: &mut SqliteConnection, cohort: i64) -> Result<Loaded, CurriculumError> {
    let mut modules: Vec<Module> = sqlx::query_as(
        "SELECT id, code, title, trainer, position, description FROM curriculum_modules ORDER BY position, id",
    )
    .fetch_all(&mut *conn)
    .await?;
    let prereqs: Vec<(i64, String)> = sqlx::query_as(
        "SELECT p.module_id, m.code FROM curriculum_prerequisites p \
         JOIN curriculum_modules m ON m.id = p.requires_module_id ORDER BY p.module_id, m.position",
    )
    .fetch_all(&mut *conn)
    .await?;
    for m in &mut modules {
        m.prerequisites = prereqs
            .iter()
            .filter(|(id, _)| *id == m.id)
            .map(|(_, c)| c.clone())
            .collect();
    }
    let rows: Vec<CriterionRow> = sqlx::query_as(
        "SELECT c.id, c.module_id, c.code, c.description, c.kind, c.protocol, c.params_json, \
         o.params_json AS override_json FROM curriculum_criteria c \
         JOIN curriculum_modules m ON m.id = c.module_id \
         LEFT JOIN cohort_criteria o ON o.criterion_id = c.id AND o.cohort_id = ? \
         ORDER BY m.position, c.id",
    )
    .bind(cohort)
    .fetch_all(&mut *conn)
    .await?;
    let mut criteria = Vec::with_capacity(rows.len());
    for r in rows {
        let json = r.override_json.as_deref().unwrap_or(&r.params_json);
        let value: serde_json::Value =
            serde_json::from_str(json).map_err(|e| CurriculumError::Params {
                code: r.code.clone(),
                source: curriculum::RuleError {
                    field: "params_json".into(),
                    message: e.to_string(),
                },
            })?;
        let rule = Rule::parse(&r.kind, &value).map_err(|source| CurriculumError::Params {
            code: r.code.clone(),
            source,
        })?;
        criteria.push((
            Criterion {
                id: r.id,
                module_id: r.module_id,
                code: r.code,
                description: r.description,
                metric: r.kind,
                protocol: r.protocol,
                threshold: rule.threshold(),
                params: rule.params(),
                overridden: r.override_json.is_some(),
            },
            rule,
        ));
    }
    Ok(Loaded { modules, criteria })
}

impl Loaded {
    fn model(&self) -> Vec<curriculum::Module> {
        self.modules
            .iter()
            .map(|m| curriculum::Module {
                id: m.id,
                code: m.code.clone(),
                prerequisites: m.prerequisites.clone(),
                criteria: self
                    .criteria
                    .iter()
                    .filter(|(c, _)| c.module_id == m.id)
                    .map(|(c, rule)| curriculum::Criterion {
                        id: c.id,
                        code: c.code.clone(),
                        protocol: c.protocol.clone(),
                        rule: rule.clone(),
                    })
                    .collect(),
            })
            .collect()
    }
}

/// The modules and the criteria in effect for `cohort` ([`DEFAULT_COHORT`]: the defaults).
pub async fn catalog(
    pool: &SqlitePool,
    cohort: i64,
) -> Result<(Vec<Module>, Vec<Criterion>), CurriculumError> {
    let mut conn = pool.acquire().await?;
    let l = load(&mut conn, cohort).await?;
    Ok((l.modules, l.criteria.into_iter().map(|(c, _)| c).collect()))
}

/// The pure model in effect for `cohort`.
pub async fn model(
    pool: &SqlitePool,
    cohort: i64,
) -> Result<Vec<curriculum::Module>, CurriculumError> {
    let mut conn = pool.acquire().await?;
    Ok(load(&mut conn, cohort).await?.model())
}

/// A criterion by code, with its kind.
pub async fn criterion_kind(
    pool: &SqlitePool,
    code: &str,
) -> Result<Option<(i64, String)>, sqlx::Error> {
    sqlx::query_as("SELECT id, kind FROM curriculum_criteria WHERE code = ?")
        .bind(code)
        .fetch_optional(pool)
        .await
}

/// Sets a cohort's parameters for one criterion (audited).
pub async fn set_cohort_rule(
    conn: &mut SqliteConnection,
    cohort: i64,
    criterion_id: i64,
    rule: &Rule,
    actor_id: i64,
) -> Result<(), sqlx::Error> {
    let before: Option<String> = sqlx::query_scalar(
        "SELECT params_json FROM cohort_criteria WHERE cohort_id = ? AND criterion_id = ?",
    )
    .bind(cohort)
    .bind(criterion_id)
    .fetch_optional(&mut *conn)
    .await?;
    let params = rule.params();
    sqlx::query(
        "INSERT INTO cohort_criteria (cohort_id, criterion_id, params_json, updated_by, updated_at_ms) \
         VALUES (?, ?, ?, ?, ?) ON CONFLICT (cohort_id, criterion_id) DO UPDATE SET \
         params_json = excluded.params_json, updated_by = excluded.updated_by, updated_at_ms = excluded.updated_at_ms",
    )
    .bind(cohort)
    .bind(criterion_id)
    .bind(params.to_string())
    .bind(actor_id)
    .bind(crate::clock::now_ms())
    .execute(&mut *conn)
    .await?;
    let before: Option<serde_json::Value> = before.and_then(|b| serde_json::from_str(&b).ok());
    super::audit::record(
        conn,
        Some(actor_id),
        "set_criterion",
        "cohort_criteria",
        &format!("{cohort}/{criterion_id}"),
        before.as_ref(),
        Some(&params),
    )
    .await
}

/// Whose history to load.
#[derive(Debug, Clone, Copy)]
enum Who {
    User(i64),
    Cohort(i64),
}

impl Who {
    fn push(self, q: &mut QueryBuilder<'_, Sqlite>, col: &str) {
        match self {
            Who::User(u) => {
                q.push(col).push(" = ").push_bind(u);
            }
            Who::Cohort(c) => {
                q.push(col)
                    .push(" IN (SELECT user_id FROM cohort_members WHERE cohort_id = ")
                    .push_bind(c)
                    .push(")");
            }
        }
    }
}

/// The histories the rules read, by trainee, each in time order.
async fn histories(
    conn: &mut SqliteConnection,
    who: Who,
) -> Result<BTreeMap<i64, History>, sqlx::Error> {
    let mut out: BTreeMap<i64, History> = BTreeMap::new();
    // Only clonus trials feed a trial-level rule; judgments come from test items. Neither
    // counts while its test runs (`scope::OPEN_TEST_SESSIONS`): progress is recomputed when
    // the session ends.
    // Each read is one JSON value (`db::push_json_rows`): a cohort's history is many rows.
    let mut q = QueryBuilder::<Sqlite>::new("");
    super::push_json_rows(
        &mut q,
        &[
            "trainee_id",
            "started_at_ms",
            "session_id",
            "configuration",
            "condition",
            "outcome",
        ],
        Some("trainee_id, started_at_ms, id"),
        |q| {
            q.push(
                "SELECT t.id, t.trainee_id, t.started_at_ms, t.session_id, \
                 COALESCE(t.configuration, ps.configuration) AS configuration, t.condition, t.outcome \
                 FROM trials t LEFT JOIN practice_sessions ps ON ps.id = t.session_id \
                 WHERE t.condition = 'clonus' AND ",
            );
            who.push(q, "t.trainee_id");
            q.push(" AND ");
            super::push_not_open_test(q, "t.session_id");
        },
    );
    let json: String = q.build_query_scalar().fetch_one(&mut *conn).await?;
    let trials: Vec<TrialFactRow> = super::decode_json_rows(&json)?;
    for (user, at_ms, session, configuration, condition, outcome) in trials {
        out.entry(user).or_default().trials.push(TrialFact {
            at_ms,
            session,
            configuration,
            condition,
            outcome,
        });
    }
    let mut q = QueryBuilder::<Sqlite>::new("");
    super::push_json_rows(
        &mut q,
        &[
            "trainee_id",
            "judged_at_ms",
            "session_id",
            "protocol",
            "condition",
            "judgment",
        ],
        Some("trainee_id, judged_at_ms, session_id, position"),
        |q| {
            q.push(
                "SELECT ps.trainee_id, i.judged_at_ms, ps.id AS session_id, ps.protocol, i.condition, \
                 i.judgment, i.position FROM test_items i JOIN practice_sessions ps ON ps.id = i.session_id \
                 WHERE i.judgment IS NOT NULL AND ",
            );
            who.push(q, "ps.trainee_id");
            q.push(" AND ");
            super::push_not_open_test(q, "ps.id");
        },
    );
    let json: String = q.build_query_scalar().fetch_one(&mut *conn).await?;
    let judged: Vec<JudgmentFactRow> = super::decode_json_rows(&json)?;
    for (user, at_ms, session, protocol, condition, judgment) in judged {
        out.entry(user).or_default().judgments.push(JudgmentFact {
            at_ms: at_ms.unwrap_or(0),
            session,
            protocol,
            condition,
            judgment,
        });
    }
    Ok(out)
}

/// Replaces the stored progress under `cohort` of every user in `progress`, in two
/// statements whatever the number of users (the rows go in as one JSON array).
async fn store(
    conn: &mut SqliteConnection,
    cohort: i64,
    progress: &[(i64, Vec<CriterionProgress>)],
    now: i64,
) -> Result<(), sqlx::Error> {
    let users: Vec<i64> = progress.iter().map(|(u, _)| *u).collect();
    sqlx::query(
        "DELETE FROM curriculum_progress WHERE cohort_id = ? \
         AND user_id IN (SELECT value FROM json_each(?))",
    )
    .bind(cohort)
    .bind(serde_json::json!(users).to_string())
    .execute(&mut *conn)
    .await?;
    let rows: Vec<serde_json::Value> = progress
        .iter()
        .flat_map(|(user, rows)| {
            rows.iter().map(move |p| {
                serde_json::json!([user, p.criterion_id, p.value, p.threshold, p.met, p.detail])
            })
        })
        .collect();
    sqlx::query(
        "INSERT INTO curriculum_progress (user_id, cohort_id, criterion_id, value, threshold, met, detail, updated_at_ms) \
         SELECT j.value ->> 0, ?, j.value ->> 1, j.value ->> 2, j.value ->> 3, j.value ->> 4, j.value ->> 5, ? \
         FROM json_each(?) j",
    )
    .bind(cohort)
    .bind(now)
    .bind(serde_json::Value::Array(rows).to_string())
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// Recomputes and stores the progress of every member of `cohort` under its criteria.
/// Returns the number of trainees recomputed.
pub async fn recompute_cohort(pool: &SqlitePool, cohort: i64) -> Result<usize, CurriculumError> {
    let mut tx = super::begin_write(pool).await?;
    let model = load(&mut tx, cohort).await?.model();
    let members: Vec<i64> =
        sqlx::query_scalar("SELECT user_id FROM cohort_members WHERE cohort_id = ?")
            .bind(cohort)
            .fetch_all(&mut *tx)
            .await?;
    let mut histories = histories(&mut tx, Who::Cohort(cohort)).await?;
    let progress: Vec<(i64, Vec<CriterionProgress>)> = members
        .iter()
        .map(|&user| {
            let h = histories.remove(&user).unwrap_or_default();
            (user, curriculum::evaluate(&model, &h))
        })
        .collect();
    store(&mut tx, cohort, &progress, crate::clock::now_ms()).await?;
    tx.commit().await?;
    Ok(members.len())
}

/// Recomputes and stores `user`'s progress under the defaults and under the criteria of each
/// cohort they belong to.
pub async fn recompute_user(pool: &SqlitePool, user: i64) -> Result<(), CurriculumError> {
    let mut tx = super::begin_write(pool).await?;
    let mut h = histories(&mut tx, Who::User(user)).await?;
    let h = h.remove(&user).unwrap_or_default();
    let mut cohorts: Vec<i64> =
        sqlx::query_scalar("SELECT cohort_id FROM cohort_members WHERE user_id = ?")
            .bind(user)
            .fetch_all(&mut *tx)
            .await?;
    cohorts.insert(0, DEFAULT_COHORT);
    let now = crate::clock::now_ms();
    for cohort in cohorts {
        let model = load(&mut tx, cohort).await?.model();
        let progress = [(user, curriculum::evaluate(&model, &h))];
        store(&mut tx, cohort, &progress, now).await?;
    }
    tx.commit().await?;
    Ok(())
}

/// After a trial is stored: recompute its trainee's progress (trials with no trainee change
/// nobody's).
pub async fn recompute_for_trial(pool: &SqlitePool, trial_id: &str) -> Result<(), CurriculumError> {
    let trainee: Option<Option<i64>> =
        sqlx::query_scalar("SELECT trainee_id FROM trials WHERE id = ?")
            .bind(trial_id)
            .fetch_optional(pool)
            .await?;
    if let Some(Some(user)) = trainee {
        recompute_user(pool, user).await?;
    }
    Ok(())
}

/// The cohort whose criteria apply to `user` by default: their first cohort, else none.
pub async fn home_cohort(pool: &SqlitePool, user: i64) -> Result<i64, sqlx::Error> {
    let c: Option<i64> =
        sqlx::query_scalar("SELECT MIN(cohort_id) FROM cohort_members WHERE user_id = ?")
            .bind(user)
            .fetch_one(pool)
            .await?;
    Ok(c.unwrap_or(DEFAULT_COHORT))
}

#[derive(Debug, FromRow)]
struct StoredRow {
    user_id: i64,
    criterion_id: i64,
    module: String,
    criterion: String,
    value: f64,
    threshold: f64,
    met: bool,
    detail: String,
}

async fn stored(
    pool: &SqlitePool,
    who: Who,
    cohort: i64,
) -> Result<BTreeMap<i64, Vec<CriterionProgress>>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(
        "SELECT p.user_id, p.criterion_id, m.code AS module, c.code AS criterion, p.value, p.threshold, p.met, p.detail \
         FROM curriculum_progress p JOIN curriculum_criteria c ON c.id = p.criterion_id \
         JOIN curriculum_modules m ON m.id = c.module_id WHERE p.cohort_id = ",
    );
    q.push_bind(cohort).push(" AND ");
    who.push(&mut q, "p.user_id");
    q.push(" ORDER BY p.user_id, m.position, c.id");
    let rows: Vec<StoredRow> = q.build_query_as().fetch_all(pool).await?;
    let mut out: BTreeMap<i64, Vec<CriterionProgress>> = BTreeMap::new();
    for r in rows {
        out.entry(r.user_id).or_default().push(CriterionProgress {
            criterion_id: r.criterion_id,
            module: r.module,
            criterion: r.criterion,
            value: r.value,
            threshold: r.threshold,
            met: r.met,
            detail: r.detail,
        });
    }
    Ok(out)
}

/// `user`'s stored progress under `cohort`'s criteria, computed first if none is stored.
pub async fn progress(
    pool: &SqlitePool,
    user: i64,
    cohort: i64,
) -> Result<Vec<CriterionProgress>, CurriculumError> {
    if let Some(p) = stored(pool, Who::User(user), cohort).await?.remove(&user) {
        return Ok(p);
    }
    recompute_user(pool, user).await?;
    if let Some(p) = stored(pool, Who::User(user), cohort).await?.remove(&user) {
        return Ok(p);
    }
    // A cohort the user is not a member of (an admin asking): compute without storing.
    let model = model(pool, cohort).await?;
    let mut conn = pool.acquire().await?;
    let h = histories(&mut conn, Who::User(user))
        .await?
        .remove(&user)
        .unwrap_or_default();
    Ok(curriculum::evaluate(&model, &h))
}

/// Every member's stored progress under the cohort's criteria (computed for members with
/// none stored).
pub async fn cohort_progress(
    pool: &SqlitePool,
    cohort: i64,
) -> Result<BTreeMap<i64, Vec<CriterionProgress>>, CurriculumError> {
    let members: Vec<i64> =
        sqlx::query_scalar("SELECT user_id FROM cohort_members WHERE cohort_id = ?")
            .bind(cohort)
            .fetch_all(pool)
            .await?;
    let mut got = stored(pool, Who::Cohort(cohort), cohort).await?;
    if members.iter().any(|m| !got.contains_key(m)) {
        recompute_cohort(pool, cohort).await?;
        got = stored(pool, Who::Cohort(cohort), cohort).await?;
    }
    Ok(got)
}

/// (trainee, started at ms, session, configuration, condition, outcome).
type TrialFactRow = (
    i64,
    i64,
    Option<String>,
    Option<String>,
    String,
    Option<String>,
);
/// (trainee, judged at ms, session, protocol, condition, judgment).
type JudgmentFactRow = (i64, Option<i64>, String, Option<String>, String, String);
