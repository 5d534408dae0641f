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
    let mut rogues = vec![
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
    // Each rogue still runs (refused, not crashed) and kept its trials.
    for r in rogues.iter_mut() {
        assert!(r.child.try_wait()?.is_none(), "{}", r.log_tail());
    }
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_revoked_device_is_refused_at_once_and_at_the_link_after_a_restart() -> anyhow::Result<()>
{
    let server = Server::start(true).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    server_device(&server.data_dir, &["revoke", "demo", "ankle-k"])?;
    let list = server_device(&server.data_dir, &["list"])?;
    assert!(list.contains("revoked"), "{list}");
    // Running server: the link was built before the revocation, the seal check was not.
    let gw = start_gateway(&server, "demo", "ankle-k", "ankle", &["--trials", "2"])?;
    eventually(Duration::from_secs(90), "a refusal as revoked", || {
        let api = &api;
        async move {
            let s = api.get_json("/api/v1/ingest").await?;
            Ok((s["trials_refused_by"]["revoked"].as_u64().unwrap_or(0) >= 1).then_some(()))
        }
    })
    .await?;
    assert_eq!(trials_of(&api, "ankle-k").await?, 0);
    drop(gw);
    // After a restart its link is refused too: nothing arrives, not even a refusal.
    let server = server.kill_and_restart(Duration::from_millis(200)).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let _gw = start_gateway(&server, "demo", "ankle-k", "ankle", &["--trials", "2"])?;
    tokio::time::sleep(WAIT).await;
    let s = api.get_json("/api/v1/ingest").await?;
    assert_eq!(s["trials_refused"], 0, "{s}");
    assert_eq!(trials_of(&api, "ankle-k").await?, 0);
    Ok(())
}
