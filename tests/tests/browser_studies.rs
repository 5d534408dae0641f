//! Issue 21: a study run from the browser, end to end. A researcher creates a study on
//! `/studies` with the demo site; the demo instructor enrols the demo student on the study's
//! page with their consent recorded; the student, on `/tests/:id` in their own browser, makes a
//! clonus-induction attempt on the real simulated ankle (its virtual trainee dorsiflexes fast
//! and holds; the server stores what the trace shows); the researcher's `/studies/:id/results` shows that attempt in the clonus chart
//! and its table, and every number the page shows is the analytics API's for the same query,
//! read here with the researcher's own session. Screenshots of the setup and results pages at
//! 1366 and 820 px wide go to `target/e2e/`.

use e2e::charts::{api_breakdown_bars, api_clonus_bars, api_likert_bars, bars_of, fmt};
use e2e::{ApiClient, Browser, Server, eventually, start_gateway};
use fantoccini::Locator;
use serde_json::{Value, json};
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

/// The page's bars of `#clonus-chart`: (category, series, mean, sd, n).
async fn page_bars(b: &Browser) -> anyhow::Result<Vec<Vec<String>>> {
    bars_of(b, "#clonus-chart").await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_from_setup_to_its_results_in_the_browser() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    // No autopilot: the only trial is the student's attempt.
    let _ankle = start_gateway(&server, "demo", "ankle-1", "ankle", &[])?;
    let student = ApiClient::login(&server, "student@demo.local", "demo").await?;
    let student_id = student.my_id().await?;
    let researcher_api = ApiClient::login(&server, "researcher@demo.local", "demo").await?;

    // The researcher creates the study with the demo site.
    let r = Browser::start().await?;
    r.login(&server, "researcher@demo.local", "demo").await?;
    r.wait_css("nav#nav a[href=\"/studies\"]", T)
        .await?
        .click()
        .await?;
    r.wait_css("#create-study input.study-site[value=\"demo\"]", T)
        .await?;
    assert!(
        r.client
            .find(Locator::Css(
                "#create-study input.study-site[value=\"demo\"]"
            ))
            .await?
            .is_selected()
            .await?,
        "the researcher's own site is the study's lead site, chosen"
    );
    r.client
        .find(Locator::Css("#study-code"))
        .await?
        .send_keys("clonus-e2e")
        .await?;
    r.client
        .find(Locator::Css("#study-title"))
        .await?
        .send_keys("Clonus induction across trainers")
        .await?;
    r.client
        .find(Locator::Css("#create-study-button"))
        .await?
        .click()
        .await?;
    let study = r
        .wait_attr("#study-page", "data-study", T, |v| !v.is_empty())
        .await?;
    let study_id: i64 = study.parse()?;
    r.wait_css("#study-sites tr.study-site-row[data-site=\"demo\"]", T)
        .await?;
    let listed = researcher_api
        .get_json(&format!("/api/v1/studies/{study_id}/sites"))
        .await?;
    assert_eq!(listed[0]["code"], "demo", "{listed}");

    // The instructor enrols the student with consent on the study's page.
    let i = Browser::start().await?;
    i.login(&server, "instructor@demo.local", "demo").await?;
    i.open(&server, &format!("/studies/{study_id}")).await?;
    i.wait_css(&format!("#enrol-user option[value=\"{student_id}\"]"), T)
        .await?;
    i.client
        .find(Locator::Css("#enrol-user"))
        .await?
        .select_by_value(&student_id.to_string())
        .await?;
    // Without consent recorded, nothing is sent.
    i.client
        .find(Locator::Css("#enrol-button"))
        .await?
        .click()
        .await?;
    i.wait_css("#consent-error", T).await?;
    i.client
        .find(Locator::Css("#enrol-consent"))
        .await?
        .click()
        .await?;
    i.client
        .find(Locator::Css("#enrol-button"))
        .await?
        .click()
        .await?;
    i.wait_css(
        "#study-participants tr.participant[data-consent=\"current\"]",
        T,
    )
    .await?;
    i.wait_css(
        "#study-sites tr.study-site-row[data-site=\"demo\"][data-consenting=\"1\"]",
        T,
    )
    .await?;
    i.close().await?;

    // The researcher's setup page now shows the site's consenting participant, by pseudonym.
    r.open(&server, &format!("/studies/{study_id}")).await?;
    r.wait_css("#study-sites tr.study-site-row[data-site=\"demo\"][data-enrolled=\"1\"][data-consenting=\"1\"]", T)
        .await?;
    let pseudonym = r
        .wait_attr(
            "#study-participants tr.participant",
            "data-pseudonym",
            T,
            |v| v.starts_with("P-"),
        )
        .await?;
    let row = r
        .client
        .find(Locator::Css("#study-participants tr.participant"))
        .await?
        .text()
        .await?;
    assert!(
        !row.contains("Demo Student"),
        "a researcher reads a pseudonym only: {row}"
    );
    r.checked_shots("#study-participants", "study-setup")
        .await?;

    // The student's clonus-induction attempt on the simulated ankle, for the study.
    eventually(T, "ankle-1 online over HTTP", || {
        let api = &student;
        async move {
            let d = api.get_json("/api/v1/devices").await?;
            Ok(d.as_array()
                .is_some_and(|a| {
                    a.iter()
                        .any(|d| d["id"] == "ankle-1" && d["online"] == true)
                })
                .then_some(()))
        }
    })
    .await?;
    let (status, session) = student
        .post_json(
            "/api/v1/sessions",
            &json!({"device": "ankle-1", "mode": "practice", "protocol": "clonus-induction", "study_id": study_id}),
        )
        .await?;
    assert_eq!(status, 201, "{session}");
    let sid = session["id"].as_str().unwrap_or_default().to_owned();
    // The attempt itself in the student's browser: the virtual trainee's maneuver chosen,
    // the attempt presented, the test ended (which stops the trial and waits for it).
    let st = Browser::start().await?;
    st.login(&server, "student@demo.local", "demo").await?;
    st.open(&server, &format!("/tests/{sid}")).await?;
    st.wait_css("#test-maneuver option[value=\"fast-dorsiflex-hold\"]", T)
        .await?;
    st.client
        .find(Locator::Css("#test-maneuver"))
        .await?
        .select_by_value("fast-dorsiflex-hold")
        .await?;
    st.wait_css("#test-next:not([disabled])", T)
        .await?
        .click()
        .await?;
    st.wait_attr("#test-progress", "data-presented", T, |v| v == "1")
        .await?;
    // The maneuver takes 4 s.
    tokio::time::sleep(Duration::from_secs(5)).await;
    st.wait_css("#test-end:not([disabled])", T)
        .await?
        .click()
        .await?;
    st.wait_attr("#test-page", "data-status", T, |v| v == "ended")
        .await?;
    st.close().await?;
    let view = student.get_json(&format!("/api/v1/sessions/{sid}")).await?;
    let trial_id = view["items"][0]["trial_id"]
        .as_str()
        .unwrap_or_default()
        .to_owned();
    let trial = eventually(T, "the attempt's trial stored", || {
        let api = &student;
        let path = format!("/api/v1/trials/{trial_id}");
        async move {
            let res = api.get(&path).await;
            if res.status() != 200 {
                return Ok(None);
            }
            Ok(Some(res.json::<Value>().await?))
        }
    })
    .await?;
    assert_eq!(trial["maneuver"], "fast-dorsiflex-hold", "{trial}");
    eprintln!("the attempt's outcome: {}", trial["outcome"]);

    // The student answers the clonus post-test questionnaire after each of two parameter sets
    // (the research's Day 1 and Day 2), twice each, so Welch's test has two groups of two.
    let items = [
        "df-velocity-threshold",
        "sustaining-torque-threshold",
        "oscillation-frequency",
        "oscillation-amplitude",
        "resistance-torque-magnitude",
        "mean-oscillation-position",
    ];
    for (k, (set, score)) in [
        ("clonus-day1@1", 5),
        ("clonus-day1@1", 4),
        ("clonus-day2@1", 1),
        ("clonus-day2@1", 2),
    ]
    .into_iter()
    .enumerate()
    {
        let answers: Vec<Value> = items
            .iter()
            .enumerate()
            .map(|(n, item)| {
                // The last item differs little between the days (a test that does not reject).
                let s = if n == 5 { 3 + (k as i64 % 2) } else { score };
                json!({"item": item, "score": s})
            })
            .collect();
        let (status, body) = student
            .post_json(
                "/api/v1/responses",
                &json!({"submission_id": uuid::Uuid::now_v7().to_string(), "instrument_id": 1,
                        "parameter_set": set, "answers": answers}),
            )
            .await?;
        assert_eq!(status, 201, "{body}");
    }

    // The results page: the chart and its tables hold the API's numbers for the same query.
    let report = researcher_api
        .get_json(&format!("/api/v1/analytics/clonus?study={study_id}"))
        .await?;
    assert_eq!(
        report["participants"], 1,
        "the student's attempt counts: {report}"
    );
    r.open(&server, &format!("/studies/{study_id}/results"))
        .await?;
    r.wait_attr("#clonus-report", "data-participants", T, |v| v == "1")
        .await?;
    let seated = "#clonus-participants tr.clonus-configuration[data-configuration=\"seated\"]";
    let cfg = &report["configurations"][0];
    assert_eq!(cfg["configuration"], "seated");
    assert_eq!(
        r.attr(seated, "data-participants").await?,
        Some(cfg["participants"].to_string())
    );
    assert_eq!(
        r.attr(seated, "data-never").await?,
        Some(cfg["never_sustained"].to_string())
    );
    assert_eq!(cfg["participants"], 1, "{cfg}");
    let want = api_clonus_bars(&report);
    assert_eq!(page_bars(&r).await?, want, "the chart's bars are the API's");
    if trial["outcome"] == "sustained" {
        assert_eq!(
            want,
            [vec![
                "seated".to_owned(),
                "all".to_owned(),
                "1".to_owned(),
                String::new(),
                "1".to_owned()
            ]],
            "sustained at the first attempt"
        );
    }
    // The table repeats each bar's numbers.
    for bar in &want {
        let (category, series, mean, n) = (&bar[0], &bar[1], &bar[2], &bar[4]);
        let text = r
            .client
            .find(Locator::Css(&format!(
                "#clonus-chart-table tr[data-category=\"{category}\"][data-series=\"{series}\"]"
            )))
            .await?
            .text()
            .await?;
        assert!(
            text.contains(mean.as_str()) && text.contains(n.as_str()),
            "{text}"
        );
    }
    let csv = r
        .attr("#clonus-chart-csv", "href")
        .await?
        .unwrap_or_default();
    assert!(csv.starts_with("data:text/csv"), "{csv}");
    r.checked_shots("#clonus-results", "study-results").await?;
    // The Likert chart and Welch's test per item, for the questionnaire chosen in the address.
    r.open(
        &server,
        &format!("/studies/{study_id}/results?instrument=1"),
    )
    .await?;
    let likert = researcher_api
        .get_json(&format!(
            "/api/v1/analytics/likert?study={study_id}&instrument=1&group_by=parameter_set"
        ))
        .await?;
    let want = api_likert_bars(&likert);
    assert_eq!(want.len(), 12, "six items × two parameter sets: {likert}");
    let got = eventually(T, "the Likert chart's bars", || {
        let r = &r;
        let want = want.clone();
        async move {
            let got = bars_of(r, "#likert-chart").await?;
            Ok((got == want).then_some(got))
        }
    })
    .await?;
    assert_eq!(got, want, "the Likert chart's bars are the API's");
    for item in items {
        let t = researcher_api
            .get_json(&format!(
                "/api/v1/analytics/ttest?study={study_id}&instrument=1&group_by=parameter_set&item={item}&a=clonus-day1%401&b=clonus-day2%401&alternative=greater"
            ))
            .await?;
        let res = &t["result"];
        assert_eq!(res["status"], "computed", "{t}");
        let row = format!("#ttest-table tr.ttest-row[data-item=\"{item}\"]");
        r.wait_css(&row, T).await?;
        for (attr, key) in [("data-t", "t"), ("data-df", "df"), ("data-p", "p")] {
            assert_eq!(
                r.attr(&row, attr).await?,
                Some(fmt(res[key].as_f64().unwrap_or(f64::NAN))),
                "{item}: {key}"
            );
        }
        assert_eq!(
            r.attr(&row, "data-reject").await?,
            Some(res["reject_null"].to_string())
        );
        let marked = r
            .attr(
                &format!("#likert-chart text.reject-mark[data-category=\"{item}\"]"),
                "data-category",
            )
            .await?
            .is_some();
        assert_eq!(
            marked,
            res["reject_null"] == true,
            "{item}: the chart's star"
        );
    }
    r.checked_shots("#likert-results", "study-results-likert")
        .await?;

    // The breakdown by job title, kept in the address, is the API's breakdown.
    r.client
        .find(Locator::Css("#clonus-breakdown"))
        .await?
        .select_by_value("job_title")
        .await?;
    eventually(T, "the breakdown in the address", || {
        let r = &r;
        async move {
            let url = r.client.current_url().await?;
            Ok(url
                .query()
                .is_some_and(|q| q.contains("breakdown=job_title"))
                .then_some(()))
        }
    })
    .await?;
    let want = api_breakdown_bars(&report, "job_title");
    let got = eventually(T, "the chart broken down by job title", || {
        let r = &r;
        let want = want.clone();
        async move {
            let got = page_bars(r).await?;
            Ok((got == want).then_some(got))
        }
    })
    .await?;
    eprintln!("bars by job title: {got:?}");
    // A shared address opens the same view.
    let url = r.client.current_url().await?;
    r.client.goto(url.as_str()).await?;
    eventually(T, "the breakdown chosen after a reload", || {
        let r = &r;
        async move {
            let el = r.wait_css("#clonus-breakdown", T).await?;
            Ok((el.prop("value").await?.as_deref() == Some("job_title")).then_some(()))
        }
    })
    .await?;
    assert_eq!(pseudonym.len(), 10, "P- and 8 characters: {pseudonym}");
    r.close().await?;
    Ok(())
}
