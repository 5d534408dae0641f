//! Central over real zenoh sessions with mutual TLS on loopback, on a real PostgreSQL: a site's
//! server offers a sealed record and gets central's sealed ack; it cannot even reach another
//! site's key (central's access policy), and a site central has not registered hears nothing.

use central::link::{LinkSettings, bus_settings};
use central::{Counters, OnWithdrawal, SiteKeys, Trust, ingest, store};
use identity::{Credentials, Holder, Role, Signer, SiteCa};
use protocol::fed::{FedAck, FedBody, FedParticipant, FedRecord, record_key};
use protocol::{SCHEMA_VERSION, Sealed};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use uuid::Uuid;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn enrol(ca: &SiteCa, out: &Path, holder: Holder, role: Role) -> Credentials {
    let issued = ca.issue(&holder).unwrap();
    let signer = Signer::generate(role.name());
    Credentials::write(out, &role, &issued, ca.cert_pem(), &signer, None).unwrap();
    Credentials::load(out).unwrap()
}

fn server(dir: &Path, site: &str) -> (SiteCa, Credentials) {
    let ca = SiteCa::open_or_create(&dir.join(format!("pki-{site}")), site).unwrap();
    let creds = enrol(
        &ca,
        &dir.join(format!("server-{site}")),
        Holder::Server {
            site: site.into(),
            hosts: vec![],
        },
        Role::Server { site: site.into() },
    );
    (ca, creds)
}

async fn site_session(endpoint: &str, creds: &Credentials, bundle: &Path) -> zenoh::Session {
    let mut s = bus::BusSettings::peer(vec![endpoint.to_owned()], vec![]);
    s.tls = Some(bus::Tls {
        ca: bundle.to_path_buf(),
        cert: creds.cert_path(),
        key: creds.key_path(),
    });
    s.open().await.unwrap()
}

/// Offers `payload` on `key`; the acks that come back within two seconds.
async fn offer(session: &zenoh::Session, key: &str, payload: Vec<u8>) -> Vec<Sealed> {
    let replies = session
        .get(key)
        .payload(payload)
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    let mut out = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(sample) = r.result() {
            out.push(protocol::decode(&sample.payload().to_bytes()).unwrap());
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_site_offers_over_tls_and_only_on_its_own_key() {
    let pg = pgtest::PgServer::start().expect("a PostgreSQL server starts");
    let pool = store::connect(&pg.url()).await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let hub = SiteCa::open_or_create(&dir.path().join("pki-hub"), "hub").unwrap();
    let central_creds = enrol(
        &hub,
        &dir.path().join("central"),
        Holder::Central {
            hub: "hub".into(),
            hosts: vec![],
        },
        Role::Central { hub: "hub".into() },
    );
    let (ca_a, site_a) = server(dir.path(), "site-a");
    let (ca_b, site_b) = server(dir.path(), "site-b");
    // Site C has a certificate but is not registered at central.
    let (ca_c, site_c) = server(dir.path(), "site-c");
    let bundle = dir.path().join("trust.pem");
    std::fs::write(
        &bundle,
        [
            hub.cert_pem(),
            ca_a.cert_pem(),
            ca_b.cert_pem(),
            ca_c.cert_pem(),
        ]
        .concat(),
    )
    .unwrap();
    for (code, creds) in [("site-a", &site_a), ("site-b", &site_b)] {
        let key = identity::public_key_hex(&creds.signer().verifying_key());
        store::add_site(&pool, code, code, &key, "test")
            .await
            .unwrap();
    }
    let study = Uuid::now_v7();
    store::add_study(
        &pool,
        study,
        "fed",
        "Fed",
        OnWithdrawal::Delete,
        &["site-a", "site-b"],
        "test",
    )
    .await
    .unwrap();

    let keys = SiteKeys::default();
    let sites = keys.refresh(&pool).await.unwrap();
    assert_eq!(sites, ["site-a", "site-b"]);
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let link = LinkSettings {
        listen: vec![endpoint.clone()],
        trust_bundle: Some(bundle.clone()),
        ..Default::default()
    };
    let session = bus_settings(&link, &central_creds, &sites)
        .open()
        .await
        .unwrap();
    let trust = Trust {
        sites: keys,
        signer: central_creds.signer().clone(),
    };
    let counters = Arc::new(Counters::default());
    tokio::spawn(ingest::run(
        session.clone(),
        sites,
        trust,
        pool.clone(),
        counters.clone(),
    ));

    let a = site_session(&endpoint, &site_a, &bundle).await;
    let c = site_session(&endpoint, &site_c, &bundle).await;
    let record = |site: &str| FedRecord {
        v: SCHEMA_VERSION,
        record_id: Uuid::now_v7(),
        site: site.into(),
        study,
        participant: "S-00112233445566778899aabb".into(),
        body: FedBody::Participant(FedParticipant {
            consent_version: "v1".into(),
            consent_given_at_unix_ms: 1_800_000_000_000,
            job_title: None,
            degree: None,
            experience_years: None,
            assessments_per_month: None,
        }),
    };
    let central_key: HashMap<String, _> = [(
        "central.hub".to_owned(),
        central_creds.signer().verifying_key(),
    )]
    .into();

    // Site A, on its own key: stored, and the ack is central's, for this offer.
    let key_a = record_key("site-a").unwrap();
    let r = record("site-a");
    let sealed = site_a.signer().seal(&key_a, protocol::encode(&r));
    let mut acks = Vec::new();
    for _ in 0..20 {
        // The link and central's declarations take a moment to reach the site.
        acks = offer(&a, &key_a, protocol::encode(&sealed)).await;
        if !acks.is_empty() {
            break;
        }
    }
    assert_eq!(acks.len(), 1, "one answer, from central");
    assert_eq!(acks[0].nonce, sealed.nonce);
    let ack: FedAck =
        protocol::decode(identity::open(&acks[0], &key_a, "central.hub", &central_key).unwrap())
            .unwrap();
    assert!(ack.stored, "{ack:?}");
    assert_eq!(ack.record_id, r.record_id);

    // Site A on site B's key, sealed as well as it can: central's link drops it unseen.
    let key_b = record_key("site-b").unwrap();
    let forged = site_a
        .signer()
        .seal(&key_b, protocol::encode(&record("site-b")));
    assert!(
        offer(&a, &key_b, protocol::encode(&forged))
            .await
            .is_empty()
    );
    // Site C, unregistered, even on its own key.
    let key_c = record_key("site-c").unwrap();
    let c_offer = site_c
        .signer()
        .seal(&key_c, protocol::encode(&record("site-c")));
    assert!(
        offer(&c, &key_c, protocol::encode(&c_offer))
            .await
            .is_empty()
    );

    let stored: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM fed_records")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(stored, 1);
    assert!(counters.refusals().is_empty(), "{:?}", counters.refusals());
    drop(a);
    drop(c);
    drop(session);
}
