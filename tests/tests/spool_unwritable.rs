//! A spool that cannot be written stops new trials with a fault event, instead of losing
//! trials quietly. The gateway runs as root in CI, so file permissions cannot make its spool
//! unwritable; a file-size limit on the running process (`prlimit`, as `ulimit -f` would) does,
//! whoever the user is: every write that extends a file fails with EFBIG.

use e2e::live::Login;
use e2e::{ApiClient, Server, eventually, is_online, start_gateway};
use protocol::{EventKind, LiveMessage};
use serde_json::json;
use std::time::Duration;

const DEVICE: &str = "arm-u";

/// Caps the size of every file process `pid` writes at `bytes`.
fn limit_file_size(pid: u32, bytes: u64) -> anyhow::Result<()> {
    let limit = libc::rlimit64 {
        rlim_cur: bytes,
        rlim_max: bytes,
    };
    // SAFETY: `limit` outlives the call; a null old-limit pointer is allowed.
    let rc = unsafe {
        libc::prlimit64(
            pid as libc::pid_t,
            libc::RLIMIT_FSIZE,
            &limit,
            std::ptr::null_mut(),
        )
    };
    anyhow::ensure!(
        rc == 0,
        "prlimit(RLIMIT_FSIZE): {}",
        std::io::Error::last_os_error()
    );
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_spool_that_cannot_be_written_stops_new_trials_with_a_fault_event() -> anyhow::Result<()>
{
    let server = Server::start(true).await?;
    let gw = start_gateway(&server, "demo", DEVICE, "arm", &[])?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    eventually(Duration::from_secs(60), "the gateway online", || {
        let api = &api;
        async move { Ok(is_online(api, DEVICE).await?.then_some(())) }
    })
    .await?;
    let admin = Login::new(&server, "admin@demo.local", "demo").await?;
    let mut live = admin.live(DEVICE).await?;
    let cmd = format!("/api/v1/devices/{DEVICE}/commands");

    // One page: the spool's next write (a trial record) cannot fit.
    limit_file_size(gw.child.id(), 4096)?;
    let started = admin
        .post_ok(
            &cmd,
            json!({"cmd": "start_trial", "trial_id": null, "maneuver": "passive-stretch"}),
        )
        .await?;
    assert_eq!(started["ok"], true, "{started}");
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let stopped = admin.post_ok(&cmd, json!({"cmd": "stop_trial"})).await?;
    assert_eq!(stopped["ok"], true, "{stopped}");

    // The fault is said on the bus (and reaches the live view) ...
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    let detail = loop {
        anyhow::ensure!(
            tokio::time::Instant::now() < deadline,
            "no spool fault event within 20 s\n{}",
            gw.log_tail()
        );
        if let Some(a) = live.next(Duration::from_secs(1)).await?
            && let LiveMessage::Event(e) = a.message
            && e.kind == EventKind::Fault
            && let Some(d) = e.detail.filter(|d| d.contains("spool_unwritable"))
        {
            break d;
        }
    };
    assert!(detail.contains("spool_unwritable"), "{detail}");

    // ... and no new trial starts: a trial that cannot be kept is not practised.
    let (status, refused) = admin
        .post(
            &cmd,
            json!({"cmd": "start_trial", "trial_id": null, "maneuver": "passive-stretch"}),
        )
        .await?;
    assert_eq!(status, 502, "{refused}");
    assert_eq!(refused["error"]["code"], "device_refused", "{refused}");
    let reason = refused["error"]["message"].as_str().unwrap_or_default();
    assert!(reason.contains("spool cannot be written"), "{refused}");
    // The loop itself lives on: the device is still online and answering.
    assert!(is_online(&api, DEVICE).await?, "the gateway stayed online");
    Ok(())
}
