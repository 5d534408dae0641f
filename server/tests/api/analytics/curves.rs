//! Learning curves per trainee and per cohort.

use super::*;
use crate::helpers::*;
use protocol::TrainerKind;

#[tokio::test]
async fn learning_curves_per_trainee_and_cohort() {
    let app = spawn_app().await;
    let demo = site(&app, "demo").await;
    let arm = device(&app, "demo", "arm-1", TrainerKind::Arm).await;
    let student = demo_id(&app, STUDENT).await;
    let other = person(&app, "o@demo.local", demo, ("student", "none", 0.0, 0.0)).await;
    // The demo student: 2 practice trials, then a test with 3 of 4 right.
    session(
        &app,
        student,
        demo,
        arm,
        "practice",
        None,
        T0,
        &[judged("lr-1", "lr-1"), judged("lr-2", "lr-2")].map(|mut i| {
            i.judgment = None;
            i
        }),
    )
    .await;
    session(
        &app,
        student,
        demo,
        arm,
        "classification",
        Some("arm-classification"),
        T0 + 1_000_000,
        &[
            judged("lr-1", "lr-1"),
            judged("lr-2", "lr-2"),
            judged("cr-1", "cr-1"),
            judged("cr-2", "lr-2"),
        ],
    )
    .await;
    session(
        &app,
        other,
        demo,
        arm,
        "classification",
        Some("arm-classification"),
        T0,
        &[judged("healthy", "healthy")],
    )
    .await;
    let admin = app.login_demo(ADMIN).await;
    let c = get_json(&admin, "/api/v1/analytics/learning-curves").await;
    assert_eq!(c["trainees"], 2);
    let student_key = student.to_string();
    let mine = c["per_trainee"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["participant"].as_str() == Some(student_key.as_str()))
        .unwrap();
    let sessions = mine["sessions"].as_array().unwrap();
    assert_eq!(sessions.len(), 2);
    assert_eq!(sessions[0]["attempts"], 2);
    assert!(sessions[0]["accuracy_pct"].is_null());
    assert_eq!(sessions[1]["session_index"], 2);
    close(
        &sessions[1]["accuracy_pct"],
        75.0,
        "second session accuracy",
    );
    assert_eq!(c["cohort"][0]["trainees"], 2);
    close(
        &c["cohort"][0]["attempts"]["mean"],
        1.5,
        "first-session attempts",
    );
    // The student sees only their own curve; the instructor their cohort (the student).
    let s = app.login_demo(STUDENT).await;
    let own = get_json(&s, "/api/v1/analytics/learning-curves?per_trainee=false").await;
    assert_eq!(own["trainees"], 1);
    assert!(own["per_trainee"].as_array().unwrap().is_empty());
    let cohort: i64 = sqlx::query_scalar("SELECT id FROM cohorts LIMIT 1")
        .fetch_one(&app.db)
        .await
        .unwrap();
    let i = app.login_demo(INSTRUCTOR).await;
    let theirs = get_json(
        &i,
        &format!("/api/v1/analytics/learning-curves?cohort={cohort}"),
    )
    .await;
    assert_eq!(theirs["trainees"], 1);
    let one = get_json(
        &admin,
        &format!("/api/v1/analytics/learning-curves?trainee={other}"),
    )
    .await;
    assert_eq!(one["trainees"], 1);
}
