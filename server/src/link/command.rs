//! Commands to devices. The server drives a gateway through its `cmd` queryable
//! (`nmt/v1/{site}/{device}/cmd`, a CBOR `CommandEnvelope` in, a `CommandReply` out). The
//! [`DeviceLink`] trait lets tests drive a recording fake instead of a gateway
//! (`testkit::RecordingLink`).

use futures::future::BoxFuture;
use protocol::keys::{DeviceKey, leaf};
use protocol::{Command, CommandEnvelope, CommandReply, SCHEMA_VERSION};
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

/// The real link: a zenoh query to the device's `cmd` queryable.
pub struct ZenohLink {
    session: zenoh::Session,
    timeout: Duration,
}

impl ZenohLink {
    pub fn new(session: zenoh::Session, timeout: Duration) -> Self {
        ZenohLink { session, timeout }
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
            let replies = self
                .session
                .get(device.key(leaf::CMD))
                .payload(protocol::encode(&envelope))
                .timeout(self.timeout)
                .await
                .map_err(|e| LinkError::Zenoh(e.to_string()))?;
            let name = format!("{}/{}", device.site, device.device);
            // The first reply decides: a device answers its own `cmd` once.
            if let Ok(reply) = replies.recv_async().await {
                match reply.result() {
                    Ok(sample) => {
                        let bytes = sample.payload().to_bytes();
                        let reply: CommandReply =
                            protocol::decode(&bytes).map_err(|e| LinkError::BadReply {
                                device: name.clone(),
                                detail: e.to_string(),
                            })?;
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
