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
