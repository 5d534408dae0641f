//! A client nobody here wrote decodes our frames: `tests/python/decode_live.py`, written only
//! with PyPI's `eclipse-zenoh` and `cbor2` from protocol/README.md, listens as a zenoh peer
//! beside the server, decodes a live gateway's trace frames, events and `state` reply, and
//! checks them. Its values must equal, sample for sample, what our server forwards over the
//! WebSocket for the same ticks.

use e2e::live::Login;
use e2e::{Server, free_port, python, start_gateway, workspace_root};
use protocol::LiveMessage;
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

const COLUMNS: [&str; 5] = [
    "angle_deg",
    "velocity_dps",
    "torque_desired_nm",
    "torque_user_nm",
    "torque_estimated_nm",
];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_decodes_live_frames_to_the_values_the_server_forwards() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let py_endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut py = Command::new(python()?)
        .arg(workspace_root().join("tests/python/decode_live.py"))
        .args([
            "--listen",
            &py_endpoint,
            "--site",
            "demo",
            "--device",
            "arm-p",
        ])
        .args(["--seconds", "3"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()?;
    let stdout = py.stdout.take().expect("piped");
    let (lines_tx, mut lines_rx) = tokio::sync::mpsc::unbounded_channel::<String>();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if lines_tx.send(line).is_err() {
                break;
            }
        }
    });
    let ready = tokio::time::timeout(Duration::from_secs(30), lines_rx.recv())
        .await?
        .ok_or_else(|| anyhow::anyhow!("the Python client exited before it was ready"))?;
    assert_eq!(ready, r#"{"ready": true}"#);

    let _gw = start_gateway(
        &server,
        "demo",
        "arm-p",
        "arm",
        &["--connect", &py_endpoint, "--insecure-loopback"],
    )?;
    let instructor = Login::new(&server, "instructor@demo.local", "demo").await?;
    let mut ws = e2e::eventually(Duration::from_secs(30), "the live socket of arm-p", || {
        let i = &instructor;
        async move { Ok(i.live("arm-p").await.ok()) }
    })
    .await?;
    // The WebSocket watches while Python collects (it stops 3 s after its first frame).
    let mut forwarded: HashMap<u64, protocol::TraceFrame> = HashMap::new();
    let mut lines = vec![];
    let status = loop {
        while let Ok(l) = lines_rx.try_recv() {
            lines.push(l);
        }
        if let Some(st) = py.try_wait()? {
            while let Some(l) = lines_rx.recv().await {
                lines.push(l);
            }
            break st;
        }
        if let Some(a) = ws.next(Duration::from_millis(50)).await?
            && let LiveMessage::Frame(f) = a.message
        {
            forwarded.insert(f.first_tick, f);
        }
    };
    // Frames still in flight to the WebSocket.
    for a in ws.collect(Duration::from_millis(500)).await? {
        if let LiveMessage::Frame(f) = a.message {
            forwarded.insert(f.first_tick, f);
        }
    }

    let mut summary = None;
    let mut decoded = vec![];
    for l in &lines {
        let v: serde_json::Value = serde_json::from_str(l)?;
        if let Some(f) = v.get("frame") {
            decoded.push(f.clone());
        } else if let Some(s) = v.get("summary") {
            summary = Some(s.clone());
        }
    }
    let summary = summary.expect("the Python client prints a summary");
    println!("python summary: {summary}");
    assert!(
        status.success(),
        "the Python client's checks failed: {summary}"
    );
    assert_eq!(summary["failures"], serde_json::json!([]));
    assert_eq!(summary["state"]["device"], "arm-p");
    assert_eq!(summary["state"]["trainer"], "arm");
    assert!(
        decoded.len() >= 100,
        "Python decoded only {} frames in 3 s",
        decoded.len()
    );

    // Every frame Python decoded that the WebSocket also carried holds the same numbers.
    let mut compared = 0;
    for f in &decoded {
        let tick = f["first_tick"].as_u64().expect("first_tick");
        let Some(ours) = forwarded.get(&tick) else {
            continue;
        };
        let cols = [
            &ours.angle_deg,
            &ours.velocity_dps,
            &ours.torque_desired_nm,
            &ours.torque_user_nm,
            &ours.torque_estimated_nm,
        ];
        for (name, col) in COLUMNS.iter().zip(cols) {
            let theirs: Vec<f32> = f[name]
                .as_array()
                .expect("column")
                .iter()
                .map(|x| x.as_f64().expect("float") as f32)
                .collect();
            assert_eq!(&theirs, col, "{name} of the frame at tick {tick}");
        }
        compared += 1;
    }
    println!(
        "compared {compared} frames (Python decoded {}, the WebSocket carried {})",
        decoded.len(),
        forwarded.len()
    );
    assert!(compared >= 100, "only {compared} frames seen by both");
    Ok(())
}
