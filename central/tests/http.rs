//! Central's researchers' HTTP against a real PostgreSQL (`pgtest`) and a real listener on
//! loopback: login and its limits, CSRF, who reads which study, and that every pooled report is
//! the `analytics` crate's report over the records the sites sent (stored by the one writer,
//! `store::store`), pooled and per site, with withdrawals out at once.

use analytics::classification::{self, JudgedItem};
use analytics::likert::{self, RawRow, Sums};
use central::people::{self, Role};
use central::{OnWithdrawal, store};
use protocol::fed::{
    FedAnswer, FedBody, FedJudgment, FedParticipant, FedRecord, FedResponse, FedWithdrawal,
};
use protocol::{ConditionId, SCHEMA_VERSION, TestProtocol};
use reqwest::StatusCode;
use serde_json::Value;
use sha2::{Digest, Sha256};
use sqlx::PgPool;
use std::collections::{BTreeMap, BTreeSet};
use uuid::Uuid;

const PASSWORD: &str = "a long test password";

struct Central {
    url: String,
    pool: PgPool,
    study: Uuid,
    other_study: Uuid,
    _pg: pgtest::PgServer,
}

fn pseudonym(site: &str, n: u32) -> String {
    let h = Sha256::digest(format!("{site}-{n}").as_bytes());
    let hex: String = h.iter().take(12).map(|b| format!("{b:02x}")).collect();
    format!("S-{hex}")
}

async fn put(pool: &PgPool, study: Uuid, site: &str, participant: &str, body: FedBody) {
    let record = FedRecord {
        v: SCHEMA_VERSION,
        record_id: Uuid::now_v7(),
        site: site.into(),
        study,
        participant: participant.into(),
        body,
    };
    let sha: [u8; 32] = Sha256::digest(protocol::encode(&record)).into();
    let stored = store::store(pool, &record, &sha, &format!("server.{site}"))
        .await
        .unwrap();
    assert_eq!(stored, store::Stored::Inserted, "{record:?}");
}

fn consent(job: protocol::JobTitle) -> FedBody {
    FedBody::Participant(FedParticipant {
        consent_version: "v1".into(),
        consent_given_at_unix_ms: 1_799_000_000_000,
        job_title: Some(job),
        degree: None,
        experience_years: Some(4),
        assessments_per_month: Some(6),
    })
}

/// The arm's 15 conditions, in the order `ConditionId` lists them.
fn arm_conditions() -> Vec<ConditionId> {
    ConditionId::all()
        .into_iter()
        .filter(|c| c.trainer() == protocol::TrainerKind::Arm)
        .collect()
}

/// What each site's participants judged, made up deterministically: the test's own record of
/// the truth that central must reproduce.
struct Sent {
    items: Vec<(String, JudgedItem)>,
    answers: Vec<(String, String, String, i16)>,
}

