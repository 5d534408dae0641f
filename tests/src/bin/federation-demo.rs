//! The multi-site demo (`cargo xtask demo --sites N` runs it): N site servers, each with its
//! own SQLite and a simulated ankle and arm on autopilot; site-a behind a site router of its
//! own, the others straight to the study's aggregator router; central on a PostgreSQL of its
//! own (initdb into a temporary directory, stopped at the end); one federated study with a
//! global id at every site. The `sample` program's simulated trainees then practise and take
//! the research's tests at every site at once (site-a's last one never consents), and their
//! de-identified records flow to central. Ctrl-C stops everything; nothing is kept.

use clap::Parser;
use e2e::federation::{self, Plan, Topology};
use std::time::Duration;

#[derive(Parser)]
#[command(name = "federation-demo", about = "A multi-site study on loopback")]
struct Args {
    /// Site servers (2 to 9), named site-a, site-b, …
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(2..=9))]
    sites: u8,
    /// Central's HTTP port (loopback only).
    #[arg(long, default_value_t = 8090)]
    central_port: u16,
    /// Simulated trainees per site (site-a has one more, who never consents).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=20))]
    trainees: u32,
    /// Do not run the simulated trainees.
    #[arg(long)]
    no_sample: bool,
}

const RESEARCHER: (&str, &str) = ("researcher@central.local", "central demo password");

fn say(msg: impl std::fmt::Display) {
    eprintln!("federation-demo: {msg}");
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    // A demo prints its banner, not every program's last log lines when it stops.
    e2e::quiet_log_tails();
    let codes: Vec<String> = (0..args.sites)
        .map(|k| format!("site-{}", char::from(b'a' + k)))
        .collect();
    let central_http = format!("127.0.0.1:{}", args.central_port);
    if std::net::TcpListener::bind(&central_http).is_err() {
        anyhow::bail!("{central_http} is taken: give another with --central-port");
    }
    say("starting PostgreSQL for central (initdb into a temporary directory)");
    let pg = e2e::pgtest::PgServer::start()?;
    let dir = e2e::artifacts_dir().join("federation-demo");
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    let plan = Plan {
        sites: codes.clone(),
        routed: vec![codes[0].clone()],
        hub: "hub".to_owned(),
        researcher: (RESEARCHER.0.to_owned(), RESEARCHER.1.to_owned()),
        central_http,
        study_code: "multisite".to_owned(),
        study_title: "Multi-site demo study".to_owned(),
    };
    say(format!(
        "issuing credentials and starting the aggregator router, central, {}'s router and {} site servers with their trainers (logs in {})",
        codes[0],
        codes.len(),
        e2e::artifacts_dir().display()
    ));
    let mut topology = federation::start(&dir, &pg.url(), &plan).await?;
    banner(&plan, &topology);

    let mut runs = tokio::task::JoinSet::new();
    if !args.no_sample {
        for (k, site) in topology.sites.iter().enumerate() {
            let url = site.server.as_ref().map(|s| s.url("")).unwrap_or_default();
            let holdouts = u32::from(k == 0);
            let mut cmd = federation::sample(
                &url,
                topology.global,
                args.trainees + holdouts,
                holdouts,
                11 + k as u64,
            )?;
            let code = site.code.clone();
            runs.spawn(async move { (code, cmd.output().await) });
        }
        say(
            "the simulated trainees are practising and taking the tests at every site (a few minutes; central fills as they go)",
        );
    }
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break,
            _ = sigterm.recv() => break,
            Some(done) = runs.join_next(), if !runs.is_empty() => {
                match done {
                    Ok((code, Ok(out))) if out.status.success() => say(format!("{code}: the simulated trainees are done")),
                    Ok((code, Ok(out))) => say(format!(
                        "{code}: the sample program failed ({}): {}",
                        out.status,
                        String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")
                    )),
                    Ok((code, Err(e))) => say(format!("{code}: the sample program did not run: {e}")),
                    Err(e) => say(format!("a sample task failed: {e}")),
                }
                if runs.is_empty() {
                    say("every site's trainees are done; their records are at central once each site's outbox drains");
                }
            }
            _ = tokio::time::sleep(Duration::from_secs(1)) => {
                if let Some(why) = exited(&mut topology) {
                    anyhow::bail!(why);
                }
            }
        }
    }
    say("stopping the trainers, the site servers, the routers, central and PostgreSQL");
    drop(runs);
    drop(topology);
    drop(pg);
    Ok(())
}

/// A process of the topology that has stopped on its own, with its log's tail.
fn exited(t: &mut Topology) -> Option<String> {
    let mut procs: Vec<(String, &mut e2e::Proc)> = vec![
        ("central".to_owned(), &mut t.central),
        ("the aggregator router".to_owned(), &mut t.aggregator),
    ];
    procs.extend(
        t.site_routers
            .iter_mut()
            .map(|p| ("a site router".to_owned(), p)),
    );
    for site in &mut t.sites {
        if let Some(server) = site.server.as_mut() {
            procs.push((format!("{}'s server", site.code), &mut server.proc));
        }
        for g in &mut site.trainers {
            procs.push((format!("{}'s trainer", site.code), g));
        }
    }
    procs
        .into_iter()
        .find_map(|(name, p)| match p.child.try_wait() {
            Ok(Some(st)) => Some(format!("{name} exited ({st}):\n{}", p.log_tail())),
            _ => None,
        })
}

fn banner(plan: &Plan, t: &Topology) {
    eprintln!();
    eprintln!("  The multi-site study is running.");
    eprintln!();
    eprintln!(
        "  Central (pooled analytics and exports): {}/",
        Topology::central_url(plan)
    );
    eprintln!("    researcher login: {} / {}", RESEARCHER.0, RESEARCHER.1);
    eprintln!(
        "    study {} (\"{}\"), global id {}",
        plan.study_code, plan.study_title, t.global
    );
    eprintln!(
        "    e.g. {}/api/v1/studies/{}/analytics/classification?by_site=true",
        Topology::central_url(plan),
        t.global
    );
    eprintln!();
    eprintln!(
        "  Sites (password `demo` for student@, instructor@, researcher@ and admin@demo.local):"
    );
    for s in &t.sites {
        let url = s.server.as_ref().map(|s| s.url("/")).unwrap_or_default();
        let via = if plan.routed.contains(&s.code) {
            "through its own router"
        } else {
            "straight to the aggregator"
        };
        eprintln!("    {:<8} {url:<28} uplink {via}", s.code);
    }
    eprintln!();
    eprintln!(
        "  Routers: the aggregator at {}, {}'s at {}.",
        t.aggregator_endpoint, plan.sites[0], t.sites[0].uplink
    );
    eprintln!("  Press Ctrl-C to stop everything (central's PostgreSQL is temporary).");
    eprintln!();
}
