//! Live fan-out: trace frames and events from zenoh to WebSocket clients, per device.
//!
//! One subscriber per key space (`nmt/v1/*/*/trace`, `nmt/v1/*/*/event`) decodes each payload
//! once, turns it into the JSON text of a `protocol::LiveMessage` once, and hands the shared
//! text to a per-device `tokio::sync::broadcast` channel. Each WebSocket client reads from its
//! own receiver: a slow client falls behind on its own, loses the oldest frames (the channel
//! overwrites them), and is told how many with a `{"type":"lost","count":n}` message. It never
//! slows the subscriber or the other clients.

use super::counters::{IngestCounters, LogOnce};
use protocol::keys::{DeviceKey, leaf};
use protocol::{Event, LiveMessage, TraceFrame};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use tokio::sync::broadcast;

/// How many messages a client may fall behind before it loses some: 256 frames ≈ 5 s of trace.
pub const CLIENT_BUFFER: usize = 256;

/// The per-device channels. Cheap to clone.
#[derive(Clone, Default)]
pub struct LiveHub {
    channels: Arc<Mutex<HashMap<DeviceKey, broadcast::Sender<Arc<str>>>>>,
    /// Per device: whether a blind or classification test runs on it now, so that trainees'
    /// live views are withheld (set before the device is told the hidden condition).
    tests: Arc<Mutex<HashMap<DeviceKey, tokio::sync::watch::Sender<bool>>>>,
    /// What arrived on each device's `trace` key, whether or not anyone watches.
    traces: Arc<Mutex<HashMap<DeviceKey, TraceStats>>>,
    /// Frames and events received from zenoh and passed on.
    pub forwarded: Arc<AtomicU64>,
}

/// The trace frames received from one device: enough to tell whether samples were lost
/// between the gateway and here.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct TraceStats {
    pub frames: u64,
    pub samples: u64,
    /// Ticks skipped between consecutive frames (samples that never arrived).
    pub gap_ticks: u64,
    /// Frames whose first tick was not after the previous frame's (a gateway restart or a
    /// duplicate).
    pub rewinds: u64,
    pub first_tick: u64,
    /// One past the last sample's tick.
    pub end_tick: u64,
}

impl TraceStats {
    /// Accounts for one frame of `len` samples starting at `first_tick`.
    pub fn record(&mut self, first_tick: u64, len: u64) {
        if self.frames == 0 {
            self.first_tick = first_tick;
        } else if first_tick > self.end_tick {
            self.gap_ticks += first_tick - self.end_tick;
        } else if first_tick < self.end_tick {
            self.rewinds += 1;
        }
        self.frames += 1;
        self.samples += len;
        self.end_tick = first_tick + len;
    }
}

impl LiveHub {
    /// Whether a test runs on the device, as a watch that changes when one starts or ends.
    pub fn under_test(&self, key: &DeviceKey) -> tokio::sync::watch::Receiver<bool> {
        let mut map = self.tests.lock().unwrap_or_else(|p| p.into_inner());
        map.entry(key.clone())
            .or_insert_with(|| tokio::sync::watch::channel(false).0)
            .subscribe()
    }

    /// Marks the start (`true`) or end of a test on the device.
    pub fn set_under_test(&self, key: &DeviceKey, running: bool) {
        let mut map = self.tests.lock().unwrap_or_else(|p| p.into_inner());
        map.entry(key.clone())
            .or_insert_with(|| tokio::sync::watch::channel(false).0)
            .send_if_modified(|v| std::mem::replace(v, running) != running);
    }

    /// Counts a received frame.
    pub fn record_frame(&self, key: &DeviceKey, first_tick: u64, len: u64) {
        let mut map = self.traces.lock().unwrap_or_else(|p| p.into_inner());
        map.entry(key.clone()).or_default().record(first_tick, len);
    }

    /// What each device's trace key delivered since start, by `site/device`.
    pub fn trace_stats(&self) -> Vec<(DeviceKey, TraceStats)> {
        let map = self.traces.lock().unwrap_or_else(|p| p.into_inner());
        let mut all: Vec<_> = map.iter().map(|(k, v)| (k.clone(), *v)).collect();
        all.sort_by_key(|a| a.0.key(""));
        all
    }

    fn sender(&self, key: &DeviceKey) -> broadcast::Sender<Arc<str>> {
        let mut map = self.channels.lock().unwrap_or_else(|p| p.into_inner());
        map.entry(key.clone())
            .or_insert_with(|| broadcast::channel(CLIENT_BUFFER).0)
            .clone()
    }

    /// A receiver of the device's live messages (JSON text), from now on.
    pub fn subscribe(&self, key: &DeviceKey) -> broadcast::Receiver<Arc<str>> {
        self.sender(key).subscribe()
    }

    /// Publishes one message to the device's clients. Without clients it is dropped at once.
    pub fn publish(&self, key: &DeviceKey, msg: &LiveMessage) {
        let sender = self.sender(key);
        if sender.receiver_count() == 0 {
            return;
        }
        // Serialising our own types to JSON cannot fail (no maps with non-string keys).
        let text: Arc<str> = serde_json::to_string(msg)
            .expect("live messages serialise")
            .into();
        let _ = sender.send(text);
        self.forwarded.fetch_add(1, Ordering::Relaxed);
    }
}

