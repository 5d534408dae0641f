//! The SQL of exports. Each entity is one query whose columns are all text (`CAST … AS
//! TEXT`, times as RFC 3339 by `strftime`), so rows format without per-type code; the first
//! column is always the participant. Queries are scoped and filtered exactly like analytics
//! (`db::analytics::push_scope_and_filter`); a study export instead reads the study's
//! consenting participants at its sites and gets raw user ids in the first column, which the
//! caller replaces by the keyed pseudonym.

use super::Scope;
use crate::analytics::filter::Filter;
use crate::db::analytics::{Cols, push_participant_expr, push_scope_and_filter};
use crate::domain::Role;
use sqlx::{QueryBuilder, Sqlite, SqlitePool};

/// What can be exported as tidy CSV.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Entity {
    Trials,
    Judgments,
    Responses,
    Sessions,
    /// Study exports only: the participants' research profiles.
    Participants,
}

impl Entity {
    pub fn parse(raw: &str) -> Option<Entity> {
        Some(match raw {
            "trials" => Entity::Trials,
            "judgments" => Entity::Judgments,
            "responses" => Entity::Responses,
            "sessions" => Entity::Sessions,
            "participants" => Entity::Participants,
            _ => return None,
        })
    }

    /// The CSV header.
    pub fn columns(self) -> &'static [&'static str] {
        match self {
            Entity::Trials => &[
                "participant",
                "trial_id",
                "site",
                "device",
                "session_id",
                "mode",
                "condition",
                "parameter_set",
                "jitter_pct",
                "attempt",
                "configuration",
                "maneuver",
                "outcome",
                "judgment",
                "started_at",
                "ended_at",
                "duration_ms",
                "sample_count",
                "tick_gaps",
                "rmse_nm",
            ],
            Entity::Judgments => &[
                "participant",
                "session_id",
                "protocol",
                "position",
                "condition",
                "judgment",
                "correct",
                "configuration",
                "trial_id",
                "parameter_set",
                "outcome",
                "presented_at",
                "judged_at",
            ],
            Entity::Responses => &[
                "participant",
                "response_id",
                "submission_id",
                "instrument",
                "instrument_version",
                "item",
                "item_group",
                "score",
                "session_id",
                "configuration",
                "parameter_set",
                "site",
                "submitted_at",
            ],
            Entity::Sessions => &[
                "participant",
                "session_id",
                "site",
                "device",
                "mode",
                "protocol",
                "configuration",
                "status",
                "started_at",
                "ended_at",
                "trials",
            ],
            Entity::Participants => &[
                "participant",
                "consent_version",
                "consent_given_at",
                "job_title",
                "degree",
                "experience_years",
                "assessments_per_month",
            ],
        }
    }
}

/// An export's query: who reads, what, with which filters, and whether it is a study export
/// (`Filter::study_id` is then the study).
#[derive(Debug, Clone)]
pub struct ExportQuery {
    pub entity: Entity,
    pub scope: Scope,
    pub filter: Filter,
    pub study_export: bool,
}

fn ts(col: &str) -> String {
    format!("strftime('%Y-%m-%dT%H:%M:%fZ', {col} / 1000.0, 'unixepoch')")
}

/// The scope a study export runs under: the whole study (its consent and site rules come
/// from `Filter::study_id`), whoever the (authorized) reader is.
fn effective_scope(e: &ExportQuery) -> Scope {
    if e.study_export {
        Scope {
            role: Role::Admin,
            ..e.scope
        }
    } else {
        e.scope
    }
}

fn push_person(q: &mut QueryBuilder<'_, Sqlite>, e: &ExportQuery, person: &str) {
    if e.study_export {
        q.push("CAST(").push(person).push(" AS TEXT)");
    } else {
        push_participant_expr(q, &e.scope, person);
    }
}

