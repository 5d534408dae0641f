//! Hostile payloads against a real server over TLS, from an enrolled device (its own
//! credentials: the link admits it, the payloads are the attack): a zstd bomb (about 1 MiB that
//! inflates to 4 GiB) and a million-deep CBOR nesting, each as a sealed trial offer and as a
//! trace frame, and oversized or deeply nested HTTP bodies. Each is refused and counted, nothing
//! is stored, and the server's peak resident memory stays under 150 MiB; the test prints it
//! (measured 104-107 MiB, 52 before the attack; 176-210 MiB before the server kept large
//! buffers out of glibc's arenas, `server/src/main.rs::map_large_buffers`).

use e2e::{ApiClient, Server, credentials_dir, device_session, offer_trial as offer};
use protocol::{ConditionId, SCHEMA_VERSION, TrainerKind, TrialRecord, TrialSummary};
use std::io::Read;
use std::time::Duration;

/// Peak and current resident set of a process, KiB (`VmHWM`, `VmRSS` in /proc/PID/status).
fn rss_kib(pid: u32) -> anyhow::Result<(u64, u64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let field = |name: &str| -> anyhow::Result<u64> {
        let line = status
            .lines()
            .find(|l| l.starts_with(name))
            .ok_or_else(|| anyhow::anyhow!("no {name} in /proc/{pid}/status"))?;
        Ok(line
            .split_whitespace()
            .nth(1)
            .and_then(|v| v.parse().ok())
            .unwrap_or(0))
    };
    Ok((field("VmHWM:")?, field("VmRSS:")?))
}

/// Frames of 64 MiB of zeros, repeated: `copies` × 64 MiB when inflated.
fn zstd_bomb(copies: usize) -> anyhow::Result<Vec<u8>> {
    let one = zstd::encode_all(std::io::repeat(0).take(64 << 20), 3)?;
    Ok(one.repeat(copies))
}

/// `{"v": 1, "x": [[[…]]]}` nested `depth` deep.
fn deep_cbor(depth: usize) -> Vec<u8> {
    let mut out = vec![0xa2, 0x61, b'v', 0x01, 0x61, b'x'];
    out.extend(std::iter::repeat_n(0x81u8, depth));
    out.push(0x00);
    out
}

fn record(device: &str, trace_zstd: Vec<u8>) -> TrialRecord {
    TrialRecord {
        v: SCHEMA_VERSION,
        trial_id: uuid::Uuid::now_v7(),
        site: "demo".into(),
        device: device.into(),
        trainer: TrainerKind::Ankle,
        condition: ConditionId::Clonus,
        parameter_set: "ankle-day1@1".into(),
        jitter_pct: 0.0,
        jitter: Default::default(),
        maneuver: None,
        started_at: "2026-12-17T10:00:00Z".into(),
        first_tick: 0,
        last_tick: 999,
        sample_count: 1000,
        tick_gaps: 0,
        summary: TrialSummary::default(),
        trace_zstd,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bombs_and_deep_nesting_are_refused_and_the_server_stays_small() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let pid = server.proc.child.id();
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let creds = identity::Credentials::load(&credentials_dir(&server.data_dir, "bad-1"))?;
    let session = device_session(&server, "bad-1").await?;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let (hwm_before, _) = rss_kib(pid)?;

    let base = "nmt/v1/demo/bad-1";
    let trial_key = format!("{base}/trial");
    let bomb = zstd_bomb(64)?;
    eprintln!(
        "zstd bomb: {} bytes, inflating to {} MiB",
        bomb.len(),
        64 * 64
    );
    assert!(
        bomb.len() < 2 << 20,
        "the bomb is small: {} bytes",
        bomb.len()
    );

    // Trial offers, sealed by the device's own key so they pass the seal: the bomb as the trace
    // (several at once), and a record body nested a million deep.
    let mut acks = Vec::new();
    let offers: Vec<_> = (0..6)
        .map(|_| {
            let r = record("bad-1", bomb.clone());
            creds.signer().seal(&trial_key, protocol::encode(&r))
        })
        .collect();
    let mut pending = Vec::new();
    for sealed in offers {
        let (s, k) = (session.clone(), trial_key.clone());
        pending.push(tokio::spawn(async move {
            offer(&s, &k, protocol::encode(&sealed)).await
        }));
    }
    for p in pending {
        acks.push(p.await??);
    }
    let deep = creds.signer().seal(&trial_key, deep_cbor(1_000_000));
    acks.push(offer(&session, &trial_key, protocol::encode(&deep)).await?);
    // Unsealed, raw: the deep nesting as the offer itself.
    acks.push(offer(&session, &trial_key, deep_cbor(1_000_000)).await?);
    for a in &acks {
        assert!(!a.stored && a.permanent, "{a:?}");
    }
    assert!(
        acks[..6]
            .iter()
            .all(|a| a.reason.as_deref().unwrap_or("").contains("trace")),
        "{acks:?}"
    );

    // Trace frames: the nesting, and the bomb's bytes as a frame.
    for payload in [deep_cbor(1_000_000), bomb.clone()] {
        session
            .put(format!("{base}/trace"), payload)
            .await
            .map_err(|e| anyhow::anyhow!("put: {e}"))?;
    }

    // HTTP: a body over the limit, and JSON nested 400 000 deep (within the size limit).
    let http = reqwest::Client::new();
    // The server answers 413 as soon as it sees the length, and may close the connection
    // before the client has finished sending: either is a refusal.
    let big = http
        .post(server.url("/api/v1/auth/login"))
        .header("content-type", "application/json")
        .body(vec![b' '; 8 << 20])
        .send()
        .await;
    match big {
        Ok(r) => assert_eq!(r.status().as_u16(), 413, "an oversized body"),
        Err(e) => assert!(e.is_request() || e.is_body() || e.is_connect(), "{e}"),
    }
    let nested = format!("{}{}", "[".repeat(400_000), "]".repeat(400_000));
    let deep_json = http
        .post(server.url("/api/v1/auth/login"))
        .header("content-type", "application/json")
        .body(nested)
        .send()
        .await?;
    assert!(
        deep_json.status().is_client_error(),
        "deep JSON: {}",
        deep_json.status()
    );

    tokio::time::sleep(Duration::from_secs(1)).await;
    let stats = api.get_json("/api/v1/ingest").await?;
    assert_eq!(stats["trials_stored"], 0, "{stats}");
    assert!(
        stats["trials_refused"].as_u64().unwrap_or(0) >= 8,
        "{stats}"
    );
    assert!(stats["malformed"].as_u64().unwrap_or(0) >= 2, "{stats}");
    let trials = api.get_json("/api/v1/trials?limit=10").await?;
    assert_eq!(trials.as_array().map(Vec::len), Some(0), "nothing stored");
    let (hwm, rss) = rss_kib(pid)?;
    eprintln!(
        "server resident memory: peak {} MiB (before the attack {} MiB), now {} MiB",
        hwm / 1024,
        hwm_before / 1024,
        rss / 1024
    );
    assert!(hwm < 150 * 1024, "peak RSS {} MiB", hwm / 1024);
    assert_eq!(api.get_json("/api/health").await?["status"], "ok");
    let _ = session.close().await;
    Ok(())
}
