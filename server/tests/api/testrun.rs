//! Blind and classification tests: the sequence the research used, the device driven through
//! the link, and no leak of the hidden condition to the trainee before the end.

use crate::fixture::trial;
use crate::helpers::*;
use protocol::{Command, ConditionId, TrainerKind};
use serde_json::{Value, json};
use std::collections::HashMap;

async fn setup() -> (TestApp, TestClient, TestClient) {
    let app = spawn_app().await;
    let now = server::testkit::clock::now_ms();
    server::testkit::db::devices::upsert(&app.db, "demo", "arm-1", TrainerKind::Arm, now)
        .await
        .unwrap();
    server::testkit::db::devices::upsert(&app.db, "demo", "ankle-1", TrainerKind::Ankle, now)
        .await
        .unwrap();
    let student = app.login_demo(STUDENT).await;
    let instructor = app.login_demo(INSTRUCTOR).await;
    (app, student, instructor)
}

/// A new clonus-induction session of the trainee on ankle-1, on the trainer's default set.
async fn clonus_session(student: &TestClient) -> String {
    let r = student
        .post(
            "/api/v1/sessions",
            &json!({"device": "ankle-1", "mode": "practice", "protocol": "clonus-induction"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned()
}

/// Everything a trainee can read about the test, as text.
async fn trainee_reads(s: &TestClient, session_id: &str) -> Vec<String> {
    let mut out = Vec::new();
    for path in [
        format!("/api/v1/sessions/{session_id}"),
        "/api/v1/sessions".to_string(),
        format!("/api/v1/trials?session={session_id}"),
        "/api/v1/trials?device=arm-1".to_string(),
        "/api/v1/trials".to_string(),
    ] {
        let r = s.get(&path).await;
        assert_eq!(r.status(), 200, "{path}");
        out.push(r.text().await.unwrap());
    }
    out
}

fn no_condition_in(bodies: &[String], judged: &[String]) {
    for body in bodies {
        let v: Value = serde_json::from_str(body).unwrap();
        for c in ConditionId::all() {
            let id = c.to_string();
            if judged.contains(&id) {
                continue; // The trainee's own answers are theirs to see.
            }
            assert!(
                !body.contains(&format!(":\"{id}\"")),
                "the hidden condition {id} leaked in {v}"
            );
        }
    }
}

#[tokio::test]
async fn an_arm_classification_test_runs_blind_and_reveals_only_at_the_end() {
    let (app, student, instructor) = setup().await;
    let r = student
        .post(
            "/api/v1/sessions",
            &json!({"device": "arm-1", "mode": "classification", "protocol": "arm-classification"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let created: Value = r.json().await.unwrap();
    let sid = created["id"].as_str().unwrap().to_owned();
    assert_eq!(created["items"].as_array().unwrap().len(), 15);
    assert!(
        created["items"]
            .as_array()
            .unwrap()
            .iter()
            .all(|i| i["condition"].is_null())
    );

    // The instructor (not the trainee) sees the sequence: the positive control of the leak check.
    let iv: Value = instructor
        .get(&format!("/api/v1/sessions/{sid}"))
        .await
        .json()
        .await
        .unwrap();
    let truth: Vec<String> = iv["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["condition"].as_str().unwrap().to_owned())
        .collect();
    let mut sorted = truth.clone();
    sorted.sort();
    let mut all: Vec<String> = TrainerKind::Arm
        .conditions()
        .iter()
        .map(|c| c.to_string())
        .collect();
    all.sort();
    assert_eq!(sorted, all, "each arm condition exactly once");

    no_condition_in(&trainee_reads(&student, &sid).await, &[]);

    // Judging before anything was presented is refused.
    let r = student
        .post(
            &format!("/api/v1/sessions/{sid}/judgments"),
            &json!({"position": 1, "judgment": "healthy"}),
        )
        .await;
    let (_, field) = error_of(r, reqwest::StatusCode::CONFLICT).await;
    assert_eq!(field.as_deref(), Some("position"));

    let mut judged = Vec::new();
    let mut expected_correct = 0;
    for (i, truth_i) in truth.iter().enumerate() {
        let r = student
            .post(&format!("/api/v1/sessions/{sid}/next"), &json!({}))
            .await;
        assert_eq!(r.status(), 200);
        let p: Value = r.json().await.unwrap();
        assert_eq!(p["position"], i as i64 + 1);
        assert_eq!(p["total"], 15);
        let body = p.to_string();
        assert!(!body.contains(&format!(":\"{truth_i}\"")));
        // The gateway delivers the trial record; it is stored as the trial queryable stores it.
        let mut t = trial(
            "demo",
            "arm-1",
            TrainerKind::Arm,
            None,
            truth_i.parse().unwrap(),
            None,
        );
        t.id = p["trial_id"].as_str().unwrap().parse().unwrap();
        server::testkit::db::trials::insert_idempotent(&app.db, &t)
            .await
            .unwrap();
        // Asking for the next one before judging is refused.
        let r = student
            .post(&format!("/api/v1/sessions/{sid}/next"), &json!({}))
            .await;
        assert_eq!(r.status(), 409);
        // Right for even positions, a wrong answer otherwise.
        let answer = if i % 2 == 0 {
            truth_i.clone()
        } else if truth_i == "healthy" {
            "lr-1".into()
        } else {
            "healthy".into()
        };
        if answer == *truth_i {
            expected_correct += 1;
        }
        judged.push(answer.clone());
        // Trials filtered by the hidden condition do not give it away.
        let by_condition: Vec<Value> = student
            .get(&format!("/api/v1/trials?condition={truth_i}"))
            .await
            .json()
            .await
            .unwrap();
        assert!(
            by_condition.is_empty(),
            "filtering by condition reveals the hidden trial"
        );
        no_condition_in(&trainee_reads(&student, &sid).await, &judged);
        let r = student
            .post(
                &format!("/api/v1/sessions/{sid}/judgments"),
                &json!({"position": i + 1, "judgment": answer}),
            )
            .await;
        assert_eq!(r.status(), 204);
        // A second judgment of the same item is a duplicate.
        let r = student
            .post(
                &format!("/api/v1/sessions/{sid}/judgments"),
                &json!({"position": i + 1, "judgment": answer}),
            )
            .await;
        assert_eq!(r.status(), 409);
    }
    let still_hidden: Value = student
        .get(&format!("/api/v1/sessions/{sid}"))
        .await
        .json()
        .await
        .unwrap();
    assert!(still_hidden["results"].is_null());
    assert!(
        still_hidden["items"]
            .as_array()
            .unwrap()
            .iter()
            .all(|i| i["condition"].is_null() && i["correct"].is_null())
    );

    // The device was driven to the hidden conditions, in order, each followed by a start.
    let sent = app.link.sent();
    let selected: Vec<String> = sent
        .iter()
        .filter_map(|(_, c)| match c {
            Command::SelectCondition { condition, .. } => Some(condition.to_string()),
            _ => None,
        })
        .collect();
    assert_eq!(selected, truth);
    assert_eq!(
        sent.iter()
            .filter(|(_, c)| matches!(c, Command::StartTrial { .. }))
            .count(),
        15
    );
    // `next` ends whatever trial runs on the device itself (the previous item's, or a
    // practice or autopilot trial before the first): each presentation stops the device
    // before selecting its condition, so a client need not know to.
    let kinds: Vec<&str> = sent
        .iter()
        .filter_map(|(_, c)| match c {
            Command::StopTrial => Some("stop"),
            Command::SelectCondition { .. } => Some("select"),
            Command::StartTrial { .. } => Some("start"),
            _ => None,
        })
        .collect();
    let mut expected = vec![];
    for _ in 0..15 {
        expected.extend(["stop", "select", "start"]);
    }
    assert_eq!(&kinds[..expected.len()], &expected[..]);

    let r = student
        .post(&format!("/api/v1/sessions/{sid}/end"), &json!({}))
        .await;
    assert_eq!(r.status(), 200);
    let ended: Value = r.json().await.unwrap();
    let items = ended["items"].as_array().unwrap();
    let revealed: Vec<&str> = items
        .iter()
        .map(|i| i["condition"].as_str().unwrap())
        .collect();
    assert_eq!(
        revealed,
        truth.iter().map(String::as_str).collect::<Vec<_>>()
    );
    let results = &ended["results"];
    assert_eq!(results["items"], 15);
    assert_eq!(results["correct"], expected_correct);
    let pct = results["agreement_pct"].as_f64().unwrap();
    assert!((pct - 100.0 * expected_correct as f64 / 15.0).abs() < 1e-9);
    // Trials now show their condition to the trainee.
    let trials: Vec<Value> = student
        .get(&format!("/api/v1/trials?session={sid}&limit=50"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(trials.len(), 15);
    assert!(
        trials
            .iter()
            .all(|t| t["hidden"] == false && t["condition"].is_string())
    );
    // Progress picked the test up.
    let progress: Vec<Value> = student
        .get("/api/v1/curriculum/progress")
        .await
        .json()
        .await
        .unwrap();
    let arm = progress
        .iter()
        .find(|p| p["module"] == "rigidity-vs-spasticity" && p["criterion"] == "arm-classification")
        .unwrap_or_else(|| panic!("no classification progress in {progress:?}"));
    // Progress counts behaviours named right, so it is at least the exact agreement.
    let behaviour_pct = arm["value"].as_f64().unwrap();
    assert!(
        (pct - 1e-9..=100.0).contains(&behaviour_pct),
        "behaviour accuracy {behaviour_pct} vs exact agreement {pct}"
    );
}

#[tokio::test]
async fn a_dtr_blind_test_has_nine_trials_three_per_level_and_dtr_answers_only() {
    let (_app, student, instructor) = setup().await;
    let sid = {
        let r = instructor
            .post("/api/v1/sessions", &json!({"trainee_id": student.id(), "device": "ankle-1", "mode": "blind", "protocol": "dtr-blind"}))
            .await;
        assert_eq!(r.status(), 201);
        r.json::<Value>().await.unwrap()["id"]
            .as_str()
            .unwrap()
            .to_owned()
    };
    let iv: Value = instructor
        .get(&format!("/api/v1/sessions/{sid}"))
        .await
        .json()
        .await
        .unwrap();
    let mut counts: HashMap<String, usize> = HashMap::new();
    for i in iv["items"].as_array().unwrap() {
        *counts
            .entry(i["condition"].as_str().unwrap().to_owned())
            .or_default() += 1;
    }
    assert_eq!(
        counts,
        HashMap::from([
            ("dtr-2".into(), 3),
            ("dtr-3".into(), 3),
            ("dtr-4".into(), 3)
        ])
    );
    assert_eq!(
        student
            .post(&format!("/api/v1/sessions/{sid}/next"), &json!({}))
            .await
            .status(),
        200
    );
    let r = student
        .post(
            &format!("/api/v1/sessions/{sid}/judgments"),
            &json!({"position": 1, "judgment": "lr-1"}),
        )
        .await;
    let (_, field) = error_of(r, reqwest::StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(field.as_deref(), Some("judgment"));
    let r = student
        .post(
            &format!("/api/v1/sessions/{sid}/judgments"),
            &json!({"position": 1, "judgment": "dtr-9"}),
        )
        .await;
    let (_, field) = error_of(r, reqwest::StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(field.as_deref(), Some("judgment"));
    // A protocol on the wrong trainer is refused.
    let r = student
        .post(
            "/api/v1/sessions",
            &json!({"device": "arm-1", "mode": "blind", "protocol": "dtr-blind"}),
        )
        .await;
    let (_, field) = error_of(r, reqwest::StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(field.as_deref(), Some("device"));
    // One open session per device.
    let r = student
        .post(
            "/api/v1/sessions",
            &json!({"device": "ankle-1", "mode": "practice"}),
        )
        .await;
    assert_eq!(r.status(), 409);
}

#[tokio::test]
async fn clonus_induction_counts_sustained_attempts_per_configuration() {
    let (app, student, _) = setup().await;
    let sid = clonus_session(&student).await;
    let outcomes = [
        ("seated", "no_clonus"),
        ("seated", "sustained"),
        ("seated", "sustained"),
        ("seated", "sustained"),
        ("supine", "unsustained"),
        ("supine", "sustained"),
    ];
    for (configuration, outcome) in outcomes {
        let r = student
            .post(
                &format!("/api/v1/sessions/{sid}/next"),
                &json!({"configuration": configuration}),
            )
            .await;
        assert_eq!(r.status(), 200);
        let p: Value = r.json().await.unwrap();
        let mut t = trial(
            "demo",
            "ankle-1",
            TrainerKind::Ankle,
            None,
            ConditionId::Clonus,
            None,
        );
        t.id = p["trial_id"].as_str().unwrap().parse().unwrap();
        t.outcome = Some(outcome.into());
        server::testkit::db::trials::insert_idempotent(&app.db, &t)
            .await
            .unwrap();
    }
    let v: Value = student
        .get(&format!("/api/v1/sessions/{sid}"))
        .await
        .json()
        .await
        .unwrap();
    let clonus = v["clonus"].as_array().unwrap();
    assert_eq!(
        clonus[0],
        json!({"configuration": "seated", "attempts": 4, "sustained": 3, "attempts_to_first_success": 2, "done": true})
    );
    assert_eq!(
        clonus[1],
        json!({"configuration": "supine", "attempts": 2, "sustained": 1, "attempts_to_first_success": 2, "done": false})
    );
    let sent = app.link.sent();
    assert!(sent.iter().all(|(_, c)| !matches!(c, Command::SelectCondition { condition, .. } if *condition != ConditionId::Clonus)));
}

/// A clonus attempt on a simulated ankle names the maneuver its virtual trainee performs; the
/// device is told it with the start, and a maneuver of the other trainer is refused before
/// anything is sent.
#[tokio::test]
async fn a_clonus_attempt_passes_its_maneuver_to_the_device() {
    let (app, student, _) = setup().await;
    let sid = clonus_session(&student).await;
    let before = app.link.sent().len();
    let r = student
        .post(
            &format!("/api/v1/sessions/{sid}/next"),
            &json!({"configuration": "seated", "maneuver": "passive-stretch"}),
        )
        .await;
    let (_, field) = error_of(r, reqwest::StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(field.as_deref(), Some("maneuver"));
    assert_eq!(app.link.sent().len(), before, "nothing reached the device");
    let r = student
        .post(
            &format!("/api/v1/sessions/{sid}/next"),
            &json!({"configuration": "seated", "maneuver": "fast-dorsiflex-hold"}),
        )
        .await;
    assert_eq!(r.status(), 200);
    let sent = app.link.sent();
    assert!(
        matches!(
            sent.last(),
            Some((
                _,
                Command::StartTrial {
                    maneuver: Some(m),
                    ..
                }
            )) if m == "fast-dorsiflex-hold"
        ),
        "{sent:?}"
    );
}

#[tokio::test]
async fn a_test_fails_cleanly_when_the_device_does_not_answer() {
    let app = spawn_app_with(|_| {}).await;
    // Replace nothing: use a server without any link.
    let dir = tempfile::tempdir().unwrap();
    let settings = test_settings(&dir);
    let no_link = server::Application::build(settings).await.unwrap();
    let base = format!("http://127.0.0.1:{}", no_link.port());
    let db = no_link.db();
    tokio::spawn(no_link.run_until_stopped());
    server::testkit::db::devices::upsert(
        &db,
        "demo",
        "arm-1",
        TrainerKind::Arm,
        server::testkit::clock::now_ms(),
    )
    .await
    .unwrap();
    let other = TestApp {
        base,
        db: db.clone(),
        link: app.link.clone(),
        _dir: dir,
        stop: app.stop.clone(),
        counters: app.counters.clone(),
    };
    let student = other.login_demo(STUDENT).await;
    let r = student
        .post(
            "/api/v1/sessions",
            &json!({"device": "arm-1", "mode": "classification", "protocol": "arm-classification"}),
        )
        .await;
    let sid = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let before = other.counts().await;
    let r = student
        .post(&format!("/api/v1/sessions/{sid}/next"), &json!({}))
        .await;
    let (code, _) = error_of(r, reqwest::StatusCode::SERVICE_UNAVAILABLE).await;
    assert_eq!(code, "device_unavailable");
    assert_eq!(other.counts().await, before, "nothing changed");
}

#[tokio::test]
async fn a_test_trial_that_arrives_after_the_test_ended_is_filed_under_its_test() {
    let (app, student, _instructor) = setup().await;
    let r = student
        .post(
            "/api/v1/sessions",
            &json!({"device": "arm-1", "mode": "classification", "protocol": "arm-classification"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let test_id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let p: Value = student
        .post(&format!("/api/v1/sessions/{test_id}/next"), &json!({}))
        .await
        .json()
        .await
        .unwrap();
    let trial_id = p["trial_id"].as_str().unwrap().to_owned();
    let r = student
        .post(&format!("/api/v1/sessions/{test_id}/end"), &json!({}))
        .await;
    assert_eq!(r.status(), 200);
    // The trainee goes on practising on the same device before the gateway delivers.
    let r = student
        .post(
            "/api/v1/sessions",
            &json!({"device": "arm-1", "mode": "practice"}),
        )
        .await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    let practice_id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    // The record carries no session id (the gateway only knows the trial id it was given).
    let mut late = trial(
        "demo",
        "arm-1",
        TrainerKind::Arm,
        None,
        ConditionId::LeadPipe(1),
        None,
    );
    late.id = trial_id.parse().unwrap();
    server::testkit::db::trials::insert_idempotent(&app.db, &late)
        .await
        .unwrap();
    let stored: Value = student
        .get(&format!("/api/v1/trials/{trial_id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(stored["session_id"], test_id.as_str(), "{stored}");
    assert_eq!(stored["trainee_id"], student.id());
    // A trial that belongs to no test still goes to the session open on the device.
    let practice = trial(
        "demo",
        "arm-1",
        TrainerKind::Arm,
        None,
        ConditionId::LeadPipe(2),
        None,
    );
    server::testkit::db::trials::insert_idempotent(&app.db, &practice)
        .await
        .unwrap();
    let stored: Value = student
        .get(&format!("/api/v1/trials/{}", practice.id))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(stored["session_id"], practice_id.as_str(), "{stored}");
}

#[tokio::test]
async fn a_session_on_a_named_parameter_set_selects_that_set_for_each_item() {
    let (app, student, _) = setup().await;
    // A label that is not a set's name is refused before anything is stored.
    for bad in [
        "Ankle Day1",
        "ankle-day1@",
        "ankle-day1@x",
        "@1",
        &"a".repeat(65),
    ] {
        let r = student
            .post(
                "/api/v1/sessions",
                &json!({"device": "ankle-1", "mode": "practice", "protocol": "clonus-induction",
                        "parameter_set": bad}),
            )
            .await;
        let (_, field) = error_of(r, reqwest::StatusCode::UNPROCESSABLE_ENTITY).await;
        assert_eq!(field.as_deref(), Some("parameter_set"), "{bad}");
    }
    let r = student
        .post(
            "/api/v1/sessions",
            &json!({"device": "ankle-1", "mode": "practice", "protocol": "clonus-induction",
                    "parameter_set": "ankle-day1@1"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let session = r.json::<Value>().await.unwrap();
    assert_eq!(session["parameter_set"], "ankle-day1@1", "{session}");
    let sid = session["id"].as_str().unwrap().to_owned();
    for _ in 0..2 {
        let r = student
            .post(&format!("/api/v1/sessions/{sid}/next"), &json!({}))
            .await;
        assert_eq!(r.status(), 200);
        let sent = app.link.sent();
        let select = sent
            .iter()
            .rev()
            .find_map(|(_, c)| match c {
                Command::SelectCondition { parameter_set, .. } => Some(parameter_set.clone()),
                _ => None,
            })
            .expect("a select was sent");
        assert_eq!(select.as_deref(), Some("ankle-day1@1"), "{sent:?}");
    }
    // A session without one leaves the trainer on its default, as before.
    let r = student
        .post(&format!("/api/v1/sessions/{sid}/end"), &json!({}))
        .await;
    assert_eq!(r.status(), 200);
    let sid = clonus_session(&student).await;
    let r = student
        .post(&format!("/api/v1/sessions/{sid}/next"), &json!({}))
        .await;
    assert_eq!(r.status(), 200);
    let sent = app.link.sent();
    assert!(
        sent.iter().rev().any(|(_, c)| matches!(
            c,
            Command::SelectCondition {
                parameter_set: None,
                ..
            }
        )),
        "{sent:?}"
    );
}
