//! Rows written straight into the tables, for tests and benches that need more (or older)
//! data than the API makes quickly: many trainees, ended sessions with judged test items,
//! questionnaire answers. No audit rows, no checks beyond the schema's. Only with the
//! `testkit` feature.

use anyhow::Context;
use sqlx::{SqliteConnection, SqlitePool};

/// The site's id, creating it (named after its code) when it is missing.
pub async fn site(conn: &mut SqliteConnection, code: &str) -> Result<i64, sqlx::Error> {
    sqlx::query("INSERT OR IGNORE INTO sites (code, name, created_at_ms) VALUES (?, ?, 0)")
        .bind(code)
        .bind(code)
        .execute(&mut *conn)
        .await?;
    sqlx::query_scalar("SELECT id FROM sites WHERE code = ?")
        .bind(code)
        .fetch_one(&mut *conn)
        .await
}

/// The id of the user with this e-mail.
pub async fn user_id(conn: &mut SqliteConnection, email: &str) -> Result<i64, sqlx::Error> {
    sqlx::query_scalar("SELECT id FROM users WHERE email = ?")
        .bind(email)
        .fetch_one(&mut *conn)
        .await
}

/// The ids of a device and of its site.
pub async fn device(
    conn: &mut SqliteConnection,
    site_code: &str,
    code: &str,
) -> Result<(i64, i64), sqlx::Error> {
    sqlx::query_as(
        "SELECT d.id, d.site_id FROM devices d JOIN sites s ON s.id = d.site_id \
         WHERE s.code = ? AND d.code = ?",
    )
    .bind(site_code)
    .bind(code)
    .fetch_one(&mut *conn)
    .await
}

/// A device at a site, made without the liveliness that makes devices in the server.
pub async fn new_device(
    conn: &mut SqliteConnection,
    site_id: i64,
    code: &str,
    trainer: &str,
) -> Result<i64, sqlx::Error> {
    sqlx::query_scalar(
        "INSERT INTO devices (site_id, code, trainer, first_seen_at_ms) VALUES (?, ?, ?, 0) RETURNING id",
    )
    .bind(site_id)
    .bind(code)
    .bind(trainer)
    .fetch_one(&mut *conn)
    .await
}

/// A user without a password (they never log in) and, for trainees, a research profile.
#[derive(Debug, Clone, Copy)]
pub struct Person<'a> {
    pub email: &'a str,
    pub name: &'a str,
    pub role: &'a str,
    pub site_id: i64,
    pub job_title: Option<&'a str>,
    pub degree: Option<&'a str>,
    pub experience_years: Option<f64>,
    pub assessments_per_month: Option<f64>,
}

impl<'a> Person<'a> {
    /// A student with no research profile.
    pub fn student(email: &'a str, name: &'a str, site_id: i64) -> Self {
        Person {
            email,
            name,
            role: "student",
            site_id,
            job_title: None,
            degree: None,
            experience_years: None,
            assessments_per_month: None,
        }
    }
}

pub async fn person(conn: &mut SqliteConnection, p: &Person<'_>) -> Result<i64, sqlx::Error> {
    sqlx::query_scalar(
        "INSERT INTO users (email, name, role, site_id, job_title, degree, experience_years, assessments_per_month, created_at_ms) \
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, 0) RETURNING id",
    )
    .bind(p.email)
    .bind(p.name)
    .bind(p.role)
    .bind(p.site_id)
    .bind(p.job_title)
    .bind(p.degree)
    .bind(p.experience_years)
    .bind(p.assessments_per_month)
    .fetch_one(&mut *conn)
    .await
}

pub async fn set_password_hash(
    conn: &mut SqliteConnection,
    user_id: i64,
    hash: &str,
) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE users SET password_hash = ? WHERE id = ?")
        .bind(hash)
        .bind(user_id)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

pub async fn cohort(
    conn: &mut SqliteConnection,
    site_id: i64,
    name: &str,
    instructor_id: i64,
) -> Result<i64, sqlx::Error> {
    sqlx::query_scalar(
        "INSERT INTO cohorts (site_id, name, instructor_id, created_at_ms) VALUES (?, ?, ?, 0) RETURNING id",
    )
    .bind(site_id)
    .bind(name)
    .bind(instructor_id)
    .fetch_one(&mut *conn)
    .await
}