async fn start() -> (Central, Sent) {
    let pg = pgtest::PgServer::start().expect("a PostgreSQL server starts");
    let pool = store::connect(&pg.url()).await.expect("migrations apply");
    for site in ["site-a", "site-b", "site-c"] {
        let s = identity::Signer::generate(format!("server.{site}"));
        store::add_site(
            &pool,
            site,
            site,
            &identity::public_key_hex(&s.verifying_key()),
            "test",
        )
        .await
        .unwrap();
    }
    let study = Uuid::now_v7();
    let other_study = Uuid::now_v7();
    store::add_study(
        &pool,
        study,
        "fed-1",
        "Pooled",
        OnWithdrawal::Exclude,
        &["site-a", "site-b", "site-c"],
        "test",
    )
    .await
    .unwrap();
    store::add_study(
        &pool,
        other_study,
        "fed-2",
        "Someone else's",
        OnWithdrawal::Delete,
        &["site-a"],
        "test",
    )
    .await
    .unwrap();
    let cheap = webauth::password::HashParams {
        memory_kib: 19_456,
        iterations: 2,
    };
    let hash = webauth::password::hash(PASSWORD.into(), cheap)
        .await
        .unwrap();
    people::add(
        &pool,
        "res@central.test",
        "Researcher",
        Role::Researcher,
        &hash,
        "test",
    )
    .await
    .unwrap();
    people::add(
        &pool,
        "admin@central.test",
        "Admin",
        Role::Admin,
        &hash,
        "test",
    )
    .await
    .unwrap();
    people::add(
        &pool,
        "outsider@central.test",
        "Outsider",
        Role::Researcher,
        &hash,
        "test",
    )
    .await
    .unwrap();
    assert!(
        people::add_researcher(&pool, study, "res@central.test", "test")
            .await
            .unwrap()
    );

    let conditions = arm_conditions();
    let mut sent = Sent {
        items: Vec::new(),
        answers: Vec::new(),
    };
    for (si, site) in ["site-a", "site-b"].into_iter().enumerate() {
        for n in 0..3u32 {
            let p = pseudonym(site, n);
            let job = if n == 0 {
                protocol::JobTitle::Physician
            } else {
                protocol::JobTitle::PhysicalTherapist
            };
            put(&pool, study, site, &p, consent(job)).await;
            // Each takes the test twice, answering alike: central counts identical items in
            // SQL, and the counts must score as the items one by one.
            for _round in 0..2 {
                let session = Uuid::now_v7();
                for (pos, truth) in conditions.iter().enumerate() {
                    // Right most of the time; otherwise the next condition, or no answer.
                    let k = (pos + n as usize + si) % 7;
                    let judgment = match k {
                        0 => None,
                        1 => Some(conditions[(pos + 1) % conditions.len()]),
                        _ => Some(*truth),
                    };
                    put(
                        &pool,
                        study,
                        site,
                        &p,
                        FedBody::Judgment(FedJudgment {
                            session_id: session,
                            protocol: Some(TestProtocol::ArmClassification),
                            position: pos as u32 + 1,
                            condition: *truth,
                            judgment,
                            configuration: None,
                            trial_id: None,
                            presented_at_unix_ms: Some(1_800_000_000_000 + pos as i64),
                            judged_at_unix_ms: Some(1_800_000_000_500 + pos as i64),
                        }),
                    )
                    .await;
                    sent.items.push((
                        site.to_owned(),
                        JudgedItem {
                            participant: p.clone(),
                            truth: *truth,
                            judgment: judgment.map(|j| j.to_string()),
                            count: 1,
                        },
                    ));
                }
            }
            let answers: Vec<FedAnswer> = ["amplitude", "threshold"]
                .iter()
                .enumerate()
                .map(|(i, item)| FedAnswer {
                    item: (*item).into(),
                    item_group: None,
                    score: 1 + ((n as i16 + i as i16 + si as i16 * 2) % 5),
                })
                .collect();
            for a in &answers {
                sent.answers
                    .push((site.to_owned(), p.clone(), a.item.clone(), a.score));
            }
            put(
                &pool,
                study,
                site,
                &p,
                FedBody::Response(FedResponse {
                    submission_id: format!("{site}-{n}"),
                    instrument: "clonus-post".into(),
                    instrument_version: 1,
                    scale_min: 1,
                    scale_max: 5,
                    session_id: None,
                    configuration: None,
                    parameter_set: Some("ankle-day1@1".into()),
                    submitted_at_unix_ms: 1_800_000_001_000,
                    answers,
                }),
            )
            .await;
        }
    }
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let state = central::http::HttpState::new(pool.clone(), url.clone());
    tokio::spawn(central::http::serve(
        listener,
        state,
        std::future::pending(),
    ));
    (
        Central {
            url,
            pool,
            study,
            other_study,
            _pg: pg,
        },
        sent,
    )
}

fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .cookie_store(true)
        .build()
        .unwrap()
}

