//! Central's receiving side against a real PostgreSQL (`pgtest`): what is stored, what is
//! acknowledged, what is refused and counted, and that nothing refused is stored.

use central::{Counters, OnWithdrawal, SiteKeys, Trust, ingest, store};
use identity::{Signer, open};
use protocol::fed::{
    FedAck, FedBody, FedJudgment, FedParticipant, FedRecord, FedTrial, FedWithdrawal,
    MAX_OFFER_BYTES, record_key,
};
use protocol::{ConditionId, SCHEMA_VERSION, Sealed, TraceColumns, TrainerKind, TrialSummary};
use sqlx::PgPool;
use std::collections::HashMap;
use uuid::Uuid;

const PSEUDONYM: &str = "S-0123456789abcdef01234567";

struct Fixture {
    pool: PgPool,
    trust: Trust,
    counters: Counters,
    site_a: Signer,
    site_b: Signer,
    study: Uuid,
    /// Kept last: the server stops when the fixture is dropped.
    _pg: pgtest::PgServer,
}

async fn fixture(on_withdrawal: OnWithdrawal) -> Fixture {
    let pg = pgtest::PgServer::start().expect("a PostgreSQL server starts");
    let pool = store::connect(&pg.url()).await.expect("migrations apply");
    let site_a = Signer::generate("server.site-a".into());
    let site_b = Signer::generate("server.site-b".into());
    for (code, s) in [("site-a", &site_a), ("site-b", &site_b)] {
        store::add_site(
            &pool,
            code,
            code,
            &identity::public_key_hex(&s.verifying_key()),
            "test",
        )
        .await
        .unwrap();
    }
    let study = Uuid::now_v7();
    store::add_study(
        &pool,
        study,
        "fed-1",
        "A federated study",
        on_withdrawal,
        &["site-a", "site-b"],
        "test",
    )
    .await
    .unwrap();
    let sites = SiteKeys::default();
    sites.refresh(&pool).await.unwrap();
    Fixture {
        pool,
        trust: Trust {
            sites,
            signer: Signer::generate("central.hub".into()),
        },
        counters: Counters::default(),
        site_a,
        site_b,
        study,
        _pg: pg,
    }
}

fn trace() -> Vec<u8> {
    let n = 100;
    protocol::encode_trace(&TraceColumns {
        v: SCHEMA_VERSION,
        tick: (0..n as u64).collect(),
        angle_deg: vec![0.0; n],
        velocity_dps: vec![0.0; n],
        torque_desired_nm: vec![0.0; n],
        torque_user_nm: vec![0.0; n],
        torque_estimated_nm: vec![0.0; n],
        motor_current_a: vec![0.0; n],
        phase: vec![0; n],
        ..Default::default()
    })
}

fn trial_record(f: &Fixture, site: &str) -> FedRecord {
    FedRecord {
        v: SCHEMA_VERSION,
        record_id: Uuid::now_v7(),
        site: site.into(),
        study: f.study,
        participant: PSEUDONYM.into(),
        body: FedBody::Trial(Box::new(FedTrial {
            trial_id: Uuid::now_v7(),
            device: "ankle-1".into(),
            trainer: TrainerKind::Ankle,
            session_id: None,
            mode: None,
            condition: ConditionId::Clonus,
            parameter_set: "ankle-default@1".into(),
            jitter_pct: 0.0,
            jitter: Default::default(),
            attempt: None,
            configuration: None,
            maneuver: None,
            started_at_unix_ms: 1_800_000_000_000,
            ended_at_unix_ms: Some(1_800_000_000_099),
            sample_count: 100,
            tick_gaps: 0,
            summary: TrialSummary::default(),
            trace_zstd: trace(),
        })),
    }
}

fn with_body(f: &Fixture, body: FedBody) -> FedRecord {
    FedRecord {
        body,
        record_id: Uuid::now_v7(),
        ..trial_record(f, "site-a")
    }
}

