//! Issue 21, "first start shows something": the real `sample` program, as `cargo xtask demo`
//! runs it, makes the sample study on a demo site through its HTTP API, with two simulated
//! trainees over two days on the real simulated ankle and arm (on autopilot between tests, as
//! in the demo). The researcher then sees the study marked as sample data in the list and on
//! its results page, and every chart of that page drawn with data whose numbers are the
//! analytics API's for the same query: the clonus attempts, the Likert bars of the Day 1 and
//! Day 2 sets with Welch's test per item, both confusion matrices, the reflex agreement and
//! the learning curves. A second run finds the study and does nothing. Screenshots at 1366 and
//! 820 px wide go to `target/e2e/`; axe-core finds nothing on the populated page.

use e2e::charts::{
    POINT_ATTRS, api_cells, api_clonus_bars, api_curve_points, api_likert_bars, api_reflex_bars,
    bars_of, rows_of,
};
use e2e::{ApiClient, Browser, Server, binary, eventually, start_gateway};
use serde_json::Value;
use std::process::Command;
use std::time::Duration;

const T: Duration = Duration::from_secs(30);
const TRAINEES: usize = 2;
const DAYS: usize = 2;

/// Runs the `sample` program against `server`; its standard error, which says each step.
fn run_sample(server: &Server) -> anyhow::Result<String> {
    let out = Command::new(binary("sample")?)
        .arg("--url")
        .arg(server.url(""))
        .args(["--trainees", &TRAINEES.to_string()])
        .args(["--days", &DAYS.to_string()])
        .args(["--seed", "7", "--online-within-s", "60"])
        .output()?;
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    eprintln!("{said}");
    anyhow::ensure!(
        out.status.success(),
        "sample failed ({}): {said}",
        out.status
    );
    Ok(said)
}

