//! The receiving side of federation: a queryable on each registered site's
//! `nmt/fed/v1/{site}/record`. An offer's payload is a `Sealed` `protocol::fed::FedRecord`; it
//! is believed only when it was sealed by that site's server (`server.{site}`, the site in the
//! key) under the key central registered for it, for that very key. Then it is checked, stored
//! exactly once ([`crate::store::store`]) and answered with a `FedAck` sealed by central,
//! carrying the offer's nonce. Everything refused is counted by reason and nothing of it is
//! stored.

use crate::store::{self, Stored};
use ed25519_dalek::VerifyingKey;
use identity::{Keyring, SealError, Signer};
use protocol::fed::{FedAck, FedRecord, MAX_OFFER_BYTES};
use protocol::sealed::server_name;
use protocol::{SCHEMA_VERSION, Sealed};
use sha2::{Digest, Sha256};
use sqlx::PgPool;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use uuid::Uuid;

/// Offers stored, duplicates acknowledged, refusals by reason.
#[derive(Debug, Default)]
pub struct Counters {
    pub stored: AtomicU64,
    pub duplicates: AtomicU64,
    pub refused: AtomicU64,
    refused_by: Mutex<BTreeMap<&'static str, u64>>,
}

impl Counters {
    fn refuse(&self, reason: &'static str) {
        self.refused.fetch_add(1, Ordering::Relaxed);
        *self
            .refused_by
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .entry(reason)
            .or_default() += 1;
    }

    /// Refusals by reason: `bad_key`, `empty`, `oversized`, `not_sealed`, `wrong_signer`,
    /// `not_enrolled`, `revoked`, `bad_signature`, `undecodable`, `key_mismatch`, `invalid`,
    /// `trace_unreadable`, `conflicting_duplicate`, `unknown_study`, `site_not_in_study`,
    /// `participant_of_another_site`, `withdrawn`, `duplicate_entity`, `unavailable`.
    pub fn refusals(&self) -> BTreeMap<&'static str, u64> {
        self.refused_by
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}

/// The registered sites' server keys, by signer name (`server.{site}`).
#[derive(Clone, Default)]
pub struct SiteKeys {
    inner: Arc<RwLock<Keys>>,
}

#[derive(Default)]
struct Keys {
    current: HashMap<String, VerifyingKey>,
    /// Signer names of revoked sites, for a clearer refusal.
    revoked: HashSet<String>,
}

impl Keyring for SiteKeys {
    fn key_of(&self, signer: &str) -> Result<VerifyingKey, SealError> {
        let keys = self.inner.read().unwrap_or_else(|p| p.into_inner());
        if let Some(k) = keys.current.get(signer) {
            return Ok(*k);
        }
        if keys.revoked.contains(signer) {
            return Err(SealError::Revoked(signer.to_owned()));
        }
        Err(SealError::UnknownSigner(signer.to_owned()))
    }
}

impl SiteKeys {
    /// Reads the sites again; returns the codes of those that may send.
    pub async fn refresh(&self, pool: &PgPool) -> Result<Vec<String>, sqlx::Error> {
        let rows = store::sites(pool).await?;
        let mut current = HashMap::new();
        let mut revoked = HashSet::new();
        let mut active = Vec::new();
        for r in rows {
            let name = server_name(&r.code);
            match identity::public_key_from_hex(&r.server_key_hex) {
                Some(k) if !r.revoked => {
                    current.insert(name, k);
                    active.push(r.code);
                }
                Some(_) => {
                    revoked.insert(name);
                }
                None => {
                    tracing::error!(site = %r.code, "a registered key is not an Ed25519 key; ignored")
                }
            }
        }
        *self.inner.write().unwrap_or_else(|p| p.into_inner()) = Keys { current, revoked };
        Ok(active)
    }

    /// Reads the sites again every two seconds until the process ends.
    pub fn spawn_refresh(&self, pool: PgPool) {
        let me = self.clone();
        tokio::spawn(async move {
            let mut every = tokio::time::interval(std::time::Duration::from_secs(2));
            loop {
                every.tick().await;
                if let Err(e) = me.refresh(&pool).await {
                    tracing::warn!(error = %e, "cannot read the registered sites");
                }
            }
        });
    }
}

/// What offers are checked against, and acks sealed with.
#[derive(Clone)]
pub struct Trust {
    pub sites: SiteKeys,
    pub signer: Signer,
}

fn ack(record_id: Uuid, stored: bool, reason: Option<String>, permanent: bool) -> FedAck {
    FedAck {
        v: SCHEMA_VERSION,
        record_id,
        stored,
        reason,
        permanent,
    }
}

/// Checks, stores and answers one offer made on `key`. The reply is the CBOR of a `Sealed`
/// `FedAck`, sealed for `key` with the offer's nonce (a new one when the offer had none).
pub async fn handle(
    key: &str,
    payload: Option<&[u8]>,
    trust: &Trust,
    pool: &PgPool,
    counters: &Counters,
) -> Vec<u8> {
    let (ack, nonce) = check_and_store(key, payload, trust, pool, counters).await;
    let body = protocol::encode(&ack);
    let sealed = match nonce {
        Some(n) => trust.signer.seal_with_nonce(key, body, n),
        None => trust.signer.seal(key, body),
    };
    protocol::encode(&sealed)
}

