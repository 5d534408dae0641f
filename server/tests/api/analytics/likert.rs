//! Questionnaire answers: Likert summaries and Welch's t-test against SciPy.

use super::*;
use crate::helpers::*;
use serde_json::Value;

fn fixture_case(name: &str) -> (Vec<f64>, Vec<f64>, Value) {
    let f: Value = serde_json::from_str(include_str!(
        "../../../../tests/reference/stats_fixture.json"
    ))
    .unwrap();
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
    // The web reads these answers through protocol's views, field for field.
    for answer in [&t, &empty] {
        let view: protocol::api::TTestReportView = serde_json::from_value(answer.clone()).unwrap();
        assert_eq!(&serde_json::to_value(&view).unwrap(), answer);
    }

    let l = get_json(
        &admin,
        "/api/v1/analytics/likert?instrument=1&group_by=parameter_set",
    )
    .await;
    assert_eq!(l["ideal"], 3);
    let view: protocol::api::LikertReportView = serde_json::from_value(l.clone()).unwrap();
    assert_eq!(serde_json::to_value(&view).unwrap(), l);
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
