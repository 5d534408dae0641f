//! Recording datasets (pvrm, issue 20): a researcher's zip upload is analysed off the request
//! with progress and stored; hostile or broken uploads are refused naming the entry (and the
//! line) and leave nothing; the parameter set made from a result is selectable on a device.

use crate::helpers::*;
use protocol::{Command, ConditionId, TrainerKind};
use reqwest::StatusCode;
use serde_json::{Value, json};
use std::io::Write;
use std::time::Duration;
use zip::write::SimpleFileOptions;

/// The smallest dataset that analyses: one MAS 2 subject, one fast stretch per muscle.
fn dataset_files() -> Vec<(String, Vec<u8>)> {
    let cfg = pvrm::synth::SynthConfig {
        subjects_per_level: 1,
        mas_levels: vec![2],
        fast_per_muscle: 1,
        slow_cycles: 0,
        ..pvrm::synth::SynthConfig::default()
    };
    pvrm::synth::cohort(&cfg).files
}

fn zip_of(files: &[(String, Vec<u8>)], method: zip::CompressionMethod) -> Vec<u8> {
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = SimpleFileOptions::default().compression_method(method);
    for (name, bytes) in files {
        w.start_file(name.as_str(), options).unwrap();
        w.write_all(bytes).unwrap();
    }
    w.finish().unwrap().into_inner()
}

fn zipped(files: &[(String, Vec<u8>)]) -> Vec<u8> {
    zip_of(files, zip::CompressionMethod::Deflated)
}

/// A study of the demo site whose researcher is the demo researcher.
async fn study(app: &TestApp) -> i64 {
    let researcher: i64 = sqlx::query_scalar("SELECT id FROM users WHERE email = ?")
        .bind(RESEARCHER)
        .fetch_one(&app.db)
        .await
        .unwrap();
    let site: i64 = sqlx::query_scalar("SELECT id FROM sites WHERE code = 'demo'")
        .fetch_one(&app.db)
        .await
        .unwrap();
    let mut tx = server::testkit::db::begin_write(&app.db).await.unwrap();
    let id =
        server::testkit::db::studies::create(&mut tx, "pvrm-1", "PVRM", site, researcher, true)
            .await
            .unwrap();
    tx.commit().await.unwrap();
    id
}

fn upload_path(study: i64, name: &str) -> String {
    format!(
        "{}?file_name={name}",
        protocol::api::study_datasets_path(study)
    )
}

async fn dataset_rows(app: &TestApp) -> i64 {
    sqlx::query_scalar("SELECT COUNT(*) FROM pvrm_datasets")
        .fetch_one(&app.db)
        .await
        .unwrap()
}

/// The one place the refusal tests upload: the status, the error's field, and nothing stored.
async fn check_refused(
    app: &TestApp,
    client: &TestClient,
    study: i64,
    body: Vec<u8>,
    status: StatusCode,
    field: Option<&str>,
) -> String {
    let r = client
        .post_raw(&upload_path(study, "bad.zip"), "application/zip", body)
        .await;
    assert_eq!(r.status(), status);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["error"]["field"].as_str(), field, "{v}");
    assert_eq!(dataset_rows(app).await, 0, "nothing stored: {v}");
    v["error"]["message"].as_str().unwrap().to_owned()
}

