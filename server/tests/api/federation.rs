//! The federation outbox (issue 16): which writes queue a de-identified study record, in the
//! write's own transaction, and `GET /api/v1/federation`.

use crate::fixture::{trial, user};
use crate::helpers::*;
use protocol::fed::{FedBody, FedRecord};
use protocol::{ConditionId, TrainerKind};
use reqwest::StatusCode;
use serde_json::{Value, json};
use server::testkit::db;
use server::testkit::domain::{Role, SessionMode};
use uuid::Uuid;

/// The queued records, oldest first.
async fn outbox(app: &TestApp) -> Vec<FedRecord> {
    let rows: Vec<Vec<u8>> = sqlx::query_scalar("SELECT payload FROM fed_outbox ORDER BY seq")
        .fetch_all(&app.db)
        .await
        .unwrap();
    rows.iter()
        .map(|p| protocol::decode(p).expect("a queued record decodes"))
        .collect()
}

fn kinds(records: &[FedRecord]) -> Vec<&'static str> {
    records.iter().map(|r| r.body.kind()).collect()
}

async fn demo_site(app: &TestApp) -> i64 {
    sqlx::query_scalar("SELECT id FROM sites WHERE code = 'demo'")
        .fetch_one(&app.db)
        .await
        .unwrap()
}

/// A federated study created over the API with the global id central knows; its local id.
async fn federated_study(app: &TestApp, global: Uuid) -> i64 {
    let admin = app.login_demo(ADMIN).await;
    let (status, body) = admin
        .post_json(
            "/api/v1/studies",
            &json!({"code": "fed-2026", "title": "Federated", "global_id": global}),
        )
        .await
        .unwrap();
    assert_eq!(status, 201, "{body}");
    assert_eq!(body["global_id"], global.to_string());
    assert_eq!(body["federated"], true);
    body["id"].as_i64().unwrap()
}

async fn consent(client: &TestClient, study: i64) {
    let (status, body) = client
        .post_json(
            &format!("/api/v1/studies/{study}/participants"),
            &json!({"consent_version": "v1"}),
        )
        .await
        .unwrap();
    assert_eq!(status, 201, "{body}");
}

#[tokio::test]
async fn a_consenting_participants_trial_is_queued_by_pseudonym_and_no_one_elses() {
    let app = spawn_app().await;
    let demo = demo_site(&app).await;
    server::testkit::demo_device(&app.db, "arm-1", TrainerKind::Arm)
        .await
        .unwrap();
    let global = Uuid::now_v7();
    let study = federated_study(&app, global).await;
    let student = app.login_demo(STUDENT).await;
    consent(&student, study).await;
    let student_id = student.my_id().await.unwrap();
    // Another trainee of the same site, who has not consented.
    let other = user(&app, "other@demo.local", Role::Student, demo).await;
    // A study of the site that is not federated: its participant's records stay here.
    let local = {
        let mut tx = db::begin_write(&app.db).await.unwrap();
        let id = db::studies::create(&mut tx, "local-1", "Local", demo, student_id, false)
            .await
            .unwrap();
        db::studies::enrol(&mut tx, id, other, "v1", other)
            .await
            .unwrap();
        tx.commit().await.unwrap();
        id
    };
    assert_eq!(kinds(&outbox(&app).await), ["participant"]);

    let mine = trial(
        "demo",
        "arm-1",
        TrainerKind::Arm,
        Some(student_id),
        ConditionId::LeadPipe(2),
        None,
    );
    let theirs = trial(
        "demo",
        "arm-1",
        TrainerKind::Arm,
        Some(other),
        ConditionId::LeadPipe(3),
        None,
    );
    let unattributed = trial(
        "demo",
        "arm-1",
        TrainerKind::Arm,
        None,
        ConditionId::LeadPipe(1),
        None,
    );
    for t in [&mine, &theirs, &unattributed] {
        db::trials::insert_idempotent(&app.db, t).await.unwrap();
    }
    // The same trial offered again is stored once, and queued once.
    db::trials::insert_idempotent(&app.db, &mine).await.unwrap();

    let queued = outbox(&app).await;
    assert_eq!(kinds(&queued), ["participant", "trial"]);
    let record = &queued[1];
    record.check().unwrap();
    assert_eq!(record.study, global);
    assert_eq!(record.site, "demo");
    let FedBody::Trial(t) = &record.body else {
        unreachable!()
    };
    assert_eq!(t.trial_id, mine.id);
    assert_eq!(t.condition, ConditionId::LeadPipe(2));
    assert_eq!(t.device, "arm-1");
    assert_eq!(t.sample_count, 2000);
    assert!(!t.trace_zstd.is_empty());
    // The pseudonym is the study export's, and nothing names the person.
    let admin = app.login_demo(ADMIN).await;
    let csv = admin
        .get(&format!("/api/v1/exports/studies/{study}/trials.csv"))
        .await
        .text()
        .await
        .unwrap();
    let exported = csv.lines().nth(1).unwrap().split(',').next().unwrap();
    assert_eq!(record.participant, exported);
    assert_eq!(queued[0].participant, exported);
    let payloads: Vec<Vec<u8>> = sqlx::query_scalar("SELECT payload FROM fed_outbox")
        .fetch_all(&app.db)
        .await
        .unwrap();
    for p in &payloads {
        let text = String::from_utf8_lossy(p);
        assert!(!text.contains("@demo.local"), "an e-mail in a record");
        assert!(!text.contains("Student"), "a name in a record");
    }
    assert!(
        outbox(&app)
            .await
            .iter()
            .all(|r| r.body.kind() != "trial" || r.participant == exported),
        "the non-consenting trainee's trial is not queued"
    );
    let _ = local;

    // The admins' view.
    let view: Value = admin.get_json("/api/v1/federation").await.unwrap();
    assert_eq!(view["outbox_depth"], 2, "{view}");
    assert_eq!(view["delivering"], false);
    assert_eq!(view["dead_letter_count"], 0);
    assert_eq!(
        student.get("/api/v1/federation").await.status(),
        StatusCode::FORBIDDEN
    );
    // The study's view shows its global id.
    let shown: Value = admin
        .get_json(&format!("/api/v1/studies/{study}"))
        .await
        .unwrap();
    assert_eq!(shown["global_id"], global.to_string());
    // A second study with the same global id is refused, naming the field.
    let r = admin
        .post(
            "/api/v1/studies",
            &json!({"code": "fed-again", "title": "Again", "global_id": global}),
        )
        .await;
    let (_, field) = error_of(r, StatusCode::CONFLICT).await;
    assert_eq!(field.as_deref(), Some("global_id"));
}

