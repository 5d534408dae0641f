//! The zenoh link end to end: trials made on simulated gateways reach the server's record
//! exactly once, complete (one sample per tick, no gaps), through crashes of either side.

use e2e::{ApiClient, Server, eventually, start_gateway};
use std::collections::HashSet;
use std::time::Duration;

/// All trials the admin can see, as (id, sample_count, tick_gaps, duration in ticks).
async fn stored_trials(api: &ApiClient) -> anyhow::Result<Vec<serde_json::Value>> {
    let v = api.get_json("/api/v1/trials?limit=500").await?;
    Ok(v.as_array().cloned().unwrap_or_default())
}

fn check_complete(trials: &[serde_json::Value]) {
    for t in trials {
        let samples = t["sample_count"].as_u64().expect("sample_count");
        let gaps = t["tick_gaps"].as_u64().expect("tick_gaps");
        assert!(
            samples > 500,
            "trial {} has only {samples} samples",
            t["id"]
        );
        assert_eq!(gaps, 0, "trial {} has {gaps} missing ticks", t["id"]);
        // A trial lasts as many milliseconds as it has samples: duration × 1000 at 1 kHz.
        if let (Some(first), Some(last)) = (t["first_tick"].as_u64(), t["last_tick"].as_u64()) {
            assert_eq!(last - first + 1, samples, "trial {}", t["id"]);
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_gateways_each_deliver_ten_complete_trials() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let _a = start_gateway(&server, "demo", "ankle-t", "ankle", &["--trials", "10"])?;
    let _b = start_gateway(&server, "demo", "arm-t", "arm", &["--trials", "10"])?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let trials = eventually(Duration::from_secs(180), "20 stored trials", || {
        let api = &api;
        async move {
            let t = stored_trials(api).await?;
            Ok((t.len() >= 20).then_some(t))
        }
    })
    .await?;
    assert_eq!(trials.len(), 20);
    let ids: HashSet<_> = trials.iter().map(|t| t["id"].to_string()).collect();
    assert_eq!(ids.len(), 20, "every trial once");
    for device in ["ankle-t", "arm-t"] {
        let n = trials.iter().filter(|t| t["device"] == device).count();
        assert_eq!(n, 10, "{device} delivered {n} trials");
    }
    check_complete(&trials);
    // The server stores its own reading of each trace; an honest gateway's summaries agree.
    let ingest = api.get_json("/api/v1/ingest").await?;
    assert_eq!(
        ingest["trials_summary_corrected"],
        serde_json::json!({}),
        "{ingest}"
    );
    Ok(())
}

/// Trial ids a gateway spooled, from its log.
fn spooled_ids(log: &str) -> HashSet<String> {
    log.lines()
        .filter(|l| l.contains("trial spooled"))
        .filter_map(|l| {
            let i = l.find("trial=")? + "trial=".len();
            Some(
                l[i..]
                    .split_whitespace()
                    .next()?
                    .trim_matches('"')
                    .to_owned(),
            )
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trials_arrive_exactly_once_when_the_server_is_killed_and_restarted() -> anyhow::Result<()>
{
    let mut server = Server::start(true).await?;
    let gw = start_gateway(&server, "demo", "arm-k", "arm", &["--trials", "8"])?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    eventually(Duration::from_secs(90), "2 stored trials", || {
        let api = &api;
        async move { Ok((stored_trials(api).await?.len() >= 2).then_some(())) }
    })
    .await?;
    // SIGKILL in the middle of the run: trials finish on the gateway while the server is down.
    server = server.kill_and_restart(Duration::from_secs(4)).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let trials = eventually(Duration::from_secs(180), "8 stored trials", || {
        let api = &api;
        async move {
            let t = stored_trials(api).await?;
            Ok((t.len() >= 8).then_some(t))
        }
    })
    .await?;
    let stored: HashSet<_> = trials
        .iter()
        .map(|t| t["id"].as_str().unwrap_or_default().to_owned())
        .collect();
    assert_eq!(trials.len(), 8, "no trial stored twice");
    assert_eq!(
        stored,
        spooled_ids(&gw.log_tail_all()),
        "every spooled trial stored"
    );
    check_complete(&trials);
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trials_arrive_exactly_once_when_the_gateway_is_killed_and_restarted() -> anyhow::Result<()>
{
    let server = Server::start(true).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    // The server refuses nothing here; to make the spool matter, the first gateway is killed
    // right after it spooled a trial, possibly before delivering it.
    let mut first = start_gateway(&server, "demo", "ankle-k", "ankle", &["--trials", "6"])?;
    eventually(Duration::from_secs(90), "a spooled trial", || {
        let first = &first;
        async move { Ok((!spooled_ids(&first.log_tail_all()).is_empty()).then_some(())) }
    })
    .await?;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    first.signal(libc::SIGKILL);
    let _ = first.child.wait();
    let before = spooled_ids(&first.log_tail_all());
    let second = start_gateway(&server, "demo", "ankle-k", "ankle", &["--trials", "2"])?;
    let want = eventually(Duration::from_secs(120), "the second run's trials", || {
        let second = &second;
        async move {
            let ids = spooled_ids(&second.log_tail_all());
            Ok((ids.len() >= 2).then_some(ids))
        }
    })
    .await?;
    let all: HashSet<String> = before.union(&want).cloned().collect();
    let trials = eventually(
        Duration::from_secs(60),
        "every spooled trial stored",
        || {
            let (api, all) = (&api, &all);
            async move {
                let t = stored_trials(api).await?;
                Ok((t.len() >= all.len()).then_some(t))
            }
        },
    )
    .await?;
    let stored: HashSet<_> = trials
        .iter()
        .map(|t| t["id"].as_str().unwrap_or_default().to_owned())
        .collect();
    assert_eq!(trials.len(), all.len(), "no trial stored twice");
    assert_eq!(stored, all);
    check_complete(&trials);
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gateway_restarted_with_a_full_spool_delivers_it() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let mut first = start_gateway(&server, "demo", "arm-s", "arm", &["--trials", "3"])?;
    // The server goes away before any trial ends: every trial must wait in the spool.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let (port, data_dir, zenoh) = (
        server.port,
        server.data_dir.clone(),
        server.zenoh_endpoint.clone(),
    );
    let restart = server.kill_and_hold();
    let spooled = eventually(Duration::from_secs(120), "3 spooled trials", || {
        let first = &first;
        async move {
            let ids = spooled_ids(&first.log_tail_all());
            Ok((ids.len() >= 3).then_some(ids))
        }
    })
    .await?;
    let status = first.terminate(Duration::from_secs(30))?;
    assert!(status.success(), "SIGTERM is a clean exit: {status}");
    assert!(
        first.log_tail_all().contains("left_in_spool=3"),
        "the first run could not deliver:\n{}",
        first.log_tail()
    );
    // Back up with the same spool while the link is still down, then the server returns.
    let holder = restart;
    let mut second = e2e::start_gateway_to(
        &zenoh,
        &data_dir,
        "demo",
        "arm-s",
        "arm",
        &["--trials", "0"],
    )?;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let server = holder.start_again(port).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let trials = eventually(Duration::from_secs(90), "the spooled trials stored", || {
        let api = &api;
        async move {
            let t = stored_trials(api).await?;
            Ok((t.len() >= 3).then_some(t))
        }
    })
    .await?;
    let stored: HashSet<_> = trials
        .iter()
        .map(|t| t["id"].as_str().unwrap_or_default().to_owned())
        .collect();
    assert_eq!(stored, spooled);
    check_complete(&trials);
    second.terminate(Duration::from_secs(30))?;
    Ok(())
}
