//! Curriculum over HTTP: progress recomputed when trials land and test items are judged,
//! instructors' per-cohort criterion edits (validated, authorized, recomputing progress),
//! and technique feedback recomputed on ingest from recorded simulated traces.

use crate::helpers::*;
use protocol::{ConditionId, SCHEMA_VERSION, TraceColumns, TrainerKind, TrialAck, TrialRecord};
use reqwest::{Method, StatusCode};
use serde_json::{Value, json};
use server::testkit::db;
use uuid::Uuid;

struct World {
    app: TestApp,
    instructor: TestClient,
    student: i64,
    cohort: i64,
}

async fn world() -> World {
    let app = spawn_app().await;
    let instructor = app.login_demo(INSTRUCTOR).await;
    let student: i64 = sqlx::query_scalar("SELECT id FROM users WHERE email = ?")
        .bind(STUDENT)
        .fetch_one(&app.db)
        .await
        .unwrap();
    let cohort: i64 = sqlx::query_scalar("SELECT cohort_id FROM cohort_members WHERE user_id = ?")
        .bind(student)
        .fetch_one(&app.db)
        .await
        .unwrap();
    World {
        app,
        instructor,
        student,
        cohort,
    }
}

/// Stores an ended test session of `protocol` for `trainee` with `(condition, judgment)`
/// items, as the session endpoints leave it.
async fn judged_test(app: &TestApp, trainee: i64, protocol: &str, items: &[(&str, &str)]) {
    let id = Uuid::now_v7().to_string();
    let site: i64 = sqlx::query_scalar("SELECT site_id FROM users WHERE id = ?")
        .bind(trainee)
        .fetch_one(&app.db)
        .await
        .unwrap();
    let mode = if protocol == "dtr-blind" {
        "blind"
    } else {
        "classification"
    };
    let mut conn = app.db.acquire().await.unwrap();
    let session = db::fixtures::Session {
        id: &id,
        site_id: site,
        trainee_id: trainee,
        device_id: None,
        mode,
        configuration: None,
        protocol: Some(protocol),
        status: "ended",
        started_at_ms: 0,
        ended_at_ms: None,
    };
    db::fixtures::session(&mut conn, &session).await.unwrap();
    for (i, (condition, judgment)) in items.iter().enumerate() {
        let item = db::fixtures::TestItem {
            session_id: &id,
            position: i as i64 + 1,
            condition,
            configuration: None,
            trial_id: None,
            presented_at_ms: Some(i as i64),
            judgment: Some(judgment),
            judged_at_ms: Some(i as i64 + 1),
        };
        db::fixtures::test_item(&mut conn, &item).await.unwrap();
    }
}

/// The progress row of `criterion` in `user`'s progress as `s` sees it.
async fn row(s: &TestClient, user: i64, criterion: &str) -> Value {
    let r = s
        .get(&format!("/api/v1/curriculum/progress?user={user}"))
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let rows: Vec<Value> = r.json().await.unwrap();
    rows.into_iter()
        .find(|r| r["criterion"] == criterion)
        .unwrap_or_else(|| panic!("no {criterion} row"))
}

fn dtr_items(correct: usize) -> Vec<(&'static str, &'static str)> {
    let levels = ["dtr-2", "dtr-3", "dtr-4"];
    (0..9)
        .map(|i| {
            let truth = levels[i % 3];
            (
                truth,
                if i < correct {
                    truth
                } else {
                    levels[(i + 1) % 3]
                },
            )
        })
        .collect()
}

#[tokio::test]
async fn editing_a_criterion_recomputes_the_cohorts_progress() {
    let w = world().await;
    judged_test(&w.app, w.student, "dtr-blind", &dtr_items(7)).await;
    db::curriculum::recompute_user(&w.app.db, w.student)
        .await
        .unwrap();
    let before = row(&w.instructor, w.student, "dtr-blind").await;
    assert_eq!(
        (before["value"].as_f64(), before["met"].as_bool()),
        (Some(7.0), Some(false))
    );
    assert_eq!(before["module_status"], "in_progress");

    let r = w
        .instructor
        .send(
            Method::PUT,
            &format!("/api/v1/cohorts/{}/curriculum/criteria/dtr-blind", w.cohort),
            Some(&json!({"items": 9, "min_correct": 7})),
        )
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let c: Value = r.json().await.unwrap();
    assert_eq!(
        (c["threshold"].as_f64(), c["overridden"].as_bool()),
        (Some(7.0), Some(true))
    );

    let after = row(&w.instructor, w.student, "dtr-blind").await;
    assert_eq!(
        (after["met"].as_bool(), after["threshold"].as_f64()),
        (Some(true), Some(7.0))
    );
    assert_eq!(after["module_status"], "mastered");
    let cohort: Value = w
        .instructor
        .get(&format!("/api/v1/cohorts/{}/curriculum/progress", w.cohort))
        .await
        .json()
        .await
        .unwrap();
    let achilles = cohort["modules"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["module"] == "achilles-reflex")
        .unwrap();
    assert_eq!(achilles["mastered"], 1);
    // The defaults are untouched: outside the cohort the criterion still needs 8.
    let defaults: Value = w
        .instructor
        .get("/api/v1/curriculum")
        .await
        .json()
        .await
        .unwrap();
    let dtr = defaults["criteria"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["code"] == "dtr-blind")
        .unwrap();
    assert_eq!(dtr["threshold"], 8.0);
}

