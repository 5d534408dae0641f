//! Device presence: which devices are alive, and what they are.
//!
//! A liveliness subscriber on `nmt/v1/*/*/alive` (with history, so gateways that were up
//! before the server are seen too) learns of devices coming and going. For each new one the
//! server queries its `state` queryable (a CBOR `DeviceState`) to learn its trainer kind,
//! upserts it into the database (creating the site when unknown) and marks it online; when
//! the token goes away the device is marked offline and its `last_seen_at` updated.
//! Malformed payloads are counted by kind and logged, never fatal.

use super::counters::IngestCounters;
use anyhow::Context;
use protocol::DeviceState;
use protocol::keys::{DeviceKey, leaf};
use sqlx::SqlitePool;
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::sample::SampleKind;

/// Devices currently online, shared between the liveliness follower and the API.
#[derive(Clone, Default)]
pub struct Presence {
    inner: Arc<Mutex<HashMap<DeviceKey, DeviceSeen>>>,
    pub counters: Arc<IngestCounters>,
}

#[derive(Debug, Clone, Copy)]
struct DeviceSeen {
    /// Bumped on every liveliness change, so a slow state query cannot mark online a device
    /// that left meanwhile.
    generation: u64,
    online: bool,
}

impl Presence {
    pub fn is_online(&self, site: &str, device: &str) -> bool {
        let Ok(key) = DeviceKey::new(site, device) else {
            return false;
        };
        self.lock().get(&key).is_some_and(|s| s.online)
    }

    /// A liveliness token appeared: a new generation, not yet online.
    fn appeared(&self, key: &DeviceKey) -> u64 {
        let mut map = self.lock();
        let entry = map.entry(key.clone()).or_insert(DeviceSeen {
            generation: 0,
            online: false,
        });
        entry.generation += 1;
        entry.online = false;
        entry.generation
    }

    /// Marks the device online if no liveliness change happened since `generation`.
    fn confirm(&self, key: &DeviceKey, generation: u64) -> bool {
        let mut map = self.lock();
        match map.get_mut(key) {
            Some(s) if s.generation == generation => {
                s.online = true;
                true
            }
            _ => false,
        }
    }

    /// Every device offline: a new session is about to say again which ones are alive (a
    /// device the new access policy shuts out never comes back).
    pub(crate) fn all_gone(&self) {
        for seen in self.lock().values_mut() {
            seen.generation += 1;
            seen.online = false;
        }
    }