#[tokio::test]
async fn a_tests_trials_and_judgments_wait_for_its_end() {
    let app = spawn_app().await;
    let demo = demo_site(&app).await;
    let (ankle, _) = server::testkit::demo_device(&app.db, "ankle-1", TrainerKind::Ankle)
        .await
        .unwrap();
    let study = federated_study(&app, Uuid::now_v7()).await;
    let student = app.login_demo(STUDENT).await;
    consent(&student, study).await;
    let student_id = student.my_id().await.unwrap();

    let session = Uuid::now_v7().to_string();
    let sequence = [ConditionId::Dtr(2), ConditionId::Dtr(4)];
    let mut tx = db::begin_write(&app.db).await.unwrap();
    db::sessions::create(
        &mut tx,
        &db::sessions::NewSession {
            id: &session,
            site_id: demo,
            trainee_id: student_id,
            instructor_id: None,
            device_id: Some(ankle),
            study_id: Some(study),
            mode: SessionMode::Blind,
            configuration: None,
            protocol: Some(protocol::TestProtocol::DtrBlind),
            parameter_set: None,
            sequence: &sequence,
        },
        student_id,
    )
    .await
    .unwrap();
    let mut first = trial(
        "demo",
        "ankle-1",
        TrainerKind::Ankle,
        None,
        ConditionId::Dtr(2),
        None,
    );
    first.maneuver = Some("tap".into());
    assert!(
        db::sessions::mark_presented(&mut tx, &session, 1, &first.id.to_string(), student_id)
            .await
            .unwrap()
    );
    tx.commit().await.unwrap();
    // The trial arrives while the test runs: it belongs to the test, and waits.
    db::trials::insert_idempotent(&app.db, &first)
        .await
        .unwrap();
    let mut tx = db::begin_write(&app.db).await.unwrap();
    db::sessions::record_judgment(&mut tx, &session, 1, "dtr-3", student_id)
        .await
        .unwrap();
    tx.commit().await.unwrap();
    assert_eq!(
        kinds(&outbox(&app).await),
        ["participant"],
        "nothing of an open test is queued"
    );

    let mut tx = db::begin_write(&app.db).await.unwrap();
    assert!(
        db::sessions::end(&mut tx, &session, student_id)
            .await
            .unwrap()
    );
    tx.commit().await.unwrap();
    let queued = outbox(&app).await;
    assert_eq!(
        kinds(&queued),
        ["participant", "session", "judgment", "judgment", "trial"]
    );
    let judged: Vec<_> = queued
        .iter()
        .filter_map(|r| match &r.body {
            FedBody::Judgment(j) => Some((j.position, j.condition, j.judgment, j.trial_id)),
            _ => None,
        })
        .collect();
    assert_eq!(
        judged,
        [
            (
                1,
                ConditionId::Dtr(2),
                Some(ConditionId::Dtr(3)),
                Some(first.id)
            ),
            (2, ConditionId::Dtr(4), None, None),
        ]
    );
    for r in &queued {
        r.check().unwrap();
    }

    // A trial of the test that arrives after its end is queued as it comes.
    let late = trial(
        "demo",
        "ankle-1",
        TrainerKind::Ankle,
        Some(student_id),
        ConditionId::Dtr(4),
        Some(&session),
    );
    db::trials::insert_idempotent(&app.db, &late).await.unwrap();
    assert_eq!(outbox(&app).await.len(), 6);
}

