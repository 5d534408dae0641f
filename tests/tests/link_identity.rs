//! Device identity end to end (real binaries, loopback, TLS on): an enrolled gateway's trials
//! are stored; a gateway without credentials, with another CA's certificate, with a revoked
//! enrolment, or with another device's credentials stores nothing.

use e2e::{
    ApiClient, Server, credentials_dir, eventually, server_device, start_gateway, start_gateway_to,
};
use std::time::Duration;

async fn trials_of(api: &ApiClient, device: &str) -> anyhow::Result<usize> {
    let v = api.get_json("/api/v1/trials?limit=500").await?;
    Ok(v.as_array()
        .map(|a| a.iter().filter(|t| t["device"] == device).count())
        .unwrap_or(0))
}

/// Long enough for a two-trial script to have been delivered, were it admitted (an admitted
/// gateway delivers its first trial within ~10 s, see `link_trials`).
const WAIT: Duration = Duration::from_secs(15);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_an_enrolled_gateway_with_its_own_credentials_is_stored() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;

    // Another site CA: a second data dir makes its own.
    let other = e2e::artifacts_dir().join(format!("other-ca-{}", std::process::id()));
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

    let tls_port = server.zenoh_endpoint.rsplit(':').next().unwrap().to_owned();
    let plain = format!("tcp/127.0.0.1:{tls_port}");
    let arm1 = credentials_dir(&server.data_dir, "arm-1");
    // No credentials for a TLS endpoint: the gateway says so and stops.
    let mut bare = start_gateway(&server, "demo", "ankle-1", "ankle", &["--no-credentials"])?;
    let status = eventually(Duration::from_secs(30), "the bare gateway to stop", || {
        let s = bare.child.try_wait();
        async move { Ok(s?) }
    })
    .await?;
    assert!(!status.success());
    assert!(
        bare.log_tail_all().contains("no credentials were given"),
        "{}",
        bare.log_tail_all()
    );
    let mut rogues = [
        // No credentials at all, plain TCP at the TLS port.
        start_gateway_to(
            &plain,
            &server.data_dir,
            "demo",
            "arm-w",
            "arm",
            &["--trials", "2", "--no-credentials", "--insecure-loopback"],
        )?,
        // A certificate from another CA, for a name that is enrolled here.
        start_gateway(
            &server,
            "demo",
            "arm-s",
            "arm",
            &[
                "--trials",
                "2",
                &format!("--credentials={}", foreign.display()),
            ],
        )?,
        // arm-1's credentials, running as arm-2.
        start_gateway(
            &server,
            "demo",
            "arm-2",
            "arm",
            &[
                "--trials",
                "2",
                &format!("--credentials={}", arm1.display()),
            ],
        )?,
    ];
    // The enrolled one, for comparison, at the same time.
    let _good = start_gateway(&server, "demo", "arm-t", "arm", &["--trials", "2"])?;
    eventually(Duration::from_secs(90), "arm-t's 2 trials", || {
        let api = &api;
        async move { Ok((trials_of(api, "arm-t").await? >= 2).then_some(())) }
    })
    .await?;
    tokio::time::sleep(WAIT).await;
    for device in ["arm-w", "arm-s", "arm-2"] {
        assert_eq!(trials_of(&api, device).await?, 0, "{device} stored a trial");
    }
    let devices = api.get_json("/api/v1/devices").await?;
    for d in devices.as_array().into_iter().flatten() {
        assert!(
            !(["arm-w", "arm-s", "arm-2"].contains(&d["id"].as_str().unwrap_or(""))
                && d["online"] == true),
            "a refused gateway shows as online: {d}"
        );
    }
    // The trainer run under the wrong name reached the server with arm-2's offers and was
    // refused by the seal, and counted.
    let stats = api.get_json("/api/v1/ingest").await?;
    assert!(
        stats["trials_refused_by"]["wrong_signer"]
            .as_u64()
            .unwrap_or(0)
            >= 1,
        "{stats}"
    );
    // Each rogue still runs (refused, not crashed) and kept its trials.
    for r in rogues.iter_mut() {
        assert!(r.child.try_wait()?.is_none(), "{}", r.log_tail());
    }
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn enrolment_and_revocation_take_effect_while_the_server_runs() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;

    // A device enrolled now, with the server running, is admitted within seconds.
    let creds = server.data_dir.join("late-creds");
    server_device(
        &server.data_dir,
        &[
            "enroll",
            "--site",
            "demo",
            "--device",
            "arm-late",
            "--trainer",
            "arm",
            "--out",
            creds.to_str().unwrap(),
        ],
    )?;
    let _late = start_gateway(
        &server,
        "demo",
        "arm-late",
        "arm",
        &[
            "--trials",
            "2",
            &format!("--credentials={}", creds.display()),
        ],
    )?;
    eventually(Duration::from_secs(90), "arm-late's 2 trials", || {
        let api = &api;
        async move { Ok((trials_of(api, "arm-late").await? >= 2).then_some(())) }
    })
    .await?;

    // A device revoked while it runs: cut off, and nothing more of it stored.
    let gw = start_gateway(&server, "demo", "ankle-k", "ankle", &["--autopilot"])?;
    eventually(Duration::from_secs(90), "a first ankle-k trial", || {
        let api = &api;
        async move { Ok((trials_of(api, "ankle-k").await? >= 1).then_some(())) }
    })
    .await?;
    server_device(&server.data_dir, &["revoke", "demo", "ankle-k"])?;
    let list = server_device(&server.data_dir, &["list"])?;
    assert!(list.contains("revoked"), "{list}");
    eventually(Duration::from_secs(60), "ankle-k offline", || {
        let api = &api;
        async move { Ok((!e2e::is_online(api, "ankle-k").await?).then_some(())) }
    })
    .await?;
    let at_revocation = trials_of(&api, "ankle-k").await?;
    tokio::time::sleep(WAIT).await;
    assert_eq!(
        trials_of(&api, "ankle-k").await?,
        at_revocation,
        "a revoked device's trials were stored"
    );
    assert!(!e2e::is_online(&api, "ankle-k").await?);
    assert!(
        gw.log_tail_all().contains("trial spooled"),
        "it kept practising"
    );

    // And after a restart too.
    let server = server.kill_and_restart(Duration::from_millis(200)).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    tokio::time::sleep(WAIT).await;
    assert_eq!(trials_of(&api, "ankle-k").await?, at_revocation);
    assert!(!e2e::is_online(&api, "ankle-k").await?);
    Ok(())
}
