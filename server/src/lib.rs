//! The record of practice: people, sessions, trials, questionnaires and blind tests, with the
//! roles that scope them. `startup` wires the pieces; `api` is the HTTP edge, `auth` the
//! sessions and the actor, `db` every SQL statement, `ingest` the zenoh side.

pub mod analytics;
pub mod assessment;
pub mod api;
pub mod auth;
pub mod clock;
pub mod curriculum;
pub mod db;
pub mod domain;
pub mod export;
pub mod link;
pub mod seed;
pub mod settings;
pub mod startup;
pub mod state;
pub mod telemetry;
