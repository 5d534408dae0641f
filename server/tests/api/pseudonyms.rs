//! Pseudonyms stay pseudonyms: nothing a researcher reads through any GET of the OpenAPI
//! document carries a participant's user id or e-mail — not in a JSON value, not in a CSV
//! cell. The participants' ids are made distinctive (from 7 000 001) so that a number equal
//! to one is a user id and not a count or a position.

use crate::fixture::{response, session, trial, user};
use crate::helpers::*;
use crate::walk::{self, Values};
use protocol::{ConditionId, TrainerKind};
use server::testkit::db;
use server::testkit::domain::Role;
use std::collections::BTreeMap;
use uuid::Uuid;

/// Where a participant's identity shows in one answer: (field, what it holds).
fn identities_in(
    fields: &BTreeMap<String, String>,
    ids: &[i64],
    emails: &[String],
) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (k, v) in fields {
        let lower = v.to_lowercase();
        if let Some(e) = emails.iter().find(|e| lower.contains(e.as_str())) {
            out.push((k.clone(), format!("the e-mail {e}")));
            continue;
        }
        // A number equal to an id, or an id standing as a word in a text (`…/7000001`).
        let words = v
            .split(|c: char| !c.is_ascii_digit())
            .filter_map(|w| w.parse::<i64>().ok());
        if let Some(id) = words.into_iter().find(|w| ids.contains(w)) {
            out.push((k.clone(), format!("the user id {id}")));
        }
    }
    out
}

