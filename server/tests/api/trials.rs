//! The trial history (contract shape, filters, pagination) and idempotent storage.

use crate::fixture::trial;
use crate::helpers::*;
use protocol::{ConditionId, TrainerKind};
use serde_json::Value;
use server::testkit::db::trials::{InsertOutcome, insert_idempotent};

#[tokio::test]
async fn trials_are_stored_once_and_listed_newest_first_in_the_contract_shape() {
    let app = spawn_app().await;
    let student = app.login_demo(STUDENT).await;
    let mut ids = Vec::new();
    for (i, c) in [
        ConditionId::LeadPipe(1),
        ConditionId::Cogwheel(2),
        ConditionId::SpBiceps(3),
    ]
    .into_iter()
    .enumerate()
    {
        let mut t = trial(
            "demo",
            "arm-1",
            TrainerKind::Arm,
            Some(student.id()),
            c,
            None,
        );
        t.started_at_ms = 1_700_000_000_000 + i as i64 * 1000;
        t.tick_gaps = i as u64;
        assert_eq!(
            insert_idempotent(&app.db, &t).await.unwrap(),
            InsertOutcome::Inserted
        );
        // Re-delivery is recognised and changes nothing.
        let before = app.counts().await;
        assert_eq!(
            insert_idempotent(&app.db, &t).await.unwrap(),
            InsertOutcome::Duplicate
        );
        assert_eq!(app.counts().await, before);
        ids.push(t.id.to_string());
    }
    let list: Vec<Value> = student
        .get("/api/v1/trials?device=arm-1&limit=2")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(list.len(), 2);
    assert_eq!(list[0]["id"], ids[2].as_str());
    for key in [
        "id",
        "condition",
        "parameter_set",
        "started_at",
        "sample_count",
        "tick_gaps",
    ] {
        assert!(list[0].get(key).is_some(), "{key} in {}", list[0]);
    }
    assert_eq!(list[0]["condition"], "sp-biceps-3");
    assert_eq!(list[0]["parameter_set"], "arm-default@1");
    assert_eq!(list[0]["sample_count"], 2000);
    assert_eq!(list[0]["tick_gaps"], 2);
    assert_eq!(list[0]["started_at"], "2023-11-14T22:13:22Z");
    let page2: Vec<Value> = student
        .get("/api/v1/trials?device=arm-1&limit=2&offset=2")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(page2.len(), 1);
    assert_eq!(page2[0]["id"], ids[0].as_str());
    let by_condition: Vec<Value> = student
        .get("/api/v1/trials?condition=cr-2")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(by_condition.len(), 1);
    let ranged: Vec<Value> = student
        .get("/api/v1/trials?from=2023-11-14T22:13:21Z&to=2023-11-14T22:13:22Z")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(ranged.len(), 1);
    assert_eq!(ranged[0]["id"], ids[1].as_str());
    let one: Value = student
        .get(&format!("/api/v1/trials/{}", ids[1]))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(one["jitter"]["tau_avg_nm"], 1.05);
    // The list reads a page as one JSON array built in SQL, the single read as a row: both
    // must give the same trial, field for field.
    let all: Vec<Value> = student
        .get("/api/v1/trials?device=arm-1")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(all.len(), 3);
    for listed in &all {
        let single: Value = student
            .get(&format!(
                "/api/v1/trials/{}",
                listed["id"].as_str().unwrap()
            ))
            .await
            .json()
            .await
            .unwrap();
        assert_eq!(listed, &single);
    }
    // The same device code at a second site: an admin naming only the code sees both
    // devices' trials, naming the site too only that one's; the student still sees their own.
    let elsewhere = trial(
        "other",
        "arm-1",
        TrainerKind::Arm,
        None,
        ConditionId::LeadPipe(2),
        None,
    );
    insert_idempotent(&app.db, &elsewhere).await.unwrap();
    let admin = app.login_demo(ADMIN).await;
    for (who, path, n) in [
        (&admin, "/api/v1/trials?device=arm-1", 4),
        (&admin, "/api/v1/trials?device=arm-1&site=other", 1),
        (&admin, "/api/v1/trials?device=arm-1&site=demo", 3),
        (&student, "/api/v1/trials?device=arm-1", 3),
    ] {
        let list: Vec<Value> = who.get(path).await.json().await.unwrap();
        assert_eq!(list.len(), n, "{path}");
    }
    // A device that does not exist is a 404 naming the field, not an empty history.
    let missing = student.get("/api/v1/trials?device=no-such-device").await;
    assert_eq!(missing.status(), 404);
    let body: Value = missing.json().await.unwrap();
    assert_eq!(body["error"]["field"], "device", "{body}");
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial_traces")
        .fetch_one(&app.db)
        .await
        .unwrap();
    assert_eq!(n, 4, "one trace per stored trial");
}

