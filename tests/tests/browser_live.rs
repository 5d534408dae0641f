//! Issue 7 (1): a student logs in, opens the live view of the simulated arm, and the trace
//! canvas changes over one second; the plot's cost figures are read from the page and
//! printed. Real server, real gateway over zenoh on loopback, real headless Chromium.

use e2e::{ApiClient, Browser, Server, eventually, start_gateway};
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn student_sees_the_arm_trace_move_and_the_plot_cost_is_reported() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let _arm = start_gateway(&server, "demo", "arm-1", "arm", &["--autopilot"])?;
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
    // From the device list, as a person would.
    b.wait_css("li.device[data-device=\"arm-1\"] a", T)
        .await?
        .click()
        .await?;
    b.wait_css("#live[data-device=\"arm-1\"]", T).await?;
    b.wait_attr("#live-status", "data-state", T, |s| s == "open")
        .await?;
    // Samples have been drawn.
    b.wait_attr("#plot-stats", "data-frames", T, |v| {
        v.parse::<u64>().is_ok_and(|n| n > 5)
    })
    .await?;

    let before = b.canvas_data_url("#trace-canvas").await?;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let after = b.canvas_data_url("#trace-canvas").await?;
    assert!(before.starts_with("data:image/png"), "a PNG data URL");
    assert_ne!(
        digest(&before),
        digest(&after),
        "the trace canvas did not change over one second of 1 kHz streaming"
    );
    let loop_png = b.canvas_data_url("#loop-canvas").await?;
    assert_ne!(
        digest(&loop_png),
        digest(&blank_like(&b).await?),
        "the torque–angle loop is drawn"
    );
    let shot = b.screenshot("live-arm-student").await?;
    eprintln!("screenshot: {}", shot.display());

    // A full 10 s window (10 000 samples per channel), then the figures the page measured
    // with performance.now() while the gateway streams at 1 kHz. Printed, not asserted.
    b.wait_attr(
        "#plot-stats",
        "data-samples",
        Duration::from_secs(40),
        |v| v.parse::<u64>().is_ok_and(|n| n >= 10_000),
    )
    .await?;
    // Let the statistics cover a few seconds at the full window.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let mut figures = Vec::new();
    for a in [
        "data-points",
        "data-frame-ms",
        "data-avg-ms",
        "data-max-ms",
        "data-fps",
        "data-frames",
        "data-live-frames",
        "data-lost",
        "data-missing-ticks",
    ] {
        figures.push(format!(
            "{a}={}",
            b.attr("#plot-stats", a).await?.unwrap_or_default()
        ));
    }
    eprintln!("plot cost (live, 1 kHz): {}", figures.join(" "));
    let shot = b.screenshot("live-arm-full-window").await?;
    eprintln!("screenshot: {}", shot.display());
    b.close().await?;
    Ok(())
}

/// A blank canvas of the loop canvas's size, as a data URL, to tell "drawn" from "empty".
async fn blank_like(b: &Browser) -> anyhow::Result<String> {
    let v = b
        .client
        .execute(
            "const s = document.querySelector('#loop-canvas'); const c = document.createElement('canvas'); \
             c.width = s.width; c.height = s.height; return c.toDataURL();",
            vec![],
        )
        .await?;
    Ok(v.as_str().unwrap_or_default().to_owned())
}

/// FNV-1a of the data URL: short to print, equal when the pixels are.
fn digest(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}
