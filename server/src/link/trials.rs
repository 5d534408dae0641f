//! Exactly-once trial delivery, the server's half.
//!
//! The server declares a queryable on `nmt/v1/*/*/trial`. A gateway offers each finished trial
//! as a query whose payload is a CBOR `protocol::TrialRecord`; the server stores it with an
//! idempotent insert (the id is the gateway's UUIDv7) and only then replies with a
//! `protocol::TrialAck { stored: true }`. A record offered twice — because the ack was lost, or
//! the gateway restarted — is stored once and acknowledged both times. A record that cannot be
//! decoded or does not match its key is counted, logged once per kind, and refused with a
//! reason; nothing is stored.
//!
//! Offers are `protocol::Sealed` envelopes: the record is believed only when the signature
//! verifies against the key enrolled for the device named by the offer's key, so a peer with
//! some other device's certificate, a revoked device, or a router in between cannot store
//! anything in a device's name. Acks are sealed by the server in turn. Refusals are counted
//! per reason (`GET /api/v1/ingest`, `trials_refused_by`).

use super::counters::{IngestCounters, LogOnce};
use crate::db;
use crate::trial_summary::{self, SummaryError};
use protocol::keys::{DeviceKey, leaf};
use protocol::sealed::device_name;
use protocol::{SCHEMA_VERSION, Sealed, TrialAck, TrialRecord};
use sqlx::SqlitePool;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use uuid::Uuid;

/// Trials stored and duplicates acknowledged, for logs and tests.
#[derive(Debug, Default)]
pub struct TrialCounters {
    pub stored: AtomicU64,
    pub duplicates: AtomicU64,
    pub refused: AtomicU64,
    /// Refusals by reason: `not_sealed`, `bad_signature`, `not_enrolled`, `revoked`,
    /// `wrong_signer`, `conflicting_duplicate`, `undecodable`, `key_mismatch`, `invalid`...
    pub refused_by: Mutex<BTreeMap<&'static str, u64>>,
    /// Stored trials whose sent summary disagreed with their trace, by field (the trace's
    /// reading is what was stored).
    pub corrected_by: Mutex<BTreeMap<&'static str, u64>>,
}

impl TrialCounters {
    fn refuse(&self, reason: &'static str) {
        self.refused.fetch_add(1, Ordering::Relaxed);
        *self
            .refused_by
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .entry(reason)
            .or_default() += 1;
    }