#[tokio::test]
async fn hostile_zips_are_refused_naming_the_entry_and_nothing_is_stored() {
    let app = spawn_app().await;
    let study = study(&app).await;
    let r = app.login_demo(RESEARCHER).await;
    let unprocessable = StatusCode::UNPROCESSABLE_ENTITY;

    // Not a zip at all.
    let msg = check_refused(
        &app,
        &r,
        study,
        b"subject,trial\n1,2\n".to_vec(),
        unprocessable,
        Some("body"),
    )
    .await;
    assert!(msg.contains("not a zip"), "{msg}");
    // A zip cut short (its central directory lost).
    let whole = zipped(&dataset_files());
    check_refused(
        &app,
        &r,
        study,
        whole[..whole.len() / 2].to_vec(),
        unprocessable,
        Some("body"),
    )
    .await;
    // Path traversal, absolute paths and drive letters.
    for evil in [
        "S001/../../etc/passwd",
        "/etc/passwd",
        "C:/windows/x.csv",
        "a\\..\\..\\b",
    ] {
        let body = zipped(&[(evil.to_owned(), b"x".to_vec())]);
        check_refused(&app, &r, study, body, unprocessable, Some(evil)).await;
    }
    // A zip bomb: 8 MiB of zeros deflates to ~8 KiB, far past the 100:1 ratio.
    let bomb = zipped(&[("S001/bomb.csv".to_owned(), vec![0u8; 8 << 20])]);
    assert!(bomb.len() < 1 << 20);
    let msg = check_refused(&app, &r, study, bomb, unprocessable, Some("S001/bomb.csv")).await;
    assert!(msg.contains("ratio"), "{msg}");
    // More entries than any dataset has.
    let many: Vec<(String, Vec<u8>)> = (0..20_001).map(|i| (format!("S{i}/x"), vec![])).collect();
    let msg = check_refused(
        &app,
        &r,
        study,
        zip_of(&many, zip::CompressionMethod::Stored),
        unprocessable,
        Some("body"),
    )
    .await;
    assert!(msg.contains("entries"), "{msg}");
    // The wrong content type.
    let res = r
        .post_raw(&upload_path(study, "x.zip"), "text/csv", b"a,b".to_vec())
        .await;
    assert_eq!(
        error_of(res, StatusCode::UNSUPPORTED_MEDIA_TYPE)
            .await
            .1
            .as_deref(),
        Some("Content-Type")
    );
    assert_eq!(dataset_rows(&app).await, 0);
}

#[tokio::test]
async fn an_upload_expanding_past_the_limit_is_refused() {
    // A server whose uploads may expand to 1 MiB in all; the dataset expands to more.
    let app = spawn_app_with(|s| s.dataset_max_expanded_mib = 1).await;
    let study = study(&app).await;
    let r = app.login_demo(RESEARCHER).await;
    let files = dataset_files();
    assert!(files.iter().map(|f| f.1.len()).sum::<usize>() > 1 << 20);
    let res = r
        .post_raw(
            &upload_path(study, "big.zip"),
            "application/zip",
            zipped(&files),
        )
        .await;
    assert_eq!(res.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let v: Value = res.json().await.unwrap();
    let field = v["error"]["field"].as_str().unwrap();
    assert!(
        files.iter().any(|f| f.0 == field),
        "the entry that overflowed: {v}"
    );
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("past the limit"),
        "{v}"
    );
    assert_eq!(dataset_rows(&app).await, 0);
}

/// Edits one file of the dataset.
fn with(mut files: Vec<(String, Vec<u8>)>, path: &str, f: impl Fn(&str) -> String) -> Vec<u8> {
    let entry = files.iter_mut().find(|e| e.0 == path).expect(path);
    entry.1 = f(std::str::from_utf8(&entry.1).unwrap()).into_bytes();
    zipped(&files)
}

#[tokio::test]
async fn broken_recordings_are_refused_naming_the_file_and_line() {
    let app = spawn_app().await;
    let study = study(&app).await;
    let r = app.login_demo(RESEARCHER).await;
    let files = dataset_files();
    const FT: &str = "S001/fast-biceps-1/ft.csv";
    const IMU: &str = "S001/fast-biceps-1/imu_forearm.csv";
    const EMG: &str = "S001/fast-biceps-1/emg.csv";
    const SUBJECT: &str = "S001/subject.toml";
    let cases: Vec<(Vec<u8>, String)> = vec![
        // Truncated in the middle of line 500.
        (
            with(files.clone(), FT, |b| {
                let cut: usize = b.lines().take(499).map(|l| l.len() + 1).sum::<usize>() + 10;
                b[..cut].to_owned()
            }),
            format!("{FT}:500"),
        ),
        // A gap: data rows 100–109 dropped; the row after it is named.
        (
            with(files.clone(), IMU, |b| {
                b.lines()
                    .enumerate()
                    .filter(|(i, _)| !(100..110).contains(i))
                    .map(|(_, l)| format!("{l}\n"))
                    .collect()
            }),
            format!("{IMU}:101"),
        ),
        // Time going backwards at line 1000.
        (
            with(files.clone(), EMG, |b| {
                b.lines()
                    .enumerate()
                    .map(|(i, l)| match (i + 1 == 1000, l.split_once(',')) {
                        (true, Some((_, rest))) => format!("0.0,{rest}\n"),
                        _ => format!("{l}\n"),
                    })
                    .collect()
            }),
            format!("{EMG}:1000"),
        ),
        // A subject file without its body mass.
        (
            with(files.clone(), SUBJECT, |b| {
                b.lines()
                    .filter(|l| !l.starts_with("body_mass_kg"))
                    .map(|l| format!("{l}\n"))
                    .collect()
            }),
            format!("{SUBJECT}:1"),
        ),
    ];
    for (body, field) in cases {
        let msg = check_refused(
            &app,
            &r,
            study,
            body,
            StatusCode::UNPROCESSABLE_ENTITY,
            Some(&field),
        )
        .await;
        assert!(msg.starts_with(field.split(':').next().unwrap()), "{msg}");
    }
}

