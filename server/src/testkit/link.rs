//! A fake gateway: acknowledges every command and remembers it.

use crate::link::{DeviceLink, LinkError};
use futures::future::BoxFuture;
use protocol::keys::DeviceKey;
use protocol::{Command, CommandReply, SCHEMA_VERSION};
use std::sync::Mutex;

/// Acknowledges every command (a `StartTrial` with the trial id it asked for, or a fresh
/// one) and remembers each, in order.
#[derive(Default)]
pub struct RecordingLink {
    sent: Mutex<Vec<(DeviceKey, Command)>>,
}

impl RecordingLink {
    pub fn sent(&self) -> Vec<(DeviceKey, Command)> {
        self.sent.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

impl DeviceLink for RecordingLink {
    fn send<'a>(
        &'a self,
        device: &'a DeviceKey,
        command: Command,
    ) -> BoxFuture<'a, Result<CommandReply, LinkError>> {
        Box::pin(async move {
            let trial_id = match &command {
                Command::StartTrial { trial_id, .. } => {
                    Some(trial_id.unwrap_or_else(uuid::Uuid::now_v7))
                }
                _ => None,
            };
            self.sent
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push((device.clone(), command));
            Ok(CommandReply {
                v: SCHEMA_VERSION,
                ok: true,
                reason: None,
                trial_id,
            })
        })
    }
}