/// Logs in; returns the client (holding the cookie) and the CSRF token.
async fn login(c: &Central, email: &str) -> (reqwest::Client, String) {
    let http = client();
    let r = http
        .post(format!("{}/api/v1/auth/login", c.url))
        .json(&serde_json::json!({"email": email, "password": PASSWORD}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let cookie = r.headers()[reqwest::header::SET_COOKIE]
        .to_str()
        .unwrap()
        .to_owned();
    assert!(
        cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"),
        "{cookie}"
    );
    let me: Value = r.json().await.unwrap();
    (http, me["csrf_token"].as_str().unwrap().to_owned())
}

async fn get(http: &reqwest::Client, url: String) -> (StatusCode, Value) {
    let r = http.get(url).send().await.unwrap();
    let status = r.status();
    (status, r.json().await.unwrap_or(Value::Null))
}

/// `v` as it reads after a trip through JSON text, as the HTTP answer does (the last digit of
/// a float can differ between `to_value` and a parse).
fn json<T: serde::Serialize>(v: &T) -> Value {
    serde_json::from_str(&serde_json::to_string(v).unwrap()).unwrap()
}

#[tokio::test]
async fn a_login_opens_a_session_that_needs_its_csrf_token_to_write() {
    let (c, _) = start().await;
    let anon = client();
    let (s, body) = get(&anon, format!("{}/api/v1/studies", c.url)).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    assert_eq!(body["error"]["code"], "unauthenticated");

    let r = anon
        .post(format!("{}/api/v1/auth/login", c.url))
        .json(&serde_json::json!({"email": "res@central.test", "password": "wrong"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    let r = anon
        .post(format!("{}/api/v1/auth/login", c.url))
        .json(&serde_json::json!({"email": "not an address", "password": "x"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(r.json::<Value>().await.unwrap()["error"]["field"], "email");

    let (http, csrf) = login(&c, "RES@central.test").await;
    let (s, me) = get(&http, format!("{}/api/v1/auth/me", c.url)).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(me["role"], "researcher");
    // The database holds the token's digest only.
    let stored: Vec<String> = sqlx::query_scalar("SELECT token_sha256 FROM web_sessions")
        .fetch_all(&c.pool)
        .await
        .unwrap();
    assert_eq!(stored.len(), 1);
    assert!(!stored.contains(&csrf));

    let r = http
        .post(format!("{}/api/v1/auth/logout", c.url))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    assert_eq!(
        r.json::<Value>().await.unwrap()["error"]["field"],
        "X-CSRF-Token"
    );
    let r = http
        .post(format!("{}/api/v1/auth/logout", c.url))
        .header("x-csrf-token", "0".repeat(64))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    let r = http
        .post(format!("{}/api/v1/auth/logout", c.url))
        .header("x-csrf-token", &csrf)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    let (s, _) = get(&http, format!("{}/api/v1/auth/me", c.url)).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    let audited: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM audit WHERE action = 'login'")
        .fetch_one(&c.pool)
        .await
        .unwrap();
    assert_eq!(audited, 1);
}

#[tokio::test]
async fn failed_logins_are_limited_and_a_forged_cookie_opens_nothing() {
    let (c, _) = start().await;
    let anon = client();
    let mut statuses = Vec::new();
    for _ in 0..6 {
        let r = anon
            .post(format!("{}/api/v1/auth/login", c.url))
            .json(&serde_json::json!({"email": "res@central.test", "password": "wrong guess"}))
            .send()
            .await
            .unwrap();
        statuses.push(r.status());
        if r.status() == StatusCode::TOO_MANY_REQUESTS {
            assert!(r.headers().contains_key(reqwest::header::RETRY_AFTER));
        }
    }
    assert_eq!(statuses[..5], [StatusCode::UNAUTHORIZED; 5]);
    assert_eq!(statuses[5], StatusCode::TOO_MANY_REQUESTS);
    // Even the right password waits out the window.
    let r = anon
        .post(format!("{}/api/v1/auth/login", c.url))
        .json(&serde_json::json!({"email": "res@central.test", "password": PASSWORD}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::TOO_MANY_REQUESTS);

    for cookie in [
        format!("nmt_central_session={}", "a".repeat(64)),
        "nmt_central_session=' OR 1=1 --".to_owned(),
        format!("nmt_central_session={}%00", "a".repeat(61)),
    ] {
        let r = reqwest::Client::new()
            .get(format!("{}/api/v1/studies", c.url))
            .header(reqwest::header::COOKIE, cookie.clone())
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "{cookie}");
    }
    let r = anon
        .post(format!("{}/api/v1/auth/login", c.url))
        .header(reqwest::header::CONTENT_TYPE, "application/json")
        .body(vec![b'{'; 64 * 1024])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::PAYLOAD_TOO_LARGE);
}

#[tokio::test]
async fn a_researcher_reads_only_their_studies() {
    let (c, _) = start().await;
    let (res, _) = login(&c, "res@central.test").await;
    let (s, list) = get(&res, format!("{}/api/v1/studies", c.url)).await;
    assert_eq!(s, StatusCode::OK);
    let codes: Vec<&str> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["code"].as_str().unwrap())
        .collect();
    assert_eq!(codes, ["fed-1"]);
    let sites = &list[0]["sites"];
    assert_eq!(sites[0]["site"], "site-a");
    assert_eq!(sites[0]["participants"], 3);
    assert_eq!(sites[0]["judgments"], 90);
    assert_eq!(sites[2]["participants"], 0);
    for path in ["", "/analytics/classification", "/export/judgments.csv"] {
        let (s, body) = get(
            &res,
            format!("{}/api/v1/studies/{}{path}", c.url, c.other_study),
        )
        .await;
        assert_eq!(s, StatusCode::NOT_FOUND, "{path}");
        assert_eq!(body["error"]["code"], "not_found");
    }
    let (s, _) = get(&res, format!("{}/api/v1/studies/not-a-uuid", c.url)).await;
    assert_eq!(s, StatusCode::NOT_FOUND);

    let (out, _) = login(&c, "outsider@central.test").await;
    let (_, list) = get(&out, format!("{}/api/v1/studies", c.url)).await;
    assert_eq!(list, Value::Array(vec![]));
    let (s, _) = get(
        &out,
        format!("{}/api/v1/studies/{}/analytics/reflex", c.url, c.study),
    )
    .await;
    assert_eq!(s, StatusCode::NOT_FOUND);

    let (admin, _) = login(&c, "admin@central.test").await;
    let (_, list) = get(&admin, format!("{}/api/v1/studies", c.url)).await;
    assert_eq!(list.as_array().unwrap().len(), 2);
}

#[tokio::test]
async fn pooled_reports_are_the_analyses_of_every_sites_records_and_withdrawal_takes_them_out() {
    let (c, sent) = start().await;
    let (res, _) = login(&c, "res@central.test").await;
    let base = format!("{}/api/v1/studies/{}/analytics", c.url, c.study);
    let none = BTreeSet::new();
    let items = |site: Option<&str>, without: &BTreeSet<String>| -> Vec<JudgedItem> {
        sent.items
            .iter()
            .filter(|(s, i)| site.is_none_or(|x| x == s) && !without.contains(&i.participant))
            .map(|(_, i)| i.clone())
            .collect()
    };

    let (s, r) = get(&res, format!("{base}/classification?by_site=true")).await;
    assert_eq!(s, StatusCode::OK, "{r}");
    assert_eq!(
        r["pooled"],
        json(&classification::classification(&items(None, &none), &none))
    );
    assert_eq!(
        r["by_site"]["site-a"],
        json(&classification::classification(
            &items(Some("site-a"), &none),
            &none
        ))
    );
    assert_eq!(
        r["by_site"]["site-b"],
        json(&classification::classification(
            &items(Some("site-b"), &none),
            &none
        ))
    );
    assert_eq!(
        r["sites"],
        serde_json::json!(["site-a", "site-b", "site-c"])
    );
    let (_, only_b) = get(&res, format!("{base}/classification?site=site-b")).await;
    assert_eq!(only_b["pooled"], r["by_site"]["site-b"]);
    assert_eq!(only_b["sites"], serde_json::json!(["site-b"]));

    // Likert, grouped by site, against the sums of the answers sent.
    let likert_of = |without: &BTreeSet<String>| {
        let rows: Vec<RawRow> = sent
            .answers
            .iter()
            .filter(|(_, p, _, _)| !without.contains(p))
            .map(|(site, _, item, score)| RawRow {
                item: item.clone(),
                item_group: None,
                raw_group: vec![site.clone()],
                sums: Sums {
                    n: 1,
                    sum: i64::from(*score),
                    sum_sq: i64::from(*score) * i64::from(*score),
                    abs_dev_sum: (i64::from(*score) - 3).abs(),
                    counts: std::array::from_fn(|k| i64::from(i64::from(*score) == k as i64 + 1)),
                },
            })
            .collect();
        json(&likert::merge(rows, &["site"], 3))
    };
    let (s, l) = get(
        &res,
        format!("{base}/likert?instrument=clonus-post&group_by=site"),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{l}");
    assert_eq!(l["items"], likert_of(&none));
    assert_eq!(l["instrument_version"], 1);
    let (s, t) = get(
        &res,
        format!(
            "{base}/ttest?instrument=clonus-post&group_by=site&item=amplitude&a=site-a&b=site-b"
        ),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{t}");
    assert!(t["result"]["status"].is_string());

    // Bad parameters are named.
    for (q, field) in [
        ("classification?site=site-z", "site"),
        ("classification?exclude=7", "exclude"),
        ("classification?by_site=maybe", "by_site"),
        ("likert?group_by=site", "instrument"),
        (
            "likert?instrument=clonus-post&group_by=shoe_size",
            "group_by",
        ),
        (
            "ttest?instrument=clonus-post&item=amplitude&a=x&b=y&alpha=2",
            "alpha",
        ),
        ("classification?user_id=1", "user_id"),
    ] {
        let (s, e) = get(&res, format!("{base}/{q}")).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{q}: {e}");
        assert_eq!(e["error"]["field"], field, "{q}");
    }
    let (s, _) = get(&res, format!("{base}/everything")).await;
    assert_eq!(s, StatusCode::NOT_FOUND);

    // A withdrawal at site-a: the next read leaves the participant out, pooled and per site.
    let gone = pseudonym("site-a", 1);
    put(
        &c.pool,
        c.study,
        "site-a",
        &gone,
        FedBody::Withdrawal(FedWithdrawal {
            withdrawn_at_unix_ms: 1_800_000_900_000,
        }),
    )
    .await;
    let without: BTreeSet<String> = [gone.clone()].into();
    let (_, r2) = get(&res, format!("{base}/classification?by_site=true")).await;
    assert_eq!(
        r2["pooled"],
        json(&classification::classification(
            &items(None, &without),
            &none
        ))
    );
    assert_ne!(r2["pooled"], r["pooled"]);
    let (_, l2) = get(
        &res,
        format!("{base}/likert?instrument=clonus-post&group_by=site"),
    )
    .await;
    assert_eq!(l2["items"], likert_of(&without));
    let (_, study) = get(&res, format!("{}/api/v1/studies/{}", c.url, c.study)).await;
    assert_eq!(study["sites"][0]["participants"], 2);
    assert_eq!(study["sites"][0]["withdrawn"], 1);

    // `exclude=` does the same for a participant still enrolled.
    let other = pseudonym("site-b", 2);
    let (_, r3) = get(&res, format!("{base}/classification?exclude={other}")).await;
    let both: BTreeSet<String> = [gone.clone(), other.clone()].into();
    let asked: BTreeSet<String> = [other.clone()].into();
    assert_eq!(
        r3["pooled"],
        json(&classification::classification(&items(None, &both), &asked))
    );

    // A parameter-set filter reads each item's trial: these items came from no trial, so
    // none is of the set, and the counts' fast path is not taken.
    let (s, r4) = get(
        &res,
        format!("{base}/classification?parameter_set=arm-day1@1"),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{r4}");
    assert_eq!(r4["pooled"]["items"], 0, "{r4}");

    // The pooled export has every site's rows, none of the withdrawn, and the same columns.
    let csv = res
        .get(format!(
            "{}/api/v1/studies/{}/export/judgments.csv",
            c.url, c.study
        ))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "participant,site,session_id,protocol,position,condition,judgment,configuration,trial_id,parameter_set,outcome,presented_at,judged_at"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 5 * 2 * 15);
    assert!(rows.iter().all(|l| !l.starts_with(&gone)));
    let per_site: BTreeMap<&str, usize> = rows.iter().fold(BTreeMap::new(), |mut m, l| {
        *m.entry(l.split(',').nth(1).unwrap()).or_default() += 1;
        m
    });
    assert_eq!(per_site, BTreeMap::from([("site-a", 60), ("site-b", 90)]));
    let x: Value = res
        .get(format!(
            "{}/api/v1/studies/{}/export/xapi.json",
            c.url, c.study
        ))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let statements = x.as_array().unwrap();
    assert_eq!(
        statements.len(),
        5 * 2,
        "one per answer (no trials in this study)"
    );
    assert!(statements.iter().all(|s| {
        s["actor"]["account"]["name"]
            .as_str()
            .unwrap()
            .starts_with("S-")
    }));
    let (s, e) = get(
        &res,
        format!("{}/api/v1/studies/{}/export/users.csv", c.url, c.study),
    )
    .await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert_eq!(e["error"]["field"], "file");
}

/// One clonus-induction attempt: its trial (with the outcome the site's detector gave) and
/// its test item.
async fn attempt(
    c: &Central,
    who: (&str, &str),
    session: Uuid,
    configuration: protocol::Configuration,
    position: u32,
    outcome: protocol::ClonusState,
) {
    let (site, p) = who;
    let trial_id = Uuid::now_v7();
    let summary = protocol::TrialSummary {
        clonus_state: Some(outcome),
        ..Default::default()
    };
    put(
        &c.pool,
        c.study,
        site,
        p,
        FedBody::Trial(Box::new(protocol::fed::FedTrial {
            trial_id,
            device: "ankle-1".into(),
            trainer: protocol::TrainerKind::Ankle,
            session_id: Some(session),
            mode: Some(protocol::SessionMode::Practice),
            condition: ConditionId::Clonus,
            parameter_set: "ankle-day1@1".into(),
            jitter_pct: 0.0,
            jitter: Default::default(),
            attempt: Some(position),
            configuration: Some(configuration),
            maneuver: None,
            started_at_unix_ms: 1_800_000_000_000 + i64::from(position),
            ended_at_unix_ms: Some(1_800_000_001_000 + i64::from(position)),
            sample_count: 1,
            tick_gaps: 0,
            summary,
            trace_zstd: Vec::new(),
        })),
    )
    .await;
    put(
        &c.pool,
        c.study,
        site,
        p,
        FedBody::Judgment(FedJudgment {
            session_id: session,
            protocol: Some(TestProtocol::ClonusInduction),
            position,
            condition: ConditionId::Clonus,
            judgment: None,
            configuration: Some(configuration),
            trial_id: Some(trial_id),
            presented_at_unix_ms: Some(1_800_000_000_000 + i64::from(position)),
            judged_at_unix_ms: None,
        }),
    )
    .await;
}

/// A clonus-induction session's own record, started at `started_unix_ms`.
async fn session(
    c: &Central,
    who: (&str, &str),
    session_id: Uuid,
    configuration: protocol::Configuration,
    started_unix_ms: i64,
) {
    let body = FedBody::Session(protocol::fed::FedSession {
        session_id,
        device: Some("ankle-1".into()),
        mode: protocol::SessionMode::Practice,
        protocol: Some(TestProtocol::ClonusInduction),
        configuration: Some(configuration),
        started_at_unix_ms: started_unix_ms,
        ended_at_unix_ms: Some(started_unix_ms + 100_000),
    });
    put(&c.pool, c.study, who.0, who.1, body).await;
}

#[tokio::test]
async fn the_pooled_clonus_report_reads_each_participants_first_session_per_configuration() {
    use analytics::breakdown::Demographics;
    use analytics::clonus::{self, ConfigurationRow};
    use protocol::{ClonusState as S, Configuration as C};
    let (c, _) = start().await;
    let (res, _) = login(&c, "res@central.test").await;
    let mut rows = Vec::new();
    for (si, site) in ["site-a", "site-b"].into_iter().enumerate() {
        let p = pseudonym(site, 1);
        for (ci, cfg) in [C::Seated, C::Supine].into_iter().enumerate() {
            // The first session: sustained at attempt 2 + si + ci of 5 (seated at site-b: never).
            let first = Uuid::now_v7();
            let sustained_at = (si, ci) != (1, 0);
            for pos in 1..=5u32 {
                let hit = sustained_at && pos == 2 + si as u32 + ci as u32;
                let o = if hit { S::Sustained } else { S::Unsustained };
                attempt(&c, (site, &p), first, cfg, pos, o).await;
            }
            session(&c, (site, &p), first, cfg, 1_700_000_000_000).await;
            // A later session, sustained at once: not the first, so not read.
            let later = Uuid::now_v7();
            attempt(&c, (site, &p), later, cfg, 1, S::Sustained).await;
            session(&c, (site, &p), later, cfg, 1_700_500_000_000).await;
            rows.push(ConfigurationRow {
                participant: p.clone(),
                demographics: Demographics {
                    job_title: Some("physical_therapist".into()),
                    degree: None,
                    experience_years: Some(4.0),
                    assessments_per_month: Some(6.0),
                },
                configuration: cfg.to_string(),
                attempts: 5,
                attempts_to_first_sustained: sustained_at.then_some(2 + si as i64 + ci as i64),
            });
        }
    }
    let expected = clonus::report(&clonus::participants(rows));
    let base = format!("{}/api/v1/studies/{}/analytics", c.url, c.study);
    let (s, r) = get(&res, format!("{base}/clonus")).await;
    assert_eq!(s, StatusCode::OK, "{r}");
    assert_eq!(r["pooled"], json(&expected), "{r}");
    // With a parameter-set filter that every attempt is of, the same.
    let (_, r) = get(&res, format!("{base}/clonus?parameter_set=ankle-day1@1")).await;
    assert_eq!(r["pooled"], json(&expected), "{r}");
}
