//! Issue 7 (3): a student answers a questionnaire laid out as a Likert matrix; a required
//! item left empty blocks submission with a message naming it (and nothing reaches the
//! server), then, with the item answered, the response is stored.

use e2e::{ApiClient, Browser, Server};
use fantoccini::Locator;
use std::time::Duration;

const T: Duration = Duration::from_secs(30);
const SKIPPED: &str = "oscillation-frequency";
const SKIPPED_PROMPT: &str = "Frequency of the clonus oscillation";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_required_item_left_empty_blocks_submission_until_answered() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let api = ApiClient::login(&server, "student@demo.local", "demo").await?;
    let b = Browser::start().await?;
    b.login(&server, "student@demo.local", "demo").await?;

    b.client
        .find(Locator::Css("nav#nav a[href=\"/questionnaires\"]"))
        .await?
        .click()
        .await?;
    b.wait_css("li.instrument[data-code=\"clonus-post-test\"] a", T)
        .await?
        .click()
        .await?;
    b.wait_css("table#likert tbody tr[data-item]", T).await?;
    let rows = b
        .client
        .find_all(Locator::Css("table#likert tbody tr[data-item]"))
        .await?;
    let mut codes = Vec::new();
    for r in &rows {
        codes.push(r.attr("data-item").await?.unwrap_or_default());
        assert_eq!(r.attr("data-required").await?.as_deref(), Some("true"));
    }
    assert!(
        codes.len() >= 6 && codes.iter().any(|c| c == SKIPPED),
        "{codes:?}"
    );
    // One column per scale point, required items marked.
    let columns = b
        .client
        .find_all(Locator::Css("table#likert thead th[data-value]"))
        .await?;
    assert_eq!(columns.len(), 5, "a 1–5 scale");
    assert!(
        !b.client
            .find_all(Locator::Css("table#likert .required-mark"))
            .await?
            .is_empty()
    );

    // Every item but one answered (by keyboard-reachable radios: click = a person's choice).
    for (i, code) in codes.iter().enumerate().filter(|(_, c)| *c != SKIPPED) {
        let score = 1 + (i % 5);
        b.client
            .find(Locator::Css(&format!("#q-{code}-{score}")))
            .await?
            .click()
            .await?;
    }
    b.client
        .find(Locator::Css("#questionnaire-submit"))
        .await?
        .click()
        .await?;
    let err = b.wait_css("#questionnaire-error .error", T).await?;
    let text = err.text().await?;
    assert!(
        text.contains(SKIPPED_PROMPT),
        "the message names the missing item: {text}"
    );
    assert_eq!(
        b.attr(&format!("tr[data-item=\"{SKIPPED}\"]"), "data-missing")
            .await?
            .as_deref(),
        Some("true"),
        "the row is marked"
    );
    let shot = b.screenshot("questionnaire-blocked").await?;
    eprintln!("screenshot: {}", shot.display());
    let responses = api.get_json("/api/v1/responses").await?;
    assert_eq!(
        responses.as_array().map(Vec::len),
        Some(0),
        "nothing was submitted"
    );

    // Answered, it submits.
    b.client
        .find(Locator::Css(&format!("#q-{SKIPPED}-3")))
        .await?
        .click()
        .await?;
    b.client
        .find(Locator::Css("#questionnaire-submit"))
        .await?
        .click()
        .await?;
    let id = b
        .wait_attr("#questionnaire-done", "data-response", T, |v| !v.is_empty())
        .await?;
    let shot = b.screenshot("questionnaire-done").await?;
    eprintln!("screenshot: {}", shot.display());
    let responses = api.get_json("/api/v1/responses").await?;
    let list = responses.as_array().cloned().unwrap_or_default();
    assert_eq!(list.len(), 1, "{responses}");
    assert_eq!(list[0]["id"].to_string(), id);
    assert_eq!(
        list[0]["answers"].as_array().map(Vec::len),
        Some(codes.len()),
        "every item answered"
    );
    b.close().await?;
    Ok(())
}
