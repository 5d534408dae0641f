//! Cohort analytics and exports end to end: the research's analyses over data seeded
//! straight into the database, read back through `/api/v1/analytics/…` and
//! `/api/v1/exports/…`.

use crate::helpers::*;
use protocol::{ConditionId, TrainerKind};
use reqwest::StatusCode;
use serde_json::Value;
use uuid::Uuid;

const T0: i64 = 1_735_689_600_000; // 2025-01-01T00:00:00Z

async fn site(app: &TestApp, code: &str) -> i64 {
    sqlx::query("INSERT OR IGNORE INTO sites (code, name, created_at_ms) VALUES (?, ?, 0)")
        .bind(code)
        .bind(code)
        .execute(&app.db)
        .await
        .unwrap();
    sqlx::query_scalar("SELECT id FROM sites WHERE code = ?")
        .bind(code)
        .fetch_one(&app.db)
        .await
        .unwrap()
}

async fn demo_id(app: &TestApp, email: &str) -> i64 {
    sqlx::query_scalar("SELECT id FROM users WHERE email = ?")
        .bind(email)
        .fetch_one(&app.db)
        .await
        .unwrap()
}

/// A student with a research profile (no password: these never log in).
async fn person(app: &TestApp, email: &str, site_id: i64, profile: (&str, &str, f64, f64)) -> i64 {
    sqlx::query_scalar(
        "INSERT INTO users (email, name, role, site_id, job_title, degree, experience_years, assessments_per_month, created_at_ms) \
         VALUES (?, ?, 'student', ?, ?, ?, ?, ?, 0) RETURNING id",
    )
    .bind(email)
    .bind(email)
    .bind(site_id)
    .bind(profile.0)
    .bind(profile.1)
    .bind(profile.2)
    .bind(profile.3)
    .fetch_one(&app.db)
    .await
    .unwrap()
}

