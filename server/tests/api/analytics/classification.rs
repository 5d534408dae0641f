//! The classification test (seed ch. 4) and the blind DTR test's agreement per level (ch. 3).

use super::*;
use crate::helpers::*;
use protocol::{ConditionId, TrainerKind};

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
