//! The dashboard's entry point: mounts the leptos app into the page's body.
//!
//! Built for the browser by `cargo xtask web` (wasm32-unknown-unknown, then wasm-bindgen; the
//! bundle lands in `web/dist/` and the server serves it). On the host this binary does
//! nothing: it exists so that `cargo clippy --workspace --all-targets` and `cargo test -p web`
//! build; the app itself lives in the library (`web/src/lib.rs`).

fn main() {
    #[cfg(target_arch = "wasm32")]
    web::start();
}
