//! Delivering spooled trials to the server, exactly once.
//!
//! The loop takes the oldest spooled records, offers each with a zenoh query on the device's
//! `trial` key (the record is the payload), and deletes a record only when the server replies
//! `stored: true`. No reply, a refusal or an error leaves it spooled and backs off
//! exponentially (0.5 s doubling to 30 s); a new record, or a server coming back, wakes the
//! loop early. The server's insert is idempotent, so a record offered twice is stored once.

use super::spool::Spool;
use identity::Signer;
use protocol::{Sealed, TrialAck};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio::sync::Notify;

/// Delivery figures, for logs and the state queryable.
#[derive(Debug, Default)]
pub(super) struct DeliveryStats {
    pub delivered: AtomicU64,
    pub failed_attempts: AtomicU64,
    pub dead_lettered: AtomicU64,
}

pub(super) struct Backoff {
    current: Duration,
    min: Duration,
    max: Duration,
}

impl Backoff {
    pub(super) fn new(min: Duration, max: Duration) -> Self {
        Backoff {
            current: min,
            min,
            max,
        }
    }
    /// The wait after a failure; each failure doubles it up to the maximum.
    pub(super) fn fail(&mut self) -> Duration {
        let d = self.current;
        self.current = (self.current * 2).min(self.max);
        d
    }
    pub(super) fn reset(&mut self) {
        self.current = self.min;
    }
}

/// How offers are sealed and acks checked: the device's signer and its server's key.
#[derive(Clone)]
pub(super) struct Sealing {
    pub signer: Signer,
    pub server_name: String,
    pub server_key: ed25519_dalek::VerifyingKey,
}

/// The one key a gateway believes: its server's.
impl identity::Keyring for Sealing {
    fn key_of(&self, signer: &str) -> Result<ed25519_dalek::VerifyingKey, identity::SealError> {
        if signer == self.server_name {
            Ok(self.server_key)
        } else {
            Err(identity::SealError::UnknownSigner(signer.to_owned()))
        }
    }
}

impl Sealing {
    /// The body of a message its server sealed for `key`.
    pub(super) fn open_from_server<'a>(
        &self,
        sealed: &'a Sealed,
        key: &str,
    ) -> Result<&'a [u8], identity::SealError> {
        identity::open(sealed, key, &self.server_name, self)
    }

    /// `body` sealed for `key`, answering the request with `nonce` when there is one.
    pub(super) fn seal_reply(
        &self,
        key: &str,
        body: Vec<u8>,
        nonce: Option<uuid::Uuid>,
    ) -> Vec<u8> {
        let sealed = match nonce {
            Some(n) => self.signer.seal_with_nonce(key, body, n),
            None => self.signer.seal(key, body),
        };
        protocol::encode(&sealed)
    }
}

pub(super) async fn run(
    session: zenoh::Session,
    sealing: Option<Sealing>,
    key: String,
    spool: Spool,
    wake: Arc<Notify>,
    stats: Arc<DeliveryStats>,
    reply_timeout: Duration,
) {
    let mut backoff = Backoff::new(Duration::from_millis(500), Duration::from_secs(30));
    loop {
        let batch = match spool.pending(16).await {
            Ok(b) => b,
            Err(e) => {
                tracing::error!(error = ?e, "cannot read the spool");
                tokio::time::sleep(backoff.fail()).await;
                continue;
            }
        };
        if batch.is_empty() {
            backoff.reset();
            wake.notified().await;
            continue;
        }
        let mut failed = false;
        for item in batch {
            match offer(
                &session,
                sealing.as_ref(),
                &key,
                &item.payload,
                reply_timeout,
            )
            .await
            {
                Ok(ack) if ack.stored && ack.trial_id == item.trial_id => {
                    if let Err(e) = spool.remove(item.trial_id).await {
                        tracing::error!(error = ?e, "delivered but could not unspool");
                        failed = true;
                        break;
                    }
                    stats.delivered.fetch_add(1, Ordering::Relaxed);
                    tracing::info!(trial = %item.trial_id, "trial delivered");
                }
                Ok(ack)
                    if ack.permanent
                        && !ack.stored
                        && (ack.trial_id == item.trial_id || ack.trial_id.is_nil()) =>
                {
                    // Refused for good: out of the way of the trials behind it, kept with why.
                    let reason = ack.reason.unwrap_or_else(|| "refused".into());
                    tracing::error!(trial = %item.trial_id, %reason, "the server refused the trial for good; moved to the dead letters (`gateway spool list`)");
                    if let Err(e) = spool.bury(item.trial_id, &reason).await {
                        tracing::error!(error = ?e, "cannot move a refused trial to the dead letters");
                        failed = true;
                        break;
                    }
                    stats.dead_lettered.fetch_add(1, Ordering::Relaxed);
                }
                Ok(ack) => {
                    tracing::warn!(trial = %item.trial_id, reason = ?ack.reason, "server did not store the trial; will retry");
                    failed = true;
                }
                Err(e) => {
                    tracing::debug!(trial = %item.trial_id, "trial offer failed: {e}");
                    failed = true;
                }
            }
            if failed {
                stats.failed_attempts.fetch_add(1, Ordering::Relaxed);
                let _ = spool.record_attempt(item.trial_id).await;
                break;
            }
        }
        if failed {
            let wait = backoff.fail();
            // A new trial does not cut a back-off short: the server is what we wait for.
            tokio::time::sleep(wait).await;
        } else {
            backoff.reset();
        }
    }
}