/// Seals `record` by `signer` for `key`, offers it, and opens central's sealed ack.
async fn offer(f: &Fixture, signer: &Signer, key: &str, record: &FedRecord) -> FedAck {
    let sealed = signer.seal(key, protocol::encode(record));
    let payload = protocol::encode(&sealed);
    offer_bytes(f, key, Some(&payload), Some(sealed.nonce)).await
}

async fn offer_bytes(
    f: &Fixture,
    key: &str,
    payload: Option<&[u8]>,
    nonce: Option<Uuid>,
) -> FedAck {
    let reply = ingest::handle(key, payload, &f.trust, &f.pool, &f.counters).await;
    let sealed: Sealed = protocol::decode(&reply).expect("the reply is sealed");
    if let Some(n) = nonce {
        assert_eq!(sealed.nonce, n, "the ack carries the offer's nonce");
    }
    let central: HashMap<String, _> =
        [("central.hub".to_owned(), f.trust.signer.verifying_key())].into();
    let body = open(&sealed, key, "central.hub", &central).expect("central sealed the ack");
    protocol::decode(body).unwrap()
}

async fn count(pool: &PgPool, table: &str) -> i64 {
    sqlx::query_scalar(&format!("SELECT COUNT(*) FROM {table}"))
        .fetch_one(pool)
        .await
        .unwrap()
}

fn key(site: &str) -> String {
    record_key(site).unwrap()
}

#[tokio::test]
async fn a_record_is_stored_once_and_offered_again_is_acknowledged_again() {
    let f = fixture(OnWithdrawal::Delete).await;
    let r = trial_record(&f, "site-a");
    let first = offer(&f, &f.site_a, &key("site-a"), &r).await;
    assert!(first.stored && first.reason.is_none(), "{first:?}");
    assert_eq!(first.record_id, r.record_id);
    let again = offer(&f, &f.site_a, &key("site-a"), &r).await;
    assert!(again.stored, "{again:?}");
    assert_eq!(count(&f.pool, "trials").await, 1);
    assert_eq!(count(&f.pool, "trial_traces").await, 1);
    assert_eq!(count(&f.pool, "fed_records").await, 1);
    assert_eq!(
        f.counters.stored.load(std::sync::atomic::Ordering::Relaxed),
        1
    );
    assert_eq!(
        f.counters
            .duplicates
            .load(std::sync::atomic::Ordering::Relaxed),
        1
    );
    let (site, pseudonym): (String, String) =
        sqlx::query_as("SELECT site, pseudonym FROM participants")
            .fetch_one(&f.pool)
            .await
            .unwrap();
    assert_eq!((site.as_str(), pseudonym.as_str()), ("site-a", PSEUDONYM));
}

#[tokio::test]
async fn the_same_id_with_other_content_is_refused_and_the_first_kept() {
    let f = fixture(OnWithdrawal::Delete).await;
    let r = trial_record(&f, "site-a");
    assert!(offer(&f, &f.site_a, &key("site-a"), &r).await.stored);
    let mut altered = r.clone();
    if let FedBody::Trial(t) = &mut altered.body {
        t.parameter_set = "ankle-default@2".into();
    }
    let ack = offer(&f, &f.site_a, &key("site-a"), &altered).await;
    assert!(!ack.stored && ack.permanent, "{ack:?}");
    assert_eq!(f.counters.refusals()["conflicting_duplicate"], 1);
    let kept: String = sqlx::query_scalar("SELECT parameter_set FROM trials")
        .fetch_one(&f.pool)
        .await
        .unwrap();
    assert_eq!(kept, "ankle-default@1");
    let audited: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM audit WHERE action = 'refuse_conflicting_duplicate' AND entity_id = $1",
    )
    .bind(r.record_id.to_string())
    .fetch_one(&f.pool)
    .await
    .unwrap();
    assert_eq!(audited, 1);
}