/// Pushes the export's `SELECT` (without `ORDER BY` when `for_count`).
pub fn push_query<'a>(q: &mut QueryBuilder<'a, Sqlite>, e: &'a ExportQuery, for_count: bool) {
    let scope = effective_scope(e);
    let f = &e.filter;
    q.push("SELECT ");
    let order = match e.entity {
        Entity::Trials => {
            push_person(q, e, "t.trainee_id");
            // Conditions of running tests are never exported, to anyone.
            let hidden = super::open_test_expr("t.session_id");
            q.push(format!(
                ", t.id, s.code, d.code, t.session_id, ps.mode, CASE WHEN {hidden} THEN NULL ELSE t.condition END, \
                 CASE WHEN {hidden} THEN NULL ELSE t.parameter_set END, CAST(t.jitter_pct AS TEXT), CAST(t.attempt AS TEXT), \
                 t.configuration, t.maneuver, CASE WHEN {hidden} THEN NULL ELSE t.outcome END, t.judgment, {}, {}, \
                 CAST(t.ended_at_ms - t.started_at_ms AS TEXT), CAST(t.sample_count AS TEXT), CAST(t.tick_gaps AS TEXT), \
                 CASE WHEN {hidden} THEN NULL ELSE CAST(json_extract(t.metrics_json, '$.rmse_nm') AS TEXT) END \
                 FROM trials t CROSS JOIN devices d ON d.id = t.device_id CROSS JOIN sites s ON s.id = t.site_id \
                 LEFT JOIN practice_sessions ps ON ps.id = t.session_id WHERE t.trainee_id IS NOT NULL",
                ts("t.started_at_ms"),
                ts("t.ended_at_ms"),
            ));
            push_scope_and_filter(
                q,
                &scope,
                f,
                &Cols {
                    person: "t.trainee_id",
                    site: "t.site_id",
                    time: "t.started_at_ms",
                    parameter_set: Some("t.parameter_set"),
                    session: None,
                    instrument: None,
                },
            );
            " ORDER BY t.started_at_ms, t.id"
        }
        Entity::Judgments => {
            push_person(q, e, "ps.trainee_id");
            q.push(format!(
                ", i.session_id, ps.protocol, CAST(i.position AS TEXT), i.condition, i.judgment, \
                 CASE WHEN i.judgment IS NULL THEN NULL WHEN i.judgment = i.condition THEN '1' ELSE '0' END, \
                 i.configuration, i.trial_id, t.parameter_set, t.outcome, {}, {} \
                 FROM test_items i JOIN practice_sessions ps ON ps.id = i.session_id \
                 LEFT JOIN trials t ON t.id = i.trial_id WHERE ps.status = 'ended'",
                ts("i.presented_at_ms"),
                ts("i.judged_at_ms"),
            ));
            push_scope_and_filter(
                q,
                &scope,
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
            " ORDER BY ps.started_at_ms, i.session_id, i.position"
        }
        Entity::Responses => {
            push_person(q, e, "r.respondent_id");
            q.push(format!(
                ", CAST(r.id AS TEXT), r.submission_id, ins.code, CAST(ins.version AS TEXT), it.code, it.item_group, \
                 CAST(a.score AS TEXT), r.session_id, r.configuration, r.parameter_set, s.code, {} \
                 FROM response_answers a JOIN questionnaire_responses r ON r.id = a.response_id \
                 JOIN instrument_items it ON it.id = a.item_id JOIN instruments ins ON ins.id = r.instrument_id \
                 JOIN sites s ON s.id = r.site_id WHERE 1 = 1",
                ts("r.submitted_at_ms"),
            ));
            push_scope_and_filter(
                q,
                &scope,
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
            " ORDER BY r.id, it.position"
        }
        Entity::Sessions => {
            push_person(q, e, "ps.trainee_id");
            q.push(format!(
                ", ps.id, s.code, d.code, ps.mode, ps.protocol, ps.configuration, ps.status, {}, {}, \
                 CAST((SELECT COUNT(*) FROM trials t2 WHERE t2.session_id = ps.id) AS TEXT) \
                 FROM practice_sessions ps JOIN sites s ON s.id = ps.site_id LEFT JOIN devices d ON d.id = ps.device_id \
                 WHERE 1 = 1",
                ts("ps.started_at_ms"),
                ts("ps.ended_at_ms"),
            ));
            if let Some(set) = &f.parameter_set {
                q.push(" AND EXISTS (SELECT 1 FROM trials t3 WHERE t3.session_id = ps.id AND t3.parameter_set = ")
                    .push_bind(set.as_str())
                    .push(")");
            }
            push_scope_and_filter(
                q,
                &scope,
                f,
                &Cols {
                    person: "ps.trainee_id",
                    site: "ps.site_id",
                    time: "ps.started_at_ms",
                    parameter_set: None,
                    session: None,
                    instrument: None,
                },
            );
            " ORDER BY ps.started_at_ms, ps.id"
        }
        Entity::Participants => {
            push_person(q, e, "sp.user_id");
            q.push(format!(
                ", sp.consent_version, {}, u.job_title, u.degree, CAST(u.experience_years AS TEXT), \
                 CAST(u.assessments_per_month AS TEXT) FROM study_participants sp JOIN users u ON u.id = sp.user_id \
                 WHERE sp.withdrawn_at_ms IS NULL AND sp.study_id = ",
                ts("sp.consent_given_at_ms"),
            ));
            q.push_bind(f.study_id.unwrap_or(0));
            push_scope_and_filter(
                q,
                &scope,
                f,
                &Cols {
                    person: "sp.user_id",
                    site: "u.site_id",
                    time: "sp.consent_given_at_ms",
                    parameter_set: None,
                    session: None,
                    instrument: None,
                },
            );
            " ORDER BY sp.user_id"
        }
    };
    if !for_count {
        q.push(order);
    }
}

/// Rows the export will have (for `X-Total-Rows`, `HEAD` and `count_only`).
pub async fn count(pool: &SqlitePool, e: &ExportQuery) -> Result<i64, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new("SELECT COUNT(*) FROM (");
    push_query(&mut q, e, true);
    q.push(")");
    q.build_query_scalar().fetch_one(pool).await
}

