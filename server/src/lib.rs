//! The record of practice: people, sessions, trials, questionnaires and blind tests, with the
//! roles that scope them. The surface is what `main.rs` needs: [`Settings`], the
//! [`Application`] they build, [`init_telemetry`], and [`run_command`] for `server device ...`; `testkit` (feature `testkit`) adds
//! what the tests and benches build their worlds with.
//!
//! Inside, dependencies go one way: `api` (the HTTP edge, with its middleware) uses
//! everything below it; `state` holds the pools and the zenoh side's handles; `link` (the
//! zenoh side) stores through `db`; `db` (every SQL statement, and the read `Scope`) uses the
//! pure rooms `analytics`, `assessment`, `curriculum`, `domain` and `auth`'s types.
#![forbid(unsafe_code)]

mod analytics;
mod api;
mod assessment;
mod auth;
mod clock;
mod curriculum;
mod datasets;
mod db;
mod device_cli;
mod domain;
mod export;
mod link;
mod pki;
mod seed;
mod settings;
mod startup;
mod state;
mod telemetry;
#[cfg(feature = "testkit")]
pub mod testkit;
mod trial_summary;

pub use device_cli::{
    AdminCommand, AuditCommand, DeviceCommand, ServerCommand, run as run_command,
};
pub use settings::Settings;
pub use startup::Application;
pub use telemetry::init as init_telemetry;
