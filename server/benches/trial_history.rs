//! Load figure for the trial-history read: `GET /api/v1/trials?device=arm-1&limit=50` by a
//! logged-in student over 100 000 stored trials, on loopback.
//!
//! `cargo bench -p server --bench trial_history` (release build). The data is seeded
//! in-process; then the real server binary is started on it as its own process (so the load
//! client and the server do not share an async runtime), and three runs are made:
//! - closed loop: 64 connections, each sending its next request when the last one answered
//!   (the most the server does at concurrency 64);
//! - open loop at 2000 and at 4000 requests/s over 64 connections: requests are due on a fixed
//!   schedule and each latency counts from when the request was *due*, so a stalled server
//!   cannot hide its queue (no coordinated omission).
//!
//! Bounded: each run stops after `NMT_BENCH_SECONDS` (default 10) or
//! `NMT_BENCH_MAX_REQUESTS` (default 200 000), and talks only to the server it started on
//! 127.0.0.1. The load client runs on the same 2 cores as the server.

use hdrhistogram::Histogram;
use server::testkit::db::{self, fixtures};
use server::testkit::{TestClient, demo_device};
use server::{Application, Settings};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

const TRIALS: usize = 100_000;
const CONCURRENCY: usize = 64;

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let seconds = env_u64("NMT_BENCH_SECONDS", 10);
    let max_requests = env_u64("NMT_BENCH_MAX_REQUESTS", 200_000);
    let dir = tempfile::tempdir()?;
    let app = Application::build(Settings::demo_under(dir.path())).await?;
    let db = app.db();

    // 100k trials on one device: half the student's, half with no trainee (site-level).
    let t0 = Instant::now();
    let (device_id, site_id) = demo_device(&db, "arm-1", protocol::TrainerKind::Arm).await?;
    let mut tx = db::begin_write(&db).await?;
    let student = fixtures::user_id(&mut tx, "student@demo.local").await?;
    let conditions: Vec<String> = protocol::TrainerKind::Arm
        .conditions()
        .iter()
        .map(|c| c.to_string())
        .collect();
    let base_ms = 1_700_000_000_000_i64;
    for i in 0..TRIALS {
        let id = uuid::Uuid::now_v7().to_string();
        let trial = fixtures::Trial {
            trainee_id: (i % 2 == 0).then_some(student),
            jitter_pct: 10.0,
            sample_count: 2000,
            metrics_json: Some("{\"rmse_nm\":0.12}"),
            created_at_ms: base_ms,
            ..fixtures::Trial::new(
                &id,
                device_id,
                site_id,
                &conditions[i % conditions.len()],
                "arm-default@1",
                base_ms + i as i64 * 1000,
            )
        };
        fixtures::trial(&mut tx, &trial).await?;
    }
    tx.commit().await?;
    fixtures::analyze(&mut *db.acquire().await?).await?;
    println!(
        "seeded {TRIALS} trials in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    // The plan of the history read as the student runs it (must walk an index, no sort).
    let scope = db::Scope {
        user_id: student,
        role: server::testkit::domain::Role::Student,
        site_id,
    };
    let filter = db::trials::TrialFilter {
        device: Some(db::trials::DeviceRef {
            code: "arm-1".into(),
            site: None,
        }),
        ..Default::default()
    };
    let page = server::testkit::domain::Page {
        limit: 50,
        offset: 0,
    };
    let t1 = Instant::now();
    let rows = db::trials::list(&db, &scope, &filter, page).await?;
    println!(
        "one history query: {} rows in {:.2} ms",
        rows.len(),
        t1.elapsed().as_secs_f64() * 1000.0
    );
    let t1 = Instant::now();
    for _ in 0..20 {
        db::trials::list(&db, &scope, &filter, page).await?;
    }
    println!(
        "history query, warm: {:.2} ms each",
        t1.elapsed().as_secs_f64() * 1000.0 / 20.0
    );
    for line in db::trials::explain_list(&db, &scope, &filter, page).await? {
        println!("  plan: {line}");
    }

    // The real binary on the seeded data, in its own process.
    drop(app);
    drop(db);
    let port = free_port();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_server"))
        .args(["--port", &port.to_string(), "--no-zenoh"])
        .arg("--data-dir")
        .arg(dir.path().join("data"))
        .arg("--web-dir")
        .arg(dir.path().join("web"))
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .spawn()?;
    let result = load(port, seconds, max_requests).await;
    let _ = child.kill();
    let _ = child.wait();
    result
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or(18080)
}

