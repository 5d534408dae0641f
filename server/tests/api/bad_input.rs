//! Bad input gets a 4xx naming the field and changes nothing (row counts compared).

use crate::helpers::*;
use reqwest::StatusCode;
use serde_json::{Value, json};

/// `(body, status, code, field)`; each is posted to `/api/v1/responses`.
fn check_cases() -> Vec<(Value, u16, &'static str, &'static str)> {
    let answers_ok = || json!([{"item": "useful-for-learning", "score": 4}]);
    let sub = uuid::Uuid::now_v7();
    vec![
        (
            json!({"submission_id": sub, "instrument_id": 4, "answers": [{"item": "useful-for-learning", "score": 0}]}),
            422,
            "invalid_field",
            "answers[0].score",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 4, "answers": [{"item": "useful-for-learning", "score": 6}]}),
            422,
            "invalid_field",
            "answers[0].score",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 4, "answers": [{"item": "useful-for-learning", "score": "4"}]}),
            422,
            "invalid_field",
            "answers[0].score",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 4, "answers": [{"item": "useful-for-learning", "score": 4.5}]}),
            422,
            "invalid_field",
            "answers[0].score",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 4, "answers": []}),
            422,
            "invalid_field",
            "answers.useful-for-learning",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 4, "answers": [{"item": "nope", "score": 3}]}),
            422,
            "invalid_field",
            "answers[0].item",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 4, "answers": [{"item": "useful-for-learning", "score": 3}, {"item": "useful-for-learning", "score": 4}]}),
            422,
            "invalid_field",
            "answers[1].item",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 4, "answers": answers_ok(), "mood": "good"}),
            422,
            "invalid_field",
            "mood",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 4, "answers": [{"item": "useful-for-learning", "score": 3, "note": "x"}]}),
            422,
            "invalid_field",
            "answers[0].note",
        ),
        (
            json!({"submission_id": "not-a-uuid", "instrument_id": 4, "answers": answers_ok()}),
            422,
            "invalid_field",
            "submission_id",
        ),
        (
            json!({"submission_id": sub, "instrument_id": "four", "answers": answers_ok()}),
            422,
            "invalid_field",
            "instrument_id",
        ),
        (
            json!({"submission_id": sub, "answers": answers_ok()}),
            422,
            "invalid_field",
            "instrument_id",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 999, "answers": answers_ok()}),
            404,
            "not_found",
            "instrument_id",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 4, "configuration": "standing", "answers": answers_ok()}),
            422,
            "invalid_field",
            "configuration",
        ),
        (
            json!({"submission_id": sub, "instrument_id": 4, "session_id": uuid::Uuid::now_v7(), "answers": answers_ok()}),
            422,
            "invalid_field",
            "session_id",
        ),
    ]
}

#[tokio::test]
async fn bad_questionnaire_responses_are_refused_and_change_nothing() {
    let app = spawn_app().await;
    let s = app.login_demo(STUDENT).await;
    let before = app.counts().await;
    for (body, status, code, field) in check_cases() {
        let r = s.post("/api/v1/responses", &body).await;
        let (c, f) = error_of(r, StatusCode::from_u16(status).unwrap()).await;
        assert_eq!((c.as_str(), f.as_deref()), (code, Some(field)), "{body}");
    }
    // A 10 MB body.
    let big = format!(
        "{{\"submission_id\": \"{}\", \"instrument_id\": 4, \"answers\": [], \"pad\": \"{}\"}}",
        uuid::Uuid::now_v7(),
        "x".repeat(10 * 1024 * 1024)
    );
    let r = s
        .post_raw("/api/v1/responses", "application/json", big.into_bytes())
        .await;
    let (c, f) = error_of(r, StatusCode::PAYLOAD_TOO_LARGE).await;
    assert_eq!(
        (c.as_str(), f.as_deref()),
        ("payload_too_large", Some("body"))
    );
    // Not JSON at all.
    let r = s
        .post_raw(
            "/api/v1/responses",
            "application/json",
            b"{\"answers\": [".to_vec(),
        )
        .await;
    assert_eq!(
        error_of(r, StatusCode::BAD_REQUEST).await.0,
        "malformed_json"
    );
    assert_eq!(app.counts().await, before, "bad input changed the database");
}

