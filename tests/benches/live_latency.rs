//! End-to-end latency of the live view: from the tick at which a sample was taken on the
//! gateway to its arrival at a WebSocket client, through the gateway's 50 Hz batching, zenoh,
//! the server's decode and fan-out, and the WebSocket. Real binaries on loopback.
//!
//! ```text
//! cargo build --release -p server -p gateway
//! NMT_BIN_DIR=$PWD/target/release cargo bench -p e2e --bench live_latency
//! ```
//! `NMT_BENCH_SECONDS` (default 30) sets the measuring window. The gateway stamps each frame
//! with the wall-clock time of its first sample's tick (`first_tick_unix_ns`); gateway and
//! client share this machine's clock, so sample `i`'s age on arrival is
//! `arrival − (first_tick_unix_ns + i ms)`. The oldest sample of a frame waited ~19 ms for its
//! batch to fill; the figures include that wait, as the issue asks.

use e2e::live::Login;
use e2e::{Server, start_gateway};
use hdrhistogram::Histogram;
use protocol::LiveMessage;
use std::time::{Duration, Instant};

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    e2e::quiet_log_tails();
    let seconds: u64 = std::env::var("NMT_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(30);
    let server = Server::start(true).await?;
    let _gw = start_gateway(&server, "demo", "arm-lat", "arm", &["--autopilot"])?;
    let instructor = Login::new(&server, "instructor@demo.local", "demo").await?;
    let mut ws = e2e::eventually(Duration::from_secs(30), "the live socket", || {
        let i = &instructor;
        async move { Ok(i.live("arm-lat").await.ok()) }
    })
    .await?;
    // Let the gateway and the socket settle before measuring.
    ws.collect(Duration::from_secs(2)).await?;

    let mut per_sample = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3)?;
    let mut newest = per_sample.clone();
    let (mut frames, mut lost, mut unstamped) = (0u64, 0u64, 0u64);
    let end = Instant::now() + Duration::from_secs(seconds);
    println!("measuring for {seconds} s ...");
    while Instant::now() < end {
        let Some(a) = ws.next(Duration::from_secs(2)).await? else {
            anyhow::bail!("no live message for 2 s");
        };
        match a.message {
            LiveMessage::Frame(f) => {
                let Some(t0) = f.first_tick_unix_ns else {
                    unstamped += 1;
                    continue;
                };
                frames += 1;
                for i in 0..f.len() as u64 {
                    let taken = t0 + i * 1_000_000;
                    per_sample.saturating_record(a.at_unix_ns.saturating_sub(taken).max(1) / 1000);
                }
                let last = t0 + (f.len() as u64 - 1) * 1_000_000;
                newest.saturating_record(a.at_unix_ns.saturating_sub(last).max(1) / 1000);
            }
            LiveMessage::Lost { count } => lost += count,
            _ => {}
        }
    }
    let ms = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1000.0;
    println!(
        "tick → WebSocket, every sample ({} samples in {frames} frames): p50 {:.1} ms, p99 {:.1} ms, p99.9 {:.1} ms, max {:.1} ms",
        per_sample.len(),
        ms(&per_sample, 0.5),
        ms(&per_sample, 0.99),
        ms(&per_sample, 0.999),
        per_sample.max() as f64 / 1000.0
    );
    println!(
        "tick → WebSocket, newest sample of each frame (transport only): p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        ms(&newest, 0.5),
        ms(&newest, 0.99),
        newest.max() as f64 / 1000.0
    );
    println!("frames lost to the client: {lost}; frames without a tick time: {unstamped}");
    println!(
        "goal: p99 under 50 ms with batching included → {}",
        if ms(&per_sample, 0.99) < 50.0 {
            "met"
        } else {
            "NOT met"
        }
    );
    Ok(())
}