#[tokio::test]
async fn a_site_cannot_sign_for_another() {
    let f = fixture(OnWithdrawal::Delete).await;
    // Site A seals site B's record for site B's key: the signer is not site B's server.
    let ack = offer(&f, &f.site_a, &key("site-b"), &trial_record(&f, "site-b")).await;
    assert!(!ack.stored && ack.permanent, "{ack:?}");
    // Site A, on its own key, with a record that says site B.
    let ack = offer(&f, &f.site_a, &key("site-a"), &trial_record(&f, "site-b")).await;
    assert!(!ack.stored, "{ack:?}");
    // A key of its own under site B's server's name.
    let impostor = Signer::generate("server.site-b".into());
    let ack = offer(&f, &impostor, &key("site-b"), &trial_record(&f, "site-b")).await;
    assert!(!ack.stored, "{ack:?}");
    // A record sealed for site A's key, replayed on site B's.
    let r = trial_record(&f, "site-b");
    let sealed = f.site_b.seal(&key("site-a"), protocol::encode(&r));
    let ack = offer_bytes(&f, &key("site-b"), Some(&protocol::encode(&sealed)), None).await;
    assert!(!ack.stored, "{ack:?}");
    // A site central does not know.
    let stranger = Signer::generate("server.site-c".into());
    let ack = offer(&f, &stranger, &key("site-c"), &trial_record(&f, "site-c")).await;
    assert!(!ack.stored, "{ack:?}");
    let by = f.counters.refusals();
    assert_eq!(by.get("wrong_signer"), Some(&1), "{by:?}");
    assert_eq!(by.get("key_mismatch"), Some(&1), "{by:?}");
    assert_eq!(by.get("bad_signature"), Some(&2), "{by:?}");
    assert_eq!(by.get("not_enrolled"), Some(&1), "{by:?}");
    assert_eq!(count(&f.pool, "fed_records").await, 0);
    assert_eq!(count(&f.pool, "participants").await, 0);
}

#[tokio::test]
async fn a_revoked_site_is_refused_and_a_new_key_restores_it() {
    let f = fixture(OnWithdrawal::Delete).await;
    assert!(store::revoke_site(&f.pool, "site-a", "test").await.unwrap());
    assert!(!store::revoke_site(&f.pool, "site-x", "test").await.unwrap());
    f.trust.sites.refresh(&f.pool).await.unwrap();
    let ack = offer(&f, &f.site_a, &key("site-a"), &trial_record(&f, "site-a")).await;
    assert!(!ack.stored && ack.permanent, "{ack:?}");
    assert_eq!(f.counters.refusals()["revoked"], 1);
    // The site rotates its server's key and is registered again.
    let rotated = Signer::generate("server.site-a".into());
    let hex = identity::public_key_hex(&rotated.verifying_key());
    store::add_site(&f.pool, "site-a", "site-a", &hex, "test")
        .await
        .unwrap();
    f.trust.sites.refresh(&f.pool).await.unwrap();
    let old = offer(&f, &f.site_a, &key("site-a"), &trial_record(&f, "site-a")).await;
    assert!(!old.stored, "the old key is refused: {old:?}");
    assert!(
        offer(&f, &rotated, &key("site-a"), &trial_record(&f, "site-a"))
            .await
            .stored
    );
}