#[tokio::test]
async fn a_used_parameter_set_cannot_change() {
    let app = spawn_app().await;
    let instructor = app.login_demo(INSTRUCTOR).await;
    let body =
        serde_json::json!({"name": "arm-default", "trainer": "arm", "params": {"tau_avg_nm": 1.2}});
    let v1: Value = instructor
        .post("/api/v1/parameter-sets", &body)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(v1["label"], "arm-default@1");
    let v2: Value = instructor
        .post("/api/v1/parameter-sets", &body)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(v2["label"], "arm-default@2");
    insert_idempotent(
        &app.db,
        &trial(
            "demo",
            "arm-1",
            TrainerKind::Arm,
            None,
            ConditionId::Healthy,
            None,
        ),
    )
    .await
    .unwrap();
    let err =
        sqlx::query("UPDATE parameter_sets SET params_json = '{}' WHERE label = 'arm-default@1'")
            .execute(&app.db)
            .await
            .unwrap_err();
    assert!(err.to_string().contains("cannot change"), "{err}");
    assert!(
        sqlx::query("DELETE FROM parameter_sets WHERE label = 'arm-default@1'")
            .execute(&app.db)
            .await
            .is_err()
    );
    // The unused version 2 is still editable at the database level.
    sqlx::query("UPDATE parameter_sets SET description = 'x' WHERE label = 'arm-default@2'")
        .execute(&app.db)
        .await
        .unwrap();
    let sets: Vec<Value> = instructor
        .get("/api/v1/parameter-sets?name=arm-default")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        sets.iter()
            .map(|s| s["in_use"].as_bool().unwrap())
            .collect::<Vec<_>>(),
        [true, false]
    );
}

#[tokio::test]
async fn changes_are_audited_with_before_and_after() {
    let app = spawn_app().await;
    let student = app.login_demo(STUDENT).await;
    let r = student
        .send(
            reqwest::Method::PATCH,
            "/api/v1/users/me",
            Some(&serde_json::json!({"job_title": "physician", "degree": "master"})),
        )
        .await;
    assert_eq!(r.status(), 200);
    let admin = app.login_demo(ADMIN).await;
    let log: Vec<Value> = admin
        .get(&format!(
            "/api/v1/audit?entity=user&entity_id={}",
            student.id()
        ))
        .await
        .json()
        .await
        .unwrap();
    let update = log.iter().find(|e| e["action"] == "update").unwrap();
    assert_eq!(update["actor_id"], student.id());
    let before: Value = serde_json::from_str(update["before_json"].as_str().unwrap()).unwrap();
    let after: Value = serde_json::from_str(update["after_json"].as_str().unwrap()).unwrap();
    assert!(before["job_title"].is_null());
    assert_eq!(after["job_title"], "physician");
}

#[tokio::test]
async fn invited_users_set_their_password_and_log_in() {
    let app = spawn_app().await;
    let instructor = app.login_demo(INSTRUCTOR).await;
    let r = instructor
        .post("/api/v1/users", &serde_json::json!({"email": "new@demo.local", "name": "New Student", "role": "student", "job_title": "resident"}))
        .await;
    assert_eq!(r.status(), 201);
    let inv: Value = r.json().await.unwrap();
    assert_eq!(inv["user"]["pending_invitation"], true);
    let token = inv["invite_token"].as_str().unwrap();
    let anon = app.anonymous();
    let r = anon
        .post(
            "/api/v1/auth/login",
            &serde_json::json!({"email": "new@demo.local", "password": "whatever1"}),
        )
        .await;
    assert_eq!(r.status(), 401, "no login before accepting");
    let r = anon
        .post(
            "/api/v1/auth/accept-invite",
            &serde_json::json!({"token": token, "password": "short"}),
        )
        .await;
    assert_eq!(
        error_of(r, reqwest::StatusCode::UNPROCESSABLE_ENTITY)
            .await
            .1
            .as_deref(),
        Some("password")
    );
    let r = anon
        .post(
            "/api/v1/auth/accept-invite",
            &serde_json::json!({"token": token, "password": "long enough now"}),
        )
        .await;
    assert_eq!(r.status(), 200);
    let r = anon
        .post(
            "/api/v1/auth/accept-invite",
            &serde_json::json!({"token": token, "password": "long enough now"}),
        )
        .await;
    assert_eq!(r.status(), 404, "an invitation works once");
    app.login("new@demo.local", "long enough now").await;
}

#[tokio::test]
async fn a_gateway_trial_record_maps_to_a_stored_trial() {
    let app = spawn_app().await;
    let record = protocol::TrialRecord {
        v: protocol::SCHEMA_VERSION,
        trial_id: uuid::Uuid::now_v7(),
        site: "demo".into(),
        device: "ankle-1".into(),
        trainer: TrainerKind::Ankle,
        condition: ConditionId::Clonus,
        parameter_set: "ankle-day2@1".into(),
        jitter_pct: 10.0,
        jitter: [("amplitude_deg".to_string(), 0.95)].into_iter().collect(),
        maneuver: Some(protocol::Maneuver::FastDorsiflexHold),
        started_at: "2025-03-01T10:00:00Z".into(),
        first_tick: 1000,
        last_tick: 4999,
        sample_count: 3990,
        tick_gaps: 10,
        summary: protocol::TrialSummary {
            clonus_state: Some(protocol::ClonusState::Sustained),
            clonus_beats: Some(7),
            ..Default::default()
        },
        trace_zstd: vec![0x28, 0xb5, 0x2f, 0xfd],
    };
    let row = server::testkit::db::trials::TrialInsert::from_record(&record).unwrap();
    assert_eq!(
        insert_idempotent(&app.db, &row).await.unwrap(),
        InsertOutcome::Inserted
    );
    let admin = app.login_demo(ADMIN).await;
    let t: Value = admin
        .get(&format!("/api/v1/trials/{}", record.trial_id))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(t["outcome"], "sustained");
    assert_eq!(t["metrics"]["clonus_beats"], 7);
    assert_eq!(t["ended_at"], "2025-03-01T10:00:03.999Z");
    assert_eq!(t["tick_gaps"], 10);
    let mut bad = record.clone();
    bad.started_at = "soon".into();
    assert!(server::testkit::db::trials::TrialInsert::from_record(&bad).is_err());
}
