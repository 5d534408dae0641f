//! Issue 16's catch-up figure: a site whose outbox holds `NMT_BENCH_OUTBOX` (100 000) trial
//! records of a consenting participant — as after a long outage of its uplink — delivers them
//! to a real `central` on a real PostgreSQL over mutual TLS. Prints the rows per second of the
//! drain and central's CPU (share of one core) and peak RSS while it ran. A figure, not an
//! assertion.
//!
//! `cargo build --release -p server -p central && NMT_BIN_DIR=$PWD/target/release cargo bench -p e2e --bench fed_catchup`
//! (`NMT_BENCH_OUTBOX=10000` for a quick look).

use e2e::{ApiClient, Proc, Server, binary, eventually, free_port};
use protocol::fed::{FedBody, FedRecord, FedTrial};
use protocol::{ConditionId, SCHEMA_VERSION, TraceColumns, TrainerKind, TrialSummary};
use serde_json::json;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use uuid::Uuid;

fn cli(program: &str, args: &[&str]) -> anyhow::Result<String> {
    let out = Command::new(binary(program)?).args(args).output()?;
    anyhow::ensure!(
        out.status.success(),
        "{program} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// CPU seconds (user + system) and peak RSS (KiB) of a process, from /proc.
fn usage(pid: u32) -> (f64, u64) {
    let tick = 100.0; // USER_HZ on Linux
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map(|(_, r)| r.split_whitespace().collect())
        .unwrap_or_default();
    let cpu = fields
        .get(11)
        .and_then(|u| u.parse::<f64>().ok())
        .unwrap_or(0.0)
        + fields
            .get(12)
            .and_then(|s| s.parse::<f64>().ok())
            .unwrap_or(0.0);
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let hwm = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0);
    (cpu / tick, hwm)
}

fn trace() -> Vec<u8> {
    let n = 200;
    protocol::encode_trace(&TraceColumns {
        v: SCHEMA_VERSION,
        tick: (0..n as u64).collect(),
        angle_deg: vec![0.0; n],
        velocity_dps: vec![0.0; n],
        torque_desired_nm: vec![0.0; n],
        torque_user_nm: vec![0.0; n],
        torque_estimated_nm: vec![0.0; n],
        motor_current_a: vec![0.0; n],
        phase: vec![0; n],
        ..Default::default()
    })
}

async fn fill_outbox(
    db: &Path,
    study_id: i64,
    global: Uuid,
    pseudonym: &str,
    n: usize,
) -> anyhow::Result<()> {
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(SqliteConnectOptions::new().filename(db))
        .await?;
    let trace = trace();
    let mut tx = pool.begin().await?;
    for i in 0..n {
        let trial_id = Uuid::now_v7();
        let record = FedRecord {
            v: SCHEMA_VERSION,
            record_id: Uuid::now_v7(),
            site: "demo".into(),
            study: global,
            participant: pseudonym.into(),
            body: FedBody::Trial(Box::new(FedTrial {
                trial_id,
                device: "arm-1".into(),
                trainer: TrainerKind::Arm,
                session_id: None,
                mode: None,
                condition: ConditionId::Healthy,
                parameter_set: "arm-default@4".into(),
                jitter_pct: 0.0,
                jitter: Default::default(),
                attempt: None,
                configuration: None,
                maneuver: None,
                started_at_unix_ms: 1_800_000_000_000 + i as i64 * 1000,
                ended_at_unix_ms: Some(1_800_000_000_199 + i as i64 * 1000),
                sample_count: 200,
                tick_gaps: 0,
                summary: TrialSummary::default(),
                trace_zstd: trace.clone(),
            })),
        };
        record.check().map_err(|e| anyhow::anyhow!("{e:?}"))?;
        sqlx::query(
            "INSERT INTO fed_outbox (record_id, study_id, site, kind, entity, payload, created_at_ms) VALUES (?, ?, 'demo', 'trial', ?, ?, ?)",
        )
        .bind(record.record_id.to_string())
        .bind(study_id)
        .bind(trial_id.to_string())
        .bind(protocol::encode(&record))
        .bind(1_800_000_000_000_i64)
        .execute(&mut *tx)
        .await?;
    }
    tx.commit().await?;
    pool.close().await;
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let n: usize = std::env::var("NMT_BENCH_OUTBOX")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000);
    let pg = pgtest::PgServer::start()?;
    let db = pg.url();
    let dir = e2e::artifacts_dir().join(format!("catchup-{}-{}", std::process::id(), free_port()));
    std::fs::create_dir_all(&dir)?;
    let creds = dir.join("central");
    let s = |p: &Path| p.to_str().unwrap_or_default().to_owned();
    cli(
        "central",
        &[
            "credentials",
            "--pki",
            &s(&dir.join("pki-hub")),
            "--hub",
            "hub",
            "--out",
            &s(&creds),
        ],
    )?;
    let site = dir.join("site");
    std::fs::create_dir_all(&site)?;
    cli(
        "server",
        &[
            "device",
            "enroll",
            "--site",
            "demo",
            "--device",
            "arm-1",
            "--data-dir",
            &s(&site),
            "--out",
            &s(&site.join("credentials")),
        ],
    )?;
    let server_creds = identity::Credentials::load(&site.join("pki/demo/server"))?;
    let key = identity::public_key_hex(&server_creds.signer().verifying_key());
    let bundle = dir.join("trust.pem");
    std::fs::write(
        &bundle,
        format!(
            "{}{}",
            std::fs::read_to_string(creds.join("ca.pem"))?,
            std::fs::read_to_string(server_creds.ca_path())?
        ),
    )?;
    let global = Uuid::now_v7();
    cli(
        "central",
        &[
            "site",
            "add",
            "--site",
            "demo",
            "--name",
            "Demo",
            "--server-key",
            &key,
            "--database-url",
            &db,
        ],
    )?;
    cli(
        "central",
        &[
            "study",
            "add",
            "--id",
            &global.to_string(),
            "--code",
            "catchup",
            "--title",
            "Catch-up",
            "--sites",
            "demo",
            "--database-url",
            &db,
        ],
    )?;
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let mut cmd = Command::new(binary("central")?);
    cmd.args([
        "serve",
        "--http",
        "127.0.0.1:0",
        "--database-url",
        &db,
        "--credentials",
        &s(&creds),
    ])
    .args(["--zenoh-listen", &endpoint, "--trust-bundle", &s(&bundle)])
    .env("RUST_LOG", "warn");
    let central = Proc::spawn(&format!("central-{}", free_port()), &mut cmd)?;
    tokio::time::sleep(Duration::from_millis(800)).await;

    let extra: Vec<String> = [
        "--central-hub",
        "hub",
        "--central-key",
        &s(&creds.join("central.pub")),
        "--central-ca",
        &s(&creds.join("ca.pem")),
        "--zenoh-connect",
        &endpoint,
    ]
    .map(str::to_owned)
    .to_vec();
    let server = Server::start_with(&site, true, &extra).await?;
    let researcher = ApiClient::login(&server, "researcher@demo.local", "demo").await?;
    let (_, study) = researcher
        .post_json(
            "/api/v1/studies",
            &json!({"code": "catchup", "title": "Catch-up", "global_id": global}),
        )
        .await?;
    let study_id = study["id"]
        .as_i64()
        .ok_or_else(|| anyhow::anyhow!("no study: {study}"))?;
    let instructor = ApiClient::login(&server, "instructor@demo.local", "demo").await?;
    let student = ApiClient::login(&server, "student@demo.local", "demo").await?;
    let (status, body) = instructor
        .post_json(
            &protocol::api::studies::study_participants_path(study_id),
            &json!({"user_id": student.my_id().await?, "consent_version": "v1"}),
        )
        .await?;
    anyhow::ensure!(status == 201, "enrolment: {body}");
    let admin = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    eventually(
        Duration::from_secs(60),
        "the consent reached central",
        || {
            let admin = &admin;
            async move {
                Ok(
                    (admin.get_json("/api/v1/federation").await?["outbox_depth"] == 0)
                        .then_some(()),
                )
            }
        },
    )
    .await?;
    let csv = admin
        .http
        .get(admin.url(&format!(
            "/api/v1/exports/studies/{study_id}/participants.csv"
        )))
        .send()
        .await?
        .text()
        .await?;
    let pseudonym = csv
        .lines()
        .nth(1)
        .and_then(|l| l.split(',').next())
        .unwrap_or_default()
        .to_owned();

    // The outage's backlog: the server is stopped, its outbox filled, and it starts again.
    let port = server.port;
    let stopped = server.kill_and_hold();
    let t0 = Instant::now();
    fill_outbox(&site.join("nmt.sqlite"), study_id, global, &pseudonym, n).await?;
    eprintln!(
        "fed_catchup: {n} trial records queued in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    let (cpu0, _) = usage(central.child.id());
    let started = Instant::now();
    let server = stopped.start_again(port).await?;
    let admin = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let mut last = n as i64;
    loop {
        let v = admin.get_json("/api/v1/federation").await?;
        let depth = v["outbox_depth"].as_i64().unwrap_or(last);
        if depth == 0 {
            break;
        }
        if depth != last {
            last = depth;
            eprint!(
                "\rfed_catchup: {depth} left ({:.0} s)   ",
                started.elapsed().as_secs_f64()
            );
        }
        anyhow::ensure!(
            started.elapsed() < Duration::from_secs(3600),
            "not drained within an hour: {v}"
        );
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let took = started.elapsed().as_secs_f64();
    let (cpu1, hwm_kib) = usage(central.child.id());
    let pool = sqlx::postgres::PgPoolOptions::new()
        .max_connections(1)
        .connect(&db)
        .await?;
    let stored: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM trials")
        .fetch_one(&pool)
        .await?;
    anyhow::ensure!(stored as usize == n, "central stored {stored} of {n}");
    println!(
        "\nfed_catchup: {n} trials from one site's outbox to central in {took:.1} s = {:.0} rows/s; central {:.0} % of one core, peak RSS {:.1} MiB; {stored} trials stored once",
        n as f64 / took,
        100.0 * (cpu1 - cpu0) / took,
        hwm_kib as f64 / 1024.0
    );
    drop(server);
    drop(central);
    Ok(())
}
