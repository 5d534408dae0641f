//! The trainer platform's server: REST API, sessions, SQLite storage, zenoh ingest, web app.
//!
//! Run with `cargo run -p server --release -- [--port 8080] [--data-dir ./data]
//! [--zenoh-listen tls/127.0.0.1:7447] [--seed-demo]`, or `server device enroll|revoke|list`; every flag is also an `NMT_…`
//! environment variable (see `--help`). Stops cleanly on SIGINT or SIGTERM.

use anyhow::Context;
use clap::Parser;
use server::Application;
use server::Settings;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    map_large_buffers();
    server::init_telemetry();
    let settings = Settings::parse();
    if let Some(command) = settings.command {
        return server::run_command(command).await;
    }
    let app = Application::build(settings)
        .await
        .context("failed to start the server")?;
    tracing::info!(port = app.port(), "server listening");
    app.run_until_stopped().await
}

/// Large buffers (a trace inflated to check it, up to `protocol::MAX_TRACE_BYTES`; a dataset
/// upload; an export) get pages of their own, mapped and unmapped with them, instead of being
/// carved from glibc's arenas. glibc's default raises its mmap threshold to the size of the
/// last large buffer freed, after which such buffers grow by copying inside an arena (the old
/// and the new one both resident) and stay with the process when freed: a flood of hostile
/// offers then costs the server far more than the two traces it inflates at a time. Measured
/// (`tests/tests/bombs.rs`, six 4 GiB zstd bombs, three runs): peak 176-183 MiB and 120-132 MiB
/// still held afterwards with glibc's default; with this, 104-107 MiB and 39-40 MiB.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn map_large_buffers() {
    // SAFETY: mallopt takes two integers and changes only the allocator's tuning; it is
    // called before the server allocates anything large.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
    }
}
