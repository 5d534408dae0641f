//! Issue 16 end to end: a real site server with a simulated trainer and a consenting
//! participant delivers the participant's trials, through its outbox, to a real `central` on
//! a real PostgreSQL over mutual TLS. Central ends with each trial exactly once, also when
//! central dies mid-stream and the site server is SIGKILLed with records still in its outbox
//! and started again.

use e2e::federation::start_central;
use e2e::{ApiClient, Server, binary, eventually, free_port, start_gateway};
use serde_json::{Value, json};
use sqlx::postgres::PgPoolOptions;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use uuid::Uuid;

fn central_cli(args: &[&str]) -> anyhow::Result<String> {
    let out = Command::new(binary("central")?).args(args).output()?;
    anyhow::ensure!(
        out.status.success(),
        "central {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

async fn login_form(b: &e2e::Browser, email: &str, password: &str) -> anyhow::Result<()> {
    let t = Duration::from_secs(20);
    for (css, v) in [("#email", email), ("#password", password)] {
        let f = b.wait_css(css, t).await?;
        f.clear().await?;
        f.send_keys(v).await?;
    }
    b.wait_css("form#login button[type=submit]", t)
        .await?
        .click()
        .await?;
    Ok(())
}

/// Central's page in real Chromium: a wrong password is told, the researcher logs in and sees
/// the study with site `demo`'s trial count, the pooled reports and the export links, and
/// axe-core finds no WCAG 2.1 A/AA violation on it.
async fn central_page(http: &str, login: (&str, &str), trials: usize) -> anyhow::Result<()> {
    let b = e2e::Browser::start().await?;
    let t = Duration::from_secs(20);
    b.client.goto(&format!("http://{http}/")).await?;
    login_form(&b, login.0, "not the password at all").await?;
    let said = eventually(t, "the wrong password is told", || {
        let b = &b;
        async move {
            let e = b.wait_css("#login-error", t).await?.text().await?;
            Ok((!e.is_empty()).then_some(e))
        }
    })
    .await?;
    anyhow::ensure!(said.contains("password"), "the login error: {said}");
    login_form(&b, login.0, login.1).await?;
    let row = b
        .wait_css("article.study tbody tr[data-site=demo] td:nth-child(5)", t)
        .await?;
    assert_eq!(row.text().await?, trials.to_string(), "the site's trials");
    let form = b.wait_css("form#login", t).await?;
    assert!(
        !form.is_displayed().await?,
        "the login form goes once logged in"
    );
    b.wait_css("article.study .classification table", t).await?;
    b.wait_css("article.study .reflex table", t).await?;
    let href = b
        .attr("article.study .exports a[data-file='trials.csv']", "href")
        .await?
        .unwrap_or_default();
    assert!(href.ends_with("/export/trials.csv"), "{href}");
    eprintln!(
        "screenshot: {}",
        b.screenshot("central-page").await?.display()
    );
    let axe = e2e::axe_source()?;
    let violations = b.axe_violations(&axe, "central").await?;
    assert!(violations.is_empty(), "central's page: {violations:#?}");
    b.close().await
}

/// The demo student withdraws their consent to the site's first study.
async fn student_after_restart(server: &Server) -> anyhow::Result<(u16, String)> {
    let student = ApiClient::login(server, "student@demo.local", "demo").await?;
    let studies = student.get_json("/api/v1/studies").await?;
    let id = studies
        .as_array()
        .and_then(|a| a.first())
        .and_then(|s| s["id"].as_i64())
        .ok_or_else(|| anyhow::anyhow!("the student sees no study: {studies}"))?;
    let r = student
        .send(
            reqwest::Method::DELETE,
            &protocol::api::studies::study_withdraw_path(id),
            None,
        )
        .await;
    let status = r.status().as_u16();
    Ok((status, r.text().await.unwrap_or_default()))
}

/// The trials a site stored for `trainee`, from its database file.
async fn site_trials(db: &Path, trainee: i64) -> anyhow::Result<BTreeSet<Uuid>> {
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(SqliteConnectOptions::new().filename(db).read_only(true))
        .await?;
    let ids: Vec<String> = sqlx::query_scalar("SELECT id FROM trials WHERE trainee_id = ?")
        .bind(trainee)
        .fetch_all(&pool)
        .await?;
    pool.close().await;
    Ok(ids.iter().filter_map(|s| s.parse().ok()).collect())
}

/// Central's trials and how many rows each has.
async fn central_trials(pool: &sqlx::PgPool) -> anyhow::Result<BTreeMap<Uuid, i64>> {
    let rows: Vec<(Uuid, i64)> =
        sqlx::query_as("SELECT trial_id, COUNT(*) FROM trials GROUP BY trial_id")
            .fetch_all(pool)
            .await?;
    Ok(rows.into_iter().collect())
}

async fn federation(admin: &ApiClient) -> anyhow::Result<Value> {
    admin.get_json("/api/v1/federation").await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sites_consenting_trials_reach_central_exactly_once_across_restarts() -> anyhow::Result<()>
{
    let pg = pgtest::PgServer::start()?;
    let db = pg.url();
    let dir = e2e::artifacts_dir().join(format!("fed-{}-{}", std::process::id(), free_port()));
    std::fs::create_dir_all(&dir)?;

    // Central's credentials from the federation's authority; its public key file.
    let central_creds = dir.join("central");
    let pki = dir.join("pki-hub");
    central_cli(&[
        "credentials",
        "--hub",
        "hub",
        "--pki",
        pki.to_str().unwrap(),
        "--out",
        central_creds.to_str().unwrap(),
    ])?;
    let central_key = central_creds.join("central.pub");
    anyhow::ensure!(
        central_key.is_file(),
        "central credentials wrote no central.pub"
    );

    // The site's server credentials exist once a device is enrolled (the real CLI).
    let site_dir: PathBuf = dir.join("site");
    std::fs::create_dir_all(&site_dir)?;
    e2e::server_device(
        &site_dir,
        &[
            "enroll",
            "--site",
            "demo",
            "--device",
            "arm-1",
            "--out",
            e2e::credentials_dir(&site_dir, "arm-1").to_str().unwrap(),
        ],
    )?;
    let server_creds = identity::Credentials::load(&site_dir.join("pki/demo/server"))?;
    let server_key = identity::public_key_hex(&server_creds.signer().verifying_key());
    let bundle = dir.join("trust.pem");
    std::fs::write(
        &bundle,
        format!(
            "{}{}",
            std::fs::read_to_string(central_creds.join("ca.pem"))?,
            std::fs::read_to_string(server_creds.ca_path())?
        ),
    )?;

    // Central knows the site and the study.
    let global = Uuid::now_v7();
    central_cli(&[
        "site",
        "add",
        "--site",
        "demo",
        "--name",
        "Demo",
        "--server-key",
        &server_key,
        "--database-url",
        &db,
    ])?;
    central_cli(&[
        "study",
        "add",
        "--id",
        &global.to_string(),
        "--code",
        "fed",
        "--title",
        "Fed",
        "--sites",
        "demo",
        "--database-url",
        &db,
    ])?;
    let central_endpoint = format!("tls/127.0.0.1:{}", free_port());
    let central_http = format!("127.0.0.1:{}", free_port());
    let bundle_s = bundle.to_string_lossy().into_owned();
    let zenoh_flags = [
        "--zenoh-listen",
        central_endpoint.as_str(),
        "--trust-bundle",
        bundle_s.as_str(),
    ];
    let mut central = start_central(&db, &central_creds, &zenoh_flags, &central_http).await?;
    let pool = PgPoolOptions::new().max_connections(2).connect(&db).await?;

    let extra: Vec<String> = [
        "--central-hub",
        "hub",
        "--central-key",
        central_key.to_str().unwrap(),
        "--central-ca",
        central_creds.join("ca.pem").to_str().unwrap(),
        "--zenoh-connect",
        &central_endpoint,
    ]
    .map(str::to_owned)
    .to_vec();
    let server = Server::start_with(&site_dir, true, &extra).await?;
    let admin = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let (status, study) = admin
        .post_json(
            "/api/v1/studies",
            &json!({"code": "fed", "title": "Fed", "global_id": global}),
        )
        .await?;
    anyhow::ensure!(status == 201, "create the study: {status} {study}");
    let study_id = study["id"].as_i64().unwrap();
    let student = ApiClient::login(&server, "student@demo.local", "demo").await?;
    let (status, body) = student
        .post_json(
            &format!("/api/v1/studies/{study_id}/participants"),
            &json!({"consent_version": "v1"}),
        )
        .await?;
    anyhow::ensure!(status == 201, "consent: {status} {body}");
    let student_id = student.my_id().await?;

    // The simulated trainer runs trials; the student's practice session owns them.
    let gateway = start_gateway(&server, "demo", "arm-1", "arm", &["--autopilot"])?;
    let session = eventually(
        Duration::from_secs(60),
        "a practice session on arm-1",
        || {
            let student = &student;
            async move {
                let (status, body) = student
                    .post_json(
                        "/api/v1/sessions",
                        &json!({"device": "arm-1", "mode": "practice"}),
                    )
                    .await?;
                Ok((status == 201).then(|| body["id"].as_str().unwrap_or_default().to_owned()))
            }
        },
    )
    .await?;
    eventually(Duration::from_secs(120), "3 trials at central", || {
        let pool = &pool;
        async move { Ok((central_trials(pool).await?.len() >= 3).then_some(())) }
    })
    .await?;

    // Central dies; the site goes on storing and queueing.
    central.signal(libc::SIGKILL);
    let _ = central.child.wait();
    let before_kill = federation(&admin).await?["delivered"].as_u64().unwrap_or(0);
    eventually(Duration::from_secs(120), "2 records waiting", || {
        let admin = &admin;
        async move {
            let v = federation(admin).await?;
            Ok((v["outbox_depth"].as_i64().unwrap_or(0) >= 2).then_some(()))
        }
    })
    .await?;
    let (status, _) = student
        .post_json(&format!("/api/v1/sessions/{session}/end"), &json!({}))
        .await?;
    anyhow::ensure!(status == 200 || status == 204, "end the session: {status}");
    drop(gateway);
    let waiting = federation(&admin).await?;
    anyhow::ensure!(
        waiting["outbox_depth"].as_i64().unwrap_or(0) >= 2,
        "the outbox is not empty before the restart: {waiting}"
    );

    // The site server is SIGKILLed with a full outbox and started again; central comes back.
    let port = server.port;
    let stopped = server.kill_and_hold();
    let central = start_central(&db, &central_creds, &zenoh_flags, &central_http).await?;
    let server = stopped.start_again(port).await?;
    let admin = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    eventually(Duration::from_secs(120), "the outbox drained", || {
        let admin = &admin;
        async move {
            let v = federation(admin).await?;
            Ok((v["outbox_depth"] == 0).then_some(v))
        }
    })
    .await?;

    let at_site = site_trials(&site_dir.join("nmt.sqlite"), student_id).await?;
    let at_central = central_trials(&pool).await?;
    anyhow::ensure!(
        at_site.len() >= 5,
        "only {} trials at the site",
        at_site.len()
    );
    let central_ids: BTreeSet<Uuid> = at_central.keys().copied().collect();
    assert_eq!(
        central_ids, at_site,
        "central has every trial of the participant"
    );
    assert!(
        at_central.values().all(|n| *n == 1),
        "each trial once: {at_central:?}"
    );
    let ledger: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM fed_records WHERE kind = 'trial'")
        .fetch_one(&pool)
        .await?;
    assert_eq!(ledger as usize, at_site.len(), "one ledger entry per trial");
    // De-identified: central holds the pseudonym the site's study export uses, and no e-mail.
    let pseudonyms: Vec<String> = sqlx::query_scalar("SELECT DISTINCT pseudonym FROM trials")
        .fetch_all(&pool)
        .await?;
    assert_eq!(pseudonyms.len(), 1);
    let csv = admin
        .http
        .get(admin.url(&format!("/api/v1/exports/studies/{study_id}/trials.csv")))
        .send()
        .await?
        .text()
        .await?;
    assert!(
        csv.lines().skip(1).all(|l| l.starts_with(&pseudonyms[0])),
        "the export's pseudonym is central's"
    );
    let view = federation(&admin).await?;
    assert_eq!(view["dead_letter_count"], 0, "{view}");
    assert_eq!(view["delivering"], true);
    println!(
        "{} trials delivered exactly once ({before_kill} before central died); after the restart: {view}",
        at_site.len()
    );

    // A researcher at central reads the study pooled; the student withdraws at the site, and
    // central's reads leave them out as soon as the withdrawal arrives.
    let out = Command::new(binary("central")?)
        .args([
            "person",
            "add",
            "--email",
            "researcher@central.test",
            "--name",
            "Researcher",
        ])
        .args(["--role", "researcher", "--database-url", &db])
        .env("NMT_CENTRAL_PASSWORD", "a long researcher password")
        .output()?;
    anyhow::ensure!(
        out.status.success(),
        "person add: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    central_cli(&[
        "study",
        "researcher",
        "--study",
        &global.to_string(),
        "--email",
        "researcher@central.test",
        "--database-url",
        &db,
    ])?;
    let researcher = reqwest::Client::builder().cookie_store(true).build()?;
    let base = format!("http://{central_http}/api/v1");
    let r = researcher
        .post(format!("{base}/auth/login"))
        .json(
            &json!({"email": "researcher@central.test", "password": "a long researcher password"}),
        )
        .send()
        .await?;
    anyhow::ensure!(r.status() == 200, "login at central: {}", r.text().await?);
    let counts = |v: &Value| {
        (
            v["sites"][0]["participants"].clone(),
            v["sites"][0]["withdrawn"].clone(),
            v["sites"][0]["trials"].clone(),
        )
    };
    let before: Value = researcher
        .get(format!("{base}/studies/{global}"))
        .send()
        .await?
        .json()
        .await?;
    assert_eq!(
        counts(&before),
        (json!(1), json!(0), json!(at_site.len())),
        "{before}"
    );
    central_page(
        &central_http,
        ("researcher@central.test", "a long researcher password"),
        at_site.len(),
    )
    .await?;
    let (status, body) = student_after_restart(&server).await?;
    assert_eq!(status, 204, "the student withdraws at the site: {body}");
    let withdrawn_at = std::time::Instant::now();
    let after = eventually(
        Duration::from_secs(60),
        "central's reads leave the withdrawn participant out",
        || {
            let (researcher, base) = (&researcher, &base);
            async move {
                let v: Value = researcher
                    .get(format!("{base}/studies/{global}"))
                    .send()
                    .await?
                    .json()
                    .await?;
                Ok((v["sites"][0]["withdrawn"] == 1).then_some(v))
            }
        },
    )
    .await?;
    let took = withdrawn_at.elapsed();
    assert_eq!(counts(&after), (json!(0), json!(1), json!(0)), "{after}");
    let csv = researcher
        .get(format!("{base}/studies/{global}/export/trials.csv"))
        .send()
        .await?
        .text()
        .await?;
    assert_eq!(
        csv.lines().count(),
        1,
        "the pooled export is the header only: {csv}"
    );
    println!(
        "a withdrawal at the site reached central's reads {:.2} s after the site answered",
        took.as_secs_f64()
    );
    drop(central);
    drop(server);
    Ok(())
}
