//! The first browser test: the demo student logs in and sees both simulated trainers online.
//! Runs the real server and two real gateways on loopback, and real headless Chromium.

use e2e::{ApiClient, Browser, Server, eventually, start_gateway};
use fantoccini::Locator;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn student_logs_in_and_sees_both_trainers_online() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let _ankle = start_gateway(&server, "demo", "ankle-1", "ankle", &["--autopilot"])?;
    let _arm = start_gateway(&server, "demo", "arm-1", "arm", &["--autopilot"])?;

    // The API sees both devices first, so a failure below is the page's, not the link's.
    let api = ApiClient::login(&server, "student@demo.local", "demo").await?;
    eventually(
        Duration::from_secs(30),
        "both devices online over HTTP",
        || {
            let api = &api;
            async move {
                let devices = api.get_json("/api/v1/devices").await?;
                let online = devices
                    .as_array()
                    .map(|a| a.iter().filter(|d| d["online"] == true).count())
                    .unwrap_or(0);
                Ok((online == 2).then_some(()))
            }
        },
    )
    .await?;

    let browser = Browser::start().await?;
    let c = &browser.client;
    c.goto(&server.url("/")).await?;
    let email = c
        .wait()
        .at_most(Duration::from_secs(20))
        .for_element(Locator::Css("#email"))
        .await?;
    email.send_keys("student@demo.local").await?;
    c.find(Locator::Css("#password"))
        .await?
        .send_keys("demo")
        .await?;
    c.find(Locator::Css("button#login")).await?.click().await?;

    for device in ["ankle-1", "arm-1"] {
        c.wait()
            .at_most(Duration::from_secs(20))
            .for_element(Locator::Css(&format!(
                "li.device[data-device=\"{device}\"][data-online=\"true\"]"
            )))
            .await
            .map_err(|e| anyhow::anyhow!("{device} not shown online: {e}"))?;
    }
    let items = c.find_all(Locator::Css("#devices li.device")).await?;
    assert_eq!(items.len(), 2, "exactly the two demo trainers are listed");
    let shot = browser.screenshot("devices-logged-in").await?;
    eprintln!("screenshot: {}", shot.display());
    browser.close().await?;
    Ok(())
}
