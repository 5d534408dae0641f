//! Clonus induction: attempts to sustained clonus, broken down by participant subgroups (ch. 2).

use super::*;
use crate::helpers::*;
use protocol::TrainerKind;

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
    // The web reads the same answer through protocol's view, field for field.
    let view: protocol::api::ClonusReportView = serde_json::from_value(r.clone()).unwrap();
    assert_eq!(serde_json::to_value(&view).unwrap(), r);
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
