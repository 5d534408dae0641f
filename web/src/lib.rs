//! The leptos dashboard: pages by user role, one HTTP client module, and a canvas plotting
//! module for live haptic traces.
//!
//! Wire types come from `protocol`; the HTTP-only bodies that `protocol` does not hold yet
//! live in [`api::bodies`] until they move there. Everything compiles on the host too (it
//! just never runs there), so host clippy sees the whole app and the plotting logic's unit
//! tests run with a plain `cargo test -p web`.

pub mod api;
pub mod app;
pub mod auth;
pub mod components;
pub mod pages;
pub mod plot;
pub mod time;

/// Mounts the app into `<body>`. Called by `main` in the browser.
pub fn start() {
    leptos::mount::mount_to_body(app::App);
}
