//! Exports: tidy CSV, the de-identified study export, a trial's trace, xAPI.

use super::*;
use crate::helpers::*;
use protocol::{ConditionId, TrainerKind};
use reqwest::StatusCode;
use serde_json::Value;

fn csv_rows(body: &str) -> Vec<Vec<String>> {
    body.lines()
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

#[tokio::test]
async fn exports_stream_tidy_csv_with_row_counts() {
    let app = spawn_app().await;
    let demo = site(&app, "demo").await;
    let arm = device(&app, "demo", "arm-1", TrainerKind::Arm).await;
    let student = demo_id(&app, STUDENT).await;
    let items: Vec<Item> = (0..120).map(|_| judged("lr-2", "lr-3")).collect();
    session(
        &app,
        student,
        demo,
        arm,
        "classification",
        Some("arm-classification"),
        T0,
        &items,
    )
    .await;
    respond(
        &app,
        student,
        demo,
        4,
        "arm-default@1",
        &[("useful-for-learning", 5)],
    )
    .await;
    let admin = app.login_demo(ADMIN).await;
    for (file, rows) in [
        ("trials.csv", 120),
        ("judgments.csv", 120),
        ("responses.csv", 1),
        ("sessions.csv", 1),
    ] {
        let path = format!("/api/v1/exports/{file}");
        let r = admin.get(&path).await;
        assert_eq!(r.status(), StatusCode::OK, "{file}");
        assert!(
            r.headers()["content-type"]
                .to_str()
                .unwrap()
                .starts_with("text/csv")
        );
        assert_eq!(
            r.headers()["x-total-rows"],
            rows.to_string().as_str(),
            "{file}"
        );
        assert!(
            r.headers().get("content-length").is_none(),
            "{file} is streamed"
        );
        let body = r.text().await.unwrap();
        let table = csv_rows(&body);
        assert_eq!(table.len(), rows + 1, "{file}: header + rows");
        assert_eq!(table[0][0], "participant");
        assert!(
            table[1..].iter().all(|r| r[0] == student.to_string()),
            "{file}"
        );
        let head = admin.http.head(admin.url(&path)).send().await.unwrap();
        assert_eq!(head.headers()["x-total-rows"], rows.to_string().as_str());
        let count = get_json(&admin, &format!("{path}?count_only=true")).await;
        assert_eq!(count["rows"], rows);
    }
    let judgments = admin
        .get("/api/v1/exports/judgments.csv")
        .await
        .text()
        .await
        .unwrap();
    let header = &csv_rows(&judgments)[0];
    let correct = header.iter().position(|c| c == "correct").unwrap();
    assert_eq!(csv_rows(&judgments)[1][correct], "0");
    // Researchers get pseudonyms only (the student takes part in a study of theirs).
    let researcher = demo_id(&app, RESEARCHER).await;
    let study = {
        let mut tx = server::testkit::db::begin_write(&app.db).await.unwrap();
        let id = server::testkit::db::studies::create(
            &mut tx, "arm-2025", "Arm", demo, researcher, true,
        )
        .await
        .unwrap();
        server::testkit::db::studies::enrol(&mut tx, id, student, "v1", student)
            .await
            .unwrap();
        tx.commit().await.unwrap();
        id
    };
    let r = app.login_demo(RESEARCHER).await;
    let body = r
        .get("/api/v1/exports/trials.csv")
        .await
        .text()
        .await
        .unwrap();
    let table = csv_rows(&body);
    assert_eq!(table.len(), 121);
    assert!(
        table[1..].iter().all(|row| row[0].starts_with("P-")),
        "pseudonyms only"
    );
    let _ = study;
}

#[tokio::test]
async fn study_export_is_keyed_consented_and_site_bound() {
    let app = spawn_app().await;
    let demo = site(&app, "demo").await;
    let other = site(&app, "other").await;
    let arm = device(&app, "demo", "arm-1", TrainerKind::Arm).await;
    let arm_b = device(&app, "other", "arm-b", TrainerKind::Arm).await;
    let student = demo_id(&app, STUDENT).await;
    let withdrawn = person(
        &app,
        "gone@demo.local",
        demo,
        ("nurse", "bachelor", 2.0, 1.0),
    )
    .await;
    let outsider = person(
        &app,
        "outsider@demo.local",
        demo,
        ("nurse", "bachelor", 2.0, 1.0),
    )
    .await;
    let researcher = demo_id(&app, RESEARCHER).await;
    let t = |c| judged(c, c);
    session(
        &app,
        student,
        demo,
        arm,
        "practice",
        None,
        T0,
        &[t("lr-1"), t("lr-2")],
    )
    .await;
    // The same participant at a site outside the study: not exported.
    session(
        &app,
        student,
        other,
        arm_b,
        "practice",
        None,
        T0,
        &[t("cr-1")],
    )
    .await;
    session(
        &app,
        withdrawn,
        demo,
        arm,
        "practice",
        None,
        T0,
        &[t("lr-3")],
    )
    .await;
    session(
        &app,
        outsider,
        demo,
        arm,
        "practice",
        None,
        T0,
        &[t("healthy")],
    )
    .await;
    let study = {
        let mut tx = server::testkit::db::begin_write(&app.db).await.unwrap();
        let id = server::testkit::db::studies::create(
            &mut tx, "arm-2025", "Arm", demo, researcher, true,
        )
        .await
        .unwrap();
        server::testkit::db::studies::enrol(&mut tx, id, student, "v1", student)
            .await
            .unwrap();
        server::testkit::db::studies::enrol(&mut tx, id, withdrawn, "v1", withdrawn)
            .await
            .unwrap();
        server::testkit::db::studies::withdraw(&mut tx, id, withdrawn)
            .await
            .unwrap();
        tx.commit().await.unwrap();
        id
    };
    let r = app.login_demo(RESEARCHER).await;
    let path = format!("/api/v1/exports/studies/{study}/trials.csv");
    let first = r.get(&path).await.text().await.unwrap();
    let table = csv_rows(&first);
    assert_eq!(
        table.len(),
        3,
        "the consenting participant's two trials at the study's site: {first}"
    );
    let pid = &table[1][0];
    assert!(pid.starts_with("S-") && pid.len() == 26, "{pid}");
    assert_ne!(*pid, student.to_string());
    assert!(table[1..].iter().all(|row| row[0] == *pid));
    let sites = table[0].iter().position(|c| c == "site").unwrap();
    assert!(table[1..].iter().all(|row| row[sites] == "demo"));
    // Stable across downloads (the key is kept server-side).
    assert_eq!(r.get(&path).await.text().await.unwrap(), first);
    let people = r
        .get(&format!("/api/v1/exports/studies/{study}/participants.csv"))
        .await
        .text()
        .await
        .unwrap();
    let people = csv_rows(&people);
    assert_eq!(people.len(), 2);
    assert_eq!(people[1][0], *pid);
    assert!(!people[0].iter().any(|c| c == "email" || c == "name"));
    let all = format!(
        "{first}{}",
        people.iter().flatten().cloned().collect::<String>()
    );
    assert!(!all.contains("@demo.local"));
    // Only the study's researchers and admins.
    let s = app.login_demo(STUDENT).await;
    assert_eq!(s.get(&path).await.status(), StatusCode::FORBIDDEN);
    let admin = app.login_demo(ADMIN).await;
    assert_eq!(admin.get(&path).await.text().await.unwrap(), first);
    let _ = outsider;
}

#[tokio::test]
async fn a_trials_trace_as_csv() {
    let app = spawn_app().await;
    let student = demo_id(&app, STUDENT).await;
    let n = 2500_u64;
    let cols = protocol::TraceColumns {
        v: protocol::wire::SCHEMA_VERSION,
        tick: (1000..1000 + n).collect(),
        angle_deg: (0..n).map(|i| i as f32 * 0.01).collect(),
        velocity_dps: vec![10.0; n as usize],
        torque_desired_nm: vec![0.5; n as usize],
        torque_user_nm: vec![0.25; n as usize],
        torque_estimated_nm: vec![0.3; n as usize],
        motor_current_a: vec![1.0; n as usize],
        phase: vec![1; n as usize],
        ..Default::default()
    };
    let bytes = zstd::encode_all(&protocol::encode(&cols)[..], 3).unwrap();
    let mut t = crate::fixture::trial(
        "demo",
        "arm-1",
        TrainerKind::Arm,
        Some(student),
        ConditionId::LeadPipe(1),
        None,
    );
    t.trace = Some(("cbor+zstd".into(), bytes));
    t.sample_count = n;
    server::testkit::db::trials::insert_idempotent(&app.db, &t)
        .await
        .unwrap();
    let s = app.login_demo(STUDENT).await;
    let path = format!("/api/v1/exports/trials/{}/trace.csv", t.id);
    let r = s.get(&path).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.headers()["x-total-rows"], n.to_string().as_str());
    let body = r.text().await.unwrap();
    let table = csv_rows(&body);
    assert_eq!(table.len() as u64, n + 1);
    assert_eq!(
        table[0],
        [
            "tick",
            "t_s",
            "angle_deg",
            "velocity_dps",
            "torque_desired_nm",
            "torque_user_nm",
            "torque_estimated_nm",
            "motor_current_a",
            "phase"
        ]
    );
    assert_eq!(table[1][0], "1000");
    assert_eq!(table[n as usize][1], "2.499");
    // Someone else's trial is not found.
    let other = person(
        &app,
        "x@demo.local",
        site(&app, "demo").await,
        ("student", "none", 0.0, 0.0),
    )
    .await;
    let _ = other;
    let researcher = app.login_demo(RESEARCHER).await;
    assert_eq!(researcher.get(&path).await.status(), StatusCode::NOT_FOUND);
}

