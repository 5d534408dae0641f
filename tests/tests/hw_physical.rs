//! `gateway run --physical` end to end: two `gateway virtual-trainer` processes (a virtual
//! C620 on a unix-datagram CAN transport, a virtual sensor board on a real pseudo-terminal,
//! around one simulated plant each) and two gateways driving them through the hardware file
//! each printed — the path a real trainer takes apart from the CAN transport — deliver their
//! trials to the server, complete, as the simulated gateways do; the ankle's clonus trials
//! track with `gateway simulate`'s RMSE within 10 %. (Spasticity's RMSE is compared on the
//! same transport in `gateway/tests/hw_virtual.rs`: a scripted gateway runs its trainer's
//! default condition, healthy on the arm.)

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

/// `gateway simulate`'s torque-tracking RMSE against the measured interaction torque over the
/// whole trial (what a trial's `rmse_nm` is where the trainer has no ground truth).
fn simulated_measured_rmse_nm(
    trainer: &str,
    condition: &str,
    maneuver: &str,
) -> anyhow::Result<f64> {
    let out = Command::new(binary("gateway")?)
        .args(["simulate", "--trainer", trainer, "--condition", condition])
        .args(["--maneuver", maneuver, "--format", "json"])
        .output()?;
    anyhow::ensure!(out.status.success(), "gateway simulate failed");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let samples = doc["samples"].as_array().cloned().unwrap_or_default();
    anyhow::ensure!(!samples.is_empty(), "no samples from gateway simulate");
    let sum: f64 = samples
        .iter()
        .map(|s| {
            let e = s["torque_desired_nm"].as_f64().unwrap_or(f64::NAN)
                - s["torque_estimated_nm"].as_f64().unwrap_or(f64::NAN);
            e * e
        })
        .sum();
    Ok((sum / samples.len() as f64).sqrt())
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
    // The clonus condition renders with SimTrainer's RMSE: the trial's own `rmse_nm` (on
    // hardware, against the trainer's measured interaction torque) beside `gateway simulate`'s
    // RMSE of the same measurement, for the maneuvers that trigger clonus (their trials span
    // exactly the simulated run).
    for maneuver in ["fast-dorsiflex-hold", "fast-dorsiflex-release"] {
        let t = trials
            .iter()
            .find(|t| t["device"] == "ankle-hw" && t["maneuver"] == maneuver)
            .unwrap_or_else(|| panic!("an ankle trial of {maneuver}"));
        let hw_rmse = t["metrics"]["rmse_nm"].as_f64().expect("rmse_nm");
        let sim_rmse = simulated_measured_rmse_nm("ankle", "clonus", maneuver)?;
        println!(
            "clonus {maneuver}: RMSE gateway run --physical {hw_rmse:.4} Nm, SimTrainer {sim_rmse:.4} Nm"
        );
        assert!(
            (hw_rmse / sim_rmse - 1.0).abs() <= 0.10,
            "{maneuver}: {hw_rmse} Nm on the physical path vs {sim_rmse} Nm simulated"
        );
        assert_eq!(
            t["metrics"]["clonus_state"],
            if maneuver == "fast-dorsiflex-hold" {
                "sustained"
            } else {
                "unsustained"
            }
        );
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