#[tokio::test]
async fn malformed_and_oversized_offers_are_refused_counted_and_not_stored() {
    let f = fixture(OnWithdrawal::Delete).await;
    let k = key("site-a");
    let garbage = [0xff_u8, 0x00, 0x13, 0x37];
    let huge = vec![0_u8; MAX_OFFER_BYTES + 1];
    let sealed_garbage = protocol::encode(&f.site_a.seal(&k, b"not cbor".to_vec()));
    let mut bad_trace = trial_record(&f, "site-a");
    if let FedBody::Trial(t) = &mut bad_trace.body {
        t.trace_zstd = vec![0x28, 0xb5, 0x2f, 0xfd, 1, 2, 3];
    }
    let mut bad_pseudonym = trial_record(&f, "site-a");
    bad_pseudonym.participant = "alice@hospital.example".into();
    let cases: Vec<(&str, Option<Vec<u8>>, &str)> = vec![
        ("nothing", None, "empty"),
        ("not CBOR", Some(garbage.to_vec()), "not_sealed"),
        ("oversized", Some(huge), "oversized"),
        ("a sealed non-record", Some(sealed_garbage), "undecodable"),
        (
            "an unreadable trace",
            Some(protocol::encode(
                &f.site_a.seal(&k, protocol::encode(&bad_trace)),
            )),
            "trace_unreadable",
        ),
        (
            "an e-mail for a pseudonym",
            Some(protocol::encode(
                &f.site_a.seal(&k, protocol::encode(&bad_pseudonym)),
            )),
            "invalid",
        ),
    ];
    for (what, payload, reason) in &cases {
        let before = f.counters.refusals().get(reason).copied().unwrap_or(0);
        let ack = offer_bytes(&f, &k, payload.as_deref(), None).await;
        assert!(!ack.stored && ack.permanent, "{what}: {ack:?}");
        let after = f.counters.refusals().get(reason).copied().unwrap_or(0);
        assert_eq!(after, before + 1, "{what}: counted as {reason}");
    }
    let ack = offer_bytes(&f, "nmt/fed/v1/*/record", Some(&garbage), None).await;
    assert!(!ack.stored);
    assert_eq!(f.counters.refusals()["bad_key"], 1);
    assert_eq!(count(&f.pool, "fed_records").await, 0);
    assert_eq!(count(&f.pool, "trials").await, 0);
}

#[tokio::test]
async fn a_study_central_does_not_know_is_refused_for_now_not_for_good() {
    let f = fixture(OnWithdrawal::Delete).await;
    let mut r = trial_record(&f, "site-a");
    r.study = Uuid::now_v7();
    let ack = offer(&f, &f.site_a, &key("site-a"), &r).await;
    assert!(!ack.stored && !ack.permanent, "{ack:?}");
    assert_eq!(f.counters.refusals()["unknown_study"], 1);
    // Once the study is registered, the same offer is stored.
    store::add_study(
        &f.pool,
        r.study,
        "late",
        "Late",
        OnWithdrawal::Delete,
        &["site-a"],
        "test",
    )
    .await
    .unwrap();
    assert!(offer(&f, &f.site_a, &key("site-a"), &r).await.stored);
}

#[tokio::test]
async fn a_pseudonym_belongs_to_one_site() {
    let f = fixture(OnWithdrawal::Delete).await;
    assert!(
        offer(&f, &f.site_a, &key("site-a"), &trial_record(&f, "site-a"))
            .await
            .stored
    );
    let ack = offer(&f, &f.site_b, &key("site-b"), &trial_record(&f, "site-b")).await;
    assert!(!ack.stored && ack.permanent, "{ack:?}");
    assert_eq!(f.counters.refusals()["participant_of_another_site"], 1);
    assert_eq!(count(&f.pool, "trials").await, 1);
}

async fn withdraw_after_a_trial(on: OnWithdrawal) -> (Fixture, FedRecord) {
    let f = fixture(on).await;
    let consent = with_body(
        &f,
        FedBody::Participant(FedParticipant {
            consent_version: "v1".into(),
            consent_given_at_unix_ms: 1_799_000_000_000,
            job_title: Some(protocol::JobTitle::Resident),
            degree: None,
            experience_years: Some(3),
            assessments_per_month: None,
        }),
    );
    assert!(offer(&f, &f.site_a, &key("site-a"), &consent).await.stored);
    let trial = trial_record(&f, "site-a");
    assert!(offer(&f, &f.site_a, &key("site-a"), &trial).await.stored);
    let w = with_body(
        &f,
        FedBody::Withdrawal(FedWithdrawal {
            withdrawn_at_unix_ms: 1_800_000_100_000,
        }),
    );
    assert!(offer(&f, &f.site_a, &key("site-a"), &w).await.stored);
    (f, trial)
}

