//! The `central` program as it is deployed: credentials from the federation's authority, a site
//! and a study registered with its commands, `central serve` on a real PostgreSQL, and a site's
//! server offering a sealed record over mutual TLS; SIGTERM stops it cleanly.

use identity::{Credentials, Holder, Role, Signer, SiteCa};
use protocol::fed::{FedAck, FedBody, FedRecord, FedWithdrawal, record_key};
use protocol::{SCHEMA_VERSION, Sealed};
use std::collections::HashMap;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use uuid::Uuid;

fn central() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_central"));
    c.env("RUST_LOG", "info,zenoh=warn");
    c
}

fn run(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

struct Serving(Child);

impl Drop for Serving {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn central_serves_a_registered_site_and_stops_on_sigterm() {
    let pg = pgtest::PgServer::start().expect("a PostgreSQL server starts");
    let db = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let creds_dir = dir.path().join("central");
    run(central()
        .args(["credentials", "--hub", "hub", "--pki"])
        .arg(dir.path().join("pki-hub"))
        .arg("--out")
        .arg(&creds_dir));
    let central_creds = Credentials::load(&creds_dir).unwrap();

    let ca = SiteCa::open_or_create(&dir.path().join("pki-a"), "site-a").unwrap();
    let issued = ca
        .issue(&Holder::Server {
            site: "site-a".into(),
            hosts: vec![],
        })
        .unwrap();
    let role = Role::Server {
        site: "site-a".into(),
    };
    let signer = Signer::generate(role.name());
    let site_dir = dir.path().join("server-a");
    Credentials::write(&site_dir, &role, &issued, ca.cert_pem(), &signer, None).unwrap();
    let site = Credentials::load(&site_dir).unwrap();
    let hub_ca = std::fs::read_to_string(central_creds.ca_path()).unwrap();
    let bundle = dir.path().join("trust.pem");
    std::fs::write(&bundle, format!("{hub_ca}{}", ca.cert_pem())).unwrap();

    let key_hex = identity::public_key_hex(&signer.verifying_key());
    run(central()
        .args(["site", "add", "--site", "site-a", "--name", "Site A"])
        .args(["--server-key", &key_hex, "--database-url", &db]));
    let study = Uuid::now_v7();
    run(central()
        .args(["study", "add", "--id", &study.to_string(), "--code", "fed"])
        .args(["--title", "Fed", "--sites", "site-a", "--database-url", &db]));

    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let log = std::fs::File::create(dir.path().join("central.log")).unwrap();
    let mut serving = Serving(
        central()
            .args([
                "serve",
                "--http",
                "127.0.0.1:0",
                "--database-url",
                &db,
                "--credentials",
            ])
            .arg(&creds_dir)
            .args(["--zenoh-listen", &endpoint, "--trust-bundle"])
            .arg(&bundle)
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap(),
    );

    let mut s = bus::BusSettings::peer(vec![endpoint.clone()], vec![]);
    s.tls = Some(bus::Tls {
        ca: bundle.clone(),
        cert: site.cert_path(),
        key: site.key_path(),
    });
    let session = s.open().await.unwrap();
    let key = record_key("site-a").unwrap();
    let record = FedRecord {
        v: SCHEMA_VERSION,
        record_id: Uuid::now_v7(),
        site: "site-a".into(),
        study,
        participant: "S-00112233445566778899aabb".into(),
        body: FedBody::Withdrawal(FedWithdrawal {
            withdrawn_at_unix_ms: 1_800_000_000_000,
        }),
    };
    let sealed = signer.seal(&key, protocol::encode(&record));
    let central_key: HashMap<String, _> = [(
        "central.hub".to_owned(),
        central_creds.signer().verifying_key(),
    )]
    .into();
    let deadline = Instant::now() + Duration::from_secs(30);
    let ack: FedAck = loop {
        assert!(
            Instant::now() < deadline,
            "no ack within 30 s: {}",
            std::fs::read_to_string(dir.path().join("central.log")).unwrap_or_default()
        );
        let replies = session
            .get(&key)
            .payload(protocol::encode(&sealed))
            .timeout(Duration::from_secs(2))
            .await
            .unwrap();
        if let Ok(reply) = replies.recv_async().await
            && let Ok(sample) = reply.result()
        {
            let answer: Sealed = protocol::decode(&sample.payload().to_bytes()).unwrap();
            let body = identity::open(&answer, &key, "central.hub", &central_key).unwrap();
            break protocol::decode(body).unwrap();
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert!(ack.stored, "{ack:?}");

    // SIGTERM: central stops by itself, successfully.
    run(Command::new("kill").args(["-TERM", &serving.0.id().to_string()]));
    let deadline = Instant::now() + Duration::from_secs(15);
    let status = loop {
        if let Some(st) = serving.0.try_wait().unwrap() {
            break st;
        }
        assert!(Instant::now() < deadline, "central ignored SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "{status}");
}