async fn offer(
    session: &zenoh::Session,
    sealing: Option<&Sealing>,
    key: &str,
    payload: &[u8],
    timeout: Duration,
) -> anyhow::Result<TrialAck> {
    let payload = match sealing {
        Some(s) => protocol::encode(&s.signer.seal(key, payload.to_vec())),
        None => payload.to_vec(),
    };
    let replies = session
        .get(key)
        .payload(payload)
        .timeout(timeout)
        .await
        .map_err(|e| anyhow::anyhow!("query failed: {e}"))?;
    match replies.recv_async().await {
        Ok(reply) => match reply.result() {
            Ok(sample) => {
                let bytes = sample.payload().to_bytes();
                match sealing {
                    // Only the authenticated server's ack may unspool a record.
                    Some(s) => {
                        let sealed: Sealed = protocol::decode(&bytes)?;
                        let body = s
                            .open_from_server(&sealed, key)
                            .map_err(|e| anyhow::anyhow!("ack not from our server: {e}"))?;
                        Ok(protocol::decode(body)?)
                    }
                    None => Ok(protocol::decode(&bytes)?),
                }
            }
            Err(err) => anyhow::bail!(
                "server replied with an error: {}",
                String::from_utf8_lossy(&err.payload().to_bytes())
            ),
        },
        Err(_) => anyhow::bail!("no reply within {timeout:?} (server down or unreachable)"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{SCHEMA_VERSION, TrialRecord};
    use uuid::Uuid;

    fn record(i: u64) -> TrialRecord {
        let mut r = super::super::spool::test_record();
        (r.first_tick, r.last_tick, r.sample_count) = (i, i, 1);
        r
    }

    /// A real spool and real zenoh sessions on loopback; the answering side refuses the first
    /// record for good, as the server does a record signed by a revoked key, and stores the
    /// rest.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_refused_record_at_the_head_does_not_hold_up_the_other_99() {
        let dir = tempfile::tempdir().unwrap();
        let spool = Spool::open(&dir.path().join("spool.sqlite")).await.unwrap();
        let records: Vec<TrialRecord> = (0..100).map(record).collect();
        for r in &records {
            spool.put(r).await.unwrap();
        }
        let poison = records[0].trial_id;
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let mut server = bus::BusSettings::peer(vec![], vec![endpoint.clone()]);
        server.insecure_loopback = true;
        let server = server.open().await.unwrap();
        let stored = Arc::new(std::sync::Mutex::new(Vec::<Uuid>::new()));
        let seen = stored.clone();
        let _q = server
            .declare_queryable("nmt/v1/demo/arm-1/trial")
            .callback(move |q| {
                let seen = seen.clone();
                tokio::spawn(async move {
                    let bytes = q
                        .payload()
                        .map(|p| p.to_bytes().into_owned())
                        .unwrap_or_default();
                    let r: TrialRecord = protocol::decode(&bytes).unwrap();
                    let ack = if r.trial_id == poison {
                        TrialAck {
                            v: SCHEMA_VERSION,
                            trial_id: r.trial_id,
                            stored: false,
                            reason: Some("`demo/arm-1` was revoked".into()),
                            permanent: true,
                        }
                    } else {
                        seen.lock().unwrap().push(r.trial_id);
                        TrialAck {
                            v: SCHEMA_VERSION,
                            trial_id: r.trial_id,
                            stored: true,
                            reason: None,
                            permanent: false,
                        }
                    };
                    let _ = q.reply(q.key_expr().clone(), protocol::encode(&ack)).await;
                });
            })
            .await
            .unwrap();
        let mut gw = bus::BusSettings::peer(vec![endpoint], vec![]);
        gw.insecure_loopback = true;
        let gw = gw.open().await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        let wake = Arc::new(Notify::new());
        let stats = Arc::new(DeliveryStats::default());
        let task = tokio::spawn(run(
            gw,
            None,
            "nmt/v1/demo/arm-1/trial".into(),
            spool.clone(),
            wake.clone(),
            stats.clone(),
            Duration::from_secs(5),
        ));
        wake.notify_one();
        for _ in 0..200 {
            if spool.count().await.unwrap() == 0 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        task.abort();
        assert_eq!(spool.count().await.unwrap(), 0, "the queue drained");
        let mut got = stored.lock().unwrap().clone();
        got.sort();
        got.dedup();
        let want: Vec<Uuid> = records[1..].iter().map(|r| r.trial_id).collect();
        assert_eq!(got, want, "the other 99 were delivered");
        let dead = spool.dead_letters().await.unwrap();
        assert_eq!(dead.len(), 1);
        assert_eq!(dead[0].trial_id, poison.to_string());
        assert!(dead[0].reason.contains("revoked"), "{}", dead[0].reason);
        assert_eq!(stats.dead_lettered.load(Ordering::Relaxed), 1);
    }

    #[test]
    fn backoff_doubles_to_its_cap_and_resets() {
        let mut b = Backoff::new(Duration::from_millis(500), Duration::from_secs(30));
        let waits: Vec<_> = (0..9).map(|_| b.fail().as_millis()).collect();
        assert_eq!(
            waits,
            vec![500, 1000, 2000, 4000, 8000, 16000, 30000, 30000, 30000]
        );
        b.reset();
        assert_eq!(b.fail().as_millis(), 500);
    }
}
