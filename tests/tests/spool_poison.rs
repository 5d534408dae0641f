//! A poison record cannot stall a gateway: with a spool of 100 trials whose oldest the real
//! server refuses for good (its trace cannot be read), the gateway delivers the other 99 and
//! keeps the refused one as a dead letter with the server's reason.

use e2e::{ApiClient, Server, binary, eventually, free_port, start_gateway, start_gateway_to};
use protocol::{ConditionId, SCHEMA_VERSION, TrainerKind, TrialRecord, TrialSummary};
use std::path::Path;
use std::time::Duration;

const DEVICE: &str = "ankle-d";

/// A recorded simulated clonus trace in the stored `cbor+zstd` form (the server's fixtures).
fn trace() -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../server/tests/api/fixtures/clonus_fast-dorsiflex-hold.trace.zst");
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn record(trace_zstd: Vec<u8>) -> TrialRecord {
    TrialRecord {
        v: SCHEMA_VERSION,
        trial_id: uuid::Uuid::now_v7(),
        site: "demo".into(),
        device: DEVICE.into(),
        trainer: TrainerKind::Ankle,
        condition: ConditionId::Clonus,
        parameter_set: "ankle-day1@1".into(),
        jitter_pct: 0.0,
        jitter: Default::default(),
        maneuver: None,
        started_at: "2026-12-17T10:00:00Z".into(),
        first_tick: 0,
        last_tick: 0,
        sample_count: 0,
        tick_gaps: 0,
        summary: TrialSummary::default(),
        trace_zstd,
    }
}

async fn spool_pool(path: &Path) -> anyhow::Result<sqlx::SqlitePool> {
    Ok(sqlx::SqlitePool::connect(&format!("sqlite://{}", path.display())).await?)
}

fn spool_list(path: &Path) -> anyhow::Result<serde_json::Value> {
    let out = std::process::Command::new(binary("gateway")?)
        .args(["spool", "--spool"])
        .arg(path)
        .args(["list", "--json"])
        .output()?;
    anyhow::ensure!(
        out.status.success(),
        "gateway spool list: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(serde_json::from_slice(&out.stdout)?)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_record_at_the_head_of_a_spool_of_100_does_not_hold_up_the_other_99()
-> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let spool = server.data_dir.join(format!("{DEVICE}.spool.sqlite"));
    // The gateway makes its spool; pointed where nobody listens, it delivers nothing.
    let mut offline = start_gateway_to(
        &format!("tls/127.0.0.1:{}", free_port()),
        &server.data_dir,
        "demo",
        DEVICE,
        "ankle",
        &[],
    )?;
    eventually(Duration::from_secs(60), "the gateway's spool", || {
        let spool = &spool;
        async move {
            if !spool.exists() {
                return Ok(None);
            }
            let pool = spool_pool(spool).await?;
            let made: Result<i64, _> = sqlx::query_scalar("SELECT count(*) FROM spool")
                .fetch_one(&pool)
                .await;
            pool.close().await;
            Ok(made.ok().map(|_| ()))
        }
    })
    .await?;
    offline.terminate(Duration::from_secs(20))?;

    // 100 finished trials, oldest first (UUIDv7); the oldest's trace is not zstd at all.
    let poison = record(b"this is not a zstd frame".to_vec());
    let good: Vec<TrialRecord> = (0..99).map(|_| record(trace())).collect();
    let pool = spool_pool(&spool).await?;
    for r in std::iter::once(&poison).chain(&good) {
        sqlx::query("INSERT INTO spool (trial_id, payload) VALUES (?, ?)")
            .bind(r.trial_id.to_string())
            .bind(protocol::encode(r))
            .execute(&pool)
            .await?;
    }
    pool.close().await;

    let gw = start_gateway(&server, "demo", DEVICE, "ankle", &[])?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let stored = eventually(Duration::from_secs(120), "99 stored trials", || {
        let api = &api;
        async move {
            let t = api
                .get_json(&format!("/api/v1/trials?device={DEVICE}&limit=500"))
                .await?;
            let ids: Vec<String> = t
                .as_array()
                .into_iter()
                .flatten()
                .filter(|t| t["device"] == DEVICE)
                .filter_map(|t| t["id"].as_str().map(str::to_owned))
                .collect();
            Ok((ids.len() >= 99).then_some(ids))
        }
    })
    .await
    .map_err(|e| anyhow::anyhow!("{e}\n{}", gw.log_tail()))?;
    let mut want: Vec<String> = good.iter().map(|r| r.trial_id.to_string()).collect();
    let mut got = stored.clone();
    want.sort();
    got.sort();
    assert_eq!(got, want, "the other 99 were stored, each once");

    let list = eventually(Duration::from_secs(30), "an empty queue", || {
        let spool = &spool;
        async move {
            let l = spool_list(spool)?;
            Ok((l["pending"] == 0).then_some(l))
        }
    })
    .await?;
    let dead = list["dead_letters"].as_array().cloned().unwrap_or_default();
    assert_eq!(dead.len(), 1, "{list}");
    assert_eq!(dead[0]["trial_id"], poison.trial_id.to_string(), "{list}");
    let reason = dead[0]["reason"].as_str().unwrap_or_default();
    assert!(reason.contains("trace cannot be read"), "{list}");

    // The counter counts refused offers, not records: when the refusal reaches the gateway
    // after its offer timed out (a loaded machine), the gateway offers the poison again and
    // it is refused and counted again. What must hold is that it was refused, is one dead
    // letter, and was never stored.
    let ingest = api.get_json("/api/v1/ingest").await?;
    let refused = ingest["trials_refused_by"]["trace_unreadable"]
        .as_i64()
        .unwrap_or(0);
    assert!(refused >= 1, "the poison was refused and counted: {ingest}");
    assert_eq!(ingest["trials_stored"], 99, "{ingest}");
    Ok(())
}
