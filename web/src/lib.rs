//! The leptos dashboard: pages by user role, one HTTP client module, and a canvas plotting
//! module for live haptic traces.
//!
//! The crate is the library of one binary: its surface is [`start`], which mounts the app;
//! everything else is crate-private. Wire and REST types come from `protocol` (`protocol::api`
//! holds the bodies). Everything compiles on the host too (it just never runs there), so host
//! clippy sees the whole app and the plotting logic's unit tests run with a plain
//! `cargo test -p web`.

#![forbid(unsafe_code)]

mod api;
mod app;
mod auth;
mod components;
mod pages;
mod plot;
mod time;

/// Mounts the app into `<body>`. Called by `main` in the browser.
pub fn start() {
    leptos::mount::mount_to_body(app::App);
}