pub async fn cohort_member(
    conn: &mut SqliteConnection,
    cohort_id: i64,
    user_id: i64,
) -> Result<(), sqlx::Error> {
    sqlx::query("INSERT INTO cohort_members (cohort_id, user_id, added_at_ms) VALUES (?, ?, 0)")
        .bind(cohort_id)
        .bind(user_id)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

/// A session row; `status` is `ended` unless told otherwise.
#[derive(Debug, Clone, Copy)]
pub struct Session<'a> {
    pub id: &'a str,
    pub site_id: i64,
    pub trainee_id: i64,
    pub device_id: Option<i64>,
    pub mode: &'a str,
    pub configuration: Option<&'a str>,
    pub protocol: Option<&'a str>,
    pub status: &'a str,
    pub started_at_ms: i64,
    pub ended_at_ms: Option<i64>,
}

pub async fn session(conn: &mut SqliteConnection, s: &Session<'_>) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT INTO practice_sessions (id, site_id, trainee_id, device_id, mode, configuration, protocol, status, \
         started_at_ms, ended_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(s.id)
    .bind(s.site_id)
    .bind(s.trainee_id)
    .bind(s.device_id)
    .bind(s.mode)
    .bind(s.configuration)
    .bind(s.protocol)
    .bind(s.status)
    .bind(s.started_at_ms)
    .bind(s.ended_at_ms)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// A trial row; the columns a trial record would fill and these leave out take the schema's
/// defaults (`jitter_pct` 0, no samples, no gaps).
#[derive(Debug, Clone, Copy)]
pub struct Trial<'a> {
    pub id: &'a str,
    pub device_id: i64,
    pub site_id: i64,
    pub session_id: Option<&'a str>,
    pub trainee_id: Option<i64>,
    pub condition: &'a str,
    pub parameter_set: &'a str,
    pub jitter_pct: f64,
    pub configuration: Option<&'a str>,
    pub outcome: Option<&'a str>,
    pub metrics_json: Option<&'a str>,
    pub judgment: Option<&'a str>,
    pub started_at_ms: i64,
    pub ended_at_ms: Option<i64>,
    pub sample_count: i64,
    pub tick_gaps: i64,
    pub created_at_ms: i64,
}

impl<'a> Trial<'a> {
    pub fn new(
        id: &'a str,
        device_id: i64,
        site_id: i64,
        condition: &'a str,
        parameter_set: &'a str,
        started_at_ms: i64,
    ) -> Self {
        Trial {
            id,
            device_id,
            site_id,
            session_id: None,
            trainee_id: None,
            condition,
            parameter_set,
            jitter_pct: 0.0,
            configuration: None,
            outcome: None,
            metrics_json: None,
            judgment: None,
            started_at_ms,
            ended_at_ms: None,
            sample_count: 0,
            tick_gaps: 0,
            created_at_ms: 0,
        }
    }
}

pub async fn trial(conn: &mut SqliteConnection, t: &Trial<'_>) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT INTO trials (id, device_id, site_id, session_id, trainee_id, condition, parameter_set, jitter_pct, \
         configuration, outcome, metrics_json, judgment, started_at_ms, ended_at_ms, sample_count, tick_gaps, \
         created_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(t.id)
    .bind(t.device_id)
    .bind(t.site_id)
    .bind(t.session_id)
    .bind(t.trainee_id)
    .bind(t.condition)
    .bind(t.parameter_set)
    .bind(t.jitter_pct)
    .bind(t.configuration)
    .bind(t.outcome)
    .bind(t.metrics_json)
    .bind(t.judgment)
    .bind(t.started_at_ms)
    .bind(t.ended_at_ms)
    .bind(t.sample_count)
    .bind(t.tick_gaps)
    .bind(t.created_at_ms)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// One item of a test's hidden sequence, judged or not.
#[derive(Debug, Clone, Copy)]
pub struct TestItem<'a> {
    pub session_id: &'a str,
    pub position: i64,
    pub condition: &'a str,
    pub configuration: Option<&'a str>,
    pub trial_id: Option<&'a str>,
    pub presented_at_ms: Option<i64>,
    pub judgment: Option<&'a str>,
    pub judged_at_ms: Option<i64>,
}