    fn gone(&self, key: &DeviceKey) {
        let mut map = self.lock();
        let entry = map.entry(key.clone()).or_insert(DeviceSeen {
            generation: 0,
            online: false,
        });
        entry.generation += 1;
        entry.online = false;
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<DeviceKey, DeviceSeen>> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Follows liveliness until the session closes.
pub async fn run(
    session: zenoh::Session,
    scope: super::SiteScope,
    trust: super::Trust,
    db: SqlitePool,
    presence: Presence,
    state_timeout: Duration,
) -> anyhow::Result<()> {
    let subscriber = session
        .liveliness()
        .declare_subscriber(scope.key(leaf::ALIVE))
        .history(true)
        .await
        .map_err(|e| anyhow::anyhow!("failed to subscribe to liveliness: {e}"))?;
    tracing::info!(key = scope.key(leaf::ALIVE), "following device liveliness");
    while let Ok(sample) = subscriber.recv_async().await {
        let key_str = sample.key_expr().as_str();
        let Some((device, "alive")) =
            DeviceKey::parse(key_str).filter(|(d, _)| scope.serves(&d.site))
        else {
            presence.counters.bad_key.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(
                key = key_str,
                "ignoring a liveliness token outside the device key space"
            );
            continue;
        };
        match sample.kind() {
            SampleKind::Put => {
                let generation = presence.appeared(&device);
                let (session, db, presence, trust) =
                    (session.clone(), db.clone(), presence.clone(), trust.clone());
                tokio::spawn(async move {
                    if let Err(e) = on_alive(
                        &session,
                        &trust,
                        &db,
                        &presence,
                        &device,
                        generation,
                        state_timeout,
                    )
                    .await
                    {
                        tracing::warn!(site = device.site, device = device.device, error = ?e, "could not register a device");
                    }
                });
            }
            SampleKind::Delete => {
                presence.gone(&device);
                tracing::info!(site = device.site, device = device.device, "device offline");
                if let Err(e) = crate::db::devices::touch(
                    &db,
                    &device.site,
                    &device.device,
                    crate::clock::now_ms(),
                )
                .await
                {
                    tracing::warn!(error = ?e, "failed to record when a device was last seen");
                }
            }
        }
    }
    Ok(())
}

/// A device's token appeared: ask what it is (a few tries), store it, mark it online.
async fn on_alive(
    session: &zenoh::Session,
    trust: &super::Trust,
    db: &SqlitePool,
    presence: &Presence,
    device: &DeviceKey,
    generation: u64,
    timeout: Duration,
) -> anyhow::Result<()> {
    let mut delay = Duration::from_millis(200);
    for attempt in 1..=5 {
        match query_state(session, trust, presence, device, timeout).await? {
            Some(state) => {
                let now = crate::clock::now_ms();
                crate::db::devices::upsert(db, &device.site, &device.device, state.trainer, now)
                    .await
                    .context("failed to store the device")?;
                if presence.confirm(device, generation) {
                    tracing::info!(site = device.site, device = device.device, trainer = %state.trainer, "device online");
                }
                return Ok(());
            }
            None => {
                tracing::debug!(
                    attempt,
                    site = device.site,
                    device = device.device,
                    "no usable state reply yet"
                );
                tokio::time::sleep(delay).await;
                delay *= 2;
            }
        }
    }
    presence
        .counters
        .state_unanswered
        .fetch_add(1, Ordering::Relaxed);
    anyhow::bail!("the device never answered its state query with a usable DeviceState")
}

/// Queries `.../state`; `None` when no reply decoded into a matching `DeviceState`.
async fn query_state(
    session: &zenoh::Session,
    trust: &super::Trust,
    presence: &Presence,
    device: &DeviceKey,
    timeout: Duration,
) -> anyhow::Result<Option<DeviceState>> {
    let key = device.key(leaf::STATE);
    // Sealed, so the device answers its own server only; the reply is sealed by the device.
    let request = trust.signer.as_ref().map(|s| s.seal(&key, Vec::new()));
    let mut get = session.get(&key).timeout(timeout);
    if let Some(r) = &request {
        get = get.payload(protocol::encode(r));
    }
    let replies = get
        .await
        .map_err(|e| anyhow::anyhow!("failed to query the device state: {e}"))?;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        let bytes = sample.payload().to_bytes();
        let body = match &request {
            Some(req) => {
                let opened = protocol::decode::<protocol::Sealed>(&bytes)
                    .map_err(|e| e.to_string())
                    .and_then(|sealed| {
                        if sealed.nonce != req.nonce {
                            return Err("the reply answers another query".to_owned());
                        }
                        identity::open(
                            &sealed,
                            &key,
                            &protocol::sealed::device_name(&device.site, &device.device),
                            &trust.enrolled,
                        )
                        .map(<[u8]>::to_vec)
                        .map_err(|e| e.to_string())
                    });
                match opened {
                    Ok(b) => b,
                    Err(e) => {
                        presence.counters.bad_seal.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(key = %key, error = %e, "dropped a state reply whose seal does not verify");
                        continue;
                    }
                }
            }
            None => bytes.into_owned(),
        };
        match protocol::decode::<DeviceState>(&body) {
            Ok(state) if state.site == device.site && state.device == device.device => {
                return Ok(Some(state));
            }
            Ok(state) => {
                presence
                    .counters
                    .mismatched_state
                    .fetch_add(1, Ordering::Relaxed);
                tracing::warn!(
                    expected = %format!("{}/{}", device.site, device.device),
                    got = %format!("{}/{}", state.site, state.device),
                    "a state reply names another device; dropped"
                );
            }
            Err(e) => {
                presence.counters.count_decode_error(&e);
                tracing::warn!(kind = e.kind(), error = %e, key = %device.key(leaf::STATE), "dropped a malformed state payload");
            }
        }
    }
    Ok(None)
}