#[tokio::test]
async fn a_withdrawal_queues_a_withdrawal_and_nothing_after_it() {
    let app = spawn_app().await;
    server::testkit::demo_device(&app.db, "arm-1", TrainerKind::Arm)
        .await
        .unwrap();
    let study = federated_study(&app, Uuid::now_v7()).await;
    let student = app.login_demo(STUDENT).await;
    consent(&student, study).await;
    let student_id = student.my_id().await.unwrap();
    let r = student
        .send(
            reqwest::Method::DELETE,
            &format!("/api/v1/studies/{study}/participants/me"),
            None,
        )
        .await;
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    let queued = outbox(&app).await;
    assert_eq!(kinds(&queued), ["participant", "withdrawal"]);
    assert_eq!(queued[0].participant, queued[1].participant);
    let FedBody::Withdrawal(w) = &queued[1].body else {
        unreachable!()
    };
    assert!(w.withdrawn_at_unix_ms > 0);
    // After the withdrawal, their trials are no longer the study's.
    let t = trial(
        "demo",
        "arm-1",
        TrainerKind::Arm,
        Some(student_id),
        ConditionId::LeadPipe(2),
        None,
    );
    db::trials::insert_idempotent(&app.db, &t).await.unwrap();
    assert_eq!(outbox(&app).await.len(), 2);
}

/// Writes a questionnaire response in a transaction it returns, with the outbox rows the
/// transaction sees.
async fn respond(
    app: &TestApp,
    student: i64,
    site: i64,
    item: i64,
    submission: &str,
) -> (sqlx::Transaction<'static, sqlx::Sqlite>, i64) {
    let mut tx = db::begin_write(&app.db).await.unwrap();
    db::instruments::insert_response(
        &mut tx,
        &db::instruments::NewResponse {
            submission_id: submission,
            instrument_id: 4,
            respondent_id: student,
            site_id: site,
            session_id: None,
            configuration: None,
            parameter_set: None,
            answers: &[(item, 4)],
        },
    )
    .await
    .unwrap();
    let queued: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM fed_outbox")
        .fetch_one(&mut *tx)
        .await
        .unwrap();
    (tx, queued)
}

#[tokio::test]
async fn a_rolled_back_write_leaves_no_outbox_row() {
    let app = spawn_app().await;
    let demo = demo_site(&app).await;
    let study = federated_study(&app, Uuid::now_v7()).await;
    let student = app.login_demo(STUDENT).await;
    consent(&student, study).await;
    let student_id = student.my_id().await.unwrap();
    let item: i64 = sqlx::query_scalar("SELECT id FROM instrument_items WHERE instrument_id = 4")
        .fetch_one(&app.db)
        .await
        .unwrap();
    // Within the transaction the record is queued; rolled back, neither row remains.
    let (tx, inside) = respond(&app, student_id, demo, item, "sub-rolled-back").await;
    assert_eq!(inside, 2);
    tx.rollback().await.unwrap();
    assert_eq!(kinds(&outbox(&app).await), ["participant"]);
    let responses: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM questionnaire_responses")
        .fetch_one(&app.db)
        .await
        .unwrap();
    assert_eq!(responses, 0);
    // Committed, both are there.
    let (tx, _) = respond(&app, student_id, demo, item, "sub-kept").await;
    tx.commit().await.unwrap();
    let queued = outbox(&app).await;
    assert_eq!(kinds(&queued), ["participant", "response"]);
    let FedBody::Response(r) = &queued[1].body else {
        unreachable!()
    };
    assert_eq!(r.submission_id, "sub-kept");
    assert_eq!(r.answers.len(), 1);
    assert_eq!(r.answers[0].score, 4);
    queued[1].check().unwrap();
}

