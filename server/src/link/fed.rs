//! Delivering the federation outbox to central, exactly once (issue 16), on the discipline of
//! the gateway's trial spool (`gateway/src/link/deliver.rs`).
//!
//! The loop takes the oldest records of the home site from `fed_outbox` (`db::fed`), seals
//! each as `server.{site}` for `nmt/fed/v1/{site}/record` and offers it as a zenoh query, a
//! few at a time. A record leaves the outbox only on a `FedAck { stored: true }` for its id,
//! sealed by `central.{hub}` under the configured key with the offer's nonce; a `permanent`
//! refusal moves it to `fed_dead_letters` with central's reason; anything else (no answer, a
//! retryable refusal, an answer central did not seal) leaves it queued and backs off 0.5 s →
//! 30 s. Central stores by record id, so a record offered twice (a lost ack, a restart) is
//! stored once.

use super::SessionCell;
use crate::db;
use ed25519_dalek::VerifyingKey;
use futures::StreamExt;
use identity::Signer;
use protocol::Sealed;
use protocol::fed::FedAck;
use sqlx::SqlitePool;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Records offered at once: enough to hide a round trip, few enough that a trial's trace or
/// two is all that is in flight.
const IN_FLIGHT: usize = 4;
/// Records read from the outbox per round.
const BATCH: i64 = 16;
/// How often an empty outbox is looked at again.
const POLL: Duration = Duration::from_millis(300);
/// Central's ack is a few hundred bytes; a larger answer is not read.
const MAX_ACK_BYTES: usize = 64 * 1024;

/// Whom the records go to: central's hub id and the key its acks must verify under.
#[derive(Clone)]
pub struct Central {
    pub hub: String,
    pub key: VerifyingKey,
}

/// Delivery figures since the server started (`GET /api/v1/federation`).
#[derive(Debug, Default)]
pub struct FedStats {
    pub delivered: AtomicU64,
    pub failed_attempts: AtomicU64,
    pub dead_lettered: AtomicU64,
    last_error: Mutex<Option<String>>,
}

impl FedStats {
    fn fail(&self, error: &str) {
        self.failed_attempts.fetch_add(1, Ordering::Relaxed);
        *self.last_error.lock().unwrap_or_else(|p| p.into_inner()) = Some(error.to_owned());
    }

    pub fn last_error(&self) -> Option<String> {
        self.last_error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}

struct Backoff {
    current: Duration,
}

impl Backoff {
    const MIN: Duration = Duration::from_millis(500);
    const MAX: Duration = Duration::from_secs(30);

