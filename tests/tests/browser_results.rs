//! Issue 21: a study's results page reproduces the research's figures from its tests. The demo
//! student, enrolled in a study with consent, takes a 15-item arm classification test on the
//! real simulated arm and a 9-item DTR blind test on the real simulated ankle, both through
//! the API; the researcher's `/studies/:id/results`, in real Chromium, then shows the 15 × 15
//! and 5 × 5 confusion matrices as heat maps whose cells are the counts of
//! `/analytics/classification?study=…`, the reflex bars of `/analytics/reflex` and the
//! learning-curve points of `/analytics/learning-curves`, each read here with the researcher's
//! own session. Before any test has ended, each section says so. Screenshots at 1366 and
//! 820 px wide go to `target/e2e/`, and at 820 px the page itself never scrolls sideways.

use e2e::charts::{POINT_ATTRS, api_cells, api_curve_points, api_reflex_bars, bars_of, rows_of};
use e2e::{ApiClient, Browser, Server, eventually, start_gateway};
use fantoccini::Locator;
use serde_json::json;
use std::time::Duration;

const T: Duration = Duration::from_secs(30);
/// The student's classification answers, cycled: a mix of right and wrong.
const ARM_ANSWERS: [&str; 6] = [
    "healthy",
    "lr-2",
    "cr-1",
    "sp-biceps-3",
    "sp-triceps-2",
    "lr-3",
];
const DTR_ANSWERS: [&str; 4] = ["dtr-2", "dtr-3", "dtr-4", "dtr-3"];

async fn wait_online(api: &ApiClient, device: &str) -> anyhow::Result<()> {
    eventually(T, &format!("{device} online over HTTP"), || async move {
        let d = api.get_json("/api/v1/devices").await?;
        Ok(d.as_array()
            .is_some_and(|a| a.iter().any(|d| d["id"] == device && d["online"] == true))
            .then_some(()))
    })
    .await
}

