//! One server ingesting many gateways at 1 kHz: `N` real gateway processes on simulated
//! trainers (default 50), each publishing its 1 kHz trace as 50 frames/s, for a measuring
//! window (default 60 s). Reports the samples the server received, the ticks missing between
//! frames (lost samples), and the server process's CPU and memory over the window.
//!
//! ```text
//! cargo build --release -p server -p gateway
//! NMT_BIN_DIR=$PWD/target/release cargo bench -p e2e --bench ingest_load
//! ```
//! Beside the streams, `NMT_BENCH_OFFERERS` test offerers (default 2, at most 4) offer sealed
//! trial records back to back, as many as the server takes (it handles 2 offers at once): the
//! ack latency and rate show what the durable (fsynced) trial commit costs under this load.
//! By default the window runs twice, on a server with `--trial-sync normal` and then one with
//! `--trial-sync full` (the default), and the last line compares them;
//! `NMT_BENCH_TRIAL_SYNC=full|normal` runs one.
//!
//! `NMT_BENCH_GATEWAYS` and `NMT_BENCH_SECONDS` change the size. The gateways run with their
//! plain sleeping wait (`NMT_RT_WAIT=sleep`): fifty busy-waiting loops cannot share 2 cores.
//! Everything talks over loopback.

use e2e::live::Login;
use e2e::offer::{Acked, spawn_offerer};
use e2e::{Server, start_gateway};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// utime + stime of a process, in clock ticks, and its resident set now and at peak (KiB).
fn proc_usage(pid: u32) -> anyhow::Result<(u64, u64, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let cpu = f.get(11).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0)
        + f.get(12).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let kib = |key: &str| {
        status
            .lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    Ok((cpu, kib("VmRSS:"), kib("VmHWM:")))
}

fn clock_ticks_per_s() -> f64 {
    // SAFETY: sysconf has no preconditions.
    (unsafe { libc::sysconf(libc::_SC_CLK_TCK) }) as f64
}

#[derive(Debug, Clone, Copy, Default)]
struct Totals {
    samples: u64,
    gap_ticks: u64,
    rewinds: u64,
    devices: u64,
}

async fn totals(api: &Login) -> anyhow::Result<Totals> {
    let (_, v) = api.get("/api/v1/ingest").await?;
    let mut t = Totals::default();
    for d in v["traces"].as_array().into_iter().flatten() {
        if d["device"].as_str().is_some_and(|s| s.starts_with("load-")) {
            t.devices += 1;
            t.samples += d["samples"].as_u64().unwrap_or(0);
            t.gap_ticks += d["gap_ticks"].as_u64().unwrap_or(0);
            t.rewinds += d["rewinds"].as_u64().unwrap_or(0);
        }
    }
    Ok(t)
}

/// What one window measured.
struct Window {
    acked: usize,
    acked_per_s: f64,
    p50_ms: f64,
    p99_ms: f64,
    received_pct: f64,
    server_cpu_pct: f64,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    e2e::quiet_log_tails();
    let n = env_u64("NMT_BENCH_GATEWAYS", 50);
    let seconds = env_u64("NMT_BENCH_SECONDS", 60);
    // `both` (the default) measures the durable ack and the one without it side by side, one
    // server after the other on the same load; `full` or `normal` measures one.
    let modes: Vec<&str> = match std::env::var("NMT_BENCH_TRIAL_SYNC").as_deref() {
        Ok("full") => vec!["full"],
        Ok("normal") => vec!["normal"],
        Ok("both") | Err(_) => vec!["normal", "full"],
        Ok(other) => anyhow::bail!("NMT_BENCH_TRIAL_SYNC={other}: full, normal or both"),
    };
    // SAFETY: set before any thread of ours reads the environment; the gateways inherit it.
    unsafe { std::env::set_var("NMT_RT_WAIT", "sleep") };
    let mut windows = vec![];
    for mode in modes {
        // SAFETY: as above; the server started next reads it (`--trial-sync`).
        unsafe { std::env::set_var("NMT_TRIAL_SYNC", mode) };
        println!("--- server --trial-sync {mode}");
        windows.push((mode, window(n, seconds).await?));
    }
    if let [("normal", a), ("full", b)] = &windows[..] {
        println!(
            "durable ack (full vs normal, same load, one run): {:.1} vs {:.1} trials/s acked \
             ({:.2}×), ack latency p50 {:.1} vs {:.1} ms ({:.2}×), p99 {:.1} vs {:.1} ms, \
             samples received {:.2} vs {:.2} %, server CPU {:.1} vs {:.1} %; {} vs {} acked",
            b.acked_per_s,
            a.acked_per_s,
            b.acked_per_s / a.acked_per_s,
            b.p50_ms,
            a.p50_ms,
            b.p50_ms / a.p50_ms,
            b.p99_ms,
            a.p99_ms,
            b.received_pct,
            a.received_pct,
            b.server_cpu_pct,
            a.server_cpu_pct,
            b.acked,
            a.acked,
        );
    }
    Ok(())
}

