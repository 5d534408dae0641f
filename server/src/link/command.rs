//! Commands to devices. The server drives a gateway through its `cmd` queryable
//! (`nmt/v1/{site}/{device}/cmd`, a CBOR `CommandEnvelope` in, a `CommandReply` out). The
//! [`DeviceLink`] trait lets tests drive a recording fake instead of a gateway
//! (`testkit::RecordingLink`).

use futures::future::BoxFuture;
use protocol::keys::{DeviceKey, leaf};
use protocol::sealed::device_name;
use protocol::{Command, CommandEnvelope, CommandReply, SCHEMA_VERSION, Sealed};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("the server runs without zenoh, so it cannot reach devices")]
    Disabled,
    #[error("device {0} did not answer in time")]
    NoReply(String),
    #[error("device {device} refused the command: {reason}")]
    Refused { device: String, reason: String },
    #[error("device {device} sent a reply that could not be decoded: {detail}")]
    BadReply { device: String, detail: String },
    #[error("zenoh failed: {0}")]
    Zenoh(String),
}

/// Sends one command to one device and waits for its acknowledgement.
pub trait DeviceLink: Send + Sync + 'static {
    fn send<'a>(
        &'a self,
        device: &'a DeviceKey,
        command: Command,
    ) -> BoxFuture<'a, Result<CommandReply, LinkError>>;
}

/// The real link: a zenoh query to the device's `cmd` queryable. The command is sealed with
/// the server's key (the gateway acts only on its server's seal, once: a nonce and a time
/// window stop replays), and the reply is believed only when sealed by the device's enrolled
/// key for the same nonce.
pub struct ZenohLink {
    session: super::SessionCell,
    timeout: Duration,
    trust: super::Trust,
}

impl ZenohLink {
    pub fn new(session: super::SessionCell, timeout: Duration, trust: super::Trust) -> Self {
        ZenohLink {
            session,
            timeout,
            trust,
        }
    }
}

impl DeviceLink for ZenohLink {
    fn send<'a>(
        &'a self,
        device: &'a DeviceKey,
        command: Command,
    ) -> BoxFuture<'a, Result<CommandReply, LinkError>> {
        Box::pin(async move {
            let envelope = CommandEnvelope {
                v: SCHEMA_VERSION,
                command,
            };
            let key = device.key(leaf::CMD);
            let (payload, nonce) = match &self.trust.signer {
                Some(signer) => {
                    let sealed = signer.seal(&key, protocol::encode(&envelope));
                    let nonce = sealed.nonce;
                    (protocol::encode(&sealed), Some(nonce))
                }
                None => (protocol::encode(&envelope), None),
            };
            let replies = self
                .session
                .current()
                .get(&key)
                .payload(payload)
                .timeout(self.timeout)
                .await
                .map_err(|e| LinkError::Zenoh(e.to_string()))?;
            let name = format!("{}/{}", device.site, device.device);
            // The first reply decides: a device answers its own `cmd` once.
            if let Ok(reply) = replies.recv_async().await {
                match reply.result() {
                    Ok(sample) => {
                        let bytes = sample.payload().to_bytes();
                        let bad = |detail: String| LinkError::BadReply {
                            device: name.clone(),
                            detail,
                        };
                        let reply: CommandReply = match nonce {
                            Some(nonce) => {
                                let sealed: Sealed =
                                    protocol::decode(&bytes).map_err(|e| bad(e.to_string()))?;
                                let body = identity::open(
                                    &sealed,
                                    &key,
                                    &device_name(&device.site, &device.device),
                                    &self.trust.enrolled,
                                )
                                .map_err(|e| bad(format!("the reply's seal: {e}")))?;
                                if sealed.nonce != nonce {
                                    return Err(bad("the reply answers another command".into()));
                                }
                                protocol::decode(body).map_err(|e| bad(e.to_string()))?
                            }
                            None => protocol::decode(&bytes).map_err(|e| bad(e.to_string()))?,
                        };
                        if !reply.ok {
                            return Err(LinkError::Refused {
                                device: name,
                                reason: reply.reason.unwrap_or_else(|| "no reason given".into()),
                            });
                        }
                        return Ok(reply);
                    }
                    Err(e) => {
                        let detail = String::from_utf8_lossy(&e.payload().to_bytes()).into_owned();
                        return Err(LinkError::Refused {
                            device: name,
                            reason: detail,
                        });
                    }
                }
            }
            Err(LinkError::NoReply(name))
        })
    }
}

/// Used when the server runs with `--no-zenoh`.
pub struct DisabledLink;

impl DeviceLink for DisabledLink {
    fn send<'a>(
        &'a self,
        _device: &'a DeviceKey,
        _command: Command,
    ) -> BoxFuture<'a, Result<CommandReply, LinkError>> {
        Box::pin(async { Err(LinkError::Disabled) })
    }
}