#[tokio::test]
async fn bad_criterion_edits_are_400_naming_the_field_and_change_nothing() {
    let w = world().await;
    let before = w.app.counts().await;
    let path = |c: &str| format!("/api/v1/cohorts/{}/curriculum/criteria/{c}", w.cohort);
    let cases: [(&str, Value, StatusCode, Option<&str>); 6] = [
        (
            "dtr-blind",
            json!({"items": 9, "min_correct": 10}),
            StatusCode::BAD_REQUEST,
            Some("min_correct"),
        ),
        (
            "dtr-blind",
            json!({"items": 9}),
            StatusCode::BAD_REQUEST,
            Some("min_correct"),
        ),
        (
            "clonus-sustained",
            json!({"configurations": ["standing"], "max_attempts": 2, "sessions": 3}),
            StatusCode::BAD_REQUEST,
            Some("configurations[0]"),
        ),
        (
            "arm-classification",
            json!({"items": 15, "min_accuracy_pct": 0}),
            StatusCode::BAD_REQUEST,
            Some("min_accuracy_pct"),
        ),
        (
            "severity-separation",
            json!({"window": 10, "min_pct": 90, "sessions": 2}),
            StatusCode::BAD_REQUEST,
            Some("sessions"),
        ),
        (
            "no-such-criterion",
            json!({"items": 9, "min_correct": 8}),
            StatusCode::NOT_FOUND,
            Some("criterion"),
        ),
    ];
    for (criterion, body, status, field) in cases {
        let r = w
            .instructor
            .send(Method::PUT, &path(criterion), Some(&body))
            .await;
        let (_, got) = error_of(r, status).await;
        assert_eq!(got.as_deref(), field, "{criterion} {body}");
    }
    assert_eq!(w.app.counts().await, before);
}

/// A recorded simulated trace (`fixtures/*.trace.zst`, written by the gateway's
/// `tests/outcome.rs`) as a gateway's trial record. Its summary claims sustained clonus and
/// carries no technique list (as an older gateway's); the server reads both from the trace.
fn record(name: &str, condition: ConditionId, trainer: TrainerKind) -> TrialRecord {
    let path = format!(
        "{}/tests/api/fixtures/{name}.trace.zst",
        env!("CARGO_MANIFEST_DIR")
    );
    let trace_zstd = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let trace: TraceColumns = protocol::decode_trace(&trace_zstd).unwrap();
    TrialRecord {
        v: SCHEMA_VERSION,
        trial_id: Uuid::now_v7(),
        site: "demo".into(),
        device: "ankle-1".into(),
        trainer,
        condition,
        parameter_set: "ankle-day1@1".into(),
        jitter_pct: 0.0,
        jitter: Default::default(),
        maneuver: None,
        started_at: "2026-12-13T10:00:00Z".into(),
        first_tick: trace.tick[0],
        last_tick: *trace.tick.last().unwrap(),
        sample_count: trace.len() as u64,
        tick_gaps: trace.tick_gaps(),
        summary: protocol::TrialSummary {
            clonus_state: Some(protocol::ClonusState::Sustained),
            ..Default::default()
        },
        trace_zstd,
    }
}

async fn offer(app: &TestApp, r: &TrialRecord) -> TrialAck {
    let key = format!("nmt/v1/{}/{}/trial", r.site, r.device);
    server::testkit::offer_trial(&app.db, &key, &protocol::encode(r)).await
}

