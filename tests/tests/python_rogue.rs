//! A rogue peer written with PyPI's `eclipse-zenoh` (no code of ours) against a real server and
//! gateway over TLS: without credentials it gets no link; with another enrolled device's
//! credentials it cannot take trial offers (`nmt/v1/*/*/trial`), send `e_stop` or
//! `reset_e_stop` to a trainer, or read its `state`; and the trainer's trials are stored by
//! the server as usual.

use e2e::{ApiClient, Server, credentials_dir, eventually, python, start_gateway, workspace_root};
use std::process::Command;
use std::time::Duration;

fn rogue(
    server: &Server,
    credentials: Option<&std::path::Path>,
) -> anyhow::Result<serde_json::Value> {
    let mut cmd = Command::new(python()?);
    cmd.arg(workspace_root().join("tests/python/rogue_peer.py"))
        .args([
            "--connect",
            &server.zenoh_endpoint,
            "--site",
            "demo",
            "--device",
            "arm-1",
        ])
        .args(["--seconds", "6"]);
    if let Some(c) = credentials {
        cmd.arg("--credentials").arg(c);
    }
    let out = cmd.output()?;
    anyhow::ensure!(
        out.status.success(),
        "rogue_peer.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = String::from_utf8_lossy(&out.stdout);
    Ok(serde_json::from_str(line.lines().last().unwrap_or("{}"))?)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rogue_peer_cannot_take_trials_command_a_trainer_or_read_its_state() -> anyhow::Result<()>
{
    let server = Server::start(true).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let gw = start_gateway(&server, "demo", "arm-1", "arm", &["--trials", "3"])?;
    eventually(Duration::from_secs(60), "arm-1 online", || {
        let api = &api;
        async move { Ok(e2e::is_online(api, "arm-1").await?.then_some(())) }
    })
    .await?;

    let bare = rogue(&server, None)?;
    assert_eq!(bare["linked"], false, "{bare}");
    let misused = rogue(&server, Some(&credentials_dir(&server.data_dir, "arm-2")))?;
    assert_eq!(
        misused["linked"], true,
        "it holds a site certificate: {misused}"
    );
    for r in [&bare, &misused] {
        for k in [
            "state_replies",
            "e_stop_replies",
            "reset_e_stop_replies",
            "offers_answered",
        ] {
            assert_eq!(r[k], 0, "{k}: {r}");
        }
    }
    // The trainer was never stopped and its trials reached the real server.
    let trials = eventually(Duration::from_secs(90), "arm-1's 3 trials", || {
        let api = &api;
        async move {
            let v = api.get_json("/api/v1/trials?limit=50").await?;
            let n = v
                .as_array()
                .map(|a| a.iter().filter(|t| t["device"] == "arm-1").count())
                .unwrap_or(0);
            Ok((n >= 3).then_some(n))
        }
    })
    .await?;
    assert_eq!(trials, 3);
    assert!(
        !gw.log_tail_all().contains("e_stop"),
        "the gateway saw an e-stop: {}",
        gw.log_tail_all()
    );
    Ok(())
}