#[tokio::test]
async fn no_endpoint_a_researcher_reads_carries_a_participant_user_id_or_email() {
    let app = spawn_app().await;
    let now = server::testkit::clock::now_ms();
    db::devices::upsert(&app.db, "demo", "arm-a", TrainerKind::Arm, now)
        .await
        .unwrap();
    let site: i64 = sqlx::query_scalar("SELECT id FROM sites WHERE code = 'demo'")
        .fetch_one(&app.db)
        .await
        .unwrap();
    // Ids from here on are 7 000 001 and up.
    sqlx::query(
        "INSERT INTO users (id, email, name, role, site_id, created_at_ms) VALUES (7000000, 'placeholder@demo.local', 'placeholder', 'student', ?, 0)",
    )
    .bind(site)
    .execute(&app.db)
    .await
    .unwrap();
    let researcher = app.login_demo(RESEARCHER).await;
    let ra = researcher.id();
    let emails = vec![
        "p1.participant@demo.local".to_owned(),
        "p2.participant@demo.local".to_owned(),
    ];
    let mut ids = Vec::new();
    for e in &emails {
        ids.push(user(&app, e, Role::Student, site).await);
    }
    assert!(ids.iter().all(|&id| id > 7_000_000), "{ids:?}");
    let study = {
        let mut tx = db::begin_write(&app.db).await.unwrap();
        let id = db::studies::create(&mut tx, "pseudo-2026", "Pseudonym study", site, ra, true)
            .await
            .unwrap();
        for &p in &ids {
            db::studies::enrol(&mut tx, id, p, "v1", p).await.unwrap();
        }
        tx.commit().await.unwrap();
        id
    };
    // Each participant: a practice session with a trial, an ended classification test with
    // judged items and a questionnaire response.
    let mut sessions = Vec::new();
    let mut trials = Vec::new();
    let mut responses = Vec::new();
    for &p in &ids {
        let s = session(&app, site, p, "arm-a").await;
        let t = trial(
            "demo",
            "arm-a",
            TrainerKind::Arm,
            Some(p),
            ConditionId::LeadPipe(2),
            Some(&s),
        );
        db::trials::insert_idempotent(&app.db, &t).await.unwrap();
        trials.push(t.id.to_string());
        sessions.push(s);
        let test = Uuid::now_v7().to_string();
        let mut conn = app.db.acquire().await.unwrap();
        db::fixtures::session(
            &mut conn,
            &db::fixtures::Session {
                id: &test,
                site_id: site,
                trainee_id: p,
                device_id: None,
                mode: "classification",
                configuration: None,
                protocol: Some("arm-classification"),
                status: "ended",
                started_at_ms: now - 60_000,
                ended_at_ms: Some(now - 1_000),
            },
        )
        .await
        .unwrap();
        for (i, (c, j)) in [("healthy", "healthy"), ("lr-1", "lr-2")]
            .iter()
            .enumerate()
        {
            db::fixtures::test_item(
                &mut conn,
                &db::fixtures::TestItem {
                    session_id: &test,
                    position: i as i64 + 1,
                    condition: c,
                    configuration: None,
                    trial_id: None,
                    presented_at_ms: Some(now - 50_000),
                    judgment: Some(j),
                    judged_at_ms: Some(now - 40_000),
                },
            )
            .await
            .unwrap();
        }
        drop(conn);
        sessions.push(test);
        responses.push(response(&app, p, site).await.to_string());
    }
    let pseudonyms: Vec<String> =
        sqlx::query_scalar("SELECT pseudonym FROM study_participants WHERE study_id = ?")
            .bind(study)
            .fetch_all(&app.db)
            .await
            .unwrap();

    let doc: serde_json::Value = researcher.get_json("/api/v1/openapi.json").await.unwrap();
    let strs = |v: &[String]| v.to_vec();
    let mut values = Values::default();
    values.0.insert("sessions/id".into(), strs(&sessions));
    values.0.insert("trials/id".into(), strs(&trials));
    values.0.insert("responses/id".into(), strs(&responses));
    values
        .0
        .insert("users/id".into(), ids.iter().map(i64::to_string).collect());
    let (study_s, site_s) = (study.to_string(), site.to_string());
    values.set("studies/id", &[&study_s]);
    values.set("sites/id", &[&site_s]);
    values.set("cohorts/id", &["1"]);
    values.set("parameter-sets/id", &["1"]);
    values.set("instruments/id", &["4"]);
    values.set("datasets/id", &["1"]);
    values.set("trials/n", &["1"]);
    values.set("?study", &[&study_s]);
    values.set("?instrument", &["4"]);
    // A participant's user id given as a filter must answer like an id nobody has: else the
    // answer joins the id to the pseudonymous records.
    let unknown = "7999999".to_owned();
    let mut probes: Vec<String> = pseudonyms.clone();
    probes.extend(ids.iter().map(i64::to_string));
    probes.push(unknown.clone());
    values.0.insert("?trainee".into(), probes.clone());
    values.0.insert("?exclude".into(), probes);
    values.0.insert("?session".into(), strs(&sessions[..1]));
    let calls = walk::calls(&doc, &values);
    let snap = walk::snapshot(&researcher, &calls).await;

    let mut found: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut pseudonym_seen = 0;
    for (call, fields) in &snap {
        for (k, what) in identities_in(fields, &ids, &emails) {
            found
                .entry(call.url.clone())
                .or_default()
                .push(format!("{k}: {what}"));
        }
        pseudonym_seen += fields
            .values()
            .filter(|v| pseudonyms.iter().any(|p| v.contains(p.as_str())))
            .count();
    }
    let by_url: BTreeMap<&str, &BTreeMap<String, String>> =
        snap.iter().map(|(c, f)| (c.url.as_str(), f)).collect();
    let mut oracles = 0;
    for (call, fields) in &snap {
        for id in &ids {
            let needle = format!("={id}");
            if !call.url.ends_with(&needle) {
                continue;
            }
            oracles += 1;
            let twin = call.url.replace(&needle, &format!("={unknown}"));
            if by_url.get(twin.as_str()) != Some(&fields) {
                found
                    .entry(call.url.clone())
                    .or_default()
                    .push(format!("answers unlike {twin}: the user id is an oracle"));
            }
        }
    }
    let (templates, ok, n_fields) = walk::coverage(&snap);
    println!(
        "pseudonym walk: {} calls over {templates} GET endpoints of the document ({ok} answered 200), {n_fields} fields searched, {pseudonym_seen} carry a pseudonym, {oracles} user-id filters compared with an unknown id",
        calls.len()
    );
    assert!(ok >= 15, "the walk reached too few endpoints: {ok}");
    // The researcher does read the participants' records, under their pseudonyms.
    assert!(pseudonym_seen > 0, "no answer named a participant at all");
    assert!(
        found.is_empty(),
        "a researcher reads participants' real identities:\n{}",
        found
            .iter()
            .map(|(url, d)| format!("{url}\n  {}", d.join("\n  ")))
            .collect::<Vec<_>>()
            .join("\n")
    );
}
