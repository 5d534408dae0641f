//! A multi-site study's topology on loopback, built with the real programs' own commands, as
//! `deploy/README.md` ("Federation") lays it out: the federation's authority and central's
//! credentials; per site its devices enrolled at its own CA, its server registered at central,
//! and (for the sites named `routed`) its own site router with an uplink to the aggregator;
//! the aggregator router; central on the PostgreSQL given, hanging off the aggregator as its
//! client; each site server federated, with a simulated ankle and arm on autopilot; a study
//! with a global id at central and a researcher who belongs to it.
//!
//! The three-site end-to-end test (`tests/federation_sites.rs`) and the multi-site demo
//! (`cargo xtask demo --sites N`, through the `federation-demo` program) both start it here.

use crate::{Proc, Server, binary, eventually, free_port, start_gateway, start_router};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use uuid::Uuid;

/// What to build.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The site codes, in order.
    pub sites: Vec<String>,
    /// The sites that reach the aggregator through a site router of their own; the others
    /// connect their server straight to the aggregator.
    pub routed: Vec<String>,
    pub hub: String,
    /// The researcher made at central for the study: e-mail and password.
    pub researcher: (String, String),
    /// Central's HTTP address, `127.0.0.1:PORT`.
    pub central_http: String,
    pub study_code: String,
    pub study_title: String,
}

/// One participating site: its data dir, and once started its server and trainers.
pub struct Site {
    pub code: String,
    pub dir: PathBuf,
    pub server: Option<Server>,
    pub trainers: Vec<Proc>,
    /// Where the site's server connects: its own router's endpoint, or the aggregator's.
    pub uplink: String,
}

/// The running topology. Dropping it stops every process (central and the routers last).
pub struct Topology {
    pub sites: Vec<Site>,
    pub site_routers: Vec<Proc>,
    pub central: Proc,
    pub aggregator: Proc,
    /// The aggregator's json5, to start it again after a cut.
    pub aggregator_config: PathBuf,
    pub aggregator_endpoint: String,
    /// The study's global id, the same at central and at every site.
    pub global: Uuid,
    /// Central's credentials (its `central.pub` and `ca.pem`, the federation's authority).
    pub central_credentials: PathBuf,
    pub federation_ca: PathBuf,
}

impl Topology {
    pub fn central_url(plan: &Plan) -> String {
        format!("http://{}", plan.central_http)
    }
}