async fn window(n: u64, seconds: u64) -> anyhow::Result<Window> {
    let server = Server::start(true).await?;
    let admin = Login::new(&server, "admin@demo.local", "demo").await?;
    println!("starting {n} gateways ...");
    let mut gateways = vec![];
    for i in 0..n {
        let trainer = if i % 2 == 0 { "arm" } else { "ankle" };
        gateways.push(start_gateway(
            &server,
            "demo",
            &format!("load-{i:02}"),
            trainer,
            &[],
        )?);
    }
    e2e::eventually(Duration::from_secs(120), "every gateway streaming", || {
        let a = &admin;
        async move { Ok((totals(a).await?.devices == n).then_some(())) }
    })
    .await?;
    tokio::time::sleep(Duration::from_secs(3)).await;

    let pid = server.proc.child.id();
    let start = totals(&admin).await?;
    let (cpu0, _, _) = proc_usage(pid)?;
    let gw_cpu0: u64 = gateways
        .iter()
        .filter_map(|g| proc_usage(g.child.id()).ok())
        .map(|u| u.0)
        .sum();
    let offerers = env_u64("NMT_BENCH_OFFERERS", 2).min(4) as usize;
    let acked = Acked::default();
    let stop = Arc::new(AtomicBool::new(false));
    let mut offer_tasks = vec![];
    for device in ["ankle-d", "ankle-t", "ankle-k", "ankle-1"]
        .into_iter()
        .take(offerers)
    {
        offer_tasks.push(spawn_offerer(&server, device, acked.clone(), stop.clone())?);
    }
    let t0 = Instant::now();
    println!("measuring for {seconds} s ...");
    let mut rss_max = 0;
    while t0.elapsed() < Duration::from_secs(seconds) {
        tokio::time::sleep(Duration::from_secs(1)).await;
        rss_max = rss_max.max(proc_usage(pid)?.1);
    }
    let elapsed = t0.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    let end = totals(&admin).await?;
    let (cpu1, rss, hwm) = proc_usage(pid)?;
    let gw_cpu1: u64 = gateways
        .iter()
        .filter_map(|g| proc_usage(g.child.id()).ok())
        .map(|u| u.0)
        .sum();
    let received = end.samples - start.samples;
    let expected = (n as f64 * elapsed * 1000.0) as u64;
    let cpu_pct = (cpu1 - cpu0) as f64 / clock_ticks_per_s() / elapsed * 100.0;
    let gw_pct = (gw_cpu1 - gw_cpu0) as f64 / clock_ticks_per_s() / elapsed * 100.0;
    println!(
        "{n} gateways × {elapsed:.1} s: received {received} samples (≈ {expected} at 1 kHz each, {:.2} %), \
         lost {} samples (ticks missing between frames), {} rewinds",
        received as f64 / expected as f64 * 100.0,
        end.gap_ticks - start.gap_ticks,
        end.rewinds - start.rewinds
    );
    println!(
        "server: CPU {cpu_pct:.1} % of one core, RSS {:.1} MiB (max {:.1} MiB in the window, peak {:.1} MiB)",
        rss as f64 / 1024.0,
        rss_max as f64 / 1024.0,
        hwm as f64 / 1024.0
    );
    println!("the {n} gateways together: CPU {gw_pct:.1} % of one core");
    for t in offer_tasks {
        t.await??;
    }
    let mut lat: Vec<f64> = acked
        .latencies()
        .iter()
        .map(|d| d.as_secs_f64() * 1e3)
        .collect();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| {
        lat.get(((lat.len() as f64 * p) as usize).min(lat.len().saturating_sub(1)))
            .copied()
            .unwrap_or(f64::NAN)
    };
    println!(
        "trial offers ({offerers} offerers back to back): {} acked as stored ({:.1}/s), ack latency \
         p50 {:.1} ms, p90 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        lat.len(),
        lat.len() as f64 / elapsed,
        q(0.5),
        q(0.9),
        q(0.99),
        lat.last().copied().unwrap_or(f64::NAN)
    );
    for mut g in gateways {
        let _ = g.terminate(Duration::from_secs(10));
    }
    let mut server = server;
    let _ = server.proc.terminate(Duration::from_secs(20));
    Ok(Window {
        acked: lat.len(),
        acked_per_s: lat.len() as f64 / elapsed,
        p50_ms: q(0.5),
        p99_ms: q(0.99),
        received_pct: received as f64 / expected as f64 * 100.0,
        server_cpu_pct: cpu_pct,
    })
}