pub async fn test_item(conn: &mut SqliteConnection, i: &TestItem<'_>) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT INTO test_items (session_id, position, condition, configuration, trial_id, presented_at_ms, judgment, \
         judged_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(i.session_id)
    .bind(i.position)
    .bind(i.condition)
    .bind(i.configuration)
    .bind(i.trial_id)
    .bind(i.presented_at_ms)
    .bind(i.judgment)
    .bind(i.judged_at_ms)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// A questionnaire response (without its answers); its id.
#[derive(Debug, Clone, Copy)]
pub struct Response<'a> {
    pub submission_id: &'a str,
    pub instrument_id: i64,
    pub respondent_id: i64,
    pub site_id: i64,
    pub session_id: Option<&'a str>,
    pub configuration: Option<&'a str>,
    pub parameter_set: Option<&'a str>,
    pub submitted_at_ms: i64,
}

pub async fn response(conn: &mut SqliteConnection, r: &Response<'_>) -> Result<i64, sqlx::Error> {
    sqlx::query_scalar(
        "INSERT INTO questionnaire_responses (submission_id, instrument_id, respondent_id, site_id, session_id, \
         configuration, parameter_set, submitted_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(r.submission_id)
    .bind(r.instrument_id)
    .bind(r.respondent_id)
    .bind(r.site_id)
    .bind(r.session_id)
    .bind(r.configuration)
    .bind(r.parameter_set)
    .bind(r.submitted_at_ms)
    .fetch_one(&mut *conn)
    .await
}

/// The answer to the instrument's item `item_code`.
pub async fn answer(
    conn: &mut SqliteConnection,
    response_id: i64,
    instrument_id: i64,
    item_code: &str,
    score: i64,
) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT INTO response_answers (response_id, item_id, score) \
         VALUES (?, (SELECT id FROM instrument_items WHERE instrument_id = ? AND code = ?), ?)",
    )
    .bind(response_id)
    .bind(instrument_id)
    .bind(item_code)
    .bind(score)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// The ids of an instrument's items, in order.
pub async fn item_ids(
    conn: &mut SqliteConnection,
    instrument_id: i64,
) -> Result<Vec<i64>, sqlx::Error> {
    sqlx::query_scalar("SELECT id FROM instrument_items WHERE instrument_id = ? ORDER BY position")
        .bind(instrument_id)
        .fetch_all(&mut *conn)
        .await
}

/// The answer to the item with this id.
pub async fn answer_item(
    conn: &mut SqliteConnection,
    response_id: i64,
    item_id: i64,
    score: i64,
) -> Result<(), sqlx::Error> {
    sqlx::query("INSERT INTO response_answers (response_id, item_id, score) VALUES (?, ?, ?)")
        .bind(response_id)
        .bind(item_id)
        .bind(score)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

/// Refreshes the query planner's statistics after a bulk load.
pub async fn analyze(conn: &mut SqliteConnection) -> Result<(), sqlx::Error> {
    sqlx::query("ANALYZE").execute(&mut *conn).await?;
    Ok(())
}

/// Row counts of every table, for tests that check bad input changed nothing.
pub async fn row_counts(pool: &SqlitePool) -> anyhow::Result<Vec<(String, i64)>> {
    let tables: Vec<(String,)> = sqlx::query_as(
        "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' \
         AND name NOT LIKE '_sqlx%' ORDER BY name",
    )
    .fetch_all(pool)
    .await
    .context("failed to list the tables")?;
    let mut out = Vec::with_capacity(tables.len());
    for (t,) in tables {
        let (n,): (i64,) = sqlx::query_as(&format!("SELECT COUNT(*) FROM \"{t}\""))
            .fetch_one(pool)
            .await
            .with_context(|| format!("failed to count {t}"))?;
        out.push((t, n));
    }
    Ok(out)
}
