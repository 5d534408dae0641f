//! No leak of a hidden condition, by construction: while a blind or classification test of a
//! trainee is open, nothing they can read through any GET of the OpenAPI document changes
//! when they judge an item — except the session's own position and answer fields. A
//! judgment that moved a curriculum value, an analytics figure, an export row or an xAPI
//! statement would tell the trainee whether they were right.

use crate::fixture::trial;
use crate::helpers::*;
use crate::walk::{self, Values};
use protocol::{ConditionId, TrainerKind};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use uuid::Uuid;

/// The fields of the trainee's own answer: what they just wrote, when, and where they are.
const OWN_ANSWER_FIELDS: &[&str] = &["judgment", "judged_at", "judged_at_ms", "position"];

/// Templates whose answers are the session itself or its items/trials, where the trainee's
/// own answer legitimately shows.
fn own_answer_allowed(template: &str, leaf: &str) -> bool {
    let session_views = [
        "/api/v1/sessions",
        "/api/v1/sessions/{id}",
        "/api/v1/trials",
        "/api/v1/trials/{id}",
        "/api/v1/exports/{file}",
        "/api/v1/exports/xapi.json",
    ];
    session_views.contains(&template) && OWN_ANSWER_FIELDS.contains(&leaf)
}

/// An ended classification test and an ended DTR test of the trainee, judged, so that
/// analytics and progress have something to move.
async fn earlier_tests(app: &TestApp, trainee: i64, site: i64) {
    let mut conn = app.db.acquire().await.unwrap();
    for (protocol, mode, items) in [
        (
            "arm-classification",
            "classification",
            vec![("healthy", "healthy"), ("lr-1", "lr-2"), ("lp-2", "lp-2")],
        ),
        (
            "dtr-blind",
            "blind",
            vec![("dtr-1", "dtr-1"), ("dtr-2", "dtr-3")],
        ),
    ] {
        let id = Uuid::now_v7().to_string();
        let s = server::testkit::db::fixtures::Session {
            id: &id,
            site_id: site,
            trainee_id: trainee,
            device_id: None,
            mode,
            configuration: None,
            protocol: Some(protocol),
            status: "ended",
            started_at_ms: 1_000,
            ended_at_ms: Some(2_000),
        };
        server::testkit::db::fixtures::session(&mut conn, &s)
            .await
            .unwrap();
        for (i, (condition, judgment)) in items.iter().enumerate() {
            let item = server::testkit::db::fixtures::TestItem {
                session_id: &id,
                position: i as i64 + 1,
                condition,
                configuration: None,
                trial_id: None,
                presented_at_ms: Some(1_000 + i as i64),
                judgment: Some(judgment),
                judged_at_ms: Some(1_001 + i as i64),
            };
            server::testkit::db::fixtures::test_item(&mut conn, &item)
                .await
                .unwrap();
        }
    }
}

#[tokio::test]
async fn a_judgment_in_an_open_classification_test_changes_nothing_the_trainee_reads_but_their_answer()
 {
    judge_and_walk(TrainerKind::Arm, "classification", "arm-classification").await;
}

#[tokio::test]
async fn a_judgment_in_an_open_blind_dtr_test_changes_nothing_the_trainee_reads_but_their_answer() {
    judge_and_walk(TrainerKind::Ankle, "blind", "dtr-blind").await;
}

