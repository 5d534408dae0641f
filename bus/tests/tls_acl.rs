//! Real zenoh sessions over mutual TLS on loopback, with the server's access policy: an
//! enrolled device is heard on its own keys only; a device of another authority, or a
//! plain-TCP peer, never gets a link.

use bus::access::AccessPolicy;
use bus::{BusSettings, Tls};
use identity::{Credentials, Holder, Role, Signer, SiteCa};
use std::path::Path;
use std::time::Duration;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn enrol(ca: &SiteCa, out: &Path, holder: Holder) -> Credentials {
    let issued = ca.issue(&holder).unwrap();
    let role = match &holder {
        Holder::Device { site, device } => Role::Device {
            site: site.clone(),
            device: device.clone(),
            trainer: None,
        },
        Holder::Server { site, .. } => Role::Server { site: site.clone() },
        Holder::Router { site, .. } => Role::Router { site: site.clone() },
        Holder::Central { hub, .. } => Role::Central { hub: hub.clone() },
    };
    let signer = Signer::generate(role.name());
    Credentials::write(out, &role, &issued, ca.cert_pem(), &signer, None).unwrap();
    Credentials::load(out).unwrap()
}

fn tls(c: &Credentials) -> Option<Tls> {
    Some(Tls {
        ca: c.ca_path(),
        cert: c.cert_path(),
        key: c.key_path(),
    })
}

struct Site {
    _dir: tempfile::TempDir,
    endpoint: String,
    server: zenoh::Session,
    arm1: Credentials,
    arm2: Credentials,
    foreign: Credentials,
}

async fn site() -> Site {
    site_with(true).await
}

async fn site_with(policy: bool) -> Site {
    let dir = tempfile::tempdir().unwrap();
    let ca = SiteCa::open_or_create(&dir.path().join("pki"), "demo").unwrap();
    let server = enrol(
        &ca,
        &dir.path().join("server"),
        Holder::Server {
            site: "demo".into(),
            hosts: vec![],
        },
    );
    let arm1 = enrol(
        &ca,
        &dir.path().join("arm-1"),
        Holder::device("demo", "arm-1").unwrap(),
    );
    let arm2 = enrol(
        &ca,
        &dir.path().join("arm-2"),
        Holder::device("demo", "arm-2").unwrap(),
    );
    let other_ca = SiteCa::open_or_create(&dir.path().join("other-pki"), "demo").unwrap();
    let foreign = enrol(
        &other_ca,
        &dir.path().join("foreign"),
        Holder::device("demo", "arm-1").unwrap(),
    );
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let mut s = BusSettings::peer(vec![], vec![endpoint.clone()]);
    s.tls = tls(&server);
    if policy {
        s.access = Some(AccessPolicy::Server {
            devices: vec![
                ("demo".into(), "arm-1".into()),
                ("demo".into(), "arm-2".into()),
            ],
            central: None,
        });
    }
    let server = s.open().await.unwrap();
    Site {
        _dir: dir,
        endpoint,
        server,
        arm1,
        arm2,
        foreign,
    }
}

async fn device(site: &Site, c: &Credentials) -> zenoh::Session {
    let mut s = BusSettings::peer(vec![site.endpoint.clone()], vec![]);
    s.tls = tls(c);
    s.open().await.unwrap()
}

async fn received(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) -> Vec<String> {
    tokio::time::sleep(Duration::from_millis(700)).await;
    let mut keys = Vec::new();
    while let Ok(Some(s)) = sub.try_recv() {
        keys.push(s.key_expr().as_str().to_owned());
    }
    keys
}