/// Waits until the rows the page shows for `css` are `want`, then returns them.
async fn page_shows(
    r: &Browser,
    css: &str,
    attrs: &[&str],
    want: &[Vec<String>],
) -> anyhow::Result<Vec<Vec<String>>> {
    let got = eventually(T, &format!("{css} as the API has it"), || async move {
        let got = rows_of(r, css, attrs).await?;
        Ok((got == want).then_some(got))
    })
    .await;
    match got {
        Ok(g) => Ok(g),
        Err(e) => {
            let now = rows_of(r, css, attrs).await?;
            anyhow::bail!("{e}\npage: {now:?}\napi:  {want:?}")
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sample_study_made_on_the_trainers_fills_every_chart_of_its_results_page()
-> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let _arm = start_gateway(&server, "demo", "arm-1", "arm", &["--autopilot"])?;
    let _ankle = start_gateway(&server, "demo", "ankle-1", "ankle", &["--autopilot"])?;
    let researcher = ApiClient::login(&server, "researcher@demo.local", "demo").await?;
    let none = researcher.get_json("/api/v1/studies").await?;
    assert_eq!(none, Value::Array(vec![]), "a new site has no study");

    let said = run_sample(&server)?;
    assert!(said.contains("done: sample study"), "{said}");
    let again = run_sample(&server)?;
    assert!(again.contains("has its sample study already"), "{again}");

    let studies = researcher.get_json("/api/v1/studies").await?;
    let study = studies
        .as_array()
        .and_then(|a| a.iter().find(|s| s["code"] == "sample"))
        .cloned()
        .unwrap_or_default();
    assert_eq!(study["sample"], true, "{studies}");
    assert_eq!(study["participants"], TRAINEES, "{study}");
    assert_eq!(study["federated"], false, "sample data stays at its site");
    let id = study["id"].as_i64().unwrap_or_default();

    // The API's figures for the study.
    let q = format!("study={id}");
    let get = |path: String| {
        let api = &researcher;
        async move { api.get_json(&path).await }
    };
    let clonus = get(format!("/api/v1/analytics/clonus?{q}")).await?;
    let likert = get(format!(
        "/api/v1/analytics/likert?{q}&instrument=1&group_by=parameter_set"
    ))
    .await?;
    let classification = get(format!("/api/v1/analytics/classification?{q}")).await?;
    let reflex = get(format!("/api/v1/analytics/reflex?{q}")).await?;
    let curves = get(format!("/api/v1/analytics/learning-curves?{q}")).await?;
    assert_eq!(clonus["participants"], TRAINEES, "{clonus}");
    assert_eq!(
        classification["items"],
        15 * TRAINEES * DAYS,
        "{classification}"
    );
    assert_eq!(reflex["participants"], TRAINEES, "{reflex}");
    let clonus_bars = api_clonus_bars(&clonus);
    assert!(
        !clonus_bars.is_empty(),
        "sustained clonus somewhere: {clonus}"
    );
    let likert_bars = api_likert_bars(&likert);
    assert_eq!(likert_bars.len(), 12, "six items × the two sets: {likert}");
    assert!(
        likert_bars
            .iter()
            .all(|b| b[1] == "ankle-day1@1" || b[1] == "ankle-day2@1"),
        "{likert_bars:?}"
    );
    let reflex_bars = api_reflex_bars(&reflex);
    assert_eq!(reflex_bars.len(), 8, "four levels × two series: {reflex}");
    let points = api_curve_points(&curves);
    assert_eq!(
        points.len(),
        DAYS * 2 * (TRAINEES + 1),
        "per day a DTR and an arm test, for the cohort and each trainee: {curves}"
    );

    // The study list marks it.
    let r = Browser::start().await?;
    r.login(&server, "researcher@demo.local", "demo").await?;
    r.open(&server, "/studies").await?;
    r.wait_css(
        "tr.study[data-code=\"sample\"][data-sample=\"true\"] .badge.sample",
        T,
    )
    .await?;

    // Its results page: the notice, then each chart with the API's numbers.
    r.open(&server, &format!("/studies/{id}/results?instrument=1"))
        .await?;
    r.wait_css("#sample-notice", T).await?;
    r.wait_attr("#clonus-report", "data-participants", T, |v| {
        v == TRAINEES.to_string()
    })
    .await?;
    let got = bars_of(&r, "#clonus-chart").await?;
    assert_eq!(got, clonus_bars, "the clonus chart's bars are the API's");
    r.checked_shots("#clonus-results", "sample-results-clonus")
        .await?;

    page_shows(
        &r,
        "#likert-chart g.bar",
        &e2e::charts::BAR_ATTRS,
        &likert_bars,
    )
    .await?;
    // Welch's test per item, as the API computes it for the same two sets; an item whose
    // groups have no variance has no test, and its row says so.
    let mut computed = 0;
    for item in likert["items"].as_array().into_iter().flatten() {
        let item = item["item"].as_str().unwrap_or_default();
        let t = get(format!(
            "/api/v1/analytics/ttest?{q}&instrument=1&group_by=parameter_set&item={item}&a=ankle-day1%401&b=ankle-day2%401&alternative=greater"
        ))
        .await?;
        let res = &t["result"];
        let row = format!("#ttest-table tr.ttest-row[data-item=\"{item}\"]");
        r.wait_css(&row, T).await?;
        if res["status"] == "computed" {
            computed += 1;
            for (attr, key) in [("data-t", "t"), ("data-df", "df"), ("data-p", "p")] {
                assert_eq!(
                    r.attr(&row, attr).await?,
                    Some(e2e::charts::fmt(res[key].as_f64().unwrap_or(f64::NAN))),
                    "{item}: {key} {t}"
                );
            }
            assert_eq!(
                r.attr(&row, "data-reject").await?,
                Some(res["reject_null"].to_string()),
                "{item}: {t}"
            );
        } else {
            assert_eq!(r.attr(&row, "data-t").await?, None, "{item}: {t}");
        }
    }
    assert!(computed >= 3, "Welch's test computed for most items");
    r.checked_shots("#likert-results", "sample-results-likert")
        .await?;

    r.wait_attr("#classification-report", "data-items", T, |v| {
        v == (15 * TRAINEES * DAYS).to_string()
    })
    .await?;
    for (css, key) in [
        ("#confusion-15", "conditions"),
        ("#confusion-5", "behaviors"),
    ] {
        let want = api_cells(&classification[key]);
        page_shows(
            &r,
            &format!("{css} g.cell"),
            &["data-row", "data-col", "data-count"],
            &want,
        )
        .await?;
    }
    r.checked_shots("#classification-results", "sample-results-confusion")
        .await?;

    page_shows(
        &r,
        "#reflex-chart g.bar",
        &e2e::charts::BAR_ATTRS,
        &reflex_bars,
    )
    .await?;
    r.checked_shots("#reflex-results", "sample-results-reflex")
        .await?;

    page_shows(&r, "#curves-chart circle.point", &POINT_ATTRS, &points).await?;
    r.checked_shots("#curves-results", "sample-results-curves")
        .await?;
    r.close().await?;
    Ok(())
}