    fn corrected(&self, fields: &[&'static str]) {
        let mut by = self.corrected_by.lock().unwrap_or_else(|p| p.into_inner());
        for f in fields {
            *by.entry(f).or_default() += 1;
        }
    }

    pub fn corrections(&self) -> BTreeMap<&'static str, u64> {
        self.corrected_by
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    pub fn refusals(&self) -> BTreeMap<&'static str, u64> {
        self.refused_by
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}

/// What the trial ingest checks seals against, and seals its acks with.
#[derive(Clone, Default)]
pub struct Trust {
    pub enrolled: super::Enrolled,
    /// The server's own signer; acks go unsealed without one (`--no-zenoh` tests only).
    pub signer: Option<identity::Signer>,
}

pub async fn run(
    session: zenoh::Session,
    scope: super::SiteScope,
    trust: Trust,
    db: SqlitePool,
    counters: Arc<IngestCounters>,
    trials: Arc<TrialCounters>,
    sync: db::trials::TrialSync,
) -> anyhow::Result<()> {
    let key = scope.key(leaf::TRIAL);
    let queryable = session
        .declare_queryable(&key)
        .await
        .map_err(|e| anyhow::anyhow!("failed to declare the trial queryable: {e}"))?;
    tracing::info!(key, "accepting trial records");
    let logged = Arc::new(LogOnce::default());
    // Offers being decoded and stored at once; more wait (the gateway's query times out and it
    // retries later), so a flood of offers cannot hold every record in memory together.
    let in_flight = Arc::new(tokio::sync::Semaphore::new(MAX_CONCURRENT_OFFERS));
    while let Ok(query) = queryable.recv_async().await {
        if DeviceKey::parse(query.key_expr().as_str()).is_some_and(|(d, _)| !scope.serves(&d.site))
        {
            // Another server's site (linked routers): not ours to answer.
            continue;
        }
        let Ok(permit) = in_flight.clone().acquire_owned().await else {
            break;
        };
        let (db, counters, trials, logged, trust) = (
            db.clone(),
            counters.clone(),
            trials.clone(),
            logged.clone(),
            trust.clone(),
        );
        // Each offer is handled on its own task so a slow disk write for one gateway does not
        // hold up the others; SQLite serialises the writes.
        tokio::spawn(async move {
            let payload = query.payload().map(|p| p.to_bytes().into_owned());
            let key = query.key_expr().as_str().to_owned();
            let ack = handle(
                &key,
                payload.as_deref(),
                &trust,
                &db,
                &counters,
                &trials,
                &logged,
                sync,
            )
            .await;
            drop(permit);
            let body = protocol::encode(&ack);
            let bytes = match &trust.signer {
                Some(signer) => protocol::encode(&signer.seal(&key, body)),
                None => body,
            };
            if let Err(e) = query.reply(query.key_expr().clone(), bytes).await {
                tracing::warn!("failed to acknowledge trial {}: {e}", ack.trial_id);
            }
        });
    }
    Ok(())
}

/// [`handle`] with counters of its own, returned beside the ack.
#[cfg(feature = "testkit")]
pub(crate) async fn offer_trial(
    db: &SqlitePool,
    trust: &Trust,
    key: &str,
    payload: &[u8],
) -> (TrialAck, TrialCounters) {
    let trials = TrialCounters::default();
    let ack = handle(
        key,
        Some(payload),
        trust,
        db,
        &IngestCounters::default(),
        &trials,
        &LogOnce::default(),
        db::trials::TrialSync::Full,
    )
    .await;
    (ack, trials)
}

/// Offers handled at once (see `run`): each may inflate a trace of up to
/// `protocol::MAX_TRACE_BYTES`, so this bounds the memory a flood of hostile offers can take.
const MAX_CONCURRENT_OFFERS: usize = 2;

#[allow(clippy::too_many_arguments)]
pub async fn handle(
    key: &str,
    payload: Option<&[u8]>,
    trust: &Trust,
    db: &SqlitePool,
    counters: &IngestCounters,
    trials: &TrialCounters,
    logged: &LogOnce,
    sync: db::trials::TrialSync,
) -> TrialAck {
    let refuse = |trial_id: Uuid, why: &'static str, reason: String| {
        trials.refuse(why);
        TrialAck {
            v: SCHEMA_VERSION,
            trial_id,
            stored: false,
            reason: Some(reason),
            permanent: true,
        }
    };
    let Some((device, _)) = DeviceKey::parse(key) else {
        counters.bad_key.fetch_add(1, Ordering::Relaxed);
        return refuse(
            Uuid::nil(),
            "bad_key",
            format!("`{key}` is not a device trial key"),
        );
    };
    let Some(payload) = payload else {
        counters.shape.fetch_add(1, Ordering::Relaxed);
        logged.warn(
            "trial_empty",
            "a trial offer came without a payload; refused",
        );
        return refuse(Uuid::nil(), "empty", "the offer has no payload".into());
    };
    let sealed: Sealed = match protocol::decode(payload) {
        Ok(s) => s,
        Err(e) => {
            counters.count_decode_error(&e);
            logged.warn(
                &format!("trial_{}", e.kind()),
                &format!("refused a trial offer that is not a sealed record: {e}"),
            );
            return refuse(
                Uuid::nil(),
                "not_sealed",
                format!("not a sealed record: {e}"),
            );
        }
    };
    let body = match identity::open(
        &sealed,
        key,
        &device_name(&device.site, &device.device),
        &trust.enrolled,
    ) {
        Ok(b) => b,
        Err(e) => {
            logged.warn(
                &format!("trial_seal_{}", e.kind()),
                &format!("refused a trial offered on {key}: {e}"),
            );
            return refuse(Uuid::nil(), e.kind(), e.to_string());
        }
    };
    let record: TrialRecord = match protocol::decode(body) {
        Ok(r) => r,
        Err(e) => {
            counters.count_decode_error(&e);
            logged.warn(
                &format!("trial_{}", e.kind()),
                &format!("refused an undecodable trial record: {e}"),
            );
            return refuse(Uuid::nil(), "undecodable", e.to_string());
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
            "key_mismatch",
            format!(
                "record is for {}/{} but was offered on {key}",
                record.site, record.device
            ),
        );
    }
    // The summary stored is the server's reading of the trace (outcome and technique), under
    // the rules of the trial's parameter set when the server knows it. A trace that cannot
    // be read (corrupt, or a zstd bomb past `MAX_TRACE_BYTES`) or whose columns disagree is
    // refused: nothing is stored that the server cannot believe or show.
    let mut record = record;
    let params = match db::parameter_sets::params_of_label(db, &record.parameter_set).await {
        Ok(p) => p,
        Err(e) => {
            tracing::error!(trial = %record.trial_id, error = %e, "failed to read the trial's parameter set");
            return TrialAck {
                v: SCHEMA_VERSION,
                trial_id: record.trial_id,
                stored: false,
                reason: Some("the server could not store the trial now; retry later".into()),
                permanent: false,
            };
        }
    };
    let rules = trial_summary::rules_from_params(params.as_ref());
    let thresholds = trial_summary::thresholds_from_params(params.as_ref(), &record);
    match trial_summary::recompute(&mut record, &rules, &thresholds) {
        Ok(differ) if differ.is_empty() => {}
        Ok(differ) => {
            trials.corrected(&differ);
            logged.warn(
                "trial_summary_corrected",
                &format!(
                    "trial {} from {}/{}: its summary disagrees with its trace on {}; stored the trace's",
                    record.trial_id,
                    record.site,
                    record.device,
                    differ.join(", ")
                ),
            );
        }
        Err(SummaryError::Trace(e)) => {
            logged.warn(
                "trial_trace_unreadable",
                &format!("refused a trial whose trace cannot be read: {e}"),
            );
            return refuse(
                record.trial_id,
                "trace_unreadable",
                format!("the trace cannot be read: {e}"),
            );
        }
        Err(SummaryError::Shape(e)) => {
            logged.warn(
                "trial_trace_shape",
                &format!("refused a trial whose trace columns disagree: {e}"),
            );
            return refuse(
                record.trial_id,
                "trace_inconsistent",
                format!("the trace is inconsistent: {e}"),
            );
        }
    }
    let insert = match db::trials::TrialInsert::from_record(&record) {
        Ok(i) => i,
        Err(e) => {
            counters.shape.fetch_add(1, Ordering::Relaxed);
            logged.warn(
                "trial_invalid",
                &format!("refused an invalid trial record: {e}"),
            );
            return refuse(record.trial_id, "invalid", e.to_string());
        }
    };
    match db::trials::insert_with(db, &insert, sync).await {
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
                db::trials::InsertOutcome::Conflict => {
                    tracing::warn!(trial = %record.trial_id, device = %record.device, "a stored trial was offered again with other content; refused, the stored one kept");
                    return refuse(
                        record.trial_id,
                        "conflicting_duplicate",
                        "a trial with this id is stored with other content".into(),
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
                permanent: false,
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
                permanent: false,
            }
        }
    }
}