fn run(program: &str, args: &[&str], password: &str) -> anyhow::Result<String> {
    let out = Command::new(binary(program)?)
        .args(args)
        .env("NMT_CENTRAL_PASSWORD", password)
        .output()?;
    anyhow::ensure!(
        out.status.success(),
        "{program} {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap_or_default()
}

/// Central's `serve` with its zenoh flags (`--zenoh-connect E`, or `--zenoh-listen E
/// --trust-bundle F`), once its HTTP answers.
pub async fn start_central(
    db: &str,
    creds: &Path,
    zenoh: &[&str],
    http: &str,
) -> anyhow::Result<Proc> {
    let mut cmd = Command::new(binary("central")?);
    cmd.args([
        "serve",
        "--http",
        http,
        "--database-url",
        db,
        "--credentials",
    ])
    .arg(creds)
    .args(zenoh)
    .env("RUST_LOG", crate::log_filter());
    let mut central = Proc::spawn(&format!("central-{}", free_port()), &mut cmd)?;
    eventually(Duration::from_secs(30), "central's HTTP answers", || {
        let url = format!("http://{http}/api/v1/health");
        async move {
            Ok(reqwest::get(url)
                .await
                .ok()
                .filter(|r| r.status() == 200)
                .map(|_| ()))
        }
    })
    .await
    .map_err(|e| anyhow::anyhow!("{e:#}\n{}", central.log_tail()))?;
    if let Some(st) = central.child.try_wait()? {
        anyhow::bail!("central exited ({st}):\n{}", central.log_tail());
    }
    Ok(central)
}

/// Builds and starts the whole topology in `dir`, with central's store at `db`.
pub async fn start(dir: &Path, db: &str, plan: &Plan) -> anyhow::Result<Topology> {
    std::fs::create_dir_all(dir)?;
    let pw = plan.researcher.1.as_str();
    let hub = plan.hub.as_str();
    let site_list = plan.sites.join(",");

    // The federation's authority issues central's and the aggregator router's certificates.
    let pki = dir.join("pki-hub");
    let central_creds = dir.join("central");
    let agg_creds = dir.join("aggregator");
    for (what, out) in [(None, &central_creds), (Some("router"), &agg_creds)] {
        let mut args: Vec<&str> = what.into_iter().collect();
        args.extend([
            "credentials",
            "--pki",
            s(&pki),
            "--hub",
            hub,
            "--out",
            s(out),
            "--hosts",
            "127.0.0.1",
        ]);
        run("central", &args, pw)?;
    }
    let fed_ca = central_creds.join("ca.pem");

    // Each site: its devices enrolled at its own CA, its server registered at central.
    let mut sites: Vec<Site> = Vec::new();
    let mut agg_trust = std::fs::read_to_string(&fed_ca)?;
    for code in &plan.sites {
        let sdir = dir.join(code);
        std::fs::create_dir_all(&sdir)?;
        run(
            "server",
            &[
                "device",
                "enroll",
                "--site",
                code,
                "--device",
                "arm-1",
                "--device",
                "ankle-1",
                "--data-dir",
                s(&sdir),
                "--out",
                s(&sdir.join("credentials")),
            ],
            pw,
        )?;
        let creds = identity::Credentials::load(&sdir.join(format!("pki/{code}/server")))?;
        let key = identity::public_key_hex(&creds.signer().verifying_key());
        run(
            "central",
            &[
                "site",
                "add",
                "--site",
                code,
                "--name",
                code,
                "--server-key",
                &key,
                "--database-url",
                db,
            ],
            pw,
        )?;
        agg_trust.push('\n');
        agg_trust.push_str(&std::fs::read_to_string(creds.ca_path())?);
        sites.push(Site {
            code: code.clone(),
            dir: sdir,
            server: None,
            trainers: Vec::new(),
            uplink: String::new(),
        });
    }
    let global = Uuid::now_v7();
    let global_s = global.to_string();
    let study_add = [
        "study",
        "add",
        "--id",
        &global_s,
        "--code",
        &plan.study_code,
        "--title",
        &plan.study_title,
        "--sites",
        &site_list,
    ];
    let person_add = [
        "person",
        "add",
        "--email",
        &plan.researcher.0,
        "--name",
        "Researcher",
        "--role",
        "researcher",
    ];
    let researcher = [
        "study",
        "researcher",
        "--study",
        &global_s,
        "--email",
        &plan.researcher.0,
    ];
    for args in [&study_add[..], &person_add, &researcher] {
        let mut args = args.to_vec();
        args.extend(["--database-url", db]);
        run("central", &args, pw)?;
    }

    // The aggregator router, and central hanging off it.
    let agg_trust_file = dir.join("aggregator-trust.pem");
    std::fs::write(&agg_trust_file, agg_trust)?;
    let agg_endpoint = format!("tls/127.0.0.1:{}", free_port());
    let agg_config = dir.join("aggregator.json5");
    run(
        "central",
        &[
            "router",
            "config",
            "--credentials",
            s(&agg_creds),
            "--sites",
            &site_list,
            "--trust-bundle",
            s(&agg_trust_file),
            "--listen",
            &agg_endpoint,
            "--out",
            s(&agg_config),
        ],
        pw,
    )?;
    let aggregator = start_router(&agg_config).await?;
    let central = start_central(
        db,
        &central_creds,
        &["--zenoh-connect", &agg_endpoint],
        &plan.central_http,
    )
    .await?;

    // The routed sites' own routers, each with its uplink to the aggregator.
    let mut site_routers = Vec::new();
    for site in &mut sites {
        if !plan.routed.contains(&site.code) {
            site.uplink = agg_endpoint.clone();
            continue;
        }
        let router_creds = site.dir.join("router-creds");
        run(
            "server",
            &[
                "router",
                "enroll",
                "--data-dir",
                s(&site.dir),
                "--site",
                &site.code,
                "--out",
                s(&router_creds),
            ],
            pw,
        )?;
        let endpoint = format!("tls/127.0.0.1:{}", free_port());
        let config = site.dir.join("router.json5");
        let wrote = run(
            "server",
            &[
                "router",
                "config",
                "--data-dir",
                s(&site.dir),
                "--site",
                &site.code,
                "--credentials",
                s(&router_creds),
                "--listen",
                &endpoint,
                "--connect",
                &agg_endpoint,
                "--uplink-hub",
                hub,
                "--uplink-ca",
                s(&fed_ca),
                "--out",
                s(&config),
            ],
            pw,
        )?;
        anyhow::ensure!(
            wrote.contains(&format!("uplink to router.{hub}")),
            "{wrote}"
        );
        site_routers.push(start_router(&config).await?);
        site.uplink = endpoint;
    }

    // The site servers, federated, with their trainers on autopilot as in the demo.
    let central_key = central_creds.join("central.pub");
    for site in &mut sites {
        let extra: Vec<String> = [
            "--demo-site",
            &site.code,
            "--central-hub",
            hub,
            "--central-key",
            s(&central_key),
            "--central-ca",
            s(&fed_ca),
            "--zenoh-connect",
            &site.uplink,
        ]
        .map(str::to_owned)
        .to_vec();
        let server = Server::start_with(&site.dir, true, &extra).await?;
        for (device, trainer) in [("arm-1", "arm"), ("ankle-1", "ankle")] {
            site.trainers.push(start_gateway(
                &server,
                &site.code,
                device,
                trainer,
                &["--autopilot"],
            )?);
        }
        site.server = Some(server);
    }

    Ok(Topology {
        sites,
        site_routers,
        central,
        aggregator,
        aggregator_config: agg_config,
        aggregator_endpoint: agg_endpoint,
        global,
        central_credentials: central_creds,
        federation_ca: fed_ca,
    })
}

/// The `sample` program's simulated trainees at one site, practising and taking the research's
/// tests in the federated study; the last `holdouts` of them never consent.
pub fn sample(
    site_url: &str,
    global: Uuid,
    trainees: u32,
    holdouts: u32,
    seed: u64,
) -> anyhow::Result<tokio::process::Command> {
    let mut cmd = tokio::process::Command::new(binary("sample")?);
    cmd.arg("--url")
        .arg(site_url)
        .args(["--trainees", &trainees.to_string()])
        .args(["--holdouts", &holdouts.to_string()])
        .args(["--days", "1"])
        .args(["--federated", &global.to_string()])
        .args(["--seed", &seed.to_string()])
        .kill_on_drop(true);
    Ok(cmd)
}
