//! The zenoh side: a fake gateway (liveliness token + `state` queryable) on loopback.

use crate::helpers::*;
use protocol::keys::{DeviceKey, leaf};
use protocol::{ConditionId, DeviceState, SCHEMA_VERSION, TrainerKind};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

async fn gateway_session(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("listen/endpoints", "[]").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    zenoh::open(c).await.unwrap()
}

/// Serves `state` for `dk` with `payload`, sealed by `signer` for the server's request as a
/// gateway does, until the session closes.
async fn serve_state(
    session: &zenoh::Session,
    dk: &DeviceKey,
    payload: Vec<u8>,
    signer: identity::Signer,
) -> zenoh::query::Queryable<()> {
    let key = dk.key(leaf::STATE);
    session
        .declare_queryable(key.clone())
        .callback(move |q| {
            let (key, payload, signer) = (key.clone(), payload.clone(), signer.clone());
            tokio::spawn(async move {
                let nonce = q
                    .payload()
                    .and_then(|p| protocol::decode::<protocol::Sealed>(&p.to_bytes()).ok())
                    .map(|s| s.nonce)
                    .unwrap_or_default();
                let sealed = signer.seal_with_nonce(&key, payload, nonce);
                let _ = q.reply(key, protocol::encode(&sealed)).await;
            });
        })
        .await
        .unwrap()
}

fn state(dk: &DeviceKey, trainer: TrainerKind) -> Vec<u8> {
    protocol::encode(&DeviceState {
        v: SCHEMA_VERSION,
        site: dk.site.clone(),
        device: dk.device.clone(),
        trainer,
        condition: ConditionId::Healthy,
        parameter_set: "arm-default@1".into(),
        jitter_pct: 0.0,
        trial_id: None,
        estopped: false,
        fault: None,
        tick: 0,
    })
}

async fn wait_for(what: &str, mut cond: impl AsyncFnMut() -> bool) {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(15) {
        if cond().await {
            return;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("timed out waiting for {what}");
}

async fn devices(s: &TestClient) -> Vec<protocol::DeviceInfo> {
    s.get("/api/v1/devices").await.json().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn devices_come_online_and_go_offline_with_their_liveliness() {
    let port = free_port();
    let app = spawn_app_with(|s| {
        s.no_zenoh = false;
        s.insecure_loopback = true;
        s.zenoh_listen = format!("tcp/127.0.0.1:{port}");
    })
    .await;
    let student = app.login_demo(STUDENT).await;

    let gw = gateway_session(port).await;
    let arm = DeviceKey::new("demo", "arm-7").unwrap();
    let signer = server::testkit::enroll(&app.db, "demo", "arm-7").await;
    let _q = serve_state(&gw, &arm, state(&arm, TrainerKind::Arm), signer).await;
    let token = gw
        .liveliness()
        .declare_token(arm.key(leaf::ALIVE))
        .await
        .unwrap();

    wait_for("arm-7 online", async || {
        devices(&student)
            .await
            .iter()
            .any(|d| d.id == "arm-7" && d.online)
    })
    .await;
    let d = devices(&student)
        .await
        .into_iter()
        .find(|d| d.id == "arm-7")
        .unwrap();
    assert_eq!(d.trainer, TrainerKind::Arm);
    assert_eq!(d.site, "demo");

    token.undeclare().await.unwrap();
    wait_for("arm-7 offline", async || {
        devices(&student)
            .await
            .iter()
            .any(|d| d.id == "arm-7" && !d.online)
    })
    .await;
    gw.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gateways_up_before_the_server_are_seen_and_unknown_sites_created() {
    let port = free_port();
    // The gateway listens; the server connects to it and must catch its existing token.
    let gw = {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"peer\"").unwrap();
        c.insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
            .unwrap();
        zenoh::open(c).await.unwrap()
    };
    let ankle = DeviceKey::new("clinic-b", "ankle-3").unwrap();
    let signer = identity::Signer::generate("clinic-b/ankle-3".into());
    let _q = serve_state(
        &gw,
        &ankle,
        state(&ankle, TrainerKind::Ankle),
        signer.clone(),
    )
    .await;
    let _token = gw
        .liveliness()
        .declare_token(ankle.key(leaf::ALIVE))
        .await
        .unwrap();

    let server_port = free_port();
    let app = spawn_app_with(|s| {
        s.no_zenoh = false;
        s.insecure_loopback = true;
        s.sites = vec!["demo".into(), "clinic-b".into()];
        s.zenoh_listen = format!("tcp/127.0.0.1:{server_port}");
        s.zenoh_connect = vec![format!("tcp/127.0.0.1:{port}")];
    })
    .await;
    // Enrolled once the server runs: it reloads the enrolments within two seconds.
    server::testkit::enroll_key(&app.db, "clinic-b", "ankle-3", &signer).await;
    let admin = app.login_demo(ADMIN).await;
    wait_for("ankle-3 online", async || {
        devices(&admin)
            .await
            .iter()
            .any(|d| d.id == "ankle-3" && d.site == "clinic-b" && d.online)
    })
    .await;
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM sites WHERE code = 'clinic-b'")
        .fetch_one(&app.db)
        .await
        .unwrap();
    assert_eq!(n, 1);
    // A student of another site does not see it.
    let student = app.login_demo(STUDENT).await;
    assert!(devices(&student).await.iter().all(|d| d.site == "demo"));
    gw.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_state_payloads_are_counted_not_fatal() {
    let port = free_port();
    let app = spawn_app_with(|s| {
        s.no_zenoh = false;
        s.insecure_loopback = true;
        s.zenoh_listen = format!("tcp/127.0.0.1:{port}");
        s.device_timeout_ms = 500;
    })
    .await;
    let gw = gateway_session(port).await;
    let bad = DeviceKey::new("demo", "bad-1").unwrap();
    // Enrolled devices whose sealed state is garbage, or names another device.
    let bad_signer = server::testkit::enroll(&app.db, "demo", "bad-1").await;
    let liar_signer = server::testkit::enroll(&app.db, "demo", "liar-1").await;
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let _q = serve_state(&gw, &bad, vec![0xff, 0x00, 0x13], bad_signer).await;
    let _t = gw
        .liveliness()
        .declare_token(bad.key(leaf::ALIVE))
        .await
        .unwrap();
    let wrong = DeviceKey::new("demo", "liar-1").unwrap();
    // Claims to be another device.
    let _q2 = serve_state(
        &gw,
        &wrong,
        state(&DeviceKey::new("demo", "arm-1").unwrap(), TrainerKind::Arm),
        liar_signer,
    )
    .await;
    let _t2 = gw
        .liveliness()
        .declare_token(wrong.key(leaf::ALIVE))
        .await
        .unwrap();

    let counters = app.counters.clone();
    wait_for("malformed counted", async || {
        counters.malformed.load(Ordering::Relaxed) >= 1
            && counters.mismatched_state.load(Ordering::Relaxed) >= 1
    })
    .await;
    // The server still answers, and neither device was stored.
    let admin = app.login_demo(ADMIN).await;
    let list = devices(&admin).await;
    assert!(
        list.iter()
            .all(|d| d.id != "bad-1" && d.id != "liar-1" && d.id != "arm-1"),
        "{list:?}"
    );
    gw.close().await.unwrap();
}
