//! A test offerer: sealed trial records offered on a device's `trial` key as a gateway offers
//! them, with a record of which the server acknowledged as stored. The durability tests and the
//! ingest bench count "acked" here rather than from a gateway's log, so each ack is known the
//! moment it arrives.

use crate::{Server, credentials_dir, offer_trial};
use protocol::{ConditionId, SCHEMA_VERSION, TraceColumns, TrainerKind, TrialAck, TrialRecord};
use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One recorded simulated ankle trace (the server's API-test fixture), read once.
pub fn fixture_trace() -> anyhow::Result<Vec<u8>> {
    let path = crate::workspace_root()
        .join("server/tests/api/fixtures/clonus_fast-dorsiflex-hold.trace.zst");
    std::fs::read(&path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// A well-formed trial of `site/device` on `trace_zstd`, with a fresh id.
pub fn record(site: &str, device: &str, trace_zstd: &[u8]) -> anyhow::Result<TrialRecord> {
    let trace: TraceColumns = protocol::decode_trace(trace_zstd)?;
    Ok(TrialRecord {
        v: SCHEMA_VERSION,
        trial_id: uuid::Uuid::now_v7(),
        site: site.into(),
        device: device.into(),
        trainer: TrainerKind::Ankle,
        condition: ConditionId::Clonus,
        parameter_set: "ankle-day1@1".into(),
        jitter_pct: 0.0,
        jitter: Default::default(),
        maneuver: None,
        started_at: "2026-12-17T10:00:00Z".into(),
        first_tick: trace.tick.first().copied().unwrap_or(0),
        last_tick: trace.tick.last().copied().unwrap_or(0),
        sample_count: trace.len() as u64,
        tick_gaps: trace.tick_gaps(),
        summary: Default::default(),
        trace_zstd: trace_zstd.to_vec(),
    })
}

/// Offers trials of an enrolled test device back to back, sealed with its own key, until
/// stopped; keeps the ids the server acknowledged as stored and each ack's latency.
#[derive(Clone, Default)]
pub struct Acked {
    inner: Arc<Mutex<(HashSet<uuid::Uuid>, Vec<Duration>)>>,
}

impl Acked {
    pub fn ids(&self) -> HashSet<uuid::Uuid> {
        self.inner.lock().map(|g| g.0.clone()).unwrap_or_default()
    }

    pub fn latencies(&self) -> Vec<Duration> {
        self.inner.lock().map(|g| g.1.clone()).unwrap_or_default()
    }

    fn add(&self, id: uuid::Uuid, latency: Duration) {
        if let Ok(mut g) = self.inner.lock() {
            g.0.insert(id);
            g.1.push(latency);
        }
    }
}

/// Spawns a task offering trials as `device` (enrolled at `demo`) to `server` until `stop` is
/// set; every stored ack goes into `acked`. Failures (the server being killed) only end an
/// offer; the loop goes on with a new record and a new session when it needs one.
pub fn spawn_offerer(
    server: &Server,
    device: &str,
    acked: Acked,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> anyhow::Result<tokio::task::JoinHandle<anyhow::Result<()>>> {
    use std::sync::atomic::Ordering;
    let creds = identity::Credentials::load(&credentials_dir(&server.data_dir, device))?;
    let trace = fixture_trace()?;
    let key = format!("nmt/v1/demo/{device}/trial");
    let device = device.to_owned();
    let endpoint = server.zenoh_endpoint.clone();
    let data_dir = server.data_dir.clone();
    Ok(tokio::spawn(async move {
        let session = crate::device_session_to(&endpoint, &data_dir, &device).await?;
        while !stop.load(Ordering::Relaxed) {
            let r = record("demo", &device, &trace)?;
            let sealed = creds.signer().seal(&key, protocol::encode(&r));
            let t0 = Instant::now();
            // Bounded: an offer in flight when the server dies may never be answered.
            let offer = offer_trial(&session, &key, protocol::encode(&sealed));
            if let Ok(Ok(TrialAck {
                stored: true,
                trial_id,
                ..
            })) = tokio::time::timeout(Duration::from_secs(5), offer).await
            {
                acked.add(trial_id, t0.elapsed());
            }
        }
        let _ = session.close().await;
        Ok(())
    }))
}