#[tokio::test]
async fn only_the_studys_researchers_use_its_datasets() {
    let app = spawn_app().await;
    let study = study(&app).await;
    let body = zipped(&dataset_files());
    for who in [STUDENT, INSTRUCTOR] {
        let c = app.login_demo(who).await;
        let res = c
            .post_raw(
                &upload_path(study, "d.zip"),
                "application/zip",
                body.clone(),
            )
            .await;
        assert!(
            matches!(res.status(), StatusCode::FORBIDDEN | StatusCode::NOT_FOUND),
            "{who}: {}",
            res.status()
        );
    }
    assert_eq!(dataset_rows(&app).await, 0);
}

/// Polls the dataset until its analysis ends; returns its view and the progress seen.
async fn wait_done(client: &TestClient, id: i64) -> (Value, Vec<(i64, i64)>) {
    let mut seen = vec![];
    for _ in 0..1200 {
        let v = client
            .get_json(&protocol::api::dataset_path(id))
            .await
            .unwrap();
        let d = &v["dataset"];
        seen.push((
            d["progress_done"].as_i64().unwrap(),
            d["progress_total"].as_i64().unwrap(),
        ));
        if matches!(d["status"].as_str(), Some("done" | "failed")) {
            return (v, seen);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("the analysis did not end in 120 s");
}

#[tokio::test]
async fn an_upload_is_analysed_with_progress_and_becomes_a_selectable_parameter_set() {
    let app = spawn_app().await;
    let study = study(&app).await;
    let r = app.login_demo(RESEARCHER).await;

    // Arrange / Act: upload, poll.
    let res = r
        .post_raw(
            &upload_path(study, "cohort.zip"),
            "application/zip",
            zipped(&dataset_files()),
        )
        .await;
    assert_eq!(res.status(), StatusCode::ACCEPTED);
    let summary: Value = res.json().await.unwrap();
    let id = summary["id"].as_i64().unwrap();
    assert_eq!(summary["progress_total"], 1);
    assert!(matches!(
        summary["status"].as_str(),
        Some("queued" | "running")
    ));
    let (view, seen) = wait_done(&r, id).await;

    // Assert: the result is stored, the per-level table has the research's values beside.
    assert_eq!(view["dataset"]["status"], "done", "{view}");
    assert_eq!(seen.last(), Some(&(1, 1)));
    let result = &view["result"];
    let levels = result["levels"].as_array().unwrap();
    let mas2 = levels.iter().find(|l| l["mas"] == 2).expect("MAS 2 row");
    assert!(mas2["catch_angle_deg"]["mean"].as_f64().is_some(), "{mas2}");
    assert!(mas2["research_catch_angle_deg"]["mean"].as_f64().is_some());
    let listed = r
        .get_json(&protocol::api::study_datasets_path(study))
        .await
        .unwrap();
    assert_eq!(listed[0]["id"], id);
    // Each stretch with a series plots on one time axis, catch and release marked.
    let trial = result["trials"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["included"] == true && t["has_series"] == true)
        .expect("an included trial with a series");
    let n = trial["n"].as_u64().unwrap() as usize;
    let series = r
        .get_json(&protocol::api::dataset_series_path(id, n))
        .await
        .unwrap();
    let len = series["t_s"].as_array().unwrap().len();
    assert!(len > 100);
    for key in [
        "elbow_angle_deg",
        "elbow_velocity_dps",
        "torque_muscle_nm",
        "emg_envelope_mv",
    ] {
        assert_eq!(series[key].as_array().map(Vec::len), Some(len), "{key}");
    }
    assert!(series["catch_time_s"].as_f64().is_some());
    let missing = r.get(&protocol::api::dataset_series_path(id, 9999)).await;
    assert_eq!(
        error_of(missing, StatusCode::NOT_FOUND).await.1.as_deref(),
        Some("n")
    );

    // A bad name is refused by field; a good one makes version 1, then 2.
    let set_path = protocol::api::dataset_parameter_set_path(id);
    let (status, bad) = r
        .post_json(&set_path, &json!({"name": "Bad Name@"}))
        .await
        .unwrap();
    assert_eq!(
        (status, bad["error"]["field"].as_str()),
        (422, Some("name")),
        "{bad}"
    );
    let (status, set) = r
        .post_json(&set_path, &json!({"name": "pvrm-mas2"}))
        .await
        .unwrap();
    assert_eq!(status, 201, "{set}");
    assert_eq!(set["label"], "pvrm-mas2@1");
    assert_eq!(set["trainer"], "arm");
    let catch = set["params"]["spasticity"]["catch_angle_deg"][1]
        .as_f64()
        .unwrap();
    let recovered = mas2["catch_angle_deg"]["mean"].as_f64().unwrap();
    assert!((catch - recovered).abs() < 0.06, "{catch} vs {recovered}");
    let (_, again) = r
        .post_json(&set_path, &json!({"name": "pvrm-mas2"}))
        .await
        .unwrap();
    assert_eq!(again["label"], "pvrm-mas2@2");

    // Selectable like any other set: listed for instructors, and a SelectCondition naming it
    // carries its text, which the gateway's own loader accepts as `name@version`.
    let now = server::testkit::clock::now_ms();
    server::testkit::db::devices::upsert(&app.db, "demo", "arm-1", TrainerKind::Arm, now)
        .await
        .unwrap();
    let i = app.login_demo(INSTRUCTOR).await;
    let sets = i
        .get_json("/api/v1/parameter-sets?name=pvrm-mas2")
        .await
        .unwrap();
    assert_eq!(sets.as_array().map(Vec::len), Some(2));
    let (status, ack) = i
        .post_json(
            "/api/v1/devices/arm-1/commands",
            &json!({"cmd": "select_condition", "condition": "sp-biceps-2", "parameter_set": "pvrm-mas2@1",
                    "parameter_set_toml": "name = \"forged\""}),
        )
        .await
        .unwrap();
    assert_eq!(status, 200, "{ack}");
    let sent = app.link.sent();
    let Some((
        _,
        Command::SelectCondition {
            condition,
            parameter_set,
            parameter_set_toml,
        },
    )) = sent.last()
    else {
        panic!("no select_condition sent: {sent:?}");
    };
    assert_eq!(*condition, ConditionId::SpBiceps(2));
    assert_eq!(parameter_set.as_deref(), Some("pvrm-mas2@1"));
    let text = parameter_set_toml
        .as_deref()
        .expect("the set's text rides along");
    assert!(!text.contains("forged"), "the client's text is replaced");
    let loaded =
        gateway::params::selected_set(TrainerKind::Arm, parameter_set.as_deref(), Some(text))
            .unwrap();
    assert_eq!(
        loaded.id().as_str(),
        "pvrm-mas2@1",
        "trials carry name@version"
    );
    // A name alone selects the newest version.
    i.post_json(
        "/api/v1/devices/arm-1/commands",
        &json!({"cmd": "select_condition", "condition": "sp-biceps-2", "parameter_set": "pvrm-mas2"}),
    )
    .await
    .unwrap();
    let sent = app.link.sent();
    assert!(matches!(
        sent.last(),
        Some((_, Command::SelectCondition { parameter_set: Some(p), parameter_set_toml: Some(_), .. })) if p == "pvrm-mas2@2"
    ));
    // Built-in sets pass through untouched.
    i.post_json(
        "/api/v1/devices/arm-1/commands",
        &json!({"cmd": "select_condition", "condition": "sp-biceps-2", "parameter_set": "arm-default@2"}),
    )
    .await
    .unwrap();
    let sent = app.link.sent();
    assert!(matches!(
        sent.last(),
        Some((_, Command::SelectCondition { parameter_set: Some(p), parameter_set_toml: None, .. })) if p == "arm-default@2"
    ));
}