/// Subscribes to traces and events until the session closes. Malformed payloads are counted
/// by kind and logged once per kind, then dropped.
pub async fn run(
    session: zenoh::Session,
    scope: super::SiteScope,
    trust: super::Trust,
    hub: LiveHub,
    counters: Arc<IngestCounters>,
) -> anyhow::Result<()> {
    let traces = session
        .declare_subscriber(scope.key(leaf::TRACE))
        .await
        .map_err(|e| anyhow::anyhow!("failed to subscribe to traces: {e}"))?;
    let events = session
        .declare_subscriber(scope.key(leaf::EVENT))
        .await
        .map_err(|e| anyhow::anyhow!("failed to subscribe to events: {e}"))?;
    let logged = LogOnce::default();
    loop {
        tokio::select! {
            s = traces.recv_async() => {
                let Ok(sample) = s else { break };
                let Some((key, _)) = DeviceKey::parse(sample.key_expr().as_str()) else {
                    counters.bad_key.fetch_add(1, Ordering::Relaxed);
                    continue;
                };
                if !scope.serves(&key.site) {
                    continue;
                }
                match protocol::decode::<TraceFrame>(&sample.payload().to_bytes()) {
                    Ok(frame) if frame.device == key.device && consistent(&frame) => {
                        hub.record_frame(&key, frame.first_tick, frame.len() as u64);
                        hub.publish(&key, &LiveMessage::Frame(frame))
                    }
                    Ok(_) => {
                        counters.shape.fetch_add(1, Ordering::Relaxed);
                        logged.warn("inconsistent_frame", "a trace frame's device or column lengths do not match; dropped");
                    }
                    Err(e) => {
                        counters.count_decode_error(&e);
                        logged.warn(e.kind(), &format!("dropped an undecodable trace frame: {e}"));
                    }
                }
            }
            s = events.recv_async() => {
                let Ok(sample) = s else { break };
                let Some((key, _)) = DeviceKey::parse(sample.key_expr().as_str()) else {
                    counters.bad_key.fetch_add(1, Ordering::Relaxed);
                    continue;
                };
                if !scope.serves(&key.site) {
                    continue;
                }
                let bytes = sample.payload().to_bytes();
                let body = match protocol::decode::<protocol::Sealed>(&bytes) {
                    Ok(sealed) => match identity::open(
                        &sealed,
                        sample.key_expr().as_str(),
                        &protocol::sealed::device_name(&key.site, &key.device),
                        &trust.enrolled,
                    ) {
                        Ok(b) => b.to_vec(),
                        Err(e) => {
                            counters.bad_seal.fetch_add(1, Ordering::Relaxed);
                            logged.warn("event_seal", &format!("dropped an event: {e}"));
                            continue;
                        }
                    },
                    Err(e) => {
                        counters.count_decode_error(&e);
                        logged.warn(e.kind(), &format!("dropped an event that is not sealed: {e}"));
                        continue;
                    }
                };
                match protocol::decode::<Event>(&body) {
                    Ok(ev) if ev.device == key.device => hub.publish(&key, &LiveMessage::Event(ev)),
                    Ok(_) => {
                        counters.shape.fetch_add(1, Ordering::Relaxed);
                        logged.warn("event_device", "an event names another device than its key; dropped");
                    }
                    Err(e) => {
                        counters.count_decode_error(&e);
                        logged.warn(e.kind(), &format!("dropped an undecodable event: {e}"));
                    }
                }
            }
        }
    }
    Ok(())
}

/// All five columns of a frame have the same length.
fn consistent(f: &TraceFrame) -> bool {
    let n = f.angle_deg.len();
    [
        f.velocity_dps.len(),
        f.torque_desired_nm.len(),
        f.torque_user_nm.len(),
        f.torque_estimated_nm.len(),
    ]
    .iter()
    .all(|&m| m == n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{EventKind, SCHEMA_VERSION};

    fn event(tick: u64) -> LiveMessage {
        LiveMessage::Event(Event {
            v: SCHEMA_VERSION,
            device: "arm-1".into(),
            tick,
            kind: EventKind::Catch,
            trial_id: None,
            detail: None,
        })
    }

    #[tokio::test]
    async fn a_slow_client_loses_frames_and_is_told_how_many_while_a_fast_one_gets_all() {
        let hub = LiveHub::default();
        let key = DeviceKey::new("demo", "arm-1").unwrap();
        let mut fast = hub.subscribe(&key);
        let mut slow = hub.subscribe(&key);
        let total = CLIENT_BUFFER as u64 + 44;
        for tick in 0..total {
            hub.publish(&key, &event(tick));
            // The fast client keeps up.
            let got = fast.recv().await.unwrap();
            assert!(got.contains(&format!("\"tick\":{tick}")));
        }
        match slow.recv().await {
            Err(broadcast::error::RecvError::Lagged(n)) => assert_eq!(n, 44),
            other => panic!("expected a lag notice, got {other:?}"),
        }
        // After the notice the slow client continues with the oldest frame still held.
        let next = slow.recv().await.unwrap();
        assert!(next.contains("\"tick\":44"), "{next}");
    }

    #[test]
    fn messages_for_a_device_without_clients_are_not_serialised() {
        let hub = LiveHub::default();
        let key = DeviceKey::new("demo", "arm-1").unwrap();
        hub.publish(&key, &event(1));
        assert_eq!(hub.forwarded.load(Ordering::Relaxed), 0);
    }
}