async fn load(port: u16, seconds: u64, max_requests: u64) -> anyhow::Result<()> {
    let base = format!("http://127.0.0.1:{port}");
    let client = reqwest::Client::builder()
        .cookie_store(true)
        .pool_max_idle_per_host(CONCURRENCY)
        .build()?;
    let up = Instant::now();
    while client
        .get(format!("{base}/api/health"))
        .send()
        .await
        .is_err()
    {
        anyhow::ensure!(
            up.elapsed() < Duration::from_secs(30),
            "server did not start"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let mut student = TestClient::with_http(&base, client.clone());
    student.sign_in("student@demo.local", "demo").await?;
    let url = format!("{base}/api/v1/trials?device=arm-1&limit=50");
    let check: Vec<serde_json::Value> = client.get(&url).send().await?.json().await?;
    anyhow::ensure!(
        check.len() == 50,
        "expected a full page, got {}",
        check.len()
    );

    // Warm-up, then the measured runs.
    let t1 = Instant::now();
    for _ in 0..200 {
        client.get(&url).send().await?.bytes().await?;
    }
    println!(
        "sequential HTTP read: {:.2} ms each",
        t1.elapsed().as_secs_f64() * 1000.0 / 200.0
    );
    for rate in [None, Some(2000.0), Some(4000.0)] {
        run(&client, &url, rate, seconds, max_requests).await?;
    }
    Ok(())
}

/// One run: closed loop (`rate` None) or open loop at `rate` requests/s.
async fn run(
    client: &reqwest::Client,
    url: &str,
    rate: Option<f64>,
    seconds: u64,
    max_requests: u64,
) -> anyhow::Result<()> {
    let issued = Arc::new(AtomicU64::new(0));
    let errors = Arc::new(AtomicU64::new(0));
    let start = Instant::now();
    let deadline = start + Duration::from_secs(seconds);
    let mut workers = Vec::new();
    for _ in 0..CONCURRENCY {
        let (client, url, issued, errors) = (
            client.clone(),
            url.to_owned(),
            issued.clone(),
            errors.clone(),
        );
        workers.push(tokio::spawn(async move {
            let mut h =
                Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).expect("histogram bounds");
            loop {
                let k = issued.fetch_add(1, Ordering::Relaxed);
                if k >= max_requests {
                    break;
                }
                // When this request is due: now (closed loop) or slot k of the schedule.
                let due = match rate {
                    None => Instant::now(),
                    Some(r) => start + Duration::from_secs_f64(k as f64 / r),
                };
                if due >= deadline || Instant::now() >= deadline {
                    break;
                }
                tokio::time::sleep_until(due.into()).await;
                match client.get(&url).send().await {
                    Ok(r) if r.status() == 200 => {
                        if r.bytes().await.is_err() {
                            errors.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    _ => {
                        errors.fetch_add(1, Ordering::Relaxed);
                    }
                }
                let _ = h.record(
                    u64::try_from(due.elapsed().as_micros())
                        .unwrap_or(u64::MAX)
                        .max(1),
                );
            }
            h
        }));
    }
    let mut all = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3)?;
    for w in workers {
        all.add(w.await?)?;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let n = all.len();
    let label = match rate {
        None => format!("closed loop, concurrency {CONCURRENCY}"),
        Some(r) => format!("open loop at {r:.0} req/s over {CONCURRENCY} connections"),
    };
    println!(
        "trial history (limit=50, {TRIALS} trials, {label}): {n} requests in {elapsed:.1} s = {:.0} req/s; \
         latency p50 {:.2} ms, p99 {:.2} ms, p99.9 {:.2} ms, max {:.2} ms; errors {}",
        n as f64 / elapsed,
        all.value_at_quantile(0.50) as f64 / 1000.0,
        all.value_at_quantile(0.99) as f64 / 1000.0,
        all.value_at_quantile(0.999) as f64 / 1000.0,
        all.max() as f64 / 1000.0,
        errors.load(Ordering::Relaxed),
    );
    Ok(())
}
