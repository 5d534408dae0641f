//! API integration tests: each test spawns the server on port 0 with a fresh SQLite file.

mod analytics;
mod auth;
mod authz;
mod bad_input;
mod curriculum;
mod datasets;
mod devices;
mod errors;
mod federation;
mod fixture;
mod hardening;
mod health;
mod helpers;
mod ingest;
mod leaks;
mod ops;
mod pseudonyms;
mod studies;
mod testrun;
mod trials;
mod walk;
mod web;