async fn check_and_store(
    key: &str,
    payload: Option<&[u8]>,
    trust: &Trust,
    pool: &PgPool,
    counters: &Counters,
) -> (FedAck, Option<Uuid>) {
    let refuse = |id: Uuid, why: &'static str, message: String| {
        counters.refuse(why);
        tracing::warn!(key, reason = why, "refused a study record: {message}");
        ack(id, false, Some(format!("{why}: {message}")), true)
    };
    let Some(site) = protocol::fed::site_of_record_key(key) else {
        return (
            refuse(
                Uuid::nil(),
                "bad_key",
                format!("`{key}` is not a record key"),
            ),
            None,
        );
    };
    let Some(payload) = payload else {
        return (
            refuse(Uuid::nil(), "empty", "the offer has no payload".into()),
            None,
        );
    };
    if payload.len() > MAX_OFFER_BYTES {
        return (
            refuse(
                Uuid::nil(),
                "oversized",
                format!(
                    "{} bytes is over the {MAX_OFFER_BYTES}-byte limit",
                    payload.len()
                ),
            ),
            None,
        );
    }
    let sealed: Sealed = match protocol::decode(payload) {
        Ok(s) => s,
        Err(e) => {
            return (
                refuse(
                    Uuid::nil(),
                    "not_sealed",
                    format!("not a sealed record: {e}"),
                ),
                None,
            );
        }
    };
    let nonce = Some(sealed.nonce);
    // The signer must be the server of the site the key names: a site signing for another is
    // refused here even if its key is registered.
    let body = match identity::open(&sealed, key, &server_name(site), &trust.sites) {
        Ok(b) => b,
        Err(e) => return (refuse(Uuid::nil(), e.kind(), e.to_string()), nonce),
    };
    let record: FedRecord = match protocol::decode(body) {
        Ok(r) => r,
        Err(e) => return (refuse(Uuid::nil(), "undecodable", e.to_string()), nonce),
    };
    if record.site != site {
        return (
            refuse(
                record.record_id,
                "key_mismatch",
                format!(
                    "the record is of site {} but was offered on {key}",
                    record.site
                ),
            ),
            nonce,
        );
    }
    if let Err(e) = record.check() {
        return (refuse(record.record_id, "invalid", e.to_string()), nonce);
    }
    if let protocol::fed::FedBody::Trial(t) = &record.body
        && let Err(e) = protocol::decode_trace(&t.trace_zstd)
    {
        return (
            refuse(
                record.record_id,
                "trace_unreadable",
                format!("the trace cannot be read: {e}"),
            ),
            nonce,
        );
    }
    let hash: [u8; 32] = Sha256::digest(protocol::encode(&record)).into();
    let id = record.record_id;
    match store::store(pool, &record, &hash, &sealed.signer).await {
        Ok(Stored::Inserted) => {
            counters.stored.fetch_add(1, Ordering::Relaxed);
            tracing::debug!(record = %id, site, kind = record.body.kind(), "study record stored");
            (ack(id, true, None, false), nonce)
        }
        Ok(Stored::Duplicate) => {
            counters.duplicates.fetch_add(1, Ordering::Relaxed);
            (ack(id, true, None, false), nonce)
        }
        Ok(Stored::Conflict) => (
            refuse(
                id,
                "conflicting_duplicate",
                "a record with this id is stored with other content".into(),
            ),
            nonce,
        ),
        Ok(Stored::Refused {
            reason,
            message,
            permanent,
        }) => {
            let mut a = refuse(id, reason, message);
            a.permanent = permanent;
            (a, nonce)
        }
        Err(e) => {
            // Not the site's fault: it keeps the record and offers it again later.
            tracing::error!(record = %id, error = %e, "failed to store a study record");
            counters.refuse("unavailable");
            (
                ack(
                    id,
                    false,
                    Some("central could not store the record now; retry later".into()),
                    false,
                ),
                nonce,
            )
        }
    }
}

/// Offers handled at once: each may hold a record of up to `MAX_OFFER_BYTES`.
const MAX_CONCURRENT_OFFERS: usize = 8;

/// Declares a queryable on each of `sites`' record keys and answers offers until the
/// session closes.
pub async fn run(
    session: zenoh::Session,
    sites: Vec<String>,
    trust: Trust,
    pool: PgPool,
    counters: Arc<Counters>,
) -> anyhow::Result<()> {
    let (tx, mut rx) = tokio::sync::mpsc::channel::<zenoh::query::Query>(64);
    let mut queryables = Vec::new();
    for site in &sites {
        let key = protocol::fed::record_key(site)?;
        let q = session
            .declare_queryable(&key)
            .callback({
                let tx = tx.clone();
                move |query| {
                    // A full channel means offers are waiting already: this one times out at
                    // the site, which offers it again later.
                    let _ = tx.try_send(query);
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("failed to declare {key}: {e}"))?;
        tracing::info!(key, "accepting study records");
        queryables.push(q);
    }
    drop(tx);
    let in_flight = Arc::new(tokio::sync::Semaphore::new(MAX_CONCURRENT_OFFERS));
    while let Some(query) = rx.recv().await {
        let Ok(permit) = in_flight.clone().acquire_owned().await else {
            break;
        };
        let (trust, pool, counters) = (trust.clone(), pool.clone(), counters.clone());
        tokio::spawn(async move {
            let key = query.key_expr().as_str().to_owned();
            let payload = query.payload().map(|p| p.to_bytes().into_owned());
            let reply = handle(&key, payload.as_deref(), &trust, &pool, &counters).await;
            drop(permit);
            if let Err(e) = query.reply(query.key_expr().clone(), reply).await {
                tracing::warn!(key, "failed to answer an offer: {e}");
            }
        });
    }
    drop(queryables);
    Ok(())
}
