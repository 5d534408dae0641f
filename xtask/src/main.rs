//! `cargo xtask` — the project's automation, in Rust so that it runs wherever cargo does.
//!
//! - `cargo xtask web`  — builds the leptos app for wasm32 and writes `web/dist/`.
//! - `cargo xtask demo` — builds everything and runs server + two simulated trainers.
//! - `cargo xtask test` — installs what the tests need, then runs every check and test.
//! - `cargo xtask structure` — lines per crate, the largest files, `pub` items, module cycles.
//!
//! Each step says what it is doing on stderr, prefixed with `xtask:`.

mod demo;
mod python;
mod run;
mod structure;
mod test;
mod web;

use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "xtask", about = "Build, demo and test the trainer platform")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Build the wasm web bundle into web/dist/.
    Web(web::WebArgs),
    /// Start the whole system on its embedded defaults (server, SQLite, two simulated trainers).
    Demo(demo::DemoArgs),
    /// Run every check and test the project has (what CI runs).
    Test(test::TestArgs),
    /// Print the workspace's shape: lines per crate, largest files, `pub` items, module cycles.
    Structure(structure::StructureArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Cmd::Web(args) => web::build(&args).map(|_| ()),
        Cmd::Demo(args) => demo::run(&args),
        Cmd::Test(args) => test::run(&args),
        Cmd::Structure(args) => structure::run(&args),
    }
}

/// The workspace root (the parent of this crate's manifest directory).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives one level below the workspace root")
        .to_path_buf()
}

/// Where cargo puts build output: `CARGO_TARGET_DIR` if set, else `<root>/target`.
pub fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .map(|p| {
            if p.is_absolute() {
                p
            } else {
                workspace_root().join(p)
            }
        })
        .unwrap_or_else(|| workspace_root().join("target"))
}

/// Prints a progress line for people watching.
pub fn say(msg: impl std::fmt::Display) {
    eprintln!("xtask: {msg}");
}