/// A test run to its end through the API: each item presented on the real device, then
/// judged with `answers` cycled.
async fn run_test(
    student: &ApiClient,
    device: &str,
    mode: &str,
    protocol: &str,
    answers: &[&str],
) -> anyhow::Result<String> {
    let (status, session) = student
        .post_json(
            "/api/v1/sessions",
            &json!({"device": device, "mode": mode, "protocol": protocol}),
        )
        .await?;
    assert_eq!(status, 201, "{session}");
    let sid = session["id"].as_str().unwrap_or_default().to_owned();
    let total = session["items"].as_array().map(Vec::len).unwrap_or(0);
    assert!(total > 0, "{session}");
    for k in 0..total {
        let (status, body) = student
            .post_json(&format!("/api/v1/sessions/{sid}/next"), &json!({}))
            .await?;
        assert_eq!(status, 200, "next {k}: {body}");
        let (status, body) = student
            .post_json(
                &format!("/api/v1/sessions/{sid}/judgments"),
                &json!({"position": k + 1, "judgment": answers[k % answers.len()]}),
            )
            .await?;
        assert_eq!(status, 204, "judgment {k}: {body}");
    }
    let (status, body) = student
        .post_json(&format!("/api/v1/sessions/{sid}/end"), &json!({}))
        .await?;
    assert_eq!(status, 200, "end: {body}");
    Ok(sid)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_studys_results_page_shows_its_tests_as_the_researchs_figures() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let _arm = start_gateway(&server, "demo", "arm-1", "arm", &[])?;
    let _ankle = start_gateway(&server, "demo", "ankle-1", "ankle", &[])?;
    let student = ApiClient::login(&server, "student@demo.local", "demo").await?;
    let student_id = student.my_id().await?;
    let instructor = ApiClient::login(&server, "instructor@demo.local", "demo").await?;
    let researcher = ApiClient::login(&server, "researcher@demo.local", "demo").await?;

    // The study, with the student enrolled and consenting.
    let (status, study) = researcher
        .post_json(
            "/api/v1/studies",
            &json!({"code": "figures-e2e", "title": "The research's figures"}),
        )
        .await?;
    assert_eq!(status, 201, "{study}");
    let study_id = study["id"].as_i64().unwrap_or_default();
    let (status, body) = instructor
        .post_json(
            &format!("/api/v1/studies/{study_id}/participants"),
            &json!({"user_id": student_id, "consent_version": "v1"}),
        )
        .await?;
    assert_eq!(status, 201, "{body}");

    // Before any test has ended, each section says so.
    let r = Browser::start().await?;
    r.login(&server, "researcher@demo.local", "demo").await?;
    r.open(&server, &format!("/studies/{study_id}/results"))
        .await?;
    r.wait_css("#no-classification", T).await?;
    r.wait_css("#no-reflex", T).await?;
    r.wait_css("#no-curves", T).await?;

    wait_online(&student, "arm-1").await?;
    wait_online(&student, "ankle-1").await?;
    run_test(
        &student,
        "arm-1",
        "classification",
        "arm-classification",
        &ARM_ANSWERS,
    )
    .await?;
    run_test(&student, "ankle-1", "blind", "dtr-blind", &DTR_ANSWERS).await?;

    let q = format!("study={study_id}");
    let classification = researcher
        .get_json(&format!("/api/v1/analytics/classification?{q}"))
        .await?;
    assert_eq!(classification["items"], 15, "{classification}");
    let reflex = researcher
        .get_json(&format!("/api/v1/analytics/reflex?{q}"))
        .await?;
    assert_eq!(reflex["levels"][3]["items"], 9, "{reflex}");
    let curves = researcher
        .get_json(&format!("/api/v1/analytics/learning-curves?{q}"))
        .await?;

    r.open(&server, &format!("/studies/{study_id}/results"))
        .await?;
    r.wait_attr("#classification-report", "data-items", T, |v| v == "15")
        .await?;

    // The heat maps' cells are the API's matrices, cell for cell.
    for (id, key, rows) in [
        ("#confusion-15", "conditions", 15),
        ("#confusion-5", "behaviors", 5),
    ] {
        let want = api_cells(&classification[key]);
        assert_eq!(
            want.len(),
            rows * (rows + 1),
            "{key}, and none/other: {}",
            classification[key]
        );
        let got = rows_of(
            &r,
            &format!("{id} g.cell"),
            &["data-row", "data-col", "data-count"],
        )
        .await?;
        assert_eq!(got, want, "{id}: the heat map's cells are the API's counts");
        assert_eq!(r.attr(id, "data-total").await?, Some("15".into()));
        // A non-empty cell writes its count; the table repeats it.
        let written = r
            .client
            .find_all(Locator::Css(&format!("{id} g.cell text")))
            .await?
            .len();
        let non_empty = want.iter().filter(|c| c[2] != "0").count();
        assert_eq!(written, non_empty, "{id}: a count in each non-empty cell");
        let csv = r
            .attr(&format!("{id}-csv"), "href")
            .await?
            .unwrap_or_default();
        assert!(csv.starts_with("data:text/csv"), "{csv}");
        let table = rows_of(&r, &format!("{id}-table tbody tr"), &["data-row"]).await?;
        assert_eq!(table.len(), rows, "{id}: a table row per true label");
    }
    r.checked_shots("#confusion-15", "study-results-confusion-15")
        .await?;
    r.checked_shots("#confusion-5", "study-results-confusion-5")
        .await?;

    // The reflex bars: per level and overall, pooled and over participants.
    let want = api_reflex_bars(&reflex);
    assert_eq!(want.len(), 8, "four levels × two series: {reflex}");
    let got = bars_of(&r, "#reflex-chart").await?;
    assert_eq!(got, want, "the reflex bars are the API's");
    r.checked_shots("#reflex-results", "study-results-reflex")
        .await?;

    // The learning curves: the cohort's mean accuracy and the trainee's, session by session.
    let want = api_curve_points(&curves);
    for p in &want {
        assert!(
            p[0] == "cohort" || p[0].starts_with("P-"),
            "a pseudonym: {p:?}"
        );
    }
    assert!(
        want.len() >= 4,
        "two judged sessions, cohort and trainee: {curves}"
    );
    let got = rows_of(&r, "#curves-chart circle.point", &POINT_ATTRS).await?;
    assert_eq!(got, want, "the learning curves' points are the API's");
    r.checked_shots("#curves-results", "study-results-curves")
        .await?;
    r.close().await?;
    Ok(())
}
