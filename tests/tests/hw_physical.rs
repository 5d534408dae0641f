//! `gateway run --physical` end to end: two `gateway virtual-trainer --lockstep` processes (a
//! virtual C620 on a unix-datagram CAN transport, a virtual sensor board on a real
//! pseudo-terminal, around one simulated plant each, stepped once per command so that a run
//! compares tick for tick with `SimTrainer`'s) and two gateways driving them through the
//! hardware file each printed — the path a real trainer takes apart from the CAN transport —,
//! one trainer after the other, deliver their trials to the server, complete, as the simulated gateways do; the arm's
//! spasticity and the ankle's clonus trials are compared with `gateway simulate`'s RMSE
//! within 10 %, over the same span of the same motion.
//! A second test shows the faults over the same path, the free-running virtual trainer told
//! to show them.

use e2e::{ApiClient, Proc, Server, artifacts_dir, binary, eventually, start_gateway};
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

/// The spasticity the arm's physical gateway renders (`gateway run --condition`), as in
/// `gateway/tests/hw_virtual.rs`.
const SPASTICITY: &str = "sp-biceps-2";

/// Scripted trials per gateway: the arm's cycle (passive stretch twice, slow stretch) five
/// passive stretches in seven, the ankle's (fast dorsiflexion held, released, slow) each three
/// times, so that a stall of the shared machine around one trial leaves others to compare.
const ARM_TRIALS: u32 = 7;
const ANKLE_TRIALS: u32 = 9;

/// The tests here run one at a time: each starts real-time processes (virtual trainers and
/// gateways) whose 1 kHz pace a shared machine keeps better without the other's.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Starts `gateway virtual-trainer` and waits for the hardware file it writes.
fn start_virtual_trainer(trainer: &str) -> anyhow::Result<(Proc, PathBuf)> {
    start_virtual_trainer_in(trainer, "trials", &["--lockstep"])
}

