//! `cargo xtask test`: every check and test the project has, in the order that fails fastest.
//! Installs what the tests need when it is missing (the wasm target; Debian's `chromium` and
//! `chromium-driver` for the browser tests; Debian's `postgresql` for the central store's
//! tests, which start servers of their own through `pgtest`; the PyPI tools of
//! `tests/python/requirements.txt` in `target/pyenv`) and says so.

use crate::run::{cargo, free_bytes, have, run_cmd};
use crate::{say, target_dir, web, workspace_root};
use anyhow::{Context, bail};
use clap::Args;
use std::process::Command;

#[derive(Debug, Clone, Args)]
pub struct TestArgs {
    /// Extra arguments passed to the test runner (e.g. a test name filter).
    #[arg(trailing_var_arg = true)]
    pub runner_args: Vec<String>,
}

pub fn run(args: &TestArgs) -> anyhow::Result<()> {
    let root = workspace_root();
    let started = std::time::Instant::now();

    say("step 1/6: making sure the test tools are installed");
    check_disk(&root);
    web::ensure_wasm_target()?;
    ensure_browser()?;
    ensure_postgres()?;
    let python = crate::python::ensure_tools(&root)?;

    say("step 2/6: formatting (cargo fmt --check)");
    run_cmd(cargo().current_dir(&root).args(["fmt", "--all", "--check"]))?;

    say(
        "step 2/6, continued: the module map has no dependency cycles (cargo xtask structure --check)",
    );
    crate::structure::run(&crate::structure::StructureArgs {
        root: Some(root.clone()),
        check: true,
        largest: 10,
    })?;

    say("step 3/6: lints (clippy -D warnings, host and wasm32)");
    run_cmd(cargo().current_dir(&root).args([
        "clippy",
        "--workspace",
        "--all-targets",
        "--",
        "-D",
        "warnings",
    ]))?;
    run_cmd(cargo().current_dir(&root).args([
        "clippy",
        "-p",
        "web",
        "--target",
        "wasm32-unknown-unknown",
        "--",
        "-D",
        "warnings",
    ]))?;

    say("step 4/6: the web bundle the browser tests load");
    web::build(&web::WebArgs { no_opt: false })?;

    say(
        "step 5/6: the server, gateway, router, central and sample binaries the end-to-end tests start",
    );
    run_cmd(cargo().current_dir(&root).args([
        "build", "-p", "server", "-p", "gateway", "-p", "router", "-p", "central", "-p", "sample",
    ]))?;

    say("step 6/6: all workspace tests");
    if have("cargo-nextest") && args.runner_args.is_empty() {
        // Before the main run, so that the runner's summary is the last thing printed.
        say("doc tests first (nextest does not run them)");
        run_cmd(
            cargo()
                .current_dir(&root)
                .args(["test", "--workspace", "--doc", "--quiet"]),
        )?;
    }
    let bin_dir = target_dir().join("debug");
    let dist = root.join("web").join("dist");
    let mut runner = if have("cargo-nextest") {
        let mut c = cargo();
        c.args(["nextest", "run", "--workspace", "--no-fail-fast"]);
        c
    } else {
        say("cargo-nextest not found; falling back to cargo test");
        let mut c = cargo();
        c.args(["test", "--workspace", "--no-fail-fast"]);
        c
    };
    runner
        .current_dir(&root)
        .env("NMT_BIN_DIR", &bin_dir)
        .env("NMT_WEB_DIST", &dist)
        .env("NMT_PYTHON", &python)
        // A failing end-to-end test's message and its programs' logs, not anyhow's
        // backtrace, are what a CI excerpt has room for (panics keep theirs).
        .env("RUST_LIB_BACKTRACE", "0")
        .args(&args.runner_args);
    run_cmd(&mut runner)?;
    say(format!(
        "all checks and tests passed in {:.0} s",
        started.elapsed().as_secs_f64()
    ));
    Ok(())
}

/// A cold build of everything the tests need (clippy's metadata, the debug binaries, the
/// test binaries, the wasm bundle) takes about this much of the target directory.
const COLD_BUILD_BYTES: u64 = 20 << 30;

/// Says how much disk is free, and warns when a cold build may not fit: running out of
/// space halfway through shows up as a confusing rustc I/O error.
fn check_disk(root: &std::path::Path) {
    let dir = if target_dir().exists() {
        target_dir()
    } else {
        root.to_path_buf()
    };
    let Some(free) = free_bytes(&dir) else {
        return;
    };
    let gib = |b: u64| b as f64 / f64::from(1u32 << 30);
    say(format!("{:.1} GiB free for {}", gib(free), dir.display()));
    if free < COLD_BUILD_BYTES {
        say(format!(
            "warning: a cold build needs about {:.0} GiB; if it fails with `No space left on device`, \
             free space or run `cargo clean`",
            gib(COLD_BUILD_BYTES)
        ));
    }
}

/// Chromium and ChromeDriver from Debian's packages, installed with apt-get when missing.
fn ensure_browser() -> anyhow::Result<()> {
    if have("chromium") && have("chromedriver") {
        return Ok(());
    }
    let root_user = unsafe_geteuid() == 0;
    if !root_user {
        bail!(
            "the browser tests need Debian's chromium and chromium-driver; install them with \
             `sudo apt-get install chromium chromium-driver` and run again"
        );
    }
    say("chromium or chromedriver missing; installing Debian's chromium and chromium-driver");
    run_cmd(Command::new("apt-get").args(["update", "-q"])).context("apt-get update failed")?;
    run_cmd(
        Command::new("apt-get")
            .env("DEBIAN_FRONTEND", "noninteractive")
            .args([
                "install",
                "-y",
                "-q",
                "--no-install-recommends",
                "chromium",
                "chromium-driver",
            ]),
    )
    .context("apt-get install chromium chromium-driver failed")?;
    if !(have("chromium") && have("chromedriver")) {
        bail!("chromium or chromedriver still missing after apt-get install");
    }
    Ok(())
}

/// Whether Debian's PostgreSQL server binaries are there (where `pgtest` looks for them).
fn have_postgres() -> bool {
    std::fs::read_dir("/usr/lib/postgresql")
        .into_iter()
        .flatten()
        .flatten()
        .any(|v| v.path().join("bin/initdb").is_file())
        || have("initdb")
        || std::env::var_os("NMT_PG_BIN").is_some()
}

/// PostgreSQL from Debian's package, installed with apt-get when missing: the central store's
/// tests `initdb` servers of their own (as an unprivileged user when run as root).
pub fn ensure_postgres() -> anyhow::Result<()> {
    if have_postgres() {
        return Ok(());
    }
    if unsafe_geteuid() != 0 {
        bail!(
            "the central store's tests need PostgreSQL; install it with \
             `sudo apt-get install postgresql` and run again"
        );
    }
    say(
        "PostgreSQL missing; installing Debian's postgresql (the tests start servers of their own)",
    );
    run_cmd(Command::new("apt-get").args(["update", "-q"])).context("apt-get update failed")?;
    run_cmd(
        Command::new("apt-get")
            .env("DEBIAN_FRONTEND", "noninteractive")
            .args([
                "install",
                "-y",
                "-q",
                "--no-install-recommends",
                "postgresql",
            ]),
    )
    .context("apt-get install postgresql failed")?;
    if !have_postgres() {
        bail!("PostgreSQL's initdb is still missing after apt-get install postgresql");
    }
    Ok(())
}

fn unsafe_geteuid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}