/// The study's export secret, made (32 random bytes) on first use.
pub async fn study_secret(pool: &SqlitePool, study_id: i64) -> Result<Vec<u8>, sqlx::Error> {
    let mut conn = pool.acquire().await?;
    study_secret_on(&mut conn, study_id).await
}

/// [`study_secret`] on `conn`, so that a write's own transaction can make it (the
/// federation outbox pseudonymises in the transaction of the row it mirrors).
pub async fn study_secret_on(
    conn: &mut sqlx::SqliteConnection,
    study_id: i64,
) -> Result<Vec<u8>, sqlx::Error> {
    let fresh: [u8; 32] = rand::random();
    sqlx::query(
        "INSERT INTO study_export_keys (study_id, secret, created_at_ms) VALUES (?, ?, ?) \
         ON CONFLICT (study_id) DO NOTHING",
    )
    .bind(study_id)
    .bind(&fresh[..])
    .bind(crate::clock::now_ms())
    .execute(&mut *conn)
    .await?;
    sqlx::query_scalar("SELECT secret FROM study_export_keys WHERE study_id = ?")
        .bind(study_id)
        .fetch_one(&mut *conn)
        .await
}

/// Rows for xAPI statements: trials with a trainee (not of open blind tests) and answers.
pub fn push_xapi_trials<'a>(q: &mut QueryBuilder<'a, Sqlite>, scope: &Scope, f: &'a Filter) {
    q.push("SELECT ");
    push_participant_expr(q, scope, "t.trainee_id");
    q.push(
        ", t.id, t.session_id, ps.mode, t.condition, t.judgment, t.outcome, t.started_at_ms, t.ended_at_ms \
         FROM trials t LEFT JOIN practice_sessions ps ON ps.id = t.session_id \
         WHERE t.trainee_id IS NOT NULL AND ",
    );
    super::push_not_open_test(q, "t.session_id");
    push_scope_and_filter(
        q,
        scope,
        f,
        &Cols {
            person: "t.trainee_id",
            site: "t.site_id",
            time: "t.started_at_ms",
            parameter_set: Some("t.parameter_set"),
            session: None,
            instrument: None,
        },
    );
}

pub fn push_xapi_answers<'a>(q: &mut QueryBuilder<'a, Sqlite>, scope: &Scope, f: &'a Filter) {
    q.push("SELECT ");
    push_participant_expr(q, scope, "r.respondent_id");
    q.push(
        ", r.id, it.id, ins.code, ins.version, it.code, it.prompt, a.score, ins.scale_min, ins.scale_max, \
         r.session_id, r.submitted_at_ms FROM response_answers a JOIN questionnaire_responses r ON r.id = a.response_id \
         JOIN instrument_items it ON it.id = a.item_id JOIN instruments ins ON ins.id = r.instrument_id WHERE 1 = 1",
    );
    push_scope_and_filter(
        q,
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
}
