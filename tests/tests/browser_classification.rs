//! Issue 7 (4): an instructor starts a 15-condition arm classification test for a student
//! from the device panel and presents each trial; the student, in their own browser, enters
//! a judgment per trial; at the end both see the truth revealed, and the instructor's
//! confusion matrix holds the 15 trials. Every trial runs on the real simulated arm (the
//! server selects the hidden condition and starts the trial over zenoh).

use e2e::{ApiClient, Browser, Server, eventually, start_gateway};
use fantoccini::Locator;
use std::time::Duration;

const T: Duration = Duration::from_secs(30);
/// The student's answers, cycled: deliberately a mix of right and wrong.
const ANSWERS: [&str; 5] = ["healthy", "lr-2", "cr-1", "sp-biceps-3", "sp-triceps-2"];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn instructor_runs_a_classification_test_and_sees_the_confusion_matrix() -> anyhow::Result<()>
{
    let server = Server::start(true).await?;
    let _arm = start_gateway(&server, "demo", "arm-1", "arm", &[])?;
    let student_api = ApiClient::login(&server, "student@demo.local", "demo").await?;
    let student_id = student_api.my_id().await?;
    eventually(T, "arm-1 online over HTTP", || {
        let api = &student_api;
        async move {
            let d = api.get_json("/api/v1/devices").await?;
            Ok(d.as_array()
                .is_some_and(|a| a.iter().any(|d| d["id"] == "arm-1" && d["online"] == true))
                .then_some(()))
        }
    })
    .await?;

    let instructor = Browser::start().await?;
    let student = Browser::start().await?;
    let i = &instructor;
    i.login(&server, "instructor@demo.local", "demo").await?;
    i.client
        .find(Locator::Css("nav#nav a[href=\"/instructor\"]"))
        .await?
        .click()
        .await?;
    i.wait_css("#panel-device option[value=\"demo/arm-1\"]", T)
        .await?;
    i.client
        .find(Locator::Css("#panel-device"))
        .await?
        .select_by_value("demo/arm-1")
        .await?;
    i.wait_css("#device-panel[data-device=\"arm-1\"]", T)
        .await?;
    i.wait_css("#estop", T).await?;
    let shot = i.screenshot("instructor-device-panel").await?;
    eprintln!("screenshot: {}", shot.display());
    i.wait_css(&format!("#test-trainee option[value=\"{student_id}\"]"), T)
        .await?;
    i.client
        .find(Locator::Css("#test-trainee"))
        .await?
        .select_by_value(&student_id.to_string())
        .await?;
    i.client
        .find(Locator::Css("#test-protocol"))
        .await?
        .select_by_value("arm-classification")
        .await?;
    i.client
        .find(Locator::Css("#test-mode"))
        .await?
        .select_by_value("classification")
        .await?;
    i.client
        .find(Locator::Css("#test-start"))
        .await?
        .click()
        .await?;
    let session = i
        .wait_attr("#test-page", "data-session", T, |v| !v.is_empty())
        .await?;
    i.wait_attr("#test-progress", "data-total", T, |v| v == "15")
        .await?;
    eprintln!("classification session {session}");

    let s = &student;
    s.login(&server, "student@demo.local", "demo").await?;
    s.open(&server, &format!("/tests/{session}")).await?;
    s.wait_attr("#test-progress", "data-total", T, |v| v == "15")
        .await?;

    for k in 1..=15usize {
        i.wait_css("#test-next:not([disabled])", T)
            .await?
            .click()
            .await?;
        i.wait_attr("#test-progress", "data-presented", T, |v| {
            v == k.to_string()
        })
        .await?;
        // The student's page learns of the new trial by itself and asks for a judgment.
        let form = s
            .wait_css(&format!("#judgment[data-position=\"{k}\"]"), T)
            .await?;
        if k == 1 {
            // Submitting without a choice is refused in words naming the field.
            form.find(Locator::Css("#judgment-submit"))
                .await?
                .click()
                .await?;
            let err = s.wait_css("#test-page .error", T).await?;
            assert_eq!(
                err.attr("data-code").await?.as_deref(),
                Some("missing_answer")
            );
            let shot = s.screenshot("student-judgment").await?;
            eprintln!("screenshot: {}", shot.display());
        }
        let answer = ANSWERS[(k - 1) % ANSWERS.len()];
        s.client
            .find(Locator::Css("#judgment-select"))
            .await?
            .select_by_value(answer)
            .await?;
        s.client
            .find(Locator::Css("#judgment-submit"))
            .await?
            .click()
            .await?;
        s.wait_attr("#test-progress", "data-judged", T, |v| v == k.to_string())
            .await?;
        i.wait_attr("#test-progress", "data-judged", T, |v| v == k.to_string())
            .await?;
    }
    // Until the end, the trainee's own reads hide the conditions.
    let hidden = student_api
        .get_json(&format!("/api/v1/sessions/{session}"))
        .await?;
    assert!(
        hidden["items"]
            .as_array()
            .is_some_and(|a| a.iter().all(|it| it["condition"].is_null())),
        "conditions hidden from the trainee while the test is open: {hidden}"
    );

    i.wait_css("#test-end:not([disabled])", T)
        .await?
        .click()
        .await?;
    i.wait_attr("#test-page", "data-status", T, |v| v == "ended")
        .await?;
    let total = i
        .wait_attr("#confusion", "data-total", T, |v| !v.is_empty())
        .await?;
    assert_eq!(
        total, "15",
        "the instructor's confusion matrix holds the 15 trials"
    );
    let cells = i
        .client
        .find_all(Locator::Css("#confusion td[data-count]"))
        .await?;
    let mut sum = 0u32;
    for c in &cells {
        sum += c
            .attr("data-count")
            .await?
            .unwrap_or_default()
            .parse::<u32>()
            .unwrap_or(0);
    }
    assert_eq!(sum, 15, "the cells add up to the 15 judged trials");
    // The server's own score agrees with what the page shows.
    let ended = student_api
        .get_json(&format!("/api/v1/sessions/{session}"))
        .await?;
    assert_eq!(ended["results"]["judged"], 15, "{ended}");
    assert_eq!(
        i.attr("#confusion", "data-correct").await?,
        Some(ended["results"]["correct"].to_string())
    );
    i.scroll_to("#confusion").await?;
    let shot = i.screenshot("instructor-confusion-matrix").await?;
    eprintln!("screenshot: {}", shot.display());

    // The cohort dashboard aggregates the cohort's ended tests: the same 15 trials.
    i.client
        .find(Locator::Css("nav#nav a[href=\"/cohort\"]"))
        .await?
        .click()
        .await?;
    let total = i
        .wait_attr("#cohort-confusion #confusion", "data-total", T, |v| {
            !v.is_empty()
        })
        .await?;
    assert_eq!(
        total, "15",
        "the cohort dashboard's matrix holds the 15 trials"
    );
    i.wait_css(
        &format!("#cohort-curves g.curve[data-trainee=\"{student_id}\"]"),
        T,
    )
    .await?;
    let shot = i.screenshot("instructor-cohort-dashboard").await?;
    eprintln!("screenshot: {}", shot.display());

    // The student sees the reveal too.
    s.wait_attr("#test-page", "data-status", T, |v| v == "ended")
        .await?;
    s.wait_attr("#confusion", "data-total", T, |v| v == "15")
        .await?;
    s.scroll_to("#confusion").await?;
    let shot = s.screenshot("student-test-revealed").await?;
    eprintln!("screenshot: {}", shot.display());

    // Each presented item is a stored trial of this session, delivered by the gateway.
    let stored = eventually(T, "15 stored trials of the session", || {
        let api = &student_api;
        let session = session.clone();
        async move {
            let t = api
                .get_json(&format!("/api/v1/trials?session={session}&limit=50"))
                .await?;
            let n = t.as_array().map(Vec::len).unwrap_or(0);
            if n > 15 {
                anyhow::bail!("{n} trials filed under a 15-item test");
            }
            Ok((n == 15).then_some(t))
        }
    })
    .await?;
    assert!(
        stored
            .as_array()
            .is_some_and(|a| a.iter().all(|t| t["sample_count"].as_i64() > Some(0))),
        "every presented trial has a stored trace"
    );
    instructor.close().await?;
    student.close().await?;
    Ok(())
}