#[tokio::test]
async fn a_duplicate_submission_is_refused_and_stored_once() {
    let app = spawn_app().await;
    let s = app.login_demo(STUDENT).await;
    let body = json!({"submission_id": uuid::Uuid::now_v7(), "instrument_id": 3, "answers": [
        {"item": "lr-resistance-magnitude", "score": 3}, {"item": "lr-range-of-motion", "score": 2},
        {"item": "cr-frequency", "score": 3}, {"item": "cr-magnitude", "score": 4}, {"item": "sp-catch-angle", "score": 1},
        {"item": "sp-catch-tone", "score": 5}, {"item": "sp-release-tone", "score": 3}, {"item": "sp-post-catch-tone", "score": 3},
        {"item": "sp-range-of-motion", "score": 3}]});
    let r = s.post("/api/v1/responses", &body).await;
    assert_eq!(r.status(), 201);
    let stored: Value = r.json().await.unwrap();
    assert_eq!(stored["answers"].as_array().unwrap().len(), 9);
    let after_first = app.counts().await;
    let r = s.post("/api/v1/responses", &body).await;
    let (code, field) = error_of(r, StatusCode::CONFLICT).await;
    assert_eq!(
        (code.as_str(), field.as_deref()),
        ("conflict", Some("submission_id"))
    );
    assert_eq!(app.counts().await, after_first);
    // Missing one required item of the nine.
    let mut missing = body.clone();
    missing["submission_id"] = json!(uuid::Uuid::now_v7());
    missing["answers"].as_array_mut().unwrap().remove(4);
    let (_, field) = error_of(
        s.post("/api/v1/responses", &missing).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(field.as_deref(), Some("answers.sp-catch-angle"));
    assert_eq!(app.counts().await, after_first);
    // The summary reports mean, SD and SE per item.
    let summary: Vec<Value> = s
        .get("/api/v1/instruments/3/summary")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(summary.len(), 9);
    assert_eq!(summary[0]["n"], 1);
    assert_eq!(summary[0]["mean"], 3.0);
}

#[tokio::test]
async fn bad_writes_elsewhere_name_their_field_and_change_nothing() {
    let app = spawn_app().await;
    let admin = app.login_demo(ADMIN).await;
    let instructor = app.login_demo(INSTRUCTOR).await;
    let before = app.counts().await;
    let cases: Vec<(&TestClient, &str, Value, u16, &str)> = vec![
        (
            &admin,
            "/api/v1/sites",
            json!({"code": "Bad Code", "name": "x"}),
            422,
            "code",
        ),
        (
            &admin,
            "/api/v1/sites",
            json!({"code": "demo", "name": "dup"}),
            409,
            "code",
        ),
        (
            &admin,
            "/api/v1/sites",
            json!({"code": "ok", "name": ""}),
            422,
            "name",
        ),
        (
            &admin,
            "/api/v1/users",
            json!({"email": "x@demo.local", "name": "X", "role": "root"}),
            422,
            "role",
        ),
        (
            &admin,
            "/api/v1/users",
            json!({"email": "student@demo.local", "name": "X", "role": "student"}),
            409,
            "email",
        ),
        (
            &admin,
            "/api/v1/users",
            json!({"email": "x@demo.local", "name": "X", "role": "student", "experience_years": 300}),
            422,
            "experience_years",
        ),
        (
            &admin,
            "/api/v1/users",
            json!({"email": "x@demo.local", "name": "X", "role": "student", "job_title": "wizard"}),
            422,
            "job_title",
        ),
        (
            &admin,
            "/api/v1/users",
            json!({"email": "x@demo.local", "name": "X", "role": "student", "site_id": 999}),
            422,
            "site_id",
        ),
        (
            &instructor,
            "/api/v1/cohorts",
            json!({"name": "Demo cohort"}),
            409,
            "name",
        ),
        (
            &instructor,
            "/api/v1/parameter-sets",
            json!({"name": "p", "trainer": "leg", "params": {"k": 1}}),
            422,
            "trainer",
        ),
        (
            &instructor,
            "/api/v1/parameter-sets",
            json!({"name": "p", "trainer": "arm", "params": {"k": "stiff"}}),
            422,
            "params.k",
        ),
        (
            &instructor,
            "/api/v1/parameter-sets",
            json!({"name": "p", "trainer": "arm", "params": {}}),
            422,
            "params",
        ),
        (
            &instructor,
            "/api/v1/instruments",
            json!({"code": "s", "title": "S", "items": [], "scale_labels": []}),
            422,
            "items",
        ),
        (
            &instructor,
            "/api/v1/instruments",
            json!({"code": "s", "title": "S", "items": [{"code": "a", "prompt": "A"}], "scale_labels": [{"value": 0, "label": "z"}]}),
            422,
            "scale_labels[0].value",
        ),
        (
            &instructor,
            "/api/v1/instruments",
            json!({"code": "clonus-post-test", "title": "S", "items": [{"code": "a", "prompt": "A"}],
            "scale_labels": [{"value": 1, "label": "a"}, {"value": 2, "label": "b"}, {"value": 3, "label": "c"}, {"value": 4, "label": "d"}, {"value": 5, "label": "e"}]}),
            409,
            "code",
        ),
        (
            &instructor,
            "/api/v1/sessions",
            json!({"device": "nope", "mode": "practice"}),
            404,
            "device",
        ),
        (
            &instructor,
            "/api/v1/sessions",
            json!({"device": "x", "mode": "blind"}),
            422,
            "protocol",
        ),
        (
            &instructor,
            "/api/v1/sessions",
            json!({"device": "x", "mode": "exam"}),
            422,
            "mode",
        ),
    ];
    for (s, path, body, status, field) in cases {
        let r = s.post(path, &body).await;
        let (_, f) = error_of(r, StatusCode::from_u16(status).unwrap()).await;
        assert_eq!(f.as_deref(), Some(field), "{path} {body}");
    }
    let r = admin.get("/api/v1/trials?condition=lr-9").await;
    assert_eq!(
        error_of(r, StatusCode::UNPROCESSABLE_ENTITY)
            .await
            .1
            .as_deref(),
        Some("condition")
    );
    let r = admin.get("/api/v1/trials?from=yesterday").await;
    assert_eq!(
        error_of(r, StatusCode::UNPROCESSABLE_ENTITY)
            .await
            .1
            .as_deref(),
        Some("from")
    );
    let r = admin.get("/api/v1/trials/not-a-uuid").await;
    assert_eq!(
        error_of(r, StatusCode::UNPROCESSABLE_ENTITY)
            .await
            .1
            .as_deref(),
        Some("path")
    );
    assert_eq!(app.counts().await, before, "bad input changed the database");
}

#[tokio::test]
async fn answered_instruments_and_the_audit_log_cannot_be_edited_in_the_database() {
    let app = spawn_app().await;
    let s = app.login_demo(STUDENT).await;
    // Before any response the preloaded instrument could still be corrected.
    sqlx::query("UPDATE instruments SET title = title WHERE id = 4")
        .execute(&app.db)
        .await
        .unwrap();
    let body = json!({"submission_id": uuid::Uuid::now_v7(), "instrument_id": 4, "answers": [{"item": "useful-for-learning", "score": 5}]});
    assert_eq!(s.post("/api/v1/responses", &body).await.status(), 201);
    for sql in [
        "UPDATE instruments SET title = 'changed' WHERE id = 4",
        "UPDATE instrument_items SET prompt = 'changed' WHERE instrument_id = 4",
        "DELETE FROM instrument_items WHERE instrument_id = 4",
        "INSERT INTO instrument_items (instrument_id, position, code, prompt) VALUES (4, 9, 'x', 'x')",
        "UPDATE scale_labels SET label = 'changed' WHERE instrument_id = 4",
        "UPDATE audit_log SET action = 'x'",
        "DELETE FROM audit_log",
    ] {
        assert!(
            sqlx::query(sql).execute(&app.db).await.is_err(),
            "{sql} was allowed"
        );
    }
    // Versioning is the way to change it.
    let admin = app.login_demo(ADMIN).await;
    let r = admin
        .post("/api/v1/instruments/4/versions", &json!({"items": [{"code": "useful-for-learning", "prompt": "Useful?"}, {"code": "would-recommend", "prompt": "Recommend?"}],
            "scale_labels": [{"value": 1, "label": "a"}, {"value": 2, "label": "b"}, {"value": 3, "label": "c"}, {"value": 4, "label": "d"}, {"value": 5, "label": "e"}]}))
        .await;
    assert_eq!(r.status(), 201);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["code"], "usefulness");
    assert_eq!(v["version"], 2);
    assert_eq!(v["items"].as_array().unwrap().len(), 2);
}
