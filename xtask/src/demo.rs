//! `cargo xtask demo`: the whole system on one machine with its embedded defaults — the server
//! on 127.0.0.1 with SQLite in the data dir, a simulated ankle trainer and a simulated arm
//! trainer connected to it over zenoh on loopback, the web UI, and the demo logins. Once the
//! trainers are online, the `sample` program makes the sample study in the background (first
//! start only: simulated trainees practise and take the research's tests on the trainers
//! through the API, so every page has real content). Ctrl-C stops the trainers (each finishes
//! its trial and flushes), then the server.

use crate::run::{cargo, run_cmd};
use crate::{say, target_dir, web, workspace_root};
use anyhow::{Context, bail};
use clap::Args;
use std::io::{Read, Write};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Args)]
pub struct DemoArgs {
    /// HTTP port of the server (loopback only).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// Where the SQLite database and the gateways' spools live.
    #[arg(long, default_value = "./data")]
    pub data_dir: PathBuf,
    /// TCP port of the server's zenoh listener (loopback only).
    #[arg(long, default_value_t = 7447)]
    pub zenoh_port: u16,
    /// Use debug builds (faster to compile, slower to run).
    #[arg(long)]
    pub debug: bool,
    /// Do not make the sample study (simulated trainees and their tests) on first start.
    #[arg(long)]
    pub no_sample: bool,
    /// Simulated trainees in the sample study.
    #[arg(long, default_value_t = 4)]
    pub sample_trainees: u16,
    /// Days of practice and tests each sample trainee has.
    #[arg(long, default_value_t = 2)]
    pub sample_days: u32,
    /// Run a multi-site study instead: this many site servers (2–9) feeding central on a
    /// PostgreSQL of its own through two zenoh routers (the `federation-demo` program).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=9))]
    pub sites: u8,
    /// Central's HTTP port, with `--sites`.
    #[arg(long, default_value_t = 8090)]
    pub central_port: u16,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let root = workspace_root();
    say("building the web bundle");
    web::build(&web::WebArgs { no_opt: false })?;
    if args.sites > 1 {
        return sites(args);
    }

    let profile = if args.debug { "debug" } else { "release" };
    say(format!(
        "building the server, the gateway and the sample program ({profile})"
    ));
    let mut build = cargo();
    build
        .current_dir(&root)
        .args(["build", "-p", "server", "-p", "gateway", "-p", "sample"]);
    if !args.debug {
        build.arg("--release");
    }
    run_cmd(&mut build)?;
    let bin = target_dir().join(profile);

    std::fs::create_dir_all(&args.data_dir)
        .with_context(|| format!("failed to create {}", args.data_dir.display()))?;
    let data_dir = args
        .data_dir
        .canonicalize()
        .context("failed to resolve the data dir")?;

    install_signal_handlers();
    let zenoh = format!("tls/127.0.0.1:{}", args.zenoh_port);
    let mut children: Vec<(&str, Child)> = Vec::new();

    // The trainers prove who they are: enrol them at the demo site's CA (made in the data dir
    // on first use) before the server starts, so its link admits them.
    let credentials = data_dir.join("credentials");
    for (device, trainer) in [("ankle-1", "ankle"), ("arm-1", "arm")] {
        if credentials.join(device).join("identity.json").exists() {
            continue;
        }
        say(format!(
            "enrolling the simulated trainer `{device}` at site demo"
        ));
        run_cmd(
            Command::new(bin.join("server"))
                .args(["device", "enroll", "--site", "demo", "--device", device])
                .args(["--trainer", trainer, "--data-dir"])
                .arg(&data_dir)
                .arg("--out")
                .arg(credentials.join(device)),
        )?;
    }

    say(format!(
        "starting the server on 127.0.0.1:{} (SQLite in {})",
        args.port,
        data_dir.display()
    ));
    let server = Command::new(bin.join("server"))
        .current_dir(&root)
        .arg("--port")
        .arg(args.port.to_string())
        .arg("--data-dir")
        .arg(&data_dir)
        .arg("--zenoh-listen")
        .arg(&zenoh)
        .arg("--seed-demo")
        .process_group(0)
        .spawn()
        .context("failed to start the server")?;
    children.push(("server", server));