async fn judge_and_walk(trainer: TrainerKind, mode: &str, protocol: &str) {
    let app = spawn_app().await;
    let now = server::testkit::clock::now_ms();
    let device = format!("{trainer}-1");
    server::testkit::db::devices::upsert(&app.db, "demo", &device, trainer, now)
        .await
        .unwrap();
    let student = app.login_demo(STUDENT).await;
    let me = student.id();
    let site: i64 = sqlx::query_scalar("SELECT site_id FROM users WHERE id = ?")
        .bind(me)
        .fetch_one(&app.db)
        .await
        .unwrap();
    earlier_tests(&app, me, site).await;

    let r = student
        .post(
            "/api/v1/sessions",
            &json!({"device": device, "mode": mode, "protocol": protocol}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let sid = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let truth: Vec<String> = sqlx::query_scalar(
        "SELECT condition FROM test_items WHERE session_id = ? ORDER BY position",
    )
    .bind(&sid)
    .fetch_all(&app.db)
    .await
    .unwrap();
    // Two items presented, their trials delivered; the first judged before the walk.
    let mut trial_ids = Vec::new();
    for (i, condition) in truth.iter().take(2).enumerate() {
        let r = student
            .post(&format!("/api/v1/sessions/{sid}/next"), &json!({}))
            .await;
        assert_eq!(r.status(), 200);
        let p: Value = r.json().await.unwrap();
        let mut t = trial(
            "demo",
            &device,
            trainer,
            None,
            condition.parse::<ConditionId>().unwrap(),
            None,
        );
        t.id = p["trial_id"].as_str().unwrap().parse().unwrap();
        server::testkit::db::trials::insert_idempotent(&app.db, &t)
            .await
            .unwrap();
        trial_ids.push(t.id.to_string());
        if i == 0 {
            let r = student
                .post(
                    &format!("/api/v1/sessions/{sid}/judgments"),
                    &json!({"position": 1, "judgment": condition}),
                )
                .await;
            assert_eq!(r.status(), 204);
        }
    }

    let doc: Value = student.get_json("/api/v1/openapi.json").await.unwrap();
    let cohort: i64 = sqlx::query_scalar("SELECT cohort_id FROM cohort_members WHERE user_id = ?")
        .bind(me)
        .fetch_one(&app.db)
        .await
        .unwrap();
    let (me_s, site_s, cohort_s) = (me.to_string(), site.to_string(), cohort.to_string());
    let mut values = Values::default();
    values.set("sessions/id", &[&sid]);
    values.set("trials/id", &[&trial_ids[0], &trial_ids[1]]);
    values.set("users/id", &[&me_s]);
    values.set("sites/id", &[&site_s]);
    values.set("cohorts/id", &[&cohort_s]);
    values.set("parameter-sets/id", &["1"]);
    values.set("instruments/id", &["1", "4"]);
    values.set("responses/id", &["1"]);
    values.set("studies/id", &["1"]);
    values.set("datasets/id", &["1"]);
    values.set("trials/n", &["1"]);
    values.set("?session", &[&sid]);
    values.set("?trainee", &[&me_s]);
    values.set("?cohort", &[&cohort_s]);
    values.set("?mode", &["classification", "blind"]);
    values.set("?protocol", &["arm-classification", "dtr-blind"]);
    let conditions: Vec<String> = trainer.conditions().iter().map(|c| c.to_string()).collect();
    values
        .0
        .insert("?condition".into(), conditions.into_iter().collect());
    let calls = walk::calls(&doc, &values);

    let before = walk::snapshot(&student, &calls).await;
    let r = student
        .post(
            &format!("/api/v1/sessions/{sid}/judgments"),
            &json!({"position": 2, "judgment": truth[1]}),
        )
        .await;
    assert_eq!(r.status(), 204);
    let after = walk::snapshot(&student, &calls).await;

    let mut leaks: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for ((call, a), (_, b)) in before.iter().zip(&after) {
        let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
        for k in keys {
            if a.get(k) == b.get(k) {
                continue;
            }
            if own_answer_allowed(&call.template, walk::leaf_name(k)) {
                continue;
            }
            leaks.entry(call.url.clone()).or_default().push(format!(
                "{k}: {:?} → {:?}",
                a.get(k),
                b.get(k)
            ));
        }
    }
    let (templates, ok, fields) = walk::coverage(&after);
    println!(
        "leak walk ({protocol}): {} calls over {templates} GET endpoints of the document ({ok} answered 200), {fields} fields compared",
        calls.len()
    );
    assert!(ok >= 20, "the walk reached too few endpoints: {ok}");
    assert!(
        leaks.is_empty(),
        "a judgment in an open test moved what the trainee reads:\n{}",
        leaks
            .iter()
            .map(|(url, d)| format!("{url}\n  {}", d.join("\n  ")))
            .collect::<Vec<_>>()
            .join("\n")
    );
}
