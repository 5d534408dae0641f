//! Exactly-once trial delivery, the server's half.
//!
//! The server declares a queryable on `nmt/v1/*/*/trial`. A gateway offers each finished trial
//! as a query whose payload is a CBOR `protocol::TrialRecord`; the server stores it with an
//! idempotent insert (the id is the gateway's UUIDv7) and only then replies with a
//! `protocol::TrialAck { stored: true }`. A record offered twice — because the ack was lost, or
//! the gateway restarted — is stored once and acknowledged both times. A record that cannot be
//! decoded or does not match its key is counted, logged once per kind, and refused with a
//! reason; nothing is stored.

use super::counters::{IngestCounters, LogOnce};
use crate::db;
use protocol::keys::{DeviceKey, leaf};
use protocol::{SCHEMA_VERSION, TrialAck, TrialRecord};
use sqlx::SqlitePool;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use uuid::Uuid;

/// Trials stored and duplicates acknowledged, for logs and tests.
#[derive(Debug, Default)]
pub struct TrialCounters {
    pub stored: AtomicU64,
    pub duplicates: AtomicU64,
    pub refused: AtomicU64,
}

pub async fn run(
    session: zenoh::Session,
    db: SqlitePool,
    counters: Arc<IngestCounters>,
    trials: Arc<TrialCounters>,
) -> anyhow::Result<()> {
    let key = format!("{}/*/*/{}", protocol::keys::PREFIX, leaf::TRIAL);
    let queryable = session
        .declare_queryable(&key)
        .await
        .map_err(|e| anyhow::anyhow!("failed to declare the trial queryable: {e}"))?;
    tracing::info!(key, "accepting trial records");
    let logged = Arc::new(LogOnce::default());
    while let Ok(query) = queryable.recv_async().await {
        let (db, counters, trials, logged) =
            (db.clone(), counters.clone(), trials.clone(), logged.clone());
        // Each offer is handled on its own task so a slow disk write for one gateway does not
        // hold up the others; SQLite serialises the writes.
        tokio::spawn(async move {
            let payload = query.payload().map(|p| p.to_bytes().into_owned());
            let ack = handle(
                query.key_expr().as_str(),
                payload.as_deref(),
                &db,
                &counters,
                &trials,
                &logged,
            )
            .await;
            let bytes = protocol::encode(&ack);
            if let Err(e) = query.reply(query.key_expr().clone(), bytes).await {
                tracing::warn!("failed to acknowledge trial {}: {e}", ack.trial_id);
            }
        });
    }
    Ok(())
}

/// [`handle`] with counters of its own.
#[cfg(feature = "testkit")]
pub(crate) async fn offer_trial(db: &SqlitePool, key: &str, payload: &[u8]) -> TrialAck {
    handle(
        key,
        Some(payload),
        db,
        &IngestCounters::default(),
        &TrialCounters::default(),
        &LogOnce::default(),
    )
    .await
}

pub async fn handle(
    key: &str,
    payload: Option<&[u8]>,
    db: &SqlitePool,
    counters: &IngestCounters,
    trials: &TrialCounters,
    logged: &LogOnce,
) -> TrialAck {
    let refuse = |trial_id: Uuid, reason: String| {
        trials.refused.fetch_add(1, Ordering::Relaxed);
        TrialAck {
            v: SCHEMA_VERSION,
            trial_id,
            stored: false,
            reason: Some(reason),
        }
    };
    let Some((device, _)) = DeviceKey::parse(key) else {
        counters.bad_key.fetch_add(1, Ordering::Relaxed);
        return refuse(Uuid::nil(), format!("`{key}` is not a device trial key"));
    };
    let Some(payload) = payload else {
        counters.shape.fetch_add(1, Ordering::Relaxed);
        logged.warn(
            "trial_empty",
            "a trial offer came without a payload; refused",
        );
        return refuse(Uuid::nil(), "the offer has no payload".into());
    };
    let record: TrialRecord = match protocol::decode(payload) {
        Ok(r) => r,
        Err(e) => {
            counters.count_decode_error(&e);
            logged.warn(
                &format!("trial_{}", e.kind()),
                &format!("refused an undecodable trial record: {e}"),
            );
            return refuse(Uuid::nil(), e.to_string());
        }
    };
    if record.site != device.site || record.device != device.device {
        counters.mismatched_state.fetch_add(1, Ordering::Relaxed);
        logged.warn(
            "trial_key_mismatch",
            "a trial record names another device than its key; refused",
        );
        return refuse(
            record.trial_id,
            format!(
                "record is for {}/{} but was offered on {key}",
                record.site, record.device
            ),
        );
    }
    // Technique feedback is recomputed from the trace itself (the `technique` crate).
    let mut record = record;
    if let Err(e) = crate::curriculum::technique::recompute(&mut record) {
        logged.warn(
            "trial_trace_unreadable",
            &format!("kept the gateway's technique list: {e}"),
        );
    }
    let insert = match db::trials::TrialInsert::from_record(&record) {
        Ok(i) => i,
        Err(e) => {
            counters.shape.fetch_add(1, Ordering::Relaxed);
            logged.warn(
                "trial_invalid",
                &format!("refused an invalid trial record: {e}"),
            );
            return refuse(record.trial_id, e.to_string());
        }
    };
    match db::trials::insert_idempotent(db, &insert).await {
        Ok(outcome) => {
            match outcome {
                db::trials::InsertOutcome::Inserted => {
                    trials.stored.fetch_add(1, Ordering::Relaxed);
                    // The trial is stored and will be acknowledged whatever happens here.
                    if let Err(e) =
                        db::curriculum::recompute_for_trial(db, &record.trial_id.to_string()).await
                    {
                        tracing::warn!(trial = %record.trial_id, error = %e, "curriculum progress not recomputed");
                    }
                    tracing::info!(
                        trial = %record.trial_id,
                        device = %record.device,
                        condition = %record.condition,
                        samples = record.sample_count,
                        "trial stored"
                    );
                }
                db::trials::InsertOutcome::Duplicate => {
                    trials.duplicates.fetch_add(1, Ordering::Relaxed);
                    tracing::info!(trial = %record.trial_id, "trial already stored; acknowledged again");
                }
            }
            TrialAck {
                v: SCHEMA_VERSION,
                trial_id: record.trial_id,
                stored: true,
                reason: None,
            }
        }
        Err(e) => {
            // Not the gateway's fault: it keeps the record and offers it again later.
            tracing::error!(trial = %record.trial_id, error = %e, "failed to store a trial");
            TrialAck {
                v: SCHEMA_VERSION,
                trial_id: record.trial_id,
                stored: false,
                reason: Some("the server could not store the trial now; retry later".into()),
            }
        }
    }
}