async fn device(app: &TestApp, site_code: &str, code: &str, trainer: TrainerKind) -> i64 {
    server::db::devices::upsert(&app.db, site_code, code, trainer, 0)
        .await
        .unwrap();
    sqlx::query_scalar(
        "SELECT d.id FROM devices d JOIN sites s ON s.id = d.site_id WHERE s.code = ? AND d.code = ?",
    )
    .bind(site_code)
    .bind(code)
    .fetch_one(&app.db)
    .await
    .unwrap()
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
    sqlx::query(
        "INSERT INTO practice_sessions (id, site_id, trainee_id, device_id, mode, protocol, status, started_at_ms, ended_at_ms) \
         VALUES (?, ?, ?, ?, ?, ?, 'ended', ?, ?)",
    )
    .bind(&id)
    .bind(site_id)
    .bind(trainee)
    .bind(device_id)
    .bind(mode)
    .bind(protocol)
    .bind(started_at_ms)
    .bind(started_at_ms + 600_000)
    .execute(&app.db)
    .await
    .unwrap();
    for (k, it) in items.iter().enumerate() {
        let trial = Uuid::now_v7().to_string();
        let at = started_at_ms + k as i64 * 10_000;
        sqlx::query(
            "INSERT INTO trials (id, device_id, site_id, session_id, trainee_id, condition, parameter_set, configuration, \
             outcome, judgment, started_at_ms, ended_at_ms, sample_count, created_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 100, 0)",
        )
        .bind(&trial)
        .bind(device_id)
        .bind(site_id)
        .bind(&id)
        .bind(trainee)
        .bind(it.condition)
        .bind(it.parameter_set)
        .bind(it.configuration)
        .bind(it.outcome)
        .bind(it.judgment)
        .bind(at)
        .bind(at + 2_500)
        .execute(&app.db)
        .await
        .unwrap();
        if protocol.is_some() {
            sqlx::query(
                "INSERT INTO test_items (session_id, position, condition, configuration, trial_id, presented_at_ms, judgment, judged_at_ms) \
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(&id)
            .bind(k as i64 + 1)
            .bind(it.condition)
            .bind(it.configuration)
            .bind(&trial)
            .bind(at)
            .bind(it.judgment)
            .bind(it.judgment.map(|_| at + 2_000))
            .execute(&app.db)
            .await
            .unwrap();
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
    let rid: i64 = sqlx::query_scalar(
        "INSERT INTO questionnaire_responses (submission_id, instrument_id, respondent_id, site_id, parameter_set, submitted_at_ms) \
         VALUES (?, ?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(Uuid::now_v7().to_string())
    .bind(instrument)
    .bind(respondent)
    .bind(site_id)
    .bind(parameter_set)
    .bind(T0)
    .fetch_one(&app.db)
    .await
    .unwrap();
    for (code, score) in answers {
        sqlx::query(
            "INSERT INTO response_answers (response_id, item_id, score) \
             VALUES (?, (SELECT id FROM instrument_items WHERE instrument_id = ? AND code = ?), ?)",
        )
        .bind(rid)
        .bind(instrument)
        .bind(code)
        .bind(score)
        .execute(&app.db)
        .await
        .unwrap();
    }
}

async fn get_json(s: &Session, path: &str) -> Value {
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

/// The seed's classification test: 7 subjects; 16 trials with the wrong behaviour, 6 by
/// subject 4 and 4 by subject 7 → 92 % without them.
#[tokio::test]
async fn classification_reproduces_the_research_percentages() {
    let app = spawn_app().await;
    let demo = site(&app, "demo").await;
    let arm = device(&app, "demo", "arm-1", TrainerKind::Arm).await;
    let wrong = [2, 1, 1, 6, 1, 1, 4];
    let mut ids = Vec::new();
    let conditions: Vec<String> = TrainerKind::Arm
        .conditions()
        .iter()
        .map(|c| c.to_string())
        .collect();
    for (k, w) in wrong.iter().enumerate() {
        let who = person(
            &app,
            &format!("clin{k}@demo.local"),
            demo,
            ("physician", "master", 10.0, 20.0),
        )
        .await;
        ids.push(who);
        let answers: Vec<String> = conditions
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let truth: ConditionId = c.parse().unwrap();
                if (1..=*w).contains(&i) {
                    if matches!(truth, ConditionId::LeadPipe(_)) {
                        "cr-1".into()
                    } else {
                        "lr-3".into()
                    }
                } else {
                    c.clone()
                }
            })
            .collect();
        let items: Vec<Item> = conditions
            .iter()
            .zip(&answers)
            .map(|(c, a)| judged(c, a))
            .collect();
        session(
            &app,
            who,
            demo,
            arm,
            "classification",
            Some("arm-classification"),
            T0 + k as i64,
            &items,
        )
        .await;
    }
    let admin = app.login_demo(ADMIN).await;
    let all = get_json(&admin, "/api/v1/analytics/classification").await;
    assert_eq!(all["participants"], 7);
    assert_eq!(all["items"], 105);
    assert_eq!(all["classified"], 89);
    close(&all["classified_pct"], 100.0 * 89.0 / 105.0, "classified %");
    assert_eq!(all["conditions"]["rows"].as_array().unwrap().len(), 15);
    assert_eq!(all["conditions"]["columns"].as_array().unwrap().len(), 16);
    assert_eq!(all["behaviors"]["rows"].as_array().unwrap().len(), 5);
    let without = get_json(
        &admin,
        &format!(
            "/api/v1/analytics/classification?exclude={},{}",
            ids[3], ids[6]
        ),
    )
    .await;
    assert_eq!(without["participants"], 5);
    assert_eq!(without["items"], 75);
    close(
        &without["classified_pct"],
        92.0,
        "classified % without subjects 4 and 7",
    );
    let per: Vec<&str> = without["per_behavior"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["behavior"].as_str().unwrap())
        .collect();
    assert_eq!(
        per,
        [
            "healthy",
            "lead_pipe",
            "cogwheel",
            "biceps_spasticity",
            "triceps_spasticity"
        ]
    );
    // Filters narrow: a parameter set nobody used, a date range after the tests.
    let none = get_json(
        &admin,
        "/api/v1/analytics/classification?parameter_set=arm-other@1",
    )
    .await;
    assert_eq!(none["items"], 0);
    assert!(none["classified_pct"].is_null(), "no items: null, not NaN");
    let later = get_json(
        &admin,
        "/api/v1/analytics/classification?from=2025-06-01T00:00:00Z",
    )
    .await;
    assert_eq!(later["items"], 0);
    // The demo instructor's cohort holds none of these clinicians.
    let instructor = app.login_demo(INSTRUCTOR).await;
    assert_eq!(
        get_json(&instructor, "/api/v1/analytics/classification").await["items"],
        0
    );
}

#[tokio::test]
async fn reflex_agreement_per_level() {
    let app = spawn_app().await;
    let demo = site(&app, "demo").await;
    let ankle = device(&app, "demo", "ankle-1", TrainerKind::Ankle).await;
    let a = person(
        &app,
        "a@demo.local",
        demo,
        ("physician", "master", 6.0, 12.0),
    )
    .await;
    let b = person(
        &app,
        "b@demo.local",
        demo,
        ("physical_therapist", "bachelor", 6.0, 12.0),
    )
    .await;
    let perfect: Vec<Item> = ["dtr-2", "dtr-3", "dtr-4"]
        .iter()
        .flat_map(|l| std::iter::repeat_n(judged(l, l), 3))
        .collect();
    session(
        &app,
        a,
        demo,
        ankle,
        "blind",
        Some("dtr-blind"),
        T0,
        &perfect,
    )
    .await;
    let mut mixed = perfect.clone();
    mixed[3] = judged("dtr-3", "dtr-2");
    mixed[4] = judged("dtr-3", "dtr-2");
    session(&app, b, demo, ankle, "blind", Some("dtr-blind"), T0, &mixed).await;
    let admin = app.login_demo(ADMIN).await;
    let r = get_json(&admin, "/api/v1/analytics/reflex").await;
    assert_eq!(r["participants"], 2);
    let levels = r["levels"].as_array().unwrap();
    assert_eq!(levels[1]["level"], "dtr-3");
    assert_eq!(levels[1]["agreed"], 4);
    close(&levels[1]["agreement_pct"], 400.0 / 6.0, "DTR 3 pooled");
    // Per participant at DTR 3: 100 % and 33.3 %.
    close(
        &levels[1]["over_participants"]["mean"],
        (100.0 + 100.0 / 3.0) / 2.0,
        "DTR 3 mean",
    );
    let overall = &levels[3];
    assert_eq!(overall["level"], "overall");
    close(&overall["agreement_pct"], 1600.0 / 18.0, "overall");
    assert_eq!(
        r["matrix"]["counts"][1][0], 2,
        "DTR 3 taken for DTR 2 twice"
    );
}

/// Table 2.3's 17 clinicians, fed through the clonus analytics: the subgroup sizes are the
/// table's.
#[tokio::test]
async fn clonus_breakdown_of_table_2_3() {
    const TABLE_2_3: [(u32, &str, &str, f64, f64); 17] = [
        (1, "master", "physician", 13.0, 50.0),
        (2, "master", "physician", 5.0, 30.0),
        (3, "master", "physician", 15.0, 30.0),
        (4, "master", "physical_therapist", 5.0, 20.0),
        (6, "bachelor", "physical_therapist", 5.0, 66.0),
        (7, "bachelor", "physical_therapist", 7.0, 14.0),
        (8, "bachelor", "physician", 20.0, 8.0),
        (9, "bachelor", "physical_therapist", 7.0, 18.0),
        (10, "master", "physical_therapist", 3.0, 3.0),
        (11, "bachelor", "physical_therapist", 5.0, 7.0),
        (13, "bachelor", "physical_therapist", 5.0, 8.0),
        (14, "bachelor", "physical_therapist", 4.0, 7.0),
        (15, "bachelor", "physical_therapist", 8.0, 8.0),
        (16, "bachelor", "physical_therapist", 6.0, 0.0),
        (17, "master", "physician", 3.0, 20.0),
        (18, "bachelor", "physician", 10.0, 4.0),
        (20, "bachelor", "physical_therapist", 6.5, 7.0),
    ];
    let app = spawn_app().await;
    let demo = site(&app, "demo").await;
    let ankle = device(&app, "demo", "ankle-1", TrainerKind::Ankle).await;
    let mut seated_firsts = Vec::new();
    for (id, degree, job, years, monthly) in TABLE_2_3 {
        let who = person(
            &app,
            &format!("subject{id}@demo.local"),
            demo,
            (job, degree, years, monthly),
        )
        .await;
        // Attempts to the first sustained clonus: (id mod 5) + 1 seated, (id mod 3) + 1 supine,
        // then two more sustained.
        let first_seated = (id % 5 + 1) as usize;
        let first_supine = (id % 3 + 1) as usize;
        seated_firsts.push(first_seated as f64);
        let mut items = Vec::new();
        for (cfg, first) in [("seated", first_seated), ("supine", first_supine)] {
            for attempt in 1..=first + 2 {
                items.push(Item {
                    condition: "clonus",
                    judgment: None,
                    configuration: Some(cfg),
                    outcome: Some(if attempt < first {
                        "unsustained"
                    } else {
                        "sustained"
                    }),
                    parameter_set: "ankle-default@1",
                });
            }
        }
        session(
            &app,
            who,
            demo,
            ankle,
            "practice",
            Some("clonus-induction"),
            T0,
            &items,
        )
        .await;
    }
    let admin = app.login_demo(ADMIN).await;
    let r = get_json(&admin, "/api/v1/analytics/clonus").await;
    assert_eq!(r["participants"], 17);
    let seated = &r["configurations"][0];
    assert_eq!(seated["configuration"], "seated");
    assert_eq!(seated["participants"], 17);
    assert_eq!(seated["never_sustained"], 0);
    let mean = seated_firsts.iter().sum::<f64>() / 17.0;
    close(
        &seated["attempts_to_first_sustained"]["mean"],
        mean,
        "seated mean",
    );
    let sizes = |dim: usize| -> Vec<(String, u64)> {
        seated["breakdown"][dim]["groups"]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| {
                (
                    g["group"].as_str().unwrap().to_owned(),
                    g["participants"].as_u64().unwrap(),
                )
            })
            .collect()
    };
    let want = |v: &[(&str, u64)]| -> Vec<(String, u64)> {
        v.iter().map(|(g, n)| ((*g).to_owned(), *n)).collect()
    };
    assert_eq!(seated["breakdown"][0]["dimension"], "job_title");
    assert_eq!(
        sizes(0),
        want(&[("physical_therapist", 11), ("physician", 6)])
    );
    assert_eq!(sizes(1), want(&[("0-5", 8), ("10-20", 3), ("5-10", 6)]));
    assert_eq!(
        sizes(2),
        want(&[("5-10", 6), ("over-10", 8), ("under-5", 3)])
    );
    assert_eq!(sizes(3), want(&[("bachelor", 11), ("master", 6)]));
    let supine = &r["configurations"][1];
    assert_eq!(supine["participants"], 17);
}

fn fixture_case(name: &str) -> (Vec<f64>, Vec<f64>, Value) {
    let f: Value =
        serde_json::from_str(include_str!("../../../tests/reference/stats_fixture.json")).unwrap();
    let c = f["ttests"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("no fixture case {name}"))
        .clone();
    let v = |k: &str| {
        c[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    (v("a"), v("b"), c)
}

/// Day-1 vs Day-2 responses from the SciPy fixture, stored as questionnaire answers and
/// compared through the API: t, df and p agree with SciPy to 1e-9.
#[tokio::test]
async fn likert_and_t_test_match_scipy_end_to_end() {
    let app = spawn_app().await;
    let demo = site(&app, "demo").await;
    let (day1, day2, want) = fixture_case("day1 vs day2 likert (greater)");
    let item = "sustaining-torque-threshold";
    for (k, s) in day1.iter().enumerate() {
        let who = person(
            &app,
            &format!("d1-{k}@demo.local"),
            demo,
            ("physician", "master", 5.0, 10.0),
        )
        .await;
        respond(
            &app,
            who,
            demo,
            1,
            "clonus-day1@1",
            &[(item, *s as i64), ("oscillation-amplitude", 3)],
        )
        .await;
    }
    for (k, s) in day2.iter().enumerate() {
        let who = person(
            &app,
            &format!("d2-{k}@demo.local"),
            demo,
            ("physical_therapist", "bachelor", 5.0, 10.0),
        )
        .await;
        respond(&app, who, demo, 1, "clonus-day2@1", &[(item, *s as i64)]).await;
    }
    let admin = app.login_demo(ADMIN).await;
    let t = get_json(
        &admin,
        &format!("/api/v1/analytics/ttest?instrument=1&item={item}&a=clonus-day1@1&b=clonus-day2@1&alternative=greater&alpha=0.05"),
    )
    .await;
    assert_eq!(t["result"]["status"], "computed", "{t}");
    close(&t["result"]["t"], want["t"].as_f64().unwrap(), "t");
    close(&t["result"]["df"], want["df"].as_f64().unwrap(), "df");
    close(&t["result"]["p"], want["p"].as_f64().unwrap(), "p");
    assert_eq!(t["result"]["reject_null"], want["reject_at_0_05"]);
    // An empty group is a typed answer, not NaN.
    let empty = get_json(
        &admin,
        &format!("/api/v1/analytics/ttest?instrument=1&item={item}&a=clonus-day1@1&b=nobody@1"),
    )
    .await;
    assert_eq!(empty["result"]["status"], "insufficient_data");
    assert_eq!(empty["result"]["reason"], "empty_group");

    let l = get_json(
        &admin,
        "/api/v1/analytics/likert?instrument=1&group_by=parameter_set",
    )
    .await;
    assert_eq!(l["ideal"], 3);
    let sttt = l["items"]
        .as_array()
        .unwrap()
        .iter()
        .find(|i| i["item"] == item)
        .unwrap();
    let day1_stats = sttt["groups"]
        .as_array()
        .unwrap()
        .iter()
        .find(|g| g["group"]["parameter_set"] == "clonus-day1@1")
        .unwrap();
    assert_eq!(day1_stats["n"], day1.len());
    let mean = day1.iter().sum::<f64>() / day1.len() as f64;
    close(&day1_stats["mean"], mean, "day-1 mean");
    close(
        &day1_stats["mean_minus_ideal"],
        mean - 3.0,
        "distance from 3",
    );
    let sd =
        (day1.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (day1.len() as f64 - 1.0)).sqrt();
    close(&day1_stats["sd"], sd, "day-1 SD");
    close(
        &day1_stats["se"],
        sd / (day1.len() as f64).sqrt(),
        "day-1 SE",
    );
    let dist: i64 = day1_stats["distribution"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_i64().unwrap())
        .sum();
    assert_eq!(dist as usize, day1.len());
    // Grouped by job title too: the Day-1 respondents are the physicians.
    let by_job = get_json(
        &admin,
        "/api/v1/analytics/likert?instrument=1&group_by=parameter_set,job_title",
    )
    .await;
    let amp = by_job["items"]
        .as_array()
        .unwrap()
        .iter()
        .find(|i| i["item"] == "oscillation-amplitude")
        .unwrap();
    let g = &amp["groups"][0];
    assert_eq!(g["group"]["job_title"], "physician");
    assert_eq!(g["n"], day1.len());
    assert_eq!(g["sd"], 0.0);
}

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

#[tokio::test]
async fn bad_filters_are_400_naming_the_parameter() {
    let app = spawn_app().await;
    let admin = app.login_demo(ADMIN).await;
    for (path, field) in [
        ("/api/v1/analytics/classification?cohort=abc", "cohort"),
        ("/api/v1/analytics/classification?from=last-week", "from"),
        ("/api/v1/analytics/reflex?to=2025-13-01T00:00:00Z", "to"),
        ("/api/v1/analytics/clonus?site=NOT%20A%20SITE", "site"),
        ("/api/v1/analytics/clonus?study=0", "study"),
        (
            "/api/v1/analytics/learning-curves?per_trainee=maybe",
            "per_trainee",
        ),
        ("/api/v1/analytics/likert", "instrument"),
        (
            "/api/v1/analytics/likert?instrument=1&group_by=shoe_size",
            "group_by",
        ),
        ("/api/v1/analytics/ttest?instrument=1&a=x&b=y", "item"),
        (
            "/api/v1/analytics/ttest?instrument=1&item=q&a=x&b=y&alternative=sideways",
            "alternative",
        ),
        (
            "/api/v1/analytics/ttest?instrument=1&item=q&a=x&b=y&alpha=1.5",
            "alpha",
        ),
        (
            "/api/v1/analytics/ttest?instrument=1&item=q&a=x&b=y&group_by=site,degree",
            "group_by",
        ),
        ("/api/v1/analytics/classification?colour=blue", "colour"),
        (
            "/api/v1/exports/trials.csv?count_only=perhaps",
            "count_only",
        ),
    ] {
        let (code, f) = error_of(admin.get(path).await, StatusCode::BAD_REQUEST).await;
        assert_eq!(
            (code.as_str(), f.as_deref()),
            ("invalid_parameter", Some(field)),
            "{path}"
        );
    }
    for (path, field) in [
        (
            "/api/v1/analytics/classification?cohort=999",
            Some("cohort"),
        ),
        (
            "/api/v1/analytics/classification?site=nowhere",
            Some("site"),
        ),
        ("/api/v1/analytics/classification?study=999", Some("study")),
        (
            "/api/v1/analytics/likert?instrument=999",
            Some("instrument"),
        ),
        ("/api/v1/exports/bogus.csv", Some("path")),
    ] {
        let (code, f) = error_of(admin.get(path).await, StatusCode::NOT_FOUND).await;
        assert_eq!(
            (code.as_str(), f.as_deref()),
            ("not_found", field),
            "{path}"
        );
    }
}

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
        let head = admin.client.head(admin.url(&path)).send().await.unwrap();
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
        let mut tx = server::db::begin_write(&app.db).await.unwrap();
        let id = server::db::studies::create(&mut tx, "arm-2025", "Arm", demo, researcher, true)
            .await
            .unwrap();
        server::db::studies::enrol(&mut tx, id, student, "v1", student)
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
        let mut tx = server::db::begin_write(&app.db).await.unwrap();
        let id = server::db::studies::create(&mut tx, "arm-2025", "Arm", demo, researcher, true)
            .await
            .unwrap();
        server::db::studies::enrol(&mut tx, id, student, "v1", student)
            .await
            .unwrap();
        server::db::studies::enrol(&mut tx, id, withdrawn, "v1", withdrawn)
            .await
            .unwrap();
        server::db::studies::withdraw(&mut tx, id, withdrawn)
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
    server::db::trials::insert_idempotent(&app.db, &t)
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
