//! Durability and recovery with the real server binary: an acked trial is never lost to a
//! crash, and `server backup` taken while trials stream in restores onto a fresh server.
//!
//! What SIGKILL proves and what it does not: a killed process loses nothing the kernel has
//! (committed WAL pages sit in the page cache), so these tests hold the server to "ack only
//! after commit". A power cut also loses the page cache; that is what `synchronous=FULL` on the
//! trial write adds (the WAL is fsynced before the commit returns, so before the ack), and it
//! can only be shown on a machine whose power is cut, not in a test.

use e2e::offer::{Acked, spawn_offerer};
use e2e::{ApiClient, Server, binary, eventually, start_gateway};
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use std::collections::HashSet;
use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The trial ids stored in a database file (the server stopped, or not: WAL readers are fine).
async fn stored_ids(db: &Path) -> anyhow::Result<HashSet<uuid::Uuid>> {
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(SqliteConnectOptions::new().filename(db))
        .await?;
    let ids: Vec<String> = sqlx::query_scalar("SELECT id FROM trials")
        .fetch_all(&pool)
        .await?;
    pool.close().await;
    Ok(ids.iter().filter_map(|s| s.parse().ok()).collect())
}

/// Row counts of every table of a database file, by name: what a restore must bring back.
async fn row_counts(db: &Path) -> anyhow::Result<Vec<(String, i64)>> {
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(SqliteConnectOptions::new().filename(db).read_only(true))
        .await?;
    let tables: Vec<String> = sqlx::query_scalar(
        "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' ORDER BY name",
    )
    .fetch_all(&pool)
    .await?;
    let mut out = vec![];
    for t in tables {
        let n: i64 = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM \"{t}\""))
            .fetch_one(&pool)
            .await?;
        out.push((t, n));
    }
    pool.close().await;
    Ok(out)
}

/// `PRAGMA integrity_check` on a database file, opened read-only by this process.
async fn integrity(db: &Path) -> anyhow::Result<String> {
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(SqliteConnectOptions::new().filename(db).read_only(true))
        .await?;
    let rows: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_all(&pool)
        .await?;
    pool.close().await;
    Ok(rows.join("; "))
}

