//! `gateway run --physical` end to end: two `gateway virtual-trainer` processes (a virtual
//! C620 on a unix-datagram CAN transport, a virtual sensor board on a real pseudo-terminal,
//! around one simulated plant each) and two gateways driving them through the hardware file
//! each printed — the path a real trainer takes apart from the CAN transport — deliver their
//! trials to the server, complete, as the simulated gateways do.

use e2e::{ApiClient, Proc, Server, artifacts_dir, binary, eventually, start_gateway};
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

/// Starts `gateway virtual-trainer` and waits for the hardware file it writes.
fn start_virtual_trainer(trainer: &str) -> anyhow::Result<(Proc, PathBuf)> {
    let dir = artifacts_dir().join(format!("virtual-{trainer}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let file = dir.join("trainer.toml");
    let mut cmd = Command::new(binary("gateway")?);
    cmd.args(["virtual-trainer", "--trainer", trainer, "--dir"])
        .arg(&dir)
        .arg("--out")
        .arg(&file)
        .env("RUST_LOG", "info");
    let p = Proc::spawn(&format!("virtual-{trainer}"), &mut cmd)?;
    let deadline = Instant::now() + Duration::from_secs(20);
    while !file.exists() {
        anyhow::ensure!(
            Instant::now() < deadline,
            "no hardware file from the virtual {trainer} trainer: {}",
            p.log_tail()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok((p, file))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn physical_gateways_on_virtual_trainers_store_their_trials() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let (arm_vt, arm_file) = start_virtual_trainer("arm")?;
    let (ankle_vt, ankle_file) = start_virtual_trainer("ankle")?;
    let arm_file = arm_file.to_string_lossy().into_owned();
    let ankle_file = ankle_file.to_string_lossy().into_owned();
    let arm = start_gateway(
        &server,
        "demo",
        "arm-hw",
        "arm",
        &["--physical", &arm_file, "--trials", "3"],
    )?;
    let ankle = start_gateway(
        &server,
        "demo",
        "ankle-hw",
        "ankle",
        &["--physical", &ankle_file, "--trials", "3"],
    )?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let trials = eventually(Duration::from_secs(180), "6 stored trials", || {
        let api = &api;
        async move {
            let v = api.get_json("/api/v1/trials?limit=500").await?;
            let t = v.as_array().cloned().unwrap_or_default();
            Ok((t.len() >= 6).then_some(t))
        }
    })
    .await
    .map_err(|e| {
        anyhow::anyhow!(
            "{e}\n--- arm gateway ---\n{}\n--- ankle gateway ---\n{}\n--- virtual arm ---\n{}\n--- virtual ankle ---\n{}",
            arm.log_tail(),
            ankle.log_tail(),
            arm_vt.log_tail(),
            ankle_vt.log_tail()
        )
    })?;
    assert_eq!(trials.len(), 6);
    for device in ["arm-hw", "ankle-hw"] {
        let n = trials.iter().filter(|t| t["device"] == device).count();
        assert_eq!(n, 3, "{device} delivered {n} trials");
    }
    for t in &trials {
        let samples = t["sample_count"].as_u64().expect("sample_count");
        assert!(
            samples > 500,
            "trial {} has only {samples} samples",
            t["id"]
        );
        assert_eq!(t["tick_gaps"].as_u64(), Some(0), "trial {}", t["id"]);
    }
    for (gw, vt) in [(&arm, &arm_vt), (&ankle, &ankle_vt)] {
        let log = gw.log_tail_all();
        assert!(
            log.contains("driving the physical trainer"),
            "{} ran on the hardware path",
            gw.name
        );
        // The virtual trainee was told each maneuver over the hardware file's trainee socket.
        let begun = vt
            .log_tail_all()
            .matches("the virtual trainee begins")
            .count();
        assert_eq!(begun, 3, "{}: {begun} maneuvers begun", vt.name);
    }
    Ok(())
}
