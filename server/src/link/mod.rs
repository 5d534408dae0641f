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
mod live;
mod presence;
mod trials;

pub(crate) use command::{DeviceLink, DisabledLink, LinkError, ZenohLink};
pub use counters::IngestCounters;
pub(crate) use live::{LiveHub, TraceStats};
pub(crate) use presence::Presence;
pub(crate) use trials::TrialCounters;
#[cfg(feature = "testkit")]
pub(crate) use trials::offer_trial;

use sqlx::SqlitePool;
use std::sync::Arc;
use std::time::Duration;

/// Opens the server's zenoh peer: listening on `listen`, connecting to `connect`, with
/// multicast scouting off (endpoints are always explicit).
pub(crate) async fn open_session(
    listen: &str,
    connect: &[String],
) -> anyhow::Result<zenoh::Session> {
    let listen_list = if listen.is_empty() {
        Vec::new()
    } else {
        vec![listen.to_owned()]
    };
    bus::BusSettings::peer(connect.to_vec(), listen_list)
        .open()
        .await
        .map_err(|e| anyhow::anyhow!("{e} (listen {listen})"))
}

/// Starts the liveliness follower, the live fan-out and the trial queryable on `session`;
/// each runs until the session closes, and an error ends only that task (logged).
pub(crate) fn spawn_tasks(
    session: &zenoh::Session,
    db: &SqlitePool,
    presence: &Presence,
    live: &LiveHub,
    trials: &Arc<TrialCounters>,
    device_timeout: Duration,
) {
    let (s, d, p) = (session.clone(), db.clone(), presence.clone());
    tokio::spawn(async move {
        if let Err(e) = presence::run(s, d, p, device_timeout).await {
            tracing::error!(error = ?e, "the zenoh ingest stopped");
        }
    });
    let (s, h, c) = (session.clone(), live.clone(), presence.counters.clone());
    tokio::spawn(async move {
        if let Err(e) = live::run(s, h, c).await {
            tracing::error!(error = ?e, "the live fan-out stopped");
        }
    });
    let (s, d, c, t) = (
        session.clone(),
        db.clone(),
        presence.counters.clone(),
        trials.clone(),
    );
    tokio::spawn(async move {
        if let Err(e) = trials::run(s, d, c, t).await {
            tracing::error!(error = ?e, "the trial ingest stopped");
        }
    });
}
