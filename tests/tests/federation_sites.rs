//! Issue 16's topology end to end: three site servers, each with its own SQLite and its
//! simulated ankle and arm, run the research's protocols for a multi-site study's simulated
//! trainees (the real `sample` program, through each site's HTTP API); site-a reaches the
//! study's aggregator router through its own site router, site-b and site-c directly; central
//! (on a real PostgreSQL) hangs off the aggregator. Mid-stream the aggregator is killed for
//! 30 s (the WAN cut) and started again.
//!
//! Central ends with every trial of every consenting participant exactly once and none of the
//! trainee who never consented; no site user's e-mail address or user id is in any of its
//! rows; its pooled classification, reflex and Likert reports equal the same analyses over
//! the three sites' study exports merged here; and site-a's server cannot offer records as
//! site-b, neither through its router nor at central.

use analytics::classification::{self, JudgedItem};
use analytics::likert::{self, RawRow, Sums};
use e2e::federation::{self, Plan, Topology};
use e2e::{ApiClient, eventually, free_port, start_router};
use serde_json::{Value, json};
use sqlx::postgres::PgPoolOptions;
use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};
use uuid::Uuid;

const SITES: [&str; 3] = ["site-a", "site-b", "site-c"];
const HUB: &str = "hub";
const RESEARCHER: (&str, &str) = ("researcher@central.test", "a long researcher password");

/// A site's study export (`participants.csv`, `trials.csv`, …) as rows of named cells.
async fn export(
    admin: &ApiClient,
    study: i64,
    file: &str,
) -> anyhow::Result<Vec<BTreeMap<String, String>>> {
    let text = admin
        .http
        .get(admin.url(&format!("/api/v1/exports/studies/{study}/{file}")))
        .send()
        .await?
        .error_for_status()?
        .text()
        .await?;
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let headers = r.headers()?.clone();
    let mut out = Vec::new();
    for rec in r.records() {
        let rec = rec?;
        out.push(
            headers
                .iter()
                .zip(rec.iter())
                .map(|(h, v)| (h.to_owned(), v.to_owned()))
                .collect(),
        );
    }
    Ok(out)
}

/// `v` as it reads after a trip through JSON text, as the HTTP answer does.
fn json_of(v: serde_json::Result<Value>) -> Value {
    v.ok()
        .and_then(|v| serde_json::from_str(&v.to_string()).ok())
        .unwrap_or_default()
}