/// Runs the xAPI validator (tests/reference/validate_xapi.py: a JSON Schema written from the
/// 1.0.3 spec, and ADL's TinCanPython) on the export, in a venv under the cargo target
/// directory. Python 3 with pip and PyPI are needed; `NMT_SKIP_PYTHON_CHECKS=1` skips (and
/// says so) on machines without them.
fn validate_xapi(statements: &str) {
    use std::process::Command;
    if std::env::var("NMT_SKIP_PYTHON_CHECKS").as_deref() == Ok("1") {
        eprintln!("NMT_SKIP_PYTHON_CHECKS=1: the xAPI statements were NOT validated");
        return;
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let venv = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("xapi-venv");
    let python = venv.join("bin/python");
    if !python.exists() {
        let made = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&venv)
            .status();
        assert!(
            made.is_ok_and(|s| s.success()),
            "python3 -m venv failed: the xAPI check needs Python 3 (set NMT_SKIP_PYTHON_CHECKS=1 to skip it knowingly)"
        );
    }
    let ready = Command::new(&python)
        .args(["-c", "import jsonschema, tincan"])
        .stderr(std::process::Stdio::null())
        .status();
    if !ready.is_ok_and(|s| s.success()) {
        let pip = Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "jsonschema==4.*",
                "tincan==1.0.0",
            ])
            .status();
        assert!(
            pip.is_ok_and(|s| s.success()),
            "pip install jsonschema tincan failed (PyPI unreachable?)"
        );
    }
    let file = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(file.path(), statements).unwrap();
    let out = Command::new(&python)
        .arg(root.join("tests/reference/validate_xapi.py"))
        .arg(file.path())
        .output()
        .expect("the validator runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "xAPI validation failed:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{text}");
}

