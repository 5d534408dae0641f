//! Issue 7 (2): a student runs a practice trial on the simulated arm — start and end through
//! the live view's buttons, i.e. browser → server → gateway over zenoh — sees its result and
//! technique feedback, finds it in their history and replays its stored trace.

use e2e::{ApiClient, Browser, Server, eventually, start_gateway};
use fantoccini::Locator;
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn student_runs_a_practice_trial_and_finds_it_in_history() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    // No autopilot: the only trial is the one the student starts.
    let _arm = start_gateway(&server, "demo", "arm-1", "arm", &[])?;
    let api = ApiClient::login(&server, "student@demo.local", "demo").await?;
    eventually(T, "arm-1 online over HTTP", || {
        let api = &api;
        async move {
            let d = api.get_json("/api/v1/devices").await?;
            Ok(d.as_array()
                .is_some_and(|a| a.iter().any(|d| d["id"] == "arm-1" && d["online"] == true))
                .then_some(()))
        }
    })
    .await?;

    let b = Browser::start().await?;
    b.login(&server, "student@demo.local", "demo").await?;
    b.open(&server, "/devices/arm-1/live").await?;
    b.wait_attr("#live-status", "data-state", T, |s| s == "open")
        .await?;
    // The maneuver list appears once the device (an arm) is known.
    b.wait_css("#trial-maneuver option[value=\"passive-stretch\"]", T)
        .await?;
    b.client
        .find(Locator::Css("#trial-maneuver"))
        .await?
        .select_by_value("passive-stretch")
        .await?;
    b.wait_css("#trial-start:not([disabled])", T)
        .await?
        .click()
        .await?;
    let trial = b
        .wait_attr("#trial-state", "data-trial", T, |v| !v.is_empty())
        .await?;
    eprintln!("trial started: {trial}");
    // The gateway reports the start over zenoh; the live view lists the event.
    b.wait_css("#events li.event[data-kind=\"TrialStarted\"]", T)
        .await?;
    b.wait_css("#trial-stop:not([disabled])", T)
        .await?
        .click()
        .await?;

    // The stored trial comes back with its result and technique feedback.
    b.wait_css(&format!("#trial-result[data-trial=\"{trial}\"]"), T)
        .await?;
    let result = b
        .client
        .find(Locator::Css("#trial-result"))
        .await?
        .text()
        .await?;
    assert!(
        result.contains("Samples"),
        "result shows the samples: {result}"
    );
    b.scroll_to("#trial-result").await?;
    let shot = b.screenshot("practice-trial-result").await?;
    eprintln!("screenshot: {}", shot.display());

    // The server has it, attributed to this student's practice session.
    let stored = api.get_json(&format!("/api/v1/trials/{trial}")).await?;
    assert_eq!(stored["mode"], "practice", "{stored}");
    assert_eq!(stored["trainee_id"].as_i64(), Some(api.my_id().await?));

    // History: the trial is listed, and opens its record and replay.
    b.client
        .find(Locator::Css("nav#nav a[href=\"/history\"]"))
        .await?
        .click()
        .await?;
    let row = b
        .wait_css(&format!("tr.trial[data-trial=\"{trial}\"]"), T)
        .await?;
    let shot = b.screenshot("history-student").await?;
    eprintln!("screenshot: {}", shot.display());
    row.find(Locator::Css("a")).await?.click().await?;
    b.wait_css(&format!("#trial-page[data-trial=\"{trial}\"]"), T)
        .await?;
    let samples = b
        .wait_attr("#replay-info", "data-samples", T, |v| {
            v.parse::<u64>().is_ok_and(|n| n > 0)
        })
        .await?;
    assert_eq!(
        samples.parse::<i64>()?,
        stored["sample_count"].as_i64().unwrap_or(-1),
        "the replay holds every stored sample"
    );
    let shot = b.screenshot("trial-replay").await?;
    eprintln!("screenshot: {}", shot.display());
    b.close().await?;
    Ok(())
}
