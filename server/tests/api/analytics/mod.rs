//! Cohort analytics and exports end to end: the research's analyses over data seeded
//! straight into the database, read back through `/api/v1/analytics/…` and
//! `/api/v1/exports/…`. One file per analysis; the seeding helpers are here.

mod classification;
mod clonus;
mod curves;
mod exports;
mod filters;
mod likert;

use crate::helpers::*;
use protocol::{ConditionId, TrainerKind};
use reqwest::StatusCode;
use serde_json::Value;
use uuid::Uuid;

const T0: i64 = 1_735_689_600_000; // 2025-01-01T00:00:00Z

async fn site(app: &TestApp, code: &str) -> i64 {
    sqlx::query("INSERT OR IGNORE INTO sites (code, name, created_at_ms) VALUES (?, ?, 0)")
        .bind(code)
        .bind(code)
        .execute(&app.db)
        .await
        .unwrap();
    sqlx::query_scalar("SELECT id FROM sites WHERE code = ?")
        .bind(code)
        .fetch_one(&app.db)
        .await
        .unwrap()
}

async fn demo_id(app: &TestApp, email: &str) -> i64 {
    sqlx::query_scalar("SELECT id FROM users WHERE email = ?")
        .bind(email)
        .fetch_one(&app.db)
        .await
        .unwrap()
}

/// A student with a research profile (no password: these never log in).
async fn person(app: &TestApp, email: &str, site_id: i64, profile: (&str, &str, f64, f64)) -> i64 {
    sqlx::query_scalar(
        "INSERT INTO users (email, name, role, site_id, job_title, degree, experience_years, assessments_per_month, created_at_ms) \
         VALUES (?, ?, 'student', ?, ?, ?, ?, ?, 0) RETURNING id",
    )
    .bind(email)
    .bind(email)
    .bind(site_id)
    .bind(profile.0)
    .bind(profile.1)
    .bind(profile.2)
    .bind(profile.3)
    .fetch_one(&app.db)
    .await
    .unwrap()
}

async fn device(app: &TestApp, site_code: &str, code: &str, trainer: TrainerKind) -> i64 {
    server::db::devices::upsert(&app.db, site_code, code, trainer, 0)
        .await
        .unwrap();
    sqlx::query_scalar(
        "SELECT d.id FROM devices d JOIN sites s ON s.id = d.site_id WHERE s.code = ? AND d.code = ?",
    )
    .bind(site_code)
    .bind(code)
    .fetch_one(&app.db)
    .await
    .unwrap()
}

#[derive(Clone, Copy)]
struct Item<'a> {
    condition: &'a str,
    judgment: Option<&'a str>,
    configuration: Option<&'a str>,
    outcome: Option<&'a str>,
    parameter_set: &'a str,
}

fn judged<'a>(condition: &'a str, judgment: &'a str) -> Item<'a> {
    Item {
        condition,
        judgment: Some(judgment),
        configuration: None,
        outcome: None,
        parameter_set: "arm-default@1",
    }
}

/// An ended (or open) session with one trial per item; test protocols also get test items.
#[allow(clippy::too_many_arguments)]
async fn session(
    app: &TestApp,
    trainee: i64,
    site_id: i64,
    device_id: i64,
    mode: &str,
    protocol: Option<&str>,
    started_at_ms: i64,
    items: &[Item<'_>],
) -> String {
    let id = Uuid::now_v7().to_string();
    sqlx::query(
        "INSERT INTO practice_sessions (id, site_id, trainee_id, device_id, mode, protocol, status, started_at_ms, ended_at_ms) \
         VALUES (?, ?, ?, ?, ?, ?, 'ended', ?, ?)",
    )
    .bind(&id)
    .bind(site_id)
    .bind(trainee)
    .bind(device_id)
    .bind(mode)
    .bind(protocol)
    .bind(started_at_ms)
    .bind(started_at_ms + 600_000)
    .execute(&app.db)
    .await
    .unwrap();
    for (k, it) in items.iter().enumerate() {
        let trial = Uuid::now_v7().to_string();
        let at = started_at_ms + k as i64 * 10_000;
        sqlx::query(
            "INSERT INTO trials (id, device_id, site_id, session_id, trainee_id, condition, parameter_set, configuration, \
             outcome, judgment, started_at_ms, ended_at_ms, sample_count, created_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 100, 0)",
        )
        .bind(&trial)
        .bind(device_id)
        .bind(site_id)
        .bind(&id)
        .bind(trainee)
        .bind(it.condition)
        .bind(it.parameter_set)
        .bind(it.configuration)
        .bind(it.outcome)
        .bind(it.judgment)
        .bind(at)
        .bind(at + 2_500)
        .execute(&app.db)
        .await
        .unwrap();
        if protocol.is_some() {
            sqlx::query(
                "INSERT INTO test_items (session_id, position, condition, configuration, trial_id, presented_at_ms, judgment, judged_at_ms) \
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(&id)
            .bind(k as i64 + 1)
            .bind(it.condition)
            .bind(it.configuration)
            .bind(&trial)
            .bind(at)
            .bind(it.judgment)
            .bind(it.judgment.map(|_| at + 2_000))
            .execute(&app.db)
            .await
            .unwrap();
        }
    }
    id
}

async fn respond(
    app: &TestApp,
    respondent: i64,
    site_id: i64,
    instrument: i64,
    parameter_set: &str,
    answers: &[(&str, i64)],
) {
    let rid: i64 = sqlx::query_scalar(
        "INSERT INTO questionnaire_responses (submission_id, instrument_id, respondent_id, site_id, parameter_set, submitted_at_ms) \
         VALUES (?, ?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(Uuid::now_v7().to_string())
    .bind(instrument)
    .bind(respondent)
    .bind(site_id)
    .bind(parameter_set)
    .bind(T0)
    .fetch_one(&app.db)
    .await
    .unwrap();
    for (code, score) in answers {
        sqlx::query(
            "INSERT INTO response_answers (response_id, item_id, score) \
             VALUES (?, (SELECT id FROM instrument_items WHERE instrument_id = ? AND code = ?), ?)",
        )
        .bind(rid)
        .bind(instrument)
        .bind(code)
        .bind(score)
        .execute(&app.db)
        .await
        .unwrap();
    }
}

async fn get_json(s: &Session, path: &str) -> Value {
    let r = s.get(path).await;
    let status = r.status();
    let body = r.text().await.unwrap();
    assert_eq!(status, StatusCode::OK, "{path}: {body}");
    serde_json::from_str(&body).unwrap()
}

fn close(got: &Value, want: f64, what: &str) {
    let g = got
        .as_f64()
        .unwrap_or_else(|| panic!("{what}: {got} is not a number"));
    assert!(
        (g - want).abs() <= 1e-9 * want.abs().max(1.0),
        "{what}: {g} vs {want}"
    );
}