fn start_virtual_trainer_in(
    trainer: &str,
    tag: &str,
    extra: &[&str],
) -> anyhow::Result<(Proc, PathBuf)> {
    let dir = artifacts_dir().join(format!("virtual-{trainer}-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let file = dir.join("trainer.toml");
    let mut cmd = Command::new(binary("gateway")?);
    cmd.args(["virtual-trainer", "--trainer", trainer, "--dir"])
        .arg(&dir)
        .arg("--out")
        .arg(&file)
        .args(extra)
        .env("RUST_LOG", "info");
    let p = Proc::spawn(&format!("virtual-{trainer}-{tag}"), &mut cmd)?;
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

/// The spans of ticks a gateway's loop spent faulted, from its log (`fault: torque off
/// tick=N` … `fault cleared tick=M`; a fault still on at the end runs to `u64::MAX`).
fn fault_spans(log: &str) -> Vec<std::ops::Range<u64>> {
    let tick = |line: &str| {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix("tick="))
            .and_then(|t| t.parse::<u64>().ok())
    };
    let mut spans = vec![];
    let mut open = None;
    for line in log.lines() {
        if line.contains("fault: torque off") {
            if let Some(t) = tick(line) {
                open.get_or_insert(t);
            }
        } else if line.contains("fault cleared")
            && let (Some(from), Some(to)) = (open, tick(line))
        {
            spans.push(from..to + 1);
            open = None;
        }
    }
    if let Some(from) = open {
        spans.push(from..u64::MAX);
    }
    spans
}

/// How long before the compared span the loop must have run without a fault: a fault turns
/// the torque off and resets the controller, whose tracking takes this long to settle again.
const SETTLE_TICKS: u64 = 300;

/// One run's columns: what the comparison needs of a trace.
#[derive(Debug, Default)]
struct Series {
    tick: Vec<u64>,
    angle_deg: Vec<f64>,
    torque_desired_nm: Vec<f64>,
    torque_estimated_nm: Vec<f64>,
}

impl Series {
    fn len(&self) -> usize {
        self.angle_deg.len()
    }

    /// RMSE of the desired torque against the trainer's measured interaction torque (4.18)
    /// over `window` (sample indices) — what a trial's `rmse_nm` is where the trainer has no
    /// ground truth, on a span both runs share.
    fn rmse_nm(&self, window: std::ops::Range<usize>) -> f64 {
        let n = window.len();
        let sum: f64 = window
            .map(|i| (self.torque_desired_nm[i] - self.torque_estimated_nm[i]).powi(2))
            .sum();
        (sum / n as f64).sqrt()
    }
}

/// Column `name` of a JSON object of columns (a stored trace) as numbers.
fn column(doc: &serde_json::Value, name: &str) -> anyhow::Result<Vec<f64>> {
    doc[name]
        .as_array()
        .ok_or_else(|| anyhow::anyhow!("no column {name}"))?
        .iter()
        .map(|v| match v {
            // A sample the trainer could not read (NaN) is written as null.
            serde_json::Value::Null => Ok(f64::NAN),
            v => v
                .as_f64()
                .ok_or_else(|| anyhow::anyhow!("{name}: not a number")),
        })
        .collect()
}

/// `gateway simulate`'s run of the maneuver, and the span of it that the research's tracking
/// figure covers (sample indices): for spasticity the first second of the stretch after the
/// approach (`gateway::sim::tracking_rmse_nm`'s window), for clonus the whole maneuver.
fn simulated(
    trainer: &str,
    condition: &str,
    maneuver: &str,
) -> anyhow::Result<(Series, std::ops::Range<usize>)> {
    let out = Command::new(binary("gateway")?)
        .args(["simulate", "--trainer", trainer, "--condition", condition])
        .args(["--maneuver", maneuver, "--format", "json"])
        .output()?;
    anyhow::ensure!(out.status.success(), "gateway simulate failed");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let samples = doc["samples"].as_array().cloned().unwrap_or_default();
    anyhow::ensure!(!samples.is_empty(), "no samples from gateway simulate");
    let mut s = Series::default();
    let mut window = 0..samples.len();
    // The approach before the script, and the length of the research's window (seed 4.2D).
    const APPROACH_S: f64 = 0.4;
    let spasticity = condition.starts_with("sp-");
    let (mut first, mut last) = (None, 0);
    for (i, x) in samples.iter().enumerate() {
        let f = |k: &str| x[k].as_f64().unwrap_or(f64::NAN);
        s.angle_deg.push(f("angle_deg"));
        s.torque_desired_nm.push(f("torque_desired_nm"));
        s.torque_estimated_nm.push(f("torque_estimated_nm"));
        let script_s = f("t_s") - APPROACH_S;
        if spasticity && (0.0..1.0).contains(&script_s) {
            first.get_or_insert(i);
            last = i + 1;
        }
    }
    if spasticity {
        window = first.ok_or_else(|| anyhow::anyhow!("no stretch in the simulated run"))?..last;
    }
    Ok((s, window))
}

/// The stored trace of trial `id`, read back through the server.
async fn stored(api: &ApiClient, id: &str) -> anyhow::Result<Series> {
    let doc = api.get_json(&format!("/api/v1/trials/{id}/trace")).await?;
    let tick = doc["tick"]
        .as_array()
        .ok_or_else(|| anyhow::anyhow!("no column tick"))?
        .iter()
        .map(|v| {
            v.as_u64()
                .ok_or_else(|| anyhow::anyhow!("tick: not a count"))
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(Series {
        tick,
        angle_deg: column(&doc, "angle_deg")?,
        torque_desired_nm: column(&doc, "torque_desired_nm")?,
        torque_estimated_nm: column(&doc, "torque_estimated_nm")?,
    })
}

/// Where `sim`'s samples start in `hw` (an offset into `hw`), and the part of `window` both
/// hold: the shift that brings the two joint-angle paths closest. A trial over the command
/// path starts its trace at the start command and its maneuver a few ticks later (the trainee
/// is told over a socket), and its stop comes after a wall-clock wait, so that the trace may
/// end a few dozen ticks before the simulated run does: the runs are compared on the same span
/// of the same motion — at least 90 % of `window` — not sample `i` with sample `i`.
fn offset_of(
    hw: &Series,
    sim: &Series,
    window: &std::ops::Range<usize>,
) -> Option<(usize, std::ops::Range<usize>)> {
    let least = window.len() * 9 / 10;
    (0..=2_000usize)
        .map_while(|lag| {
            let end = (window.end + lag).min(hw.len()).checked_sub(lag)?;
            (end >= window.start + least).then_some((lag, window.start..end))
        })
        .map(|(lag, span)| {
            let n = span.len() as f64;
            let mse: f64 = span
                .clone()
                .map(|i| (hw.angle_deg[i + lag] - sim.angle_deg[i]).powi(2))
                .sum::<f64>()
                / n;
            (lag, span, mse)
        })
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .map(|(lag, span, _)| (lag, span))
}

/// One trainer of the trials test: which gateway, which condition, what is compared.
struct Rig {
    trainer: &'static str,
    device: &'static str,
    condition: &'static str,
    trials: u32,
    compared: &'static [&'static str],
}

const RIGS: [Rig; 2] = [
    Rig {
        trainer: "arm",
        device: "arm-hw",
        condition: SPASTICITY,
        trials: ARM_TRIALS,
        compared: &["passive-stretch"],
    },
    Rig {
        trainer: "ankle",
        device: "ankle-hw",
        condition: "clonus",
        trials: ANKLE_TRIALS,
        compared: &["fast-dorsiflex-hold", "fast-dorsiflex-release"],
    },
];

/// Rounds of scripted trials a maneuver may take to find one that ran its compared span
/// without a fault (`NMT_E2E_HW_ROUNDS`): a stall of the shared machine can fault every trial of
/// a maneuver in one round, and three rounds in a row have not been seen to.
fn rounds() -> u32 {
    std::env::var("NMT_E2E_HW_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|n| *n > 0)
        .unwrap_or(3)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn physical_gateways_on_virtual_trainers_store_their_trials() -> anyhow::Result<()> {
    let _one = ONE_AT_A_TIME.lock().await;
    let server = Server::start(true).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    // One trainer at a time: a virtual trainer and its gateway are three threads at real-time
    // priority each keeping a 1 kHz pace; two such pairs beside the server on 2 cores fell
    // behind (stale faults) every second or so, one pair every few seconds.
    for rig in &RIGS {
        let mut pending: Vec<&str> = rig.compared.to_vec();
        let mut seen = std::collections::HashSet::new();
        let mut round = 0;
        while !pending.is_empty() {
            round += 1;
            let (trials, gw) = run_round(&server, &api, rig, &seen).await?;
            seen.extend(
                trials
                    .iter()
                    .filter_map(|t| t["id"].as_str().map(str::to_owned)),
            );
            pending = compare(&api, rig, &trials, &gw, &pending).await?;
            if !pending.is_empty() {
                let faults = fault_spans(&gw.log_tail_all()).len();
                anyhow::ensure!(
                    round < rounds(),
                    "{} {pending:?}: in {round} rounds no trial ran its compared span without a \
                     fault ({faults} faults in the last round); the gateway's log:\n{}",
                    rig.condition,
                    gw.log_tail()
                );
                println!(
                    "{} {pending:?}: round {round} had no fault-free trial ({faults} faults in \
                     the gateway's run); another round",
                    rig.condition
                );
            }
        }
    }
    Ok(())
}

/// One round of a rig: a fresh virtual trainer and a `gateway run --physical` on it running the
/// rig's scripted trials; returns them once stored (the trials in `seen` were earlier rounds'),
/// with the gateway for its log.
async fn run_round(
    server: &Server,
    api: &ApiClient,
    rig: &Rig,
    seen: &std::collections::HashSet<String>,
) -> anyhow::Result<(Vec<serde_json::Value>, Proc)> {
    let (vt, file) = start_virtual_trainer(rig.trainer)?;
    let file = file.to_string_lossy().into_owned();
    let n = rig.trials.to_string();
    let wait = physical_wait();
    let gw = start_gateway(
        server,
        "demo",
        rig.device,
        rig.trainer,
        &[
            "--physical",
            &file,
            "--condition",
            rig.condition,
            "--trials",
            &n,
            "--wait",
            &wait,
        ],
    )?;
    let want = rig.trials as usize;
    let trials = eventually(
        Duration::from_secs(300),
        "every trial stored",
        || async move {
            let v = api.get_json("/api/v1/trials?limit=500").await?;
            let t: Vec<_> = v
                .as_array()
                .cloned()
                .unwrap_or_default()
                .into_iter()
                .filter(|t| {
                    t["device"] == rig.device
                        && t["id"].as_str().is_some_and(|id| !seen.contains(id))
                })
                .collect();
            Ok((t.len() >= want).then_some(t))
        },
    )
    .await
    .map_err(|e| {
        anyhow::anyhow!(
            "{e}\n--- gateway ---\n{}\n--- virtual trainer ---\n{}",
            gw.log_tail(),
            vt.log_tail()
        )
    })?;
    assert_eq!(
        trials.len(),
        want,
        "{} delivered {} trials",
        rig.device,
        trials.len()
    );
    for t in &trials {
        let samples = t["sample_count"].as_u64().expect("sample_count");
        assert!(
            samples > 500,
            "trial {} has only {samples} samples",
            t["id"]
        );
        assert_eq!(t["tick_gaps"].as_u64(), Some(0), "trial {}", t["id"]);
        assert_eq!(t["condition"], rig.condition, "trial {}", t["id"]);
    }
    assert!(
        gw.log_tail_all().contains("driving the physical trainer"),
        "{} ran on the hardware path",
        gw.name
    );
    // The virtual trainee was told each maneuver over the hardware file's trainee socket.
    let begun = vt
        .log_tail_all()
        .matches("the virtual trainee begins")
        .count();
    assert_eq!(begun, want, "{}: {begun} maneuvers begun", vt.name);
    Ok((trials, gw))
}

/// Each compared maneuver renders with SimTrainer's RMSE within 10 %: a stored trial's RMSE
/// of the desired against the measured interaction torque (4.18) — the trainer has no ground
/// truth on hardware; `gateway/tests/hw_virtual.rs` compares the felt torque in process —
/// beside `gateway simulate`'s of the same measurement, over the same span of the same
/// motion (the research's window for spasticity, the whole maneuver for clonus). A trial is
/// compared only if the loop ran that span, and the settling time before it, without a fault
/// (this shared machine can stall the loop or a virtual device for milliseconds). Returns the
/// maneuvers of `maneuvers` that no trial of this round could be compared on.
async fn compare<'m>(
    api: &ApiClient,
    rig: &Rig,
    trials: &[serde_json::Value],
    gw: &Proc,
    maneuvers: &[&'m str],
) -> anyhow::Result<Vec<&'m str>> {
    let faults = fault_spans(&gw.log_tail_all());
    let mut uncompared = vec![];
    for &maneuver in maneuvers {
        let (sim, window) = simulated(rig.trainer, rig.condition, maneuver)?;
        let of_maneuver: Vec<_> = trials
            .iter()
            .filter(|t| t["maneuver"] == maneuver)
            .collect();
        let mut found = None;
        for t in &of_maneuver {
            let id = t["id"].as_str().expect("trial id").to_owned();
            let hw = stored(api, &id).await?;
            let Some((lag, span)) = offset_of(&hw, &sim, &window) else {
                anyhow::bail!(
                    "trial {id} ({} samples) holds less than 90 % of the simulated span {window:?}",
                    hw.len()
                );
            };
            let ticks = hw.tick[span.start + lag].saturating_sub(SETTLE_TICKS)
                ..hw.tick[span.end + lag - 1] + 1;
            if faults
                .iter()
                .all(|f| f.end <= ticks.start || f.start >= ticks.end)
            {
                found = Some((t, id, hw, lag, span));
                break;
            }
        }
        let Some((t, id, hw, lag, span)) = found else {
            uncompared.push(maneuver);
            continue;
        };
        let sim_rmse = sim.rmse_nm(span.clone());
        let hw_rmse = hw.rmse_nm(span.start + lag..span.end + lag);
        let angle_rmse_deg = (span
            .clone()
            .map(|i| (hw.angle_deg[i + lag] - sim.angle_deg[i]).powi(2))
            .sum::<f64>()
            / span.len() as f64)
            .sqrt();
        println!(
            "{} {maneuver}: RMSE over {} samples (trial {id} from sample {}, paths {angle_rmse_deg:.2}° \
             apart; {} faults in the gateway's run): gateway run --physical {hw_rmse:.4} Nm, \
             SimTrainer {sim_rmse:.4} Nm ({:+.1} %); the whole trial's rmse_nm {:.4} Nm",
            rig.condition,
            span.len(),
            span.start + lag,
            faults.len(),
            (hw_rmse / sim_rmse - 1.0) * 100.0,
            t["metrics"]["rmse_nm"].as_f64().unwrap_or(f64::NAN),
        );
        assert!(
            (hw_rmse / sim_rmse - 1.0).abs() <= 0.10,
            "{} {maneuver}: {hw_rmse} Nm on the physical path vs {sim_rmse} Nm simulated",
            rig.condition
        );
        let clonus_state = match maneuver {
            "fast-dorsiflex-hold" => Some("sustained"),
            "fast-dorsiflex-release" => Some("unsustained"),
            _ => None,
        };
        if let Some(want) = clonus_state {
            assert_eq!(t["metrics"]["clonus_state"], want, "trial {id}");
        }
    }
    Ok(uncompared)
}

/// How the physical gateways' loops wait for each tick (`NMT_E2E_HW_WAIT`): by default
/// `hybrid`, as a trainer computer runs it (`deploy/gateway.env`). With `sleep`, the
/// program's default for shared machines, this VM's late wake-ups left the loop ≥ 3 ticks
/// behind about once a second (stale faults: 14 in the ankle's run, one clonus maneuver
/// with no fault-free trial); with `hybrid`, 1.
fn physical_wait() -> String {
    std::env::var("NMT_E2E_HW_WAIT").unwrap_or_else(|_| "hybrid".into())
}

/// Waits until `log()` satisfies `pred`, or fails with `what` and the log's tail.
fn wait_log(proc: &Proc, what: &str, secs: u64, pred: impl Fn(&str) -> bool) -> anyhow::Result<()> {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while Instant::now() < deadline {
        if pred(&proc.log_tail_all()) {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    anyhow::bail!("{what}: not seen in {}:\n{}", proc.name, proc.log_tail())
}

/// Fault events raised and cleared so far, from the gateway's log.
fn fault_counts(log: &str) -> (usize, usize) {
    (
        log.matches("fault: torque off").count(),
        log.matches("fault cleared").count(),
    )
}

/// Over the cross-process path: the virtual devices show a fault on request (ESC silent, ESC
/// over-temperature, a CRC-failure burst, then the board unplugged for good), and the gateway
/// running `--physical` raises each as its fault event, clears the recoverable ones, and
/// runs on — its trials still reach the server. (The torque-zero-within-two-ticks timing of
/// each is shown tick by tick in `gateway/tests/hw_virtual.rs`.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn faults_on_the_physical_path_are_raised_and_the_gateway_lives_on() -> anyhow::Result<()> {
    let _one = ONE_AT_A_TIME.lock().await;
    let server = Server::start(true).await?;
    let (vt, file) = start_virtual_trainer_in("ankle", "faults", &[])?;
    let trainee = file.with_file_name("trainee.sock");
    let file = file.to_string_lossy().into_owned();
    let mut gw = start_gateway(
        &server,
        "demo",
        "ankle-hw",
        "ankle",
        &["--physical", &file, "--trials", "2"],
    )?;
    wait_log(&gw, "the physical trainer", 30, |l| {
        l.contains("driving the physical trainer")
    })?;
    let socket = std::os::unix::net::UnixDatagram::unbound()?;
    let say = |word: &str| socket.send_to(word.as_bytes(), &trainee).map(|_| ());
    let mut injections = 0;
    for (word, want) in [
        ("over-temperature", "over_temperature"),
        ("esc-silent", "esc_missing"),
        ("crc-burst", "serial_crc_burst"),
    ] {
        // Into a healthy loop (a fault already active keeps its own cause, so a `stale` the
        // loaded machine raises at that moment hides the injected one: tried up to 5 times).
        let needle = format!("fault=\"{want}\"");
        let mut seen = false;
        for _ in 0..5 {
            wait_log(&gw, "no active fault", 30, |l| {
                let (raised, cleared) = fault_counts(l);
                raised == cleared
            })?;
            say(&format!("fault:{word}"))?;
            seen = wait_log(&gw, &needle, 10, |l| l.contains(&needle)).is_ok();
            say("fault:clear")?;
            injections += 2;
            wait_log(&gw, "the fault clears", 10, |l| {
                let (raised, cleared) = fault_counts(l);
                raised == cleared
            })?;
            if seen {
                break;
            }
        }
        anyhow::ensure!(
            seen,
            "{needle} not raised in 5 injections: {}",
            gw.log_tail()
        );
    }
    say("fault:unplug")?;
    wait_log(&gw, "serial_disconnected", 10, |l| {
        l.contains("fault=\"serial_disconnected\"")
    })?;
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        gw.child.try_wait()?.is_none(),
        "the gateway lives on: {}",
        gw.log_tail()
    );
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let trials = eventually(Duration::from_secs(60), "2 stored trials", || {
        let api = &api;
        async move {
            let v = api.get_json("/api/v1/trials?limit=500").await?;
            let t = v.as_array().cloned().unwrap_or_default();
            Ok((t.len() >= 2).then_some(t))
        }
    })
    .await?;
    assert!(trials.iter().all(|t| t["tick_gaps"].as_u64() == Some(0)));
    gw.terminate(Duration::from_secs(10))?;
    let shown = vt
        .log_tail_all()
        .matches("the virtual devices show a fault")
        .count();
    assert_eq!(
        shown,
        injections + 1,
        "each fault and its clear, and the unplug"
    );
    Ok(())
}
