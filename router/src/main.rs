//! `router --config FILE`: a zenoh router on a site's (or a study aggregator's) json5 file.
//!
//! The stock `zenohd -c FILE` runs the same file; this program exists because no prebuilt
//! `zenohd` can be installed here, and it holds the file to the bus's rules first
//! (`bus::router_config`: TLS with mutual authentication, access control default-deny, no
//! multicast scouting, the message-size limit) instead of running whatever it is given.

#![forbid(unsafe_code)]

use anyhow::Context;
use clap::Parser;
use std::path::PathBuf;
use tokio::signal::unix::{SignalKind, signal};

#[derive(Debug, Parser)]
#[command(
    version,
    about = "A zenoh router on a json5 file written by `server router config`"
)]
struct Args {
    /// The router's json5 configuration.
    #[arg(long, env = "NMT_ROUTER_CONFIG")]
    config: PathBuf,
    /// Allow plain TCP endpoints on 127.0.0.0/8 and no access control (development).
    #[arg(long, env = "NMT_INSECURE_LOOPBACK")]
    insecure_loopback: bool,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("failed to start the async runtime")?;
    runtime.block_on(async move {
        let session = bus::open_router(&args.config, args.insecure_loopback)
            .await
            .with_context(|| format!("failed to start the router on {}", args.config.display()))?;
        tracing::info!(config = %args.config.display(), zid = %session.zid(), "router listening");
        let mut term = signal(SignalKind::terminate()).context("failed to watch SIGTERM")?;
        let mut int = signal(SignalKind::interrupt()).context("failed to watch SIGINT")?;
        tokio::select! {
            _ = term.recv() => {}
            _ = int.recv() => {}
        }
        tracing::info!("router stopping");
        session
            .close()
            .await
            .map_err(|e| anyhow::anyhow!("failed to close the router: {e}"))?;
        Ok(())
    })
}