    let result = (|| -> anyhow::Result<()> {
        wait_for_health(args.port, &mut children)?;
        for (device, trainer) in [("ankle-1", "ankle"), ("arm-1", "arm")] {
            say(format!(
                "starting the simulated {trainer} trainer `{device}`"
            ));
            let child = Command::new(bin.join("gateway"))
                .current_dir(&root)
                .args([
                    "run",
                    "--site",
                    "demo",
                    "--device",
                    device,
                    "--trainer",
                    trainer,
                ])
                .arg("--connect")
                .arg(&zenoh)
                .arg("--credentials")
                .arg(credentials.join(device))
                .arg("--spool")
                .arg(data_dir.join(format!("{device}.spool.sqlite")))
                .arg("--autopilot")
                .process_group(0)
                .spawn()
                .with_context(|| format!("failed to start gateway {device}"))?;
            children.push(("gateway", child));
        }
        print_banner(args.port);
        // The sample study: its program stops at once when the site has one already.
        let mut sample = if args.no_sample {
            None
        } else {
            say(format!(
                "making the sample study in the background: {} simulated trainees, {} day(s) \
                 each, on the trainers (a few minutes; pages fill as they go)",
                args.sample_trainees, args.sample_days
            ));
            Some(
                Command::new(bin.join("sample"))
                    .arg("--url")
                    .arg(format!("http://127.0.0.1:{}", args.port))
                    .arg("--trainees")
                    .arg(args.sample_trainees.to_string())
                    .arg("--days")
                    .arg(args.sample_days.to_string())
                    .process_group(0)
                    .spawn()
                    .context("failed to start the sample program")?,
            )
        };
        while !STOP.load(Ordering::SeqCst) {
            for (name, child) in children.iter_mut() {
                if let Some(status) = child.try_wait()? {
                    bail!("{name} exited unexpectedly ({status})");
                }
            }
            if let Some(status) = sample.as_mut().map(Child::try_wait).transpose()?.flatten() {
                if status.success() {
                    say(
                        "the sample study is ready: log in as researcher@demo.local, Studies → sample → Results",
                    );
                } else {
                    say(format!(
                        "the sample program failed ({status}); the demo goes on without a complete sample study"
                    ));
                }
                sample = None;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        if let Some(mut s) = sample {
            say("stopping the sample program (its study stays as far as it got)");
            let _ = s.kill();
            let _ = s.wait();
        }
        say("Ctrl-C: stopping the trainers, then the server");
        Ok(())
    })();

    shutdown(&mut children);
    result
}

/// `--sites N`: the multi-site study, run by `federation-demo` (the e2e crate's topology, the
/// one the three-site test starts). It finds the programs in `NMT_BIN_DIR` and the web bundle
/// in `NMT_WEB_DIST`, and stops everything on Ctrl-C.
fn sites(args: &DemoArgs) -> anyhow::Result<()> {
    let root = workspace_root();
    crate::test::ensure_postgres()?;
    let profile = if args.debug { "debug" } else { "release" };
    say(format!(
        "building the site server, the gateway, the sample program, central, the router and \
         federation-demo ({profile})"
    ));
    let mut build = cargo();
    build.current_dir(&root).args([
        "build",
        "-p",
        "server",
        "-p",
        "gateway",
        "-p",
        "sample",
        "-p",
        "central",
        "-p",
        "router",
        "-p",
        "e2e",
        "--bin",
        "federation-demo",
        "--bin",
        "server",
        "--bin",
        "gateway",
        "--bin",
        "sample",
        "--bin",
        "central",
        "--bin",
        "router",
    ]);
    if !args.debug {
        build.arg("--release");
    }
    run_cmd(&mut build)?;
    let bin = target_dir().join(profile);
    install_signal_handlers();
    let mut demo = Command::new(bin.join("federation-demo"));
    demo.current_dir(&root)
        .args(["--sites", &args.sites.to_string()])
        .args(["--central-port", &args.central_port.to_string()])
        .args(["--trainees", &args.sample_trainees.clamp(1, 20).to_string()])
        .env("NMT_BIN_DIR", &bin)
        .env("NMT_WEB_DIST", root.join("web/dist"));
    if args.no_sample {
        demo.arg("--no-sample");
    }
    say("starting federation-demo");
    // It shares our process group, so Ctrl-C reaches it too; we wait for it to stop.
    let status = demo.status().context("failed to start federation-demo")?;
    if !status.success() && !STOP.load(Ordering::SeqCst) {
        bail!("federation-demo failed ({status})");
    }
    Ok(())
}

fn install_signal_handlers() {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

/// Stops children in reverse start order (gateways before the server): SIGTERM, then SIGKILL
/// after 15 s.
fn shutdown(children: &mut Vec<(&str, Child)>) {
    while let Some((name, mut child)) = children.pop() {
        if let Ok(Some(_)) = child.try_wait() {
            continue;
        }
        // SAFETY: kill with a pid we own and a valid signal number.
        unsafe {
            libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
        }
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            match child.try_wait() {
                Ok(Some(status)) => {
                    say(format!("{name} stopped ({status})"));
                    break;
                }
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(100))
                }
                _ => {
                    say(format!("{name} did not stop within 15 s; killing it"));
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
            }
        }
    }
}

fn wait_for_health(port: u16, children: &mut [(&str, Child)]) -> anyhow::Result<()> {
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline {
        if STOP.load(Ordering::SeqCst) {
            bail!("interrupted while waiting for the server");
        }
        for (name, child) in children.iter_mut() {
            if let Some(status) = child.try_wait()? {
                bail!("{name} exited before it was ready ({status})");
            }
        }
        if health_ok(port) {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(250));
    }
    bail!("the server did not answer /api/health on port {port} within 60 s")
}

/// A bare HTTP/1.0 GET so xtask needs no HTTP client.
fn health_ok(port: u16) -> bool {
    let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", port)) else {
        return false;
    };
    let _ = s.set_read_timeout(Some(Duration::from_secs(2)));
    if s.write_all(b"GET /api/health HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n")
        .is_err()
    {
        return false;
    }
    let mut buf = String::new();
    let _ = s.read_to_string(&mut buf);
    buf.starts_with("HTTP/1.0 200") || buf.starts_with("HTTP/1.1 200")
}

fn print_banner(port: u16) {
    let url = format!("http://127.0.0.1:{port}/");
    eprintln!();
    eprintln!("  The trainer platform is running: {url}");
    eprintln!();
    eprintln!("  Demo logins (password `demo` for all):");
    for (who, what) in [
        ("student@demo.local", "practises on the trainers"),
        ("instructor@demo.local", "runs tests, reviews the cohort"),
        ("researcher@demo.local", "studies and de-identified exports"),
        ("admin@demo.local", "sites, users, devices"),
    ] {
        eprintln!("    {who:<24} {what}");
    }
    eprintln!();
    eprintln!("  Trainers: ankle-1 (ankle) and arm-1 (arm), site `demo`, on autopilot.");
    eprintln!("  Press Ctrl-C to stop everything.");
    eprintln!();
}