fn server_cli(args: &[&str], data_dir: &Path) -> anyhow::Result<String> {
    let out = Command::new(binary("server")?)
        .args(args)
        .arg("--data-dir")
        .arg(data_dir)
        .output()?;
    anyhow::ensure!(
        out.status.success(),
        "server {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

const OFFERERS: [&str; 4] = ["ankle-d", "ankle-t", "ankle-k", "ankle-1"];

/// `NMT_POWER_CUTS` (default 20): how many times the power-cut test kills the server.
fn power_cuts() -> usize {
    std::env::var("NMT_POWER_CUTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_acked_trial_survives_sigkill_in_the_middle_of_offers() -> anyhow::Result<()> {
    let mut server = Server::start(true).await?;
    let db = server.data_dir.join("nmt.sqlite");
    let cuts = power_cuts();
    let mut acked_total = 0;
    for cut in 0..cuts {
        let acked = Acked::default();
        let stop = Arc::new(AtomicBool::new(false));
        let tasks = OFFERERS[..2]
            .iter()
            .map(|d| spawn_offerer(&server, d, acked.clone(), stop.clone()))
            .collect::<anyhow::Result<Vec<_>>>()?;
        eventually(Duration::from_secs(60), "a few acked offers", || {
            let n = acked.ids().len();
            async move { Ok((n >= 3).then_some(())) }
        })
        .await?;
        // Somewhere in the stream, not always at the same phase of an offer.
        tokio::time::sleep(Duration::from_millis(17 * (cut as u64 % 11))).await;
        let port = server.port;
        let stopped = server.kill_and_hold();
        stop.store(true, Ordering::Relaxed);
        for t in tasks {
            t.abort();
        }
        let acked = acked.ids();
        let stored = stored_ids(&db).await?;
        let lost: Vec<_> = acked.difference(&stored).collect();
        assert!(
            lost.is_empty(),
            "kill {cut}: {} of {} acked trials are not in the database: {lost:?}",
            lost.len(),
            acked.len()
        );
        acked_total += acked.len();
        server = stopped.start_again(port).await?;
    }
    println!("{cuts} SIGKILLs mid-stream: all {acked_total} acked trials stored");
    Ok(())
}

/// The gateways streaming while the backup is taken: `NMT_BACKUP_GATEWAYS`, at most 50 (issue
/// 18: "while 50 gateways stream"; `cargo test -p e2e --test durability` with
/// `NMT_BACKUP_GATEWAYS=50` and release binaries in `NMT_BIN_DIR`). By default 20: fifty
/// debug-build gateways at 1 kHz need about 1.8 of this machine's 2 cores, and the server,
/// left the rest, fell minutes behind reading their streams.
fn streaming_gateways() -> usize {
    std::env::var("NMT_BACKUP_GATEWAYS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20)
        .clamp(1, e2e::LOAD_DEVICES)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_backup_taken_while_gateways_stream_and_run_trials_is_intact_and_restores_to_its_row_counts()
-> anyhow::Result<()> {
    let mut server = Server::start(true).await?;
    let streaming_n = streaming_gateways();
    // Real gateways on simulated trainers, each streaming its 1 kHz trace and running
    // scripted trials that it spools and delivers; their loops sleep rather than spin, since
    // fifty spinning loops cannot share 2 cores.
    let admin = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let streaming = || async {
        let v = admin.get_json("/api/v1/ingest").await?;
        let n = v["traces"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|d| d["device"].as_str().is_some_and(|s| s.starts_with("load-")))
            .count();
        anyhow::Ok(n)
    };
    // Started ten at a time, each ten streaming before the next: fifty TLS handshakes at
    // once on 2 cores outlast zenoh's handshake timeout, and the gateways keep retrying.
    let mut gateways = vec![];
    let seen = std::sync::atomic::AtomicUsize::new(0);
    for batch in (0..streaming_n).collect::<Vec<_>>().chunks(10) {
        for &i in batch {
            let trainer = if i % 2 == 0 { "arm" } else { "ankle" };
            gateways.push(start_gateway(
                &server,
                "demo",
                &format!("load-{i:02}"),
                trainer,
                &["--trials", "2", "--wait", "sleep"],
            )?);
        }
        let want = gateways.len();
        eventually(
            Duration::from_secs(120),
            "the gateways streaming",
            || async {
                let n = streaming().await?;
                seen.store(n, Ordering::Relaxed);
                Ok((n >= want).then_some(()))
            },
        )
        .await
        .map_err(|e| {
            let n = seen.load(Ordering::Relaxed);
            let tails: Vec<String> = gateways
                .iter()
                .rev()
                .take(2)
                .map(|g| g.log_tail())
                .collect();
            anyhow::anyhow!("{e}: {n} of {want} streaming\n{}", tails.join("\n---\n"))
        })?;
    }
    // Offers whose acks the test sees, beside the gateways' own trials.
    let acked = Acked::default();
    let stop = Arc::new(AtomicBool::new(false));
    let tasks = OFFERERS[..2]
        .iter()
        .map(|d| spawn_offerer(&server, d, acked.clone(), stop.clone()))
        .collect::<anyhow::Result<Vec<_>>>()?;
    eventually(Duration::from_secs(120), "20 acked offers", || {
        let n = acked.ids().len();
        async move { Ok((n >= 20).then_some(())) }
    })
    .await?;

    // Everything acked before the backup starts must be in it; the writers go on meanwhile.
    let before = acked.ids();
    let copy = server.data_dir.with_extension("backup.sqlite");
    let data_dir = server.data_dir.clone();
    let to = copy.to_str().unwrap_or_default().to_owned();
    let started = std::time::Instant::now();
    let report =
        tokio::task::spawn_blocking(move || server_cli(&["backup", "--to", &to], &data_dir))
            .await??;
    let took = started.elapsed();
    let during = acked.ids().len() - before.len();
    let still = streaming().await?;
    // Still writing after it: the backup did not stop the ingest.
    let after_backup = acked.ids().len();
    eventually(
        Duration::from_secs(60),
        "offers acked after the backup",
        || {
            let n = acked.ids().len();
            async move { Ok((n > after_backup).then_some(())) }
        },
    )
    .await?;
    stop.store(true, Ordering::Relaxed);
    for t in tasks {
        t.await??;
    }
    for g in &mut gateways {
        let _ = g.terminate(Duration::from_secs(10));
    }
    println!(
        "{report}backup took {:.2} s with {still} of {streaming_n} gateways streaming \
         (offers acked while it ran: {during})",
        took.as_secs_f64()
    );
    assert!(report.contains("integrity ok"), "{report}");
    assert_eq!(
        still, streaming_n,
        "every gateway streamed across the backup"
    );
    // The copy opens here, in another process than the one that wrote it, and is intact.
    assert_eq!(integrity(&copy).await?, "ok");

    let in_copy = stored_ids(&copy).await?;
    let missing: Vec<_> = before.difference(&in_copy).collect();
    assert!(
        missing.is_empty(),
        "{} trials acked before the backup are not in it: {missing:?}",
        missing.len()
    );
    let copy_counts = row_counts(&copy).await?;
    let trials_in_copy = copy_counts
        .iter()
        .find(|(t, _)| t == "trials")
        .map_or(0, |(_, n)| *n);
    server.proc.terminate(Duration::from_secs(20))?;

    // A fresh server restored from the copy (with the devices' credentials, so that its
    // start enrols nothing) holds what the copy holds, table by table.
    let fresh = server.data_dir.with_extension("restored");
    std::fs::create_dir_all(&fresh)?;
    for dir in ["credentials", "pki"] {
        copy_dir(&server.data_dir.join(dir), &fresh.join(dir))?;
    }
    let restored = server_cli(&["restore", &copy.to_string_lossy()], &fresh)?;
    println!("{restored}");
    let mut again = Server::start_in(&fresh, true).await?;
    again.proc.terminate(Duration::from_secs(20))?;
    let fresh_db = fresh.join("nmt.sqlite");
    let fresh_counts = row_counts(&fresh_db).await?;
    assert_eq!(fresh_counts, copy_counts);
    println!(
        "restored: {} tables with the copy's row counts ({trials_in_copy} trials)",
        fresh_counts.len()
    );
    let all_acked_before = stored_ids(&fresh_db).await?;
    assert!(before.is_subset(&all_acked_before));
    Ok(())
}

fn copy_dir(from: &Path, to: &Path) -> anyhow::Result<()> {
    if !from.exists() {
        return Ok(());
    }
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        let target = to.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &target)?;
        } else {
            std::fs::copy(e.path(), &target)?;
        }
    }
    Ok(())
}