/// arm-1 puts on each of `keys`; which of them the server's subscriber receives.
async fn heard_from_arm1(policy: bool, keys: &[&str]) -> Vec<String> {
    let site = site_with(policy).await;
    let sub = site
        .server
        .declare_subscriber("nmt/v1/demo/*/trace")
        .await
        .unwrap();
    let arm1 = device(&site, &site.arm1).await;
    tokio::time::sleep(Duration::from_millis(700)).await;
    for k in keys {
        arm1.put(*k, b"x".to_vec()).await.unwrap();
    }
    received(&sub).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_enrolled_device_is_heard_on_its_own_keys_only() {
    let heard = heard_from_arm1(
        true,
        &["nmt/v1/demo/arm-1/trace", "nmt/v1/demo/arm-2/trace"],
    )
    .await;
    assert_eq!(heard, vec!["nmt/v1/demo/arm-1/trace".to_owned()]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_device_cannot_answer_for_the_server_or_read_another_state() {
    let (own, other, stolen) = cross_device(true).await;
    assert_eq!(own, 1, "the server reads arm-2's state");
    assert_eq!(other, 0, "arm-1 may not read arm-2's state");
    assert_eq!(
        stolen, 0,
        "arm-2's trial offer never reaches arm-1's queryable"
    );
}

/// The control: without the policy the forged put reaches the server, so its refusal above is
/// the policy's doing. Between two devices there is no route even without the policy: the
/// server's peer does not broker for the peers connected to it, so the device-to-device zeros
/// above hold by topology as well; the policy is what keeps them once routers that do route sit
/// in between (multi-site work).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_the_policy_the_same_attempts_succeed() {
    let heard = heard_from_arm1(false, &["nmt/v1/demo/arm-2/trace"]).await;
    assert_eq!(heard, vec!["nmt/v1/demo/arm-2/trace".to_owned()]);
    assert_eq!(cross_device(false).await, (1, 0, 0));
}

/// (replies to the server's state query, to arm-1's query of arm-2's state, and to arm-2's
/// trial offer from arm-1's thief queryable)
async fn cross_device(policy: bool) -> (usize, usize, usize) {
    let site = site_with(policy).await;
    // arm-2 answers its own state query; arm-1 tries to take every device's trials.
    let arm2 = device(&site, &site.arm2).await;
    let _state = arm2
        .declare_queryable("nmt/v1/demo/arm-2/state")
        .callback(|q| {
            tokio::spawn(async move {
                let _ = q.reply(q.key_expr().clone(), b"state".to_vec()).await;
            });
        })
        .await
        .unwrap();
    let arm1 = device(&site, &site.arm1).await;
    let _thief = arm1
        .declare_queryable("nmt/v1/demo/*/trial")
        .callback(|q| {
            tokio::spawn(async move {
                let _ = q.reply(q.key_expr().clone(), b"stored".to_vec()).await;
            });
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(700)).await;
    let count = |replies: zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>| async move {
        let mut n = 0;
        while let Ok(r) = replies.recv_async().await {
            if r.result().is_ok() {
                n += 1;
            }
        }
        n
    };
    // The server reads arm-2's state; arm-1 may not.
    let by_server = site
        .server
        .get("nmt/v1/demo/arm-2/state")
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    let own = count(by_server).await;
    let by_arm1 = arm1
        .get("nmt/v1/demo/arm-2/state")
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    let other = count(by_arm1).await;
    let offer = arm2
        .get("nmt/v1/demo/arm-2/trial")
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    let stolen = count(offer).await;
    (own, other, stolen)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn another_authority_and_plain_tcp_get_no_link() {
    let site = site().await;
    let sub = site.server.declare_subscriber("nmt/v1/**").await.unwrap();
    let foreign = device(&site, &site.foreign).await;
    let mut plain = BusSettings::peer(vec![site.endpoint.replace("tls/", "tcp/")], vec![]);
    plain.insecure_loopback = true;
    let plain = plain.open().await.unwrap();
    tokio::time::sleep(Duration::from_millis(700)).await;
    for s in [&foreign, &plain] {
        s.put("nmt/v1/demo/arm-1/trace", b"x".to_vec())
            .await
            .unwrap();
        assert_eq!(s.info().peers_zid().await.count(), 0);
    }
    assert!(received(&sub).await.is_empty());
}
