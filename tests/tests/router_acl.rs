//! A site router between the gateways and the server, as `server router config` writes it:
//! mutual TLS on the site CA and access control by certificate name at the router, seals
//! checked end to end. An enrolled gateway's trials reach the server through it; a gateway
//! with another CA's certificate is refused at the router; one running under another device's
//! name can publish nothing in that name, and its trial offers reach the server only to be
//! refused by their seal and counted.

use e2e::{
    ApiClient, Server, credentials_dir, eventually, free_port, is_online, server_device,
    start_gateway_to, start_router,
};
use std::process::Command;
use std::time::Duration;

async fn trials_of(api: &ApiClient, device: &str) -> anyhow::Result<usize> {
    let v = api.get_json("/api/v1/trials?limit=500").await?;
    Ok(v.as_array()
        .map(|a| a.iter().filter(|t| t["device"] == device).count())
        .unwrap_or(0))
}

fn server_cli(args: &[&str]) -> anyhow::Result<String> {
    let out = Command::new(e2e::binary("server")?).args(args).output()?;
    anyhow::ensure!(
        out.status.success(),
        "server {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_site_router_admits_enrolled_gateways_by_name_and_nothing_else() -> anyhow::Result<()> {
    if e2e::plain_bus() {
        eprintln!("skipped: a site router is TLS-only, and NMT_E2E_PLAIN_BUS is set");
        return Ok(());
    }
    let server = Server::start(true).await?;
    let data = server.data_dir.to_str().unwrap().to_owned();
    let creds = server.data_dir.join("router-creds");
    let config = server.data_dir.join("router.json5");
    server_cli(&[
        "router",
        "enroll",
        "--data-dir",
        &data,
        "--site",
        "demo",
        "--out",
        creds.to_str().unwrap(),
    ])?;
    let router_endpoint = format!("tls/127.0.0.1:{}", free_port());
    let wrote = server_cli(&[
        "router",
        "config",
        "--data-dir",
        &data,
        "--site",
        "demo",
        "--credentials",
        creds.to_str().unwrap(),
        "--listen",
        &router_endpoint,
        "--connect",
        &server.zenoh_endpoint,
        "--out",
        config.to_str().unwrap(),
    ])?;
    assert!(wrote.contains("enrolled device(s)"), "{wrote}");
    let _router = start_router(&config).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;

    // Another site CA's certificate, for a name enrolled here.
    let other = e2e::artifacts_dir().join(format!("router-other-ca-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&other);
    let foreign = other.join("arm-s-creds");
    server_device(
        &other,
        &[
            "enroll",
            "--site",
            "demo",
            "--device",
            "arm-s",
            "--out",
            foreign.to_str().unwrap(),
        ],
    )?;
    let arm1 = credentials_dir(&server.data_dir, "arm-1");
    let via_router = |device: &str, trainer: &str, extra: &[&str]| {
        start_gateway_to(
            &router_endpoint,
            &server.data_dir,
            "demo",
            device,
            trainer,
            extra,
        )
    };
    let _good = via_router("arm-1", "arm", &["--trials", "2"])?;
    let _foreign = via_router(
        "arm-s",
        "arm",
        &[
            "--trials",
            "2",
            &format!("--credentials={}", foreign.display()),
        ],
    )?;
    let _impostor = via_router(
        "arm-2",
        "arm",
        &[
            "--trials",
            "2",
            &format!("--credentials={}", arm1.display()),
        ],
    )?;

    eventually(
        Duration::from_secs(120),
        "arm-1's 2 trials through the router",
        || {
            let api = &api;
            async move { Ok((trials_of(api, "arm-1").await? >= 2).then_some(())) }
        },
    )
    .await?;
    assert!(
        is_online(&api, "arm-1").await?,
        "arm-1's liveliness crosses the router"
    );
    // The impostor's offers reach the server (only it answers `trial`) and are refused there.
    let ingest = eventually(
        Duration::from_secs(60),
        "the impostor's offers refused",
        || {
            let api = &api;
            async move {
                let i = api.get_json("/api/v1/ingest").await?;
                Ok(
                    (i["trials_refused_by"]["wrong_signer"].as_u64().unwrap_or(0) >= 1)
                        .then_some(i),
                )
            }
        },
    )
    .await?;
    // What the router lets through, seen as the server would see it (the server's own
    // certificate), before any of the server's end-to-end checks: arm-1's traffic, and
    // nothing published or declared in arm-2's or arm-s's name.
    let observed = observe(&server, &router_endpoint, Duration::from_secs(4)).await?;
    assert!(
        observed.iter().any(|k| k == "nmt/v1/demo/arm-1/trace"),
        "arm-1's frames cross the router: {observed:?}"
    );
    assert!(
        observed
            .iter()
            .all(|k| !k.contains("/arm-2/") && !k.contains("/arm-s/")),
        "the router let an impostor's or a foreign certificate's traffic through: {observed:?}"
    );
    assert_eq!(trials_of(&api, "arm-2").await?, 0, "{ingest}");
    assert_eq!(trials_of(&api, "arm-s").await?, 0, "{ingest}");
    // At the router: nothing is published in arm-2's name and nothing of arm-s gets through.
    assert!(
        !is_online(&api, "arm-2").await?,
        "the impostor is not alive as arm-2"
    );
    assert!(
        !is_online(&api, "arm-s").await?,
        "the foreign certificate is not admitted"
    );
    let traces = ingest["traces"].as_array().cloned().unwrap_or_default();
    assert!(
        traces
            .iter()
            .all(|t| t["device"] != "arm-2" && t["device"] != "arm-s"),
        "no trace frames of arm-2 or arm-s reached the server: {ingest}"
    );
    assert!(
        traces.iter().any(|t| t["device"] == "arm-1"),
        "arm-1's frames did: {ingest}"
    );
    Ok(())
}

/// The keys of the trace frames, events and liveliness tokens a session holding the server's
/// certificate receives through the router for `window`.
async fn observe(
    server: &Server,
    router_endpoint: &str,
    window: Duration,
) -> anyhow::Result<std::collections::BTreeSet<String>> {
    let own = server.data_dir.join("pki/demo/server");
    // A client: everything it hears comes through the router.
    let mut s = bus::BusSettings::peer(vec![router_endpoint.to_owned()], vec![]);
    s.mode = bus::Mode::Client;
    s.tls = Some(bus::Tls {
        ca: own.join("ca.pem"),
        cert: own.join("cert.pem"),
        key: own.join("key.pem"),
    });
    let session = s.open().await?;
    let puts = session
        .declare_subscriber("nmt/v1/demo/**")
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let alive = session
        .liveliness()
        .declare_subscriber("nmt/v1/demo/*/alive")
        .history(true)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut keys = std::collections::BTreeSet::new();
    let end = tokio::time::Instant::now() + window;
    loop {
        tokio::select! {
            s = puts.recv_async() => { if let Ok(s) = s { keys.insert(s.key_expr().to_string()); } }
            s = alive.recv_async() => { if let Ok(s) = s { keys.insert(s.key_expr().to_string()); } }
            _ = tokio::time::sleep_until(end) => break,
        }
    }
    let _ = session.close().await;
    Ok(keys)
}
