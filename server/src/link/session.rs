//! The server's zenoh session, reopened with a new access policy when the enrolled devices
//! change: zenoh reads `access_control` only when a session opens, so enrolling a device, or
//! revoking one, takes effect at the link within a few seconds, without a restart.
//!
//! Reopening closes the old session (its tasks end with it), opens the new one on the same
//! endpoints and starts the tasks again. Gateways reconnect by themselves, and whatever was in
//! flight is offered again from their spools, so nothing is lost; live viewers see a gap of
//! about a second.

use super::{Enrolled, LiveHub, Presence, SiteScope, TrialCounters, Trust};
use sqlx::SqlitePool;
use std::sync::{Arc, RwLock};
use std::time::Duration;

/// The session in use now; clone it for each use, never hold it across a reopen.
#[derive(Clone)]
pub(crate) struct SessionCell {
    inner: Arc<RwLock<zenoh::Session>>,
}

impl SessionCell {
    pub(crate) fn current(&self) -> zenoh::Session {
        self.inner.read().unwrap_or_else(|p| p.into_inner()).clone()
    }

    fn replace(&self, session: zenoh::Session) {
        *self.inner.write().unwrap_or_else(|p| p.into_inner()) = session;
    }
}

/// What the tasks on a session need, to start them again on a new one.
#[derive(Clone)]
pub(crate) struct Tasks {
    pub scope: SiteScope,
    pub trust: Trust,
    pub db: SqlitePool,
    pub presence: Presence,
    pub live: LiveHub,
    pub trials: Arc<TrialCounters>,
    pub device_timeout: Duration,
    pub trial_sync: crate::db::trials::TrialSync,
}

impl Tasks {
    fn spawn_on(&self, session: &zenoh::Session) {
        super::spawn_tasks(
            session,
            &self.scope,
            &self.trust,
            &self.db,
            &self.presence,
            &self.live,
            &self.trials,
            self.device_timeout,
            self.trial_sync,
        );
    }
}

/// Opens the session on `bus` (its policy from `enrolled` now), starts the tasks, and, when the
/// settings carry a policy, follows the enrolments.
pub(crate) async fn start(
    bus: bus::BusSettings,
    enrolled: Enrolled,
    tasks: Tasks,
) -> anyhow::Result<SessionCell> {
    let mut devices = enrolled.devices(&tasks.scope);
    let session = open(&bus, &devices).await?;
    tasks.spawn_on(&session);
    let cell = SessionCell {
        inner: Arc::new(RwLock::new(session)),
    };
    if bus.access.is_some() {
        let cell = cell.clone();
        tokio::spawn(async move {
            let mut every = tokio::time::interval(Duration::from_secs(2));
            loop {
                every.tick().await;
                let now = enrolled.devices(&tasks.scope);
                if now == devices {
                    continue;
                }
                tracing::info!(
                    before = devices.len(),
                    after = now.len(),
                    "the enrolled devices changed; reopening the zenoh session with the new access policy"
                );
                let old = cell.current();
                if let Err(e) = old.close().await {
                    tracing::warn!(error = %e, "failed to close the old zenoh session");
                }
                match reopen(&bus, &now).await {
                    Ok(session) => {
                        tasks.presence.all_gone();
                        tasks.spawn_on(&session);
                        cell.replace(session);
                        devices = now;
                    }
                    Err(e) => {
                        // Keep trying: without a session no trial arrives.
                        tracing::error!(error = %e, "cannot reopen the zenoh session; retrying");
                    }
                }
            }
        });
    }
    Ok(cell)
}

async fn open(
    bus: &bus::BusSettings,
    devices: &[(String, String)],
) -> anyhow::Result<zenoh::Session> {
    let mut bus = bus.clone();
    if let Some(bus::access::AccessPolicy::Server { central, .. }) = &bus.access {
        bus.access = Some(bus::access::AccessPolicy::Server {
            devices: devices.to_vec(),
            central: central.clone(),
        });
    }
    super::open_session(&bus).await
}

/// The listener's port may take a moment to be free after the close.
async fn reopen(
    bus: &bus::BusSettings,
    devices: &[(String, String)],
) -> anyhow::Result<zenoh::Session> {
    let mut last = None;
    for _ in 0..20 {
        match open(bus, devices).await {
            Ok(s) => return Ok(s),
            Err(e) => {
                last = Some(e);
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
        }
    }
    Err(last.unwrap_or_else(|| anyhow::anyhow!("no attempt made")))
}
