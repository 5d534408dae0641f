//! The server's zenoh side: one peer session and what runs on it.
//!
//! - `presence`: follows device liveliness and asks each new device what it is;
//! - `trials`: the `nmt/v1/*/*/trial` queryable that stores offered trial records once;
//! - `live`: trace and event fan-out to WebSocket clients, per device;
//! - `command`: commands to a device's `cmd` queryable (the [`DeviceLink`] the API calls);
//! - `counters`: what was dropped, by cause.
//!
//! Nothing here knows of HTTP or the application state: the API reads the handles
//! ([`Presence`], [`LiveHub`], [`TrialCounters`]) that `startup` creates and passes in.

mod command;
mod counters;
mod enrolled;
mod live;
mod presence;
mod session;
mod trials;

pub(crate) use command::{DeviceLink, DisabledLink, LinkError, ZenohLink};
#[cfg(feature = "testkit")]
pub use counters::IngestCounters;
pub(crate) use enrolled::{Enrolled, SiteScope};
pub(crate) use live::{LiveHub, TraceStats};
pub(crate) use presence::Presence;
pub(crate) use session::{SessionCell, Tasks, start as start_session};
#[cfg(feature = "testkit")]
pub(crate) use trials::offer_trial;
pub(crate) use trials::{TrialCounters, Trust};

use sqlx::SqlitePool;
use std::sync::Arc;
use std::time::Duration;

/// Opens the server's zenoh peer: listening on `settings.zenoh_listen` with the home site's
/// certificate (mutual TLS on the site CA), connecting to `settings.zenoh_connect`, with the
/// access policy of the devices enrolled at the served sites, multicast scouting off.
pub(crate) fn bus_settings(
    settings: &crate::settings::Settings,
    own: Option<&identity::Credentials>,
    scope: &SiteScope,
    enrolled: &Enrolled,
) -> bus::BusSettings {
    let listen = if settings.zenoh_listen.is_empty() {
        Vec::new()
    } else {
        vec![settings.zenoh_listen.clone()]
    };
    let mut bus = bus::BusSettings::peer(settings.zenoh_connect.clone(), listen);
    bus.insecure_loopback = settings.insecure_loopback;
    bus.config_file = settings.zenoh_config.clone();
    if let Some(own) = own {
        bus.tls = Some(bus::Tls {
            ca: own.ca_path(),
            cert: own.cert_path(),
            key: own.key_path(),
        });
        // `--insecure-loopback` (development, tests) admits plain-TCP peers, which carry no
        // certificate name for a policy to match; seals are still checked.
        if !settings.insecure_loopback {
            bus.access = Some(bus::access::AccessPolicy::Server {
                devices: enrolled.devices(scope),
            });
        }
    }
    bus
}

pub(crate) async fn open_session(bus: &bus::BusSettings) -> anyhow::Result<zenoh::Session> {
    bus.open()
        .await
        .map_err(|e| anyhow::anyhow!("{e} (listen {})", bus.listen.join(",")))
}

/// Starts the liveliness follower, the live fan-out and the trial queryable on `session`;
/// each runs until the session closes, and an error ends only that task (logged).
#[allow(clippy::too_many_arguments)]
pub(crate) fn spawn_tasks(
    session: &zenoh::Session,
    scope: &SiteScope,
    trust: &trials::Trust,
    db: &SqlitePool,
    presence: &Presence,
    live: &LiveHub,
    trials: &Arc<TrialCounters>,
    device_timeout: Duration,
    trial_sync: crate::db::trials::TrialSync,
) {
    let (s, d, p, k, tr) = (
        session.clone(),
        db.clone(),
        presence.clone(),
        scope.clone(),
        trust.clone(),
    );
    tokio::spawn(async move {
        if let Err(e) = presence::run(s, k, tr, d, p, device_timeout).await {
            tracing::error!(error = ?e, "the zenoh ingest stopped");
        }
    });
    let (s, h, c, k, tr) = (
        session.clone(),
        live.clone(),
        presence.counters.clone(),
        scope.clone(),
        trust.clone(),
    );
    tokio::spawn(async move {
        if let Err(e) = live::run(s, k, tr, h, c).await {
            tracing::error!(error = ?e, "the live fan-out stopped");
        }
    });
    let (s, d, c, t, k, tr) = (
        session.clone(),
        db.clone(),
        presence.counters.clone(),
        trials.clone(),
        scope.clone(),
        trust.clone(),
    );
    tokio::spawn(async move {
        if let Err(e) = trials::run(s, k, tr, d, c, t, trial_sync).await {
            tracing::error!(error = ?e, "the trial ingest stopped");
        }
    });
}