/// Likert items in code order (central orders items by code; a site by the instrument).
fn by_item(mut v: Value) -> Value {
    if let Some(a) = v.as_array_mut() {
        a.sort_by(|x, y| x["item"].as_str().cmp(&y["item"].as_str()));
    }
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_sites_feed_central_through_routers_exactly_once_and_pool_to_the_sites_analyses()
-> anyhow::Result<()> {
    if e2e::plain_bus() {
        eprintln!("skipped: the federation's routers are TLS-only, and NMT_E2E_PLAIN_BUS is set");
        return Ok(());
    }
    let pg = pgtest::PgServer::start()?;
    let db = pg.url();
    let dir = e2e::artifacts_dir().join(format!("fed3-{}-{}", std::process::id(), free_port()));
    let central_http = format!("127.0.0.1:{}", free_port());
    let plan = Plan {
        sites: SITES.map(str::to_owned).to_vec(),
        routed: vec!["site-a".to_owned()],
        hub: HUB.to_owned(),
        researcher: (RESEARCHER.0.to_owned(), RESEARCHER.1.to_owned()),
        central_http: central_http.clone(),
        study_code: "fed3".to_owned(),
        study_title: "Three sites".to_owned(),
    };
    let Topology {
        sites,
        site_routers: _site_routers,
        central,
        mut aggregator,
        aggregator_config: agg_config,
        aggregator_endpoint: _,
        global,
        central_credentials: central_creds,
        federation_ca: fed_ca,
    } = federation::start(&dir, &db, &plan).await?;
    let a_dir = sites[0].dir.clone();
    let a_router_endpoint = sites[0].uplink.clone();

    // The simulated trainees of each site, at once; site-a's last one never consents.
    let mut runs = Vec::new();
    for (k, site) in sites.iter().enumerate() {
        let url = site.server.as_ref().map(|s| s.url("")).unwrap_or_default();
        let (trainees, holdouts) = if site.code == "site-a" {
            (2, 1)
        } else {
            (1, 0)
        };
        let mut cmd = federation::sample(&url, global, trainees, holdouts, 11 + k as u64)?;
        runs.push((site.code.as_str(), cmd.output()));
    }
    // The WAN cut: 20 s into the work, the aggregator dies for 30 s.
    let cut = async {
        tokio::time::sleep(Duration::from_secs(20)).await;
        let _ = aggregator.child.kill();
        let _ = aggregator.child.wait();
        let cut_at = Instant::now();
        tokio::time::sleep(Duration::from_secs(30)).await;
        let back = start_router(&agg_config).await;
        (back, cut_at.elapsed())
    };
    let work = futures::future::join_all(
        runs.into_iter()
            .map(|(code, out)| async move { (code, out.await) }),
    );
    let (outs, (back, down)) = tokio::join!(work, cut);
    aggregator = back?;
    for (code, out) in outs {
        let out = out?;
        anyhow::ensure!(
            out.status.success(),
            "sample at {code} failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        eprintln!(
            "{code}: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
    }
    eprintln!(
        "the aggregator was down for {:.1} s while the sites worked",
        down.as_secs_f64()
    );

    // Every site's outbox drains, with no dead letter.
    let mut admins = Vec::new();
    for site in &sites {
        let server = site
            .server
            .as_ref()
            .ok_or_else(|| anyhow::anyhow!("no server"))?;
        let admin = ApiClient::login(server, "admin@demo.local", "demo").await?;
        let drained = eventually(
            Duration::from_secs(180),
            &format!("{}'s outbox drained", site.code),
            || {
                let admin = &admin;
                async move {
                    let v = admin.get_json("/api/v1/federation").await?;
                    Ok((v["outbox_depth"] == 0).then_some(v))
                }
            },
        )
        .await;
        let v = match drained {
            Ok(v) => v,
            Err(e) => {
                let view = admin
                    .get_json("/api/v1/federation")
                    .await
                    .unwrap_or_default();
                let stored: Vec<(String, i64)> = sqlx::query_as(
                    "SELECT site, COUNT(*) FROM fed_records GROUP BY site ORDER BY site",
                )
                .fetch_all(&PgPoolOptions::new().max_connections(1).connect(&db).await?)
                .await?;
                anyhow::bail!(
                    "{e:#}\n{}: {view}\ncentral's ledger per site: {stored:?}",
                    site.code
                );
            }
        };
        assert_eq!(v["dead_letter_count"], 0, "{}: {v}", site.code);
        admins.push(admin);
    }

    // The sites' study exports, merged by hand.
    let mut trials_at_sites: BTreeSet<Uuid> = BTreeSet::new();
    let mut items_classification = Vec::new();
    let mut items_reflex = Vec::new();
    let mut likert_rows = Vec::new();
    let mut instrument = None;
    let mut holdout_trials: BTreeSet<Uuid> = BTreeSet::new();
    for (site, admin) in sites.iter().zip(&admins) {
        let studies = admin.get_json("/api/v1/studies").await?;
        let study = studies
            .as_array()
            .and_then(|a| {
                a.iter()
                    .find(|s| s["global_id"] == json!(global.to_string()))
            })
            .cloned()
            .ok_or_else(|| anyhow::anyhow!("{} has no study {global}: {studies}", site.code))?;
        let id = study["id"].as_i64().unwrap_or_default();
        assert_eq!(study["federated"], true);
        for t in export(admin, id, "trials.csv").await? {
            trials_at_sites.insert(t["trial_id"].parse()?);
        }
        for j in export(admin, id, "judgments.csv").await? {
            let item = JudgedItem {
                participant: j["participant"].clone(),
                truth: j["condition"]
                    .parse()
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?,
                judgment: Some(j["judgment"].clone()).filter(|s| !s.is_empty()),
                count: 1,
            };
            match j["protocol"].as_str() {
                "arm-classification" => items_classification.push(item),
                "dtr-blind" => items_reflex.push(item),
                _ => {}
            }
        }
        for r in export(admin, id, "responses.csv").await? {
            instrument = Some((r["instrument"].clone(), r["instrument_version"].clone()));
            let score: i64 = r["score"].parse()?;
            likert_rows.push(RawRow {
                item: r["item"].clone(),
                item_group: Some(r["item_group"].clone()).filter(|s| !s.is_empty()),
                raw_group: vec![site.code.to_owned()],
                sums: Sums {
                    n: 1,
                    sum: score,
                    sum_sq: score * score,
                    abs_dev_sum: (score - 3).abs(),
                    counts: std::array::from_fn(|k| i64::from(score == k as i64 + 1)),
                },
            });
        }
        if site.code == "site-a" {
            // The holdout: the sample trainee the study's participants do not list.
            let enrolled: BTreeSet<i64> = admin
                .get_json(&protocol::api::studies::study_participants_path(id))
                .await?
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|p| p["user_id"].as_i64())
                .collect();
            let users = admin.get_json("/api/v1/users?limit=500").await?;
            let holdouts: BTreeSet<i64> = users
                .as_array()
                .into_iter()
                .flatten()
                .filter(|u| {
                    u["email"]
                        .as_str()
                        .is_some_and(|e| e.starts_with("sample-trainee-"))
                })
                .filter_map(|u| u["id"].as_i64())
                .filter(|u| !enrolled.contains(u))
                .collect();
            assert_eq!(
                holdouts.len(),
                1,
                "one trainee at site-a never consented: {users}"
            );
            let all = admin.get_json("/api/v1/trials?limit=500").await?;
            for t in all.as_array().into_iter().flatten() {
                if t["trainee_id"]
                    .as_i64()
                    .is_some_and(|u| holdouts.contains(&u))
                    && let Some(tid) = t["id"].as_str().and_then(|s| s.parse::<Uuid>().ok())
                {
                    holdout_trials.insert(tid);
                }
            }
        }
    }
    holdout_trials.retain(|t| !trials_at_sites.contains(t));
    assert!(
        !holdout_trials.is_empty(),
        "the trainee without consent made trials at site-a"
    );

    // Central: each trial of a consenting participant once, none of the holdout's.
    let pool = PgPoolOptions::new().max_connections(2).connect(&db).await?;
    let rows: Vec<(Uuid, i64)> =
        sqlx::query_as("SELECT trial_id, COUNT(*) FROM trials GROUP BY trial_id")
            .fetch_all(&pool)
            .await?;
    let at_central: BTreeSet<Uuid> = rows.iter().map(|r| r.0).collect();
    assert!(rows.iter().all(|r| r.1 == 1), "each trial once");
    assert_eq!(
        at_central, trials_at_sites,
        "central has exactly the consenting participants' trials"
    );
    assert!(
        at_central.is_disjoint(&holdout_trials),
        "none of the trainee who never consented"
    );
    let per_site: Vec<(String, i64)> =
        sqlx::query_as("SELECT site, COUNT(*) FROM trials GROUP BY site ORDER BY site")
            .fetch_all(&pool)
            .await?;
    assert_eq!(per_site.len(), 3, "every site's trials: {per_site:?}");

    // No site user's e-mail address or user id in any row of central's.
    let tables: Vec<String> = sqlx::query_scalar(
        "SELECT table_name::text FROM information_schema.tables WHERE table_schema = 'public' AND table_type = 'BASE TABLE'",
    )
    .fetch_all(&pool)
    .await?;
    let mut site_user_ids = BTreeSet::new();
    for admin in &admins {
        for u in admin
            .get_json("/api/v1/users?limit=500")
            .await?
            .as_array()
            .into_iter()
            .flatten()
        {
            site_user_ids.insert(u["id"].as_i64().unwrap_or_default());
        }
    }
    for t in &tables {
        let text: Vec<String> =
            sqlx::query_scalar(&format!("SELECT row_to_json(x)::text FROM {t} x"))
                .fetch_all(&pool)
                .await?;
        for row in text {
            assert!(
                !row.contains("@demo.local"),
                "a site user's e-mail in central's {t}: {row}"
            );
            let v: Value = serde_json::from_str(&row)?;
            for col in v.as_object().into_iter().flat_map(|o| o.keys()) {
                assert!(
                    !(col.contains("user")
                        || col.contains("trainee")
                        || col.contains("respondent")),
                    "a user column in central's {t}: {col}"
                );
            }
        }
    }
    let pseudonyms: Vec<String> = sqlx::query_scalar("SELECT pseudonym FROM participants")
        .fetch_all(&pool)
        .await?;
    assert!(
        pseudonyms
            .iter()
            .all(|p| p.starts_with("S-") && p.len() == 26),
        "{pseudonyms:?}"
    );
    assert_eq!(pseudonyms.len(), 3, "one consenting trainee per site");

    // Central's pooled reports against the merged exports.
    let researcher = reqwest::Client::builder().cookie_store(true).build()?;
    let base = format!("http://{central_http}/api/v1");
    let r = researcher
        .post(format!("{base}/auth/login"))
        .json(&json!({"email": RESEARCHER.0, "password": RESEARCHER.1}))
        .send()
        .await?;
    anyhow::ensure!(r.status() == 200, "login at central: {}", r.text().await?);
    let get = |path: String| {
        let researcher = &researcher;
        async move {
            researcher
                .get(path)
                .send()
                .await?
                .error_for_status()?
                .json::<Value>()
                .await
        }
    };
    let none = BTreeSet::new();
    let c = get(format!("{base}/studies/{global}/analytics/classification")).await?;
    assert!(!items_classification.is_empty());
    assert_eq!(
        c["pooled"],
        json_of(serde_json::to_value(classification::classification(
            &items_classification,
            &none
        )))
    );
    let rf = get(format!("{base}/studies/{global}/analytics/reflex")).await?;
    assert!(!items_reflex.is_empty());
    assert_eq!(
        rf["pooled"],
        json_of(serde_json::to_value(classification::reflex(
            &items_reflex,
            &none
        )))
    );
    let (code, version) =
        instrument.ok_or_else(|| anyhow::anyhow!("no questionnaire response at any site"))?;
    let l = get(format!(
        "{base}/studies/{global}/analytics/likert?instrument={code}&instrument_version={version}&group_by=site"
    ))
    .await?;
    assert_eq!(
        by_item(l["items"].clone()),
        by_item(json_of(serde_json::to_value(likert::merge(
            likert_rows,
            &["site"],
            3
        ))))
    );
    eprintln!(
        "central: {} trials from 3 sites exactly once; {} classification and {} DTR items pooled",
        at_central.len(),
        items_classification.len(),
        items_reflex.len()
    );

    // Site-a's server cannot offer records as site-b: refused at its router, and at central.
    let a_creds = identity::Credentials::load(&a_dir.join("pki/site-a/server"))?;
    let trust = a_dir.join("rogue-trust.pem");
    std::fs::write(
        &trust,
        format!(
            "{}\n{}",
            std::fs::read_to_string(a_creds.ca_path())?,
            std::fs::read_to_string(&fed_ca)?
        ),
    )?;
    let mut settings = bus::BusSettings::peer(vec![a_router_endpoint.clone()], vec![]);
    settings.tls = Some(bus::Tls {
        ca: trust,
        cert: a_creds.cert_path(),
        key: a_creds.key_path(),
    });
    let rogue = settings.open().await?;
    let forged = protocol::fed::FedRecord {
        v: protocol::SCHEMA_VERSION,
        record_id: Uuid::now_v7(),
        site: "site-b".into(),
        study: global,
        participant: pseudonyms[0].clone(),
        body: protocol::fed::FedBody::Withdrawal(protocol::fed::FedWithdrawal {
            withdrawn_at_unix_ms: 1_800_000_000_000,
        }),
    };
    let ledger_before: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM fed_records")
        .fetch_one(&pool)
        .await?;
    let mut answers = BTreeMap::new();
    for site in ["site-b", "site-a"] {
        let key = protocol::fed::record_key(site)?;
        let sealed = a_creds.signer().seal(&key, protocol::encode(&forged));
        let replies = rogue
            .get(&key)
            .payload(protocol::encode(&sealed))
            .timeout(Duration::from_secs(5))
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut got = Vec::new();
        while let Ok(r) = replies.recv_async().await {
            if let Ok(sample) = r.result() {
                let sealed: protocol::Sealed = protocol::decode(&sample.payload().to_bytes())?;
                let central_key: std::collections::HashMap<String, _> = [(
                    protocol::sealed::central_name(HUB),
                    identity::Credentials::load(&central_creds)?
                        .signer()
                        .verifying_key(),
                )]
                .into();
                let body = identity::open(
                    &sealed,
                    &key,
                    &protocol::sealed::central_name(HUB),
                    &central_key,
                )?;
                let ack: protocol::fed::FedAck = protocol::decode(body)?;
                got.push(ack);
            }
        }
        answers.insert(site, got);
    }
    assert!(
        answers["site-b"].is_empty(),
        "site-b's key is closed to site-a at its router: {answers:?}"
    );
    assert_eq!(
        answers["site-a"].len(),
        1,
        "central answers on site-a's own key: {answers:?}"
    );
    assert!(
        !answers["site-a"][0].stored,
        "and refuses a record that names site-b: {answers:?}"
    );
    let ledger_after: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM fed_records")
        .fetch_one(&pool)
        .await?;
    assert_eq!(
        ledger_before, ledger_after,
        "nothing of the forgery is stored"
    );
    let withdrawn: i64 =
        sqlx::query_scalar("SELECT COUNT(*) FROM participants WHERE withdrawn_at IS NOT NULL")
            .fetch_one(&pool)
            .await?;
    assert_eq!(withdrawn, 0);
    drop(rogue);
    drop(central);
    drop(aggregator);
    drop(sites);
    Ok(())
}
