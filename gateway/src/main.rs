//! `gateway` — runs one trainer: the 1 kHz haptic loop, its safety supervisor, and the zenoh
//! link to the server.
//!
//! Run `cargo run -p gateway --release -- --help` for the subcommands (`run`, `simulate`,
//! `ablation`, `bench`); `../shared/contract.md` documents them.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "gateway", version, about = "Trainer gateway: 1 kHz haptic loop + zenoh link")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a gateway on a (simulated) trainer, publishing over zenoh.
    Run(gateway::link::RunArgs),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Cmd::Run(args) => gateway::link::run(args),
    }
}