    fn new() -> Self {
        Backoff { current: Self::MIN }
    }
    /// The wait after a failure; each failure doubles it up to the maximum.
    fn fail(&mut self) -> Duration {
        let d = self.current;
        self.current = (self.current * 2).min(Self::MAX);
        d
    }
    fn reset(&mut self) {
        self.current = Self::MIN;
    }
}

/// What one offer came to.
#[derive(Debug)]
enum Outcome {
    Stored,
    Refused { reason: String },
    Retry { error: String },
}

/// Delivers `site`'s outbox until the process ends.
pub(crate) async fn run(
    cell: SessionCell,
    site: String,
    signer: Signer,
    central: Central,
    db: SqlitePool,
    stats: Arc<FedStats>,
    reply_timeout: Duration,
) {
    let key = match protocol::fed::record_key(&site) {
        Ok(k) => k,
        Err(e) => {
            tracing::error!(site, error = %e, "no federation key for the site; nothing is delivered");
            return;
        }
    };
    let central_name = protocol::sealed::central_name(&central.hub);
    let keyring: HashMap<String, VerifyingKey> = [(central_name.clone(), central.key)].into();
    let mut backoff = Backoff::new();
    loop {
        let batch = match db::fed::pending(&db, &site, BATCH).await {
            Ok(b) => b,
            Err(e) => {
                tracing::error!(error = ?e, "cannot read the federation outbox");
                tokio::time::sleep(backoff.fail()).await;
                continue;
            }
        };
        if batch.is_empty() {
            backoff.reset();
            tokio::time::sleep(POLL).await;
            continue;
        }
        let batch = in_order(batch);
        let session = cell.current();
        let offers = batch.into_iter().map(|item| {
            let (session, signer, keyring, key, name) = (
                session.clone(),
                signer.clone(),
                &keyring,
                key.as_str(),
                central_name.as_str(),
            );
            async move {
                let outcome =
                    offer(&session, &signer, keyring, name, key, &item, reply_timeout).await;
                (item, outcome)
            }
        });
        let results: Vec<_> = futures::stream::iter(offers)
            .buffered(IN_FLIGHT)
            .collect()
            .await;
        let mut failed = false;
        for (item, outcome) in results {
            let step = match outcome {
                Outcome::Stored => db::fed::remove(&db, &item.record_id).await.map(|()| {
                    stats.delivered.fetch_add(1, Ordering::Relaxed);
                    tracing::debug!(record = %item.record_id, kind = %item.kind, "study record delivered");
                }),
                Outcome::Refused { reason } => {
                    tracing::error!(record = %item.record_id, kind = %item.kind, %reason, "central refused a study record for good; moved to the dead letters");
                    db::fed::bury(&db, &item.record_id, &reason).await.map(|()| {
                        stats.dead_lettered.fetch_add(1, Ordering::Relaxed);
                    })
                }
                Outcome::Retry { error } => {
                    tracing::debug!(record = %item.record_id, "study record not delivered: {error}");
                    failed = true;
                    stats.fail(&error);
                    db::fed::record_attempt(&db, &item.record_id, &error).await
                }
            };
            if let Err(e) = step {
                tracing::error!(error = ?e, "cannot update the federation outbox");
                failed = true;
            }
        }
        if failed {
            tokio::time::sleep(backoff.fail()).await;
        } else {
            backoff.reset();
        }
    }
}

/// The part of an oldest-first batch that may be in flight together: a withdrawal goes alone
/// and after everything queued before it, so that central never sees a participant's earlier
/// record after their withdrawal.
fn in_order(mut batch: Vec<db::fed::Pending>) -> Vec<db::fed::Pending> {
    match batch.iter().position(|p| p.kind == "withdrawal") {
        Some(0) => batch.truncate(1),
        Some(i) => batch.truncate(i),
        None => {}
    }
    batch
}

async fn offer(
    session: &zenoh::Session,
    signer: &Signer,
    keyring: &HashMap<String, VerifyingKey>,
    central_name: &str,
    key: &str,
    item: &db::fed::Pending,
    timeout: Duration,
) -> Outcome {
    let retry = |error: String| Outcome::Retry { error };
    let Ok(record_id) = uuid::Uuid::parse_str(&item.record_id) else {
        return Outcome::Refused {
            reason: "the outbox row's record id is not a UUID".into(),
        };
    };
    let sealed = signer.seal(key, item.payload.clone());
    let nonce = sealed.nonce;
    let replies = match session
        .get(key)
        .payload(protocol::encode(&sealed))
        .timeout(timeout)
        .await
    {
        Ok(r) => r,
        Err(e) => return retry(format!("query failed: {e}")),
    };
    let mut last = format!("no answer from central within {timeout:?}");
    while let Ok(reply) = replies.recv_async().await {
        let sample = match reply.result() {
            Ok(s) => s,
            Err(e) => {
                last = format!(
                    "central answered with an error: {}",
                    String::from_utf8_lossy(&e.payload().to_bytes())
                );
                continue;
            }
        };
        let bytes = sample.payload().to_bytes();
        if bytes.len() > MAX_ACK_BYTES {
            last = format!("an answer of {} bytes is not an ack", bytes.len());
            continue;
        }
        // Only central's seal, for this very offer, may take a record out of the outbox.
        let ack = protocol::decode::<Sealed>(&bytes)
            .map_err(|e| format!("an answer is not sealed: {e}"))
            .and_then(|s| {
                if s.nonce != nonce {
                    return Err("an answer is not for this offer (nonce)".to_owned());
                }
                let body = identity::open(&s, key, central_name, keyring)
                    .map_err(|e| format!("an answer is not central's: {e}"))?;
                protocol::decode::<FedAck>(body).map_err(|e| format!("an undecodable ack: {e}"))
            });
        match ack.and_then(|a| outcome_of(a, record_id)) {
            Ok(outcome) => return outcome,
            Err(e) => last = e,
        }
    }
    retry(last)
}

/// What central's (verified) ack means for the record offered: stored, refused for good, or
/// (`Err`, with why) neither, so the record stays queued.
fn outcome_of(a: FedAck, record_id: uuid::Uuid) -> Result<Outcome, String> {
    if a.stored && a.record_id == record_id {
        return Ok(Outcome::Stored);
    }
    // A refusal before the record could be read names no record (`nil`).
    if !a.stored && a.permanent && (a.record_id == record_id || a.record_id.is_nil()) {
        return Ok(Outcome::Refused {
            reason: a.reason.unwrap_or_else(|| "refused".into()),
        });
    }
    if a.stored {
        return Err(format!("an ack for another record ({})", a.record_id));
    }
    Err(format!(
        "central did not store it: {}",
        a.reason.unwrap_or_else(|| "no reason given".into())
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pending(kind: &str) -> db::fed::Pending {
        db::fed::Pending {
            record_id: uuid::Uuid::now_v7().to_string(),
            kind: kind.into(),
            payload: vec![],
        }
    }

    #[test]
    fn a_withdrawal_goes_alone_and_after_what_was_queued_before_it() {
        let kinds = |b: Vec<db::fed::Pending>| -> Vec<String> {
            in_order(b).into_iter().map(|p| p.kind).collect()
        };
        assert_eq!(
            kinds(vec![
                pending("trial"),
                pending("withdrawal"),
                pending("trial")
            ]),
            ["trial"]
        );
        assert_eq!(
            kinds(vec![pending("withdrawal"), pending("trial")]),
            ["withdrawal"]
        );
        assert_eq!(
            kinds(vec![pending("trial"), pending("session")]),
            ["trial", "session"]
        );
    }

    #[test]
    fn only_an_ack_for_this_record_takes_it_out_of_the_outbox() {
        let id = uuid::Uuid::now_v7();
        let ack = |record_id, stored, permanent| FedAck {
            v: protocol::SCHEMA_VERSION,
            record_id,
            stored,
            reason: (!stored).then(|| "unknown_study: not registered".to_owned()),
            permanent,
        };
        assert!(matches!(
            outcome_of(ack(id, true, false), id),
            Ok(Outcome::Stored)
        ));
        assert!(outcome_of(ack(uuid::Uuid::now_v7(), true, false), id).is_err());
        // Retryable refusals leave it queued; permanent ones bury it, with central's words.
        let retry = outcome_of(ack(id, false, false), id).unwrap_err();
        assert!(retry.contains("unknown_study"), "{retry}");
        match outcome_of(ack(uuid::Uuid::nil(), false, true), id) {
            Ok(Outcome::Refused { reason }) => assert!(reason.contains("unknown_study")),
            _ => panic!("a permanent refusal buries the record"),
        }
        assert!(outcome_of(ack(uuid::Uuid::now_v7(), false, true), id).is_err());
    }

    #[test]
    fn backoff_doubles_from_half_a_second_to_thirty_and_resets() {
        let mut b = Backoff::new();
        let waits: Vec<_> = (0..9).map(|_| b.fail().as_millis()).collect();
        assert_eq!(
            waits,
            vec![500, 1000, 2000, 4000, 8000, 16000, 30000, 30000, 30000]
        );
        b.reset();
        assert_eq!(b.fail().as_millis(), 500);
    }
}
