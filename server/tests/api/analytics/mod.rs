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
use protocol::TrainerKind;
use reqwest::StatusCode;
use serde_json::Value;
use server::testkit::db::fixtures;
use uuid::Uuid;

const T0: i64 = 1_735_689_600_000; // 2025-01-01T00:00:00Z

async fn site(app: &TestApp, code: &str) -> i64 {
    fixtures::site(&mut *conn(app).await, code).await.unwrap()
}

async fn demo_id(app: &TestApp, email: &str) -> i64 {
    fixtures::user_id(&mut *conn(app).await, email)
        .await
        .unwrap()
}

async fn conn(app: &TestApp) -> sqlx::pool::PoolConnection<sqlx::Sqlite> {
    app.db.acquire().await.unwrap()
}

/// A student with a research profile (no password: these never log in).
async fn person(app: &TestApp, email: &str, site_id: i64, profile: (&str, &str, f64, f64)) -> i64 {
    let person = fixtures::Person {
        job_title: Some(profile.0),
        degree: Some(profile.1),
        experience_years: Some(profile.2),
        assessments_per_month: Some(profile.3),
        ..fixtures::Person::student(email, email, site_id)
    };
    fixtures::person(&mut *conn(app).await, &person)
        .await
        .unwrap()
}

async fn device(app: &TestApp, site_code: &str, code: &str, trainer: TrainerKind) -> i64 {
    server::testkit::db::devices::upsert(&app.db, site_code, code, trainer, 0)
        .await
        .unwrap();
    fixtures::device(&mut *conn(app).await, site_code, code)
        .await
        .unwrap()
        .0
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
    let mut c = conn(app).await;
    let session = fixtures::Session {
        id: &id,
        site_id,
        trainee_id: trainee,
        device_id: Some(device_id),
        mode,
        configuration: None,
        protocol,
        status: "ended",
        started_at_ms,
        ended_at_ms: Some(started_at_ms + 600_000),
    };
    fixtures::session(&mut c, &session).await.unwrap();
    for (k, it) in items.iter().enumerate() {
        let trial = Uuid::now_v7().to_string();
        let at = started_at_ms + k as i64 * 10_000;
        let row = fixtures::Trial {
            session_id: Some(&id),
            trainee_id: Some(trainee),
            configuration: it.configuration,
            outcome: it.outcome,
            judgment: it.judgment,
            ended_at_ms: Some(at + 2_500),
            sample_count: 100,
            ..fixtures::Trial::new(
                &trial,
                device_id,
                site_id,
                it.condition,
                it.parameter_set,
                at,
            )
        };
        fixtures::trial(&mut c, &row).await.unwrap();
        if protocol.is_some() {
            let item = fixtures::TestItem {
                session_id: &id,
                position: k as i64 + 1,
                condition: it.condition,
                configuration: it.configuration,
                trial_id: Some(&trial),
                presented_at_ms: Some(at),
                judgment: it.judgment,
                judged_at_ms: it.judgment.map(|_| at + 2_000),
            };
            fixtures::test_item(&mut c, &item).await.unwrap();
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
    let mut c = conn(app).await;
    let submission = Uuid::now_v7().to_string();
    let response = fixtures::Response {
        submission_id: &submission,
        instrument_id: instrument,
        respondent_id: respondent,
        site_id,
        session_id: None,
        configuration: None,
        parameter_set: Some(parameter_set),
        submitted_at_ms: T0,
    };
    let rid = fixtures::response(&mut c, &response).await.unwrap();
    for (code, score) in answers {
        fixtures::answer(&mut c, rid, instrument, code, *score)
            .await
            .unwrap();
    }
}

async fn get_json(s: &TestClient, path: &str) -> Value {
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