#[tokio::test]
async fn a_withdrawal_deletes_the_records_and_refuses_new_ones() {
    let (f, old_trial) = withdraw_after_a_trial(OnWithdrawal::Delete).await;
    assert_eq!(count(&f.pool, "trials").await, 0);
    assert_eq!(count(&f.pool, "trial_traces").await, 0);
    let (withdrawn, job): (bool, Option<String>) =
        sqlx::query_as("SELECT withdrawn_at IS NOT NULL, job_title FROM participants")
            .fetch_one(&f.pool)
            .await
            .unwrap();
    assert!(withdrawn);
    assert_eq!(job, None, "the profile goes with the records");
    // The old trial offered again (its ack was lost) is acknowledged, not stored again.
    assert!(
        offer(&f, &f.site_a, &key("site-a"), &old_trial)
            .await
            .stored
    );
    assert_eq!(count(&f.pool, "trials").await, 0);
    // A new one is refused for good.
    let ack = offer(&f, &f.site_a, &key("site-a"), &trial_record(&f, "site-a")).await;
    assert!(!ack.stored && ack.permanent, "{ack:?}");
    assert_eq!(f.counters.refusals()["withdrawn"], 1);
    let (action, affected): (String, i64) =
        sqlx::query_as("SELECT action, records_affected FROM withdrawals")
            .fetch_one(&f.pool)
            .await
            .unwrap();
    assert_eq!((action.as_str(), affected), ("deleted", 1));
    let audited: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM audit WHERE action = 'withdraw' AND actor = 'server.site-a'",
    )
    .fetch_one(&f.pool)
    .await
    .unwrap();
    assert_eq!(audited, 1);
}

type CountRow = (String, String, String, String, String, i64);

/// `item_counts`, and the same counts made from `test_items` here.
async fn counts_and_items(pool: &PgPool) -> (Vec<CountRow>, Vec<CountRow>) {
    let kept = sqlx::query_as(
        "SELECT protocol, site, pseudonym, condition, judgment, n FROM item_counts ORDER BY 1, 2, 3, 4, 5",
    )
    .fetch_all(pool)
    .await
    .unwrap();
    let made = sqlx::query_as(
        "SELECT protocol, site, pseudonym, condition, COALESCE(judgment, ''), COUNT(*) FROM test_items \
         WHERE protocol IS NOT NULL GROUP BY 1, 2, 3, 4, 5 ORDER BY 1, 2, 3, 4, 5",
    )
    .fetch_all(pool)
    .await
    .unwrap();
    (kept, made)
}

