//! API integration tests: each test spawns the server on port 0 with a fresh SQLite file.

mod auth;
mod devices;
mod errors;
mod health;
mod helpers;
mod ingest;
mod web;
