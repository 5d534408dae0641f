//! The server's zenoh side: one peer session and what runs on it.
//!
//! - `presence`: follows device liveliness and asks each new device what it is;
//! - `trials`: the `nmt/v1/*/*/trial` queryable that stores offered trial records once;
//! - `live`: trace and event fan-out to WebSocket clients, per device;
//! - `command`: commands to a device's `cmd` queryable (the [`DeviceLink`] the API calls);
//! - `counters`: what was dropped, by cause;
//! - `fed`: the federation outbox's delivery to central (issue 16).
//!
//! Nothing here knows of HTTP or the application state: the API reads the handles
//! ([`Presence`], [`LiveHub`], [`TrialCounters`]) that `startup` creates and passes in.

mod command;
mod counters;
mod enrolled;
mod fed;
mod live;
mod presence;
mod session;
mod trials;

pub(crate) use command::{DeviceLink, DisabledLink, LinkError, ZenohLink};
#[cfg(feature = "testkit")]
pub use counters::IngestCounters;
pub(crate) use enrolled::{Enrolled, SiteScope};
pub(crate) use fed::{Central, FedStats};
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
/// access policy of the devices enrolled at the served sites, multicast scouting off. With
/// `federation` (central's hub and the trust bundle holding the site CA and the federation's
/// authority), the policy also lets the server offer its site's study records to central.
pub(crate) fn bus_settings(
    settings: &crate::settings::Settings,
    own: Option<&identity::Credentials>,
    scope: &SiteScope,
    enrolled: &Enrolled,
    federation: Option<(&str, Option<&std::path::Path>)>,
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
        let ca = federation
            .and_then(|(_, bundle)| bundle)
            .map_or_else(|| own.ca_path(), std::path::Path::to_path_buf);
        bus.tls = Some(bus::Tls {
            ca,
            cert: own.cert_path(),
            key: own.key_path(),
        });
        // `--insecure-loopback` (development, tests) admits plain-TCP peers, which carry no
        // certificate name for a policy to match; seals are still checked.
        if !settings.insecure_loopback {
            bus.access = Some(bus::access::AccessPolicy::Server {
                devices: enrolled.devices(scope),
                central: federation.map(|(hub, _)| bus::access::CentralPeer {
                    hub: hub.to_owned(),
                    site: own.role.site().to_owned(),
                }),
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

/// Starts the federation outbox's delivery to central for `site`, on whatever session `cell`
/// holds at each round (it is reopened when the enrolments change).
pub(crate) fn spawn_federation(
    cell: &SessionCell,
    site: String,
    signer: identity::Signer,
    central: Central,
    db: &SqlitePool,
    stats: &Arc<FedStats>,
) {
    tokio::spawn(fed::run(
        cell.clone(),
        site,
        signer,
        central,
        db.clone(),
        stats.clone(),
        Duration::from_secs(10),
    ));
}