#[tokio::test]
async fn item_counts_agree_with_the_items_through_inserts_an_update_and_a_withdrawal() {
    let f = fixture(OnWithdrawal::Delete).await;
    let consent = with_body(
        &f,
        FedBody::Participant(FedParticipant {
            consent_version: "v1".into(),
            consent_given_at_unix_ms: 1_799_000_000_000,
            job_title: None,
            degree: None,
            experience_years: None,
            assessments_per_month: None,
        }),
    );
    assert!(offer(&f, &f.site_a, &key("site-a"), &consent).await.stored);
    let arm = TrainerKind::Arm.conditions();
    // The same test twice, answered alike, with an unanswered item: counts of 2, and ''.
    for _ in 0..2 {
        let session = Uuid::now_v7();
        for (k, truth) in arm.iter().take(5).enumerate() {
            let j = with_body(
                &f,
                FedBody::Judgment(FedJudgment {
                    session_id: session,
                    protocol: Some(protocol::TestProtocol::ArmClassification),
                    position: k as u32 + 1,
                    condition: *truth,
                    judgment: (k != 4).then_some(*truth),
                    configuration: None,
                    trial_id: None,
                    presented_at_unix_ms: Some(1_800_000_000_000),
                    judged_at_unix_ms: Some(1_800_000_000_500),
                }),
            );
            assert!(offer(&f, &f.site_a, &key("site-a"), &j).await.stored);
            // Offered again (a lost ack): stored once, counted once.
            assert!(offer(&f, &f.site_a, &key("site-a"), &j).await.stored);
        }
    }
    let (kept, made) = counts_and_items(&f.pool).await;
    assert_eq!(kept, made);
    assert_eq!(kept.len(), 5);
    assert!(kept.iter().all(|r| r.5 == 2), "{kept:?}");
    assert!(kept.iter().any(|r| r.4.is_empty()), "the unanswered item");

    // An operator's correction of one item moves one count.
    sqlx::query("UPDATE test_items SET judgment = 'healthy' WHERE position = 2 AND session_id = (SELECT session_id FROM test_items ORDER BY session_id LIMIT 1)")
        .execute(&f.pool)
        .await
        .unwrap();
    let (kept, made) = counts_and_items(&f.pool).await;
    assert_eq!(kept, made);
    assert_eq!(kept.len(), 6);

    // A withdrawal that deletes the records takes the counts with them.
    let w = with_body(
        &f,
        FedBody::Withdrawal(FedWithdrawal {
            withdrawn_at_unix_ms: 1_800_000_100_000,
        }),
    );
    assert!(offer(&f, &f.site_a, &key("site-a"), &w).await.stored);
    let (kept, made) = counts_and_items(&f.pool).await;
    assert_eq!((kept.len(), made.len()), (0, 0));
}

#[tokio::test]
async fn a_study_may_keep_and_exclude_instead() {
    let (f, _) = withdraw_after_a_trial(OnWithdrawal::Exclude).await;
    assert_eq!(count(&f.pool, "trials").await, 1);
    let (action, affected): (String, i64) =
        sqlx::query_as("SELECT action, records_affected FROM withdrawals")
            .fetch_one(&f.pool)
            .await
            .unwrap();
    assert_eq!((action.as_str(), affected), ("excluded", 1));
}

#[tokio::test]
async fn the_audit_trail_is_append_only() {
    let f = fixture(OnWithdrawal::Delete).await;
    assert!(count(&f.pool, "audit").await >= 3);
    for sql in [
        "UPDATE audit SET actor = 'someone else'",
        "DELETE FROM audit",
        "TRUNCATE audit",
    ] {
        let e = sqlx::query(sql).execute(&f.pool).await.unwrap_err();
        assert!(e.to_string().contains("append-only"), "{sql}: {e}");
    }
}

#[tokio::test]
async fn no_column_can_hold_a_name_or_an_email() {
    let f = fixture(OnWithdrawal::Delete).await;
    let columns: Vec<String> = sqlx::query_scalar(
        "SELECT table_name || '.' || column_name FROM information_schema.columns \
         WHERE table_schema = 'public' AND (column_name LIKE '%email%' OR column_name LIKE '%user%' \
         OR column_name IN ('name', 'first_name', 'last_name', 'trainee_id', 'respondent_id'))",
    )
    .fetch_all(&f.pool)
    .await
    .unwrap();
    // `sites.name` is the hospital's name; `people` are central's own accounts (researchers
    // and admins, made by an operator), and no table links them to a participant.
    let mut columns = columns;
    columns.sort();
    assert_eq!(columns, ["people.email", "people.name", "sites.name"]);
    let linked: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM information_schema.referential_constraints rc          JOIN information_schema.key_column_usage k ON k.constraint_name = rc.constraint_name          JOIN information_schema.constraint_column_usage u ON u.constraint_name = rc.constraint_name          WHERE u.table_name = 'people' AND k.table_name NOT IN ('study_researchers', 'web_sessions')",
    )
    .fetch_one(&f.pool)
    .await
    .unwrap();
    assert_eq!(linked, 0, "only the accounts' own tables refer to people");
}