/// `server federation status|retry` against the running server's own database file.
fn federation_cli(app: &TestApp, args: &[&str]) -> (bool, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_server"))
        .arg("federation")
        .args(args)
        .arg("--data-dir")
        .arg(app._dir.path().join("data"))
        .output()
        .expect("the server binary runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

#[tokio::test]
async fn a_dead_letter_is_listed_and_put_back_in_the_outbox_from_the_command_line() {
    let app = spawn_app().await;
    let global = Uuid::now_v7();
    let study = federated_study(&app, global).await;
    let student = app.login_demo(STUDENT).await;
    consent(&student, study).await;
    let queued: Vec<String> = sqlx::query_scalar("SELECT record_id FROM fed_outbox")
        .fetch_all(&app.db)
        .await
        .unwrap();
    assert_eq!(queued.len(), 1, "the consent is queued");
    let id = &queued[0];
    db::fed::bury(
        &app.db,
        id,
        "permanent: the study is not registered at central",
    )
    .await
    .unwrap();

    let (ok, text) = federation_cli(&app, &["status"]);
    assert!(ok, "{text}");
    // A data directory with no database is refused, not answered from a new empty one.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_server"))
        .args(["federation", "status", "--data-dir"])
        .arg(app._dir.path().join("no-such-dir"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no database at"));
    assert!(!app._dir.path().join("no-such-dir").exists());
    assert!(
        text.contains("0 records wait for central; 1 dead letters"),
        "{text}"
    );
    assert!(
        text.contains(id) && text.contains("not registered at central"),
        "{text}"
    );
    let (ok, text) = federation_cli(&app, &["status", "--json"]);
    assert!(ok, "{text}");
    let v: Value = serde_json::from_str(&text).expect("status --json is JSON");
    assert_eq!(v["dead_letter_count"], 1);
    assert_eq!(v["dead_letters"][0]["record_id"], id.as_str());
    assert_eq!(v["dead_letters"][0]["kind"], "participant");

    // An unknown record is refused in words; nothing moves.
    let (ok, text) = federation_cli(&app, &["retry", "--record", "no-such-record"]);
    assert!(
        !ok && text.contains("no dead letter no-such-record"),
        "{text}"
    );
    let (ok, text) = federation_cli(&app, &["retry"]);
    assert!(
        !ok && text.contains("--record"),
        "retry needs a record or --all: {text}"
    );

    let (ok, text) = federation_cli(&app, &["retry", "--record", id]);
    assert!(ok, "{text}");
    assert!(text.contains("1 back in the outbox, 0 left"), "{text}");
    assert_eq!(kinds(&outbox(&app).await), ["participant"]);
    let dead: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM fed_dead_letters")
        .fetch_one(&app.db)
        .await
        .unwrap();
    assert_eq!(dead, 0);
    let audited: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM audit_log WHERE action = 'requeue' AND entity = 'fed_record' AND entity_id = ?",
    )
    .bind(id)
    .fetch_one(&app.db)
    .await
    .unwrap();
    assert_eq!(audited, 1, "the move is in the audit log");
    // The audit chain still holds after a write from another process.
    let v = db::audit::verify(&app.db).await.unwrap();
    assert!(v.broken.is_none(), "{v:?}");

    // A dead letter whose entity has a newer record queued stays where it is.
    db::fed::bury(&app.db, id, "permanent: again")
        .await
        .unwrap();
    sqlx::query(
        "INSERT INTO fed_outbox (record_id, study_id, site, kind, entity, payload, created_at_ms) \
         SELECT 'newer', study_id, site, kind, entity, payload, created_at_ms FROM fed_dead_letters WHERE record_id = ?",
    )
    .bind(id)
    .execute(&app.db)
    .await
    .unwrap();
    let (ok, text) = federation_cli(&app, &["retry", "--all"]);
    assert!(ok, "{text}");
    assert!(text.contains("0 back in the outbox, 1 left"), "{text}");
}