#[tokio::test]
async fn ingest_recomputes_technique_from_the_trace_and_progress_of_the_trainee() {
    let w = world().await;
    // An open seated session on the device attributes the trials to the student.
    db::devices::upsert(
        &w.app.db,
        "demo",
        "ankle-1",
        TrainerKind::Ankle,
        server::testkit::clock::now_ms(),
    )
    .await
    .unwrap();
    let student = w.app.login_demo(STUDENT).await;
    let r = student
        .post(
            "/api/v1/sessions",
            &json!({"device": "ankle-1", "mode": "practice", "configuration": "seated"}),
        )
        .await;
    let status = r.status();
    let body: Value = r.json().await.unwrap();
    assert_eq!(status, StatusCode::CREATED, "{body}");

    let slow = record(
        "clonus_slow-dorsiflex",
        ConditionId::Clonus,
        TrainerKind::Ankle,
    );
    let key = format!("nmt/v1/{}/{}/trial", slow.site, slow.device);
    let (ack, corrected) =
        server::testkit::offer_trial_counted(&w.app.db, &key, &protocol::encode(&slow)).await;
    assert!(ack.stored, "{ack:?}");
    // Counted as corrected (`GET /ingest`'s `trials_summary_corrected`).
    assert_eq!(corrected.get("clonus_state"), Some(&1), "{corrected:?}");
    let metrics: String = sqlx::query_scalar("SELECT metrics_json FROM trials WHERE id = ?")
        .bind(slow.trial_id.to_string())
        .fetch_one(&w.app.db)
        .await
        .unwrap();
    let metrics: Value = serde_json::from_str(&metrics).unwrap();
    let velocity = metrics["technique"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["metric"] == "peak_dorsiflexion_velocity_dps")
        .expect("technique recomputed on ingest");
    assert_eq!(velocity["ok"], false);
    // The record claimed sustained clonus; its trace has none, and that is what was stored.
    let outcome: Option<String> = sqlx::query_scalar("SELECT outcome FROM trials WHERE id = ?")
        .bind(slow.trial_id.to_string())
        .fetch_one(&w.app.db)
        .await
        .unwrap();
    assert_eq!(outcome.as_deref(), Some("no_clonus"));
    assert_eq!(metrics["clonus_state"], "no_clonus", "{metrics}");
    let p = row(&student, w.student, "clonus-sustained").await;
    assert!(
        p["detail"].as_str().unwrap().contains("seated: 0 of 3"),
        "a false claim moves no progress: {p}"
    );

    // A trace that does show sustained clonus moves the student's clonus progress: seated 1
    // of 3 sessions.
    let hold = record(
        "clonus_fast-dorsiflex-hold",
        ConditionId::Clonus,
        TrainerKind::Ankle,
    );
    let ack = offer(&w.app, &hold).await;
    assert!(ack.stored, "{ack:?}");
    let p = row(&student, w.student, "clonus-sustained").await;
    assert!(
        p["detail"].as_str().unwrap().contains("seated: 1 of 3"),
        "{p}"
    );
}

#[tokio::test]
async fn a_stored_id_offered_again_with_other_content_keeps_the_first() {
    let w = world().await;
    let first = record(
        "clonus_fast-dorsiflex-hold",
        ConditionId::Clonus,
        TrainerKind::Ankle,
    );
    let ack = offer(&w.app, &first).await;
    assert!(ack.stored, "{ack:?}");
    // A lost ack: the same record again is a duplicate, acknowledged.
    let again = offer(&w.app, &first).await;
    assert!(again.stored, "{again:?}");
    // The same id with another trace (or condition) is not.
    let mut altered = first.clone();
    altered.condition = ConditionId::Healthy;
    altered.trace_zstd = record(
        "clonus_slow-dorsiflex",
        ConditionId::Clonus,
        TrainerKind::Ankle,
    )
    .trace_zstd;
    let refused = offer(&w.app, &altered).await;
    assert!(!refused.stored && refused.permanent, "{refused:?}");
    assert!(
        refused
            .reason
            .as_deref()
            .unwrap_or("")
            .contains("other content"),
        "{refused:?}"
    );
    let (condition,): (String,) = sqlx::query_as("SELECT condition FROM trials WHERE id = ?")
        .bind(first.trial_id.to_string())
        .fetch_one(&w.app.db)
        .await
        .unwrap();
    assert_eq!(condition, first.condition.to_string(), "the first is kept");
}

/// Issue 21: the preloaded questionnaires and modules cite the research by name; none of
/// their texts, as a student reads them, says "seed".
#[tokio::test]
async fn preloaded_texts_cite_the_research_not_the_seed() {
    let app = spawn_app().await;
    let student = app.login_demo(STUDENT).await;
    let mut texts = Vec::new();
    for id in 1..=4 {
        let r = student.get(&format!("/api/v1/instruments/{id}")).await;
        assert_eq!(r.status(), 200);
        texts.push(r.text().await.unwrap());
    }
    let r = student.get("/api/v1/curriculum").await;
    assert_eq!(r.status(), 200);
    texts.push(r.text().await.unwrap());
    let r = student.get("/api/v1/curriculum/progress").await;
    assert_eq!(r.status(), 200);
    texts.push(r.text().await.unwrap());
    for t in &texts {
        assert!(!t.to_lowercase().contains("seed"), "{t}");
    }
    assert!(
        texts[0].contains("Development and Validation of Lower- and Upper-Extremity"),
        "{}",
        texts[0]
    );
}