#[tokio::test]
async fn xapi_statements_validate_against_1_0_3() {
    let app = spawn_app().await;
    let demo = site(&app, "demo").await;
    let arm = device(&app, "demo", "arm-1", TrainerKind::Arm).await;
    let ankle = device(&app, "demo", "ankle-1", TrainerKind::Ankle).await;
    let student = demo_id(&app, STUDENT).await;
    session(
        &app,
        student,
        demo,
        arm,
        "classification",
        Some("arm-classification"),
        T0,
        &[judged("lr-1", "lr-1"), judged("sp-biceps-2", "lr-3")],
    )
    .await;
    session(
        &app,
        student,
        demo,
        ankle,
        "practice",
        Some("clonus-induction"),
        T0 + 5_000_000,
        &[Item {
            condition: "clonus",
            judgment: None,
            configuration: Some("seated"),
            outcome: Some("sustained"),
            parameter_set: "ankle-default@1",
        }],
    )
    .await;
    respond(
        &app,
        student,
        demo,
        4,
        "arm-default@1",
        &[("useful-for-learning", 4)],
    )
    .await;
    let admin = app.login_demo(ADMIN).await;
    let r = admin.get("/api/v1/exports/xapi.json").await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.headers()["x-total-rows"], "4");
    let body = r.text().await.unwrap();
    let statements: Vec<Value> = serde_json::from_str(&body).unwrap();
    assert_eq!(statements.len(), 4);
    let verbs: Vec<&str> = statements
        .iter()
        .map(|s| s["verb"]["id"].as_str().unwrap())
        .collect();
    assert_eq!(
        verbs,
        [
            "http://adlnet.gov/expapi/verbs/passed",
            "http://adlnet.gov/expapi/verbs/failed",
            "http://adlnet.gov/expapi/verbs/attempted",
            "http://adlnet.gov/expapi/verbs/answered",
        ]
    );
    let actor = &statements[0]["actor"]["account"];
    assert_eq!(actor["name"], student.to_string());
    assert!(
        actor["homePage"]
            .as_str()
            .unwrap()
            .starts_with("http://127.0.0.1:")
    );
    assert!(statements[0]["context"]["registration"].is_string());
    assert_eq!(statements[0]["result"]["duration"], "PT2.500S");
    assert!(
        statements[0]["object"]["id"]
            .as_str()
            .unwrap()
            .ends_with("/xapi/activities/conditions/lr-1")
    );
    assert!(!body.contains("@demo.local"), "no e-mail addresses");
    validate_xapi(&body);
}
