//! The federation outbox (issue 16): de-identified study records waiting for central.
//!
//! Each `enqueue_*` runs inside the transaction that writes the row it mirrors, so a record
//! is queued exactly when its row exists: a rolled-back write leaves no outbox row. A record is
//! queued once per federated study (`studies.federated`) in which the person is a consenting
//! participant and whose sites include the row's site, under the study's pseudonym as the study
//! export writes it (`export::pseudonym`): no name, e-mail or user id is in the payload.
//!
//! No hidden condition leaves an open test: a trial of a running blind or classification
//! test is held back, and [`enqueue_ended_session`] queues the test's trials and its judged
//! items when the test ends.
//!
//! The delivery task (`link/fed.rs`) reads the queue oldest first and removes a record only on
//! central's sealed `stored: true`, or buries it in `fed_dead_letters` on a permanent refusal.

use protocol::fed::{
    FedAnswer, FedBody, FedJudgment, FedParticipant, FedRecord, FedResponse, FedSession, FedTrial,
    FedWithdrawal,
};
use protocol::{ConditionId, SCHEMA_VERSION};
use sqlx::{FromRow, SqliteConnection, SqlitePool};
use std::collections::BTreeMap;
use uuid::Uuid;

/// A federated study a person's row is sent to.
struct Target {
    study_id: i64,
    global_id: Uuid,
    pseudonym: String,
}

/// The federated studies `user_id` consents to now whose sites include `site_id`, each with
/// the person's pseudonym in it.
async fn targets(
    conn: &mut SqliteConnection,
    user_id: i64,
    site_id: i64,
) -> Result<Vec<Target>, sqlx::Error> {
    let rows: Vec<(i64, String)> = sqlx::query_as(
        "SELECT st.id, st.global_id FROM study_participants sp JOIN studies st ON st.id = sp.study_id \
         WHERE st.federated = 1 AND sp.user_id = ? AND sp.withdrawn_at_ms IS NULL \
         AND EXISTS (SELECT 1 FROM study_sites ss WHERE ss.study_id = st.id AND ss.site_id = ?) \
         ORDER BY st.id",
    )
    .bind(user_id)
    .bind(site_id)
    .fetch_all(&mut *conn)
    .await?;
    let mut out = Vec::with_capacity(rows.len());
    for (study_id, global) in rows {
        let Ok(global_id) = Uuid::parse_str(&global) else {
            tracing::error!(
                study_id,
                "a study's global id is not a UUID; nothing queued"
            );
            continue;
        };
        out.push(Target {
            study_id,
            global_id,
            pseudonym: pseudonym(conn, study_id, user_id).await?,
        });
    }
    Ok(out)
}

/// The person's study pseudonym, the study export's (the study's secret made on first use).
async fn pseudonym(
    conn: &mut SqliteConnection,
    study_id: i64,
    user_id: i64,
) -> Result<String, sqlx::Error> {
    let secret = super::export::study_secret_on(conn, study_id).await?;
    Ok(crate::export::pseudonym::participant_id(
        &secret,
        &user_id.to_string(),
    ))
}

async fn site_code(conn: &mut SqliteConnection, site_id: i64) -> Result<String, sqlx::Error> {
    sqlx::query_scalar("SELECT code FROM sites WHERE id = ?")
        .bind(site_id)
        .fetch_one(&mut *conn)
        .await
}

/// Queues `body` for each target; returns how many rows were written.
async fn push(
    conn: &mut SqliteConnection,
    targets: &[Target],
    site: &str,
    entity: &str,
    body: &FedBody,
) -> Result<u64, sqlx::Error> {
    let mut n = 0;
    for t in targets {
        let record = FedRecord {
            v: SCHEMA_VERSION,
            record_id: Uuid::now_v7(),
            site: site.to_owned(),
            study: t.global_id,
            participant: t.pseudonym.clone(),
            body: body.clone(),
        };
        if let Err(e) = record.check() {
            // Our own rows should always make a valid record; one that does not would be
            // refused by central for good, so it is not queued (and the row is still stored).
            tracing::error!(kind = body.kind(), entity, error = %e, "a study record is not valid; not queued");
            continue;
        }
        n += sqlx::query(
            "INSERT INTO fed_outbox (record_id, study_id, site, kind, entity, payload, created_at_ms) \
             VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (study_id, kind, entity) DO NOTHING",
        )
        .bind(record.record_id.to_string())
        .bind(t.study_id)
        .bind(site)
        .bind(body.kind())
        .bind(entity)
        .bind(protocol::encode(&record))
        .bind(crate::clock::now_ms())
        .execute(&mut *conn)
        .await?
        .rows_affected();
    }
    Ok(n)
}

fn parse<T: std::str::FromStr>(raw: Option<&str>) -> Option<T> {
    raw.and_then(|s| s.parse().ok())
}

#[derive(FromRow)]
struct TrialRow {
    id: String,
    site: String,
    device: String,
    trainer: String,
    session_id: Option<String>,
    mode: Option<String>,
    condition: String,
    parameter_set: String,
    jitter_pct: f64,
    jitter_json: Option<String>,
    attempt: Option<i64>,
    configuration: Option<String>,
    maneuver: Option<String>,
    started_at_ms: i64,
    ended_at_ms: Option<i64>,
    sample_count: i64,
    tick_gaps: i64,
    metrics_json: Option<String>,
    trace: Option<Vec<u8>>,
}

/// Queues a stored trial, unless its session is a running test (then [`enqueue_ended_session`]
/// queues it at the test's end) or it has no trainee.
pub async fn enqueue_trial(
    conn: &mut SqliteConnection,
    trial_id: &str,
) -> Result<u64, sqlx::Error> {
    // Who and where first: most trials go to no study, and need not be read whole.
    let head: Option<(Option<i64>, i64, bool)> = sqlx::query_as(&format!(
        "SELECT t.trainee_id, t.site_id, {} FROM trials t WHERE t.id = ?",
        super::open_test_expr("t.session_id")
    ))
    .bind(trial_id)
    .fetch_optional(&mut *conn)
    .await?;
    let Some((Some(trainee), site_id, false)) = head else {
        return Ok(0);
    };
    let targets = targets(conn, trainee, site_id).await?;
    if targets.is_empty() {
        return Ok(0);
    }
    let row: Option<TrialRow> = sqlx::query_as(
        "SELECT t.id, s.code AS site, d.code AS device, d.trainer, t.session_id, \
         ps.mode, t.condition, t.parameter_set, t.jitter_pct, t.jitter_json, t.attempt, \
         t.configuration, t.maneuver, t.started_at_ms, t.ended_at_ms, t.sample_count, t.tick_gaps, \
         t.metrics_json, tt.data AS trace FROM trials t JOIN devices d ON d.id = t.device_id \
         JOIN sites s ON s.id = t.site_id LEFT JOIN practice_sessions ps ON ps.id = t.session_id \
         LEFT JOIN trial_traces tt ON tt.trial_id = t.id WHERE t.id = ?",
    )
    .bind(trial_id)
    .fetch_optional(&mut *conn)
    .await?;
    let Some(row) = row else { return Ok(0) };
    let Some(body) = trial_body(&row) else {
        tracing::error!(trial = %row.id, "a stored trial cannot be read as a study record; not queued");
        return Ok(0);
    };
    push(conn, &targets, &row.site, &row.id, &body).await
}

fn trial_body(r: &TrialRow) -> Option<FedBody> {
    let summary = match &r.metrics_json {
        Some(m) => {
            // The ingest stores the whole summary; rows written otherwise may lack its list.
            let mut v: serde_json::Value = serde_json::from_str(m).ok()?;
            if let Some(o) = v.as_object_mut() {
                o.entry("technique")
                    .or_insert_with(|| serde_json::json!([]));
            }
            serde_json::from_value(v).ok()?
        }
        None => protocol::TrialSummary::default(),
    };
    let jitter: BTreeMap<String, f64> = match &r.jitter_json {
        Some(j) => serde_json::from_str(j).ok()?,
        None => BTreeMap::new(),
    };
    Some(FedBody::Trial(Box::new(FedTrial {
        trial_id: Uuid::parse_str(&r.id).ok()?,
        device: r.device.clone(),
        trainer: r.trainer.parse().ok()?,
        session_id: parse(r.session_id.as_deref()),
        mode: parse(r.mode.as_deref()),
        condition: r.condition.parse().ok()?,
        parameter_set: r.parameter_set.clone(),
        jitter_pct: r.jitter_pct,
        jitter,
        attempt: r.attempt.and_then(|a| u32::try_from(a).ok()),
        configuration: parse(r.configuration.as_deref()),
        maneuver: parse(r.maneuver.as_deref()),
        started_at_unix_ms: r.started_at_ms,
        ended_at_unix_ms: r.ended_at_ms,
        sample_count: u64::try_from(r.sample_count).unwrap_or(0),
        tick_gaps: u64::try_from(r.tick_gaps).unwrap_or(0),
        summary,
        trace_zstd: r.trace.clone()?,
    })))
}

#[derive(FromRow)]
struct SessionRow {
    id: String,
    site_id: i64,
    site: String,
    trainee_id: i64,
    device: Option<String>,
    mode: String,
    protocol: Option<String>,
    configuration: Option<String>,
    started_at_ms: i64,
    ended_at_ms: Option<i64>,
}

#[derive(FromRow)]
struct ItemRow {
    position: i64,
    condition: String,
    judgment: Option<String>,
    configuration: Option<String>,
    trial_id: Option<String>,
    presented_at_ms: Option<i64>,
    judged_at_ms: Option<i64>,
}

/// Queues an ended session: the session itself and, for a blind or classification test,
/// its items with their judgments and the trials it held back while it ran.
pub async fn enqueue_ended_session(
    conn: &mut SqliteConnection,
    session_id: &str,
) -> Result<u64, sqlx::Error> {
    let row: Option<SessionRow> = sqlx::query_as(
        "SELECT ps.id, ps.site_id, s.code AS site, ps.trainee_id, d.code AS device, ps.mode, ps.protocol, \
         ps.configuration, ps.started_at_ms, ps.ended_at_ms FROM practice_sessions ps \
         JOIN sites s ON s.id = ps.site_id LEFT JOIN devices d ON d.id = ps.device_id \
         WHERE ps.id = ? AND ps.status = 'ended'",
    )
    .bind(session_id)
    .fetch_optional(&mut *conn)
    .await?;
    let Some(s) = row else { return Ok(0) };
    let targets = targets(conn, s.trainee_id, s.site_id).await?;
    if targets.is_empty() {
        return Ok(0);
    }
    let (Ok(id), Some(mode)) = (
        Uuid::parse_str(&s.id),
        parse::<protocol::SessionMode>(Some(s.mode.as_str())),
    ) else {
        tracing::error!(session = %s.id, "a stored session cannot be read as a study record; not queued");
        return Ok(0);
    };
    let test_protocol = parse(s.protocol.as_deref());
    let body = FedBody::Session(FedSession {
        session_id: id,
        device: s.device.clone(),
        mode,
        protocol: test_protocol,
        configuration: parse(s.configuration.as_deref()),
        started_at_unix_ms: s.started_at_ms,
        ended_at_unix_ms: s.ended_at_ms,
    });
    let mut n = push(conn, &targets, &s.site, &s.id, &body).await?;
    if !matches!(s.mode.as_str(), "blind" | "classification") {
        return Ok(n);
    }
    let items: Vec<ItemRow> = sqlx::query_as(
        "SELECT position, condition, judgment, configuration, trial_id, presented_at_ms, judged_at_ms \
         FROM test_items WHERE session_id = ? ORDER BY position",
    )
    .bind(&s.id)
    .fetch_all(&mut *conn)
    .await?;
    for i in items {
        let (Ok(position), Ok(condition)) = (
            u32::try_from(i.position),
            i.condition.parse::<ConditionId>(),
        ) else {
            continue;
        };
        let body = FedBody::Judgment(FedJudgment {
            session_id: id,
            protocol: test_protocol,
            position,
            condition,
            judgment: parse(i.judgment.as_deref()),
            configuration: parse(i.configuration.as_deref()),
            trial_id: parse(i.trial_id.as_deref()),
            presented_at_unix_ms: i.presented_at_ms,
            judged_at_unix_ms: i.judged_at_ms,
        });
        n += push(
            conn,
            &targets,
            &s.site,
            &format!("{}/{position}", s.id),
            &body,
        )
        .await?;
    }
    // The trials the test held back (a trial arriving after the end is queued as it comes).
    let trials: Vec<String> =
        sqlx::query_scalar("SELECT id FROM trials WHERE session_id = ? ORDER BY started_at_ms, id")
            .bind(&s.id)
            .fetch_all(&mut *conn)
            .await?;
    for t in trials {
        n += enqueue_trial(conn, &t).await?;
    }
    Ok(n)
}

#[derive(FromRow)]
struct ResponseRow {
    respondent_id: i64,
    site_id: i64,
    site: String,
    submission_id: String,
    instrument: String,
    instrument_version: i64,
    scale_min: i64,
    scale_max: i64,
    session_id: Option<String>,
    configuration: Option<String>,
    parameter_set: Option<String>,
    submitted_at_ms: i64,
}

/// Queues a stored questionnaire response with its answers.
pub async fn enqueue_response(
    conn: &mut SqliteConnection,
    response_id: i64,
) -> Result<u64, sqlx::Error> {
    let row: Option<ResponseRow> = sqlx::query_as(
        "SELECT r.respondent_id, r.site_id, s.code AS site, r.submission_id, ins.code AS instrument, \
         ins.version AS instrument_version, ins.scale_min, ins.scale_max, r.session_id, r.configuration, \
         r.parameter_set, r.submitted_at_ms FROM questionnaire_responses r \
         JOIN instruments ins ON ins.id = r.instrument_id JOIN sites s ON s.id = r.site_id WHERE r.id = ?",
    )
    .bind(response_id)
    .fetch_optional(&mut *conn)
    .await?;
    let Some(r) = row else { return Ok(0) };
    let targets = targets(conn, r.respondent_id, r.site_id).await?;
    if targets.is_empty() {
        return Ok(0);
    }
    let answers: Vec<(String, Option<String>, i64)> = sqlx::query_as(
        "SELECT it.code, it.item_group, a.score FROM response_answers a \
         JOIN instrument_items it ON it.id = a.item_id WHERE a.response_id = ? ORDER BY it.position",
    )
    .bind(response_id)
    .fetch_all(&mut *conn)
    .await?;
    let small = |v: i64| i16::try_from(v).unwrap_or(i16::MAX);
    let body = FedBody::Response(FedResponse {
        submission_id: r.submission_id.clone(),
        instrument: r.instrument,
        instrument_version: u32::try_from(r.instrument_version).unwrap_or(0),
        scale_min: small(r.scale_min),
        scale_max: small(r.scale_max),
        session_id: parse(r.session_id.as_deref()),
        configuration: parse(r.configuration.as_deref()),
        parameter_set: r.parameter_set,
        submitted_at_unix_ms: r.submitted_at_ms,
        answers: answers
            .into_iter()
            .map(|(item, item_group, score)| FedAnswer {
                item,
                item_group,
                score: small(score),
            })
            .collect(),
    });
    push(
        conn,
        &targets,
        &r.site,
        &format!("response/{response_id}"),
        &body,
    )
    .await
}

#[derive(FromRow)]
struct ParticipantRow {
    site_id: i64,
    consent_version: String,
    consent_given_at_ms: i64,
    job_title: Option<String>,
    degree: Option<String>,
    experience_years: Option<i64>,
    assessments_per_month: Option<i64>,
}

/// Queues a new consent (with the research profile, as `participants.csv` has it).
pub async fn enqueue_participant(
    conn: &mut SqliteConnection,
    study_id: i64,
    user_id: i64,
) -> Result<u64, sqlx::Error> {
    let row: Option<ParticipantRow> = sqlx::query_as(
        "SELECT u.site_id, sp.consent_version, sp.consent_given_at_ms, u.job_title, u.degree, \
         u.experience_years, u.assessments_per_month FROM study_participants sp \
         JOIN users u ON u.id = sp.user_id WHERE sp.study_id = ? AND sp.user_id = ? AND sp.withdrawn_at_ms IS NULL",
    )
    .bind(study_id)
    .bind(user_id)
    .fetch_optional(&mut *conn)
    .await?;
    let Some(p) = row else { return Ok(0) };
    let targets: Vec<Target> = targets(conn, user_id, p.site_id)
        .await?
        .into_iter()
        .filter(|t| t.study_id == study_id)
        .collect();
    let Some(target) = targets.first() else {
        return Ok(0);
    };
    let body = FedBody::Participant(FedParticipant {
        consent_version: p.consent_version,
        consent_given_at_unix_ms: p.consent_given_at_ms,
        job_title: parse(p.job_title.as_deref()),
        degree: parse(p.degree.as_deref()),
        experience_years: p.experience_years.and_then(|y| u8::try_from(y).ok()),
        assessments_per_month: p.assessments_per_month.and_then(|a| u32::try_from(a).ok()),
    });
    let site = site_code(conn, p.site_id).await?;
    let entity = format!("consent/{}/{}", target.pseudonym, p.consent_given_at_ms);
    push(conn, &targets, &site, &entity, &body).await
}

/// Queues a withdrawal from a federated study, written with the withdrawal itself (the
/// participant no longer consents, so this is the one record queued without consent).
pub async fn enqueue_withdrawal(
    conn: &mut SqliteConnection,
    study_id: i64,
    user_id: i64,
    withdrawn_at_ms: i64,
) -> Result<u64, sqlx::Error> {
    let row: Option<(String, i64)> = sqlx::query_as(
        "SELECT st.global_id, u.site_id FROM studies st JOIN users u ON u.id = ? \
         WHERE st.id = ? AND st.federated = 1 \
         AND EXISTS (SELECT 1 FROM study_sites ss WHERE ss.study_id = st.id AND ss.site_id = u.site_id)",
    )
    .bind(user_id)
    .bind(study_id)
    .fetch_optional(&mut *conn)
    .await?;
    let Some((global, site_id)) = row else {
        return Ok(0);
    };
    let Ok(global_id) = Uuid::parse_str(&global) else {
        return Ok(0);
    };
    let target = Target {
        study_id,
        global_id,
        pseudonym: pseudonym(conn, study_id, user_id).await?,
    };
    let site = site_code(conn, site_id).await?;
    let entity = format!("withdrawal/{}/{withdrawn_at_ms}", target.pseudonym);
    let body = FedBody::Withdrawal(FedWithdrawal {
        withdrawn_at_unix_ms: withdrawn_at_ms,
    });
    push(conn, &[target], &site, &entity, &body).await
}

/// One queued record, as the delivery task offers it.
#[derive(Debug, Clone, FromRow)]
pub struct Pending {
    pub record_id: String,
    pub kind: String,
    /// The CBOR of the `FedRecord`.
    pub payload: Vec<u8>,
}

/// The oldest `limit` records of `site` waiting for central.
pub async fn pending(
    pool: &SqlitePool,
    site: &str,
    limit: i64,
) -> Result<Vec<Pending>, sqlx::Error> {
    sqlx::query_as(
        "SELECT record_id, kind, payload FROM fed_outbox WHERE site = ? ORDER BY seq LIMIT ?",
    )
    .bind(site)
    .bind(limit)
    .fetch_all(pool)
    .await
}

/// Central stored the record: it leaves the outbox.
pub async fn remove(pool: &SqlitePool, record_id: &str) -> Result<(), sqlx::Error> {
    sqlx::query("DELETE FROM fed_outbox WHERE record_id = ?")
        .bind(record_id)
        .execute(pool)
        .await?;
    Ok(())
}

/// Central refused the record for good: it moves to the dead letters with the reason.
pub async fn bury(pool: &SqlitePool, record_id: &str, reason: &str) -> Result<(), sqlx::Error> {
    let mut tx = super::begin_write(pool).await?;
    sqlx::query(
        "INSERT INTO fed_dead_letters (record_id, study_id, site, kind, entity, payload, reason, created_at_ms, buried_at_ms) \
         SELECT record_id, study_id, site, kind, entity, payload, ?, created_at_ms, ? FROM fed_outbox WHERE record_id = ? \
         ON CONFLICT (record_id) DO NOTHING",
    )
    .bind(reason)
    .bind(crate::clock::now_ms())
    .bind(record_id)
    .execute(&mut *tx)
    .await?;
    sqlx::query("DELETE FROM fed_outbox WHERE record_id = ?")
        .bind(record_id)
        .execute(&mut *tx)
        .await?;
    tx.commit().await
}

/// What [`requeue_dead`] did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Requeued {
    /// Dead letters put back at the end of the outbox.
    pub requeued: Vec<String>,
    /// Dead letters left where they are: the outbox holds a newer record of the same entity.
    pub superseded: Vec<String>,
}

/// Puts dead letters back at the end of the outbox, after what central refused has been put
/// right there (a study registered late, a key rotated): `record` alone, or every one. Each
/// move is in the audit log; `actor_id` is `None` from the command line.
pub async fn requeue_dead(
    pool: &SqlitePool,
    record: Option<&str>,
    actor_id: Option<i64>,
) -> Result<Requeued, sqlx::Error> {
    let mut tx = super::begin_write(pool).await?;
    let ids: Vec<String> = match record {
        Some(id) => {
            sqlx::query_scalar("SELECT record_id FROM fed_dead_letters WHERE record_id = ?")
                .bind(id)
                .fetch_all(&mut *tx)
                .await?
        }
        None => {
            sqlx::query_scalar(
                "SELECT record_id FROM fed_dead_letters ORDER BY created_at_ms, record_id",
            )
            .fetch_all(&mut *tx)
            .await?
        }
    };
    let mut out = Requeued::default();
    for id in ids {
        let moved = sqlx::query(
            "INSERT INTO fed_outbox (record_id, study_id, site, kind, entity, payload, created_at_ms) \
             SELECT record_id, study_id, site, kind, entity, payload, created_at_ms FROM fed_dead_letters \
             WHERE record_id = ? ON CONFLICT DO NOTHING",
        )
        .bind(&id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if moved == 0 {
            out.superseded.push(id);
            continue;
        }
        sqlx::query("DELETE FROM fed_dead_letters WHERE record_id = ?")
            .bind(&id)
            .execute(&mut *tx)
            .await?;
        super::audit::record(
            &mut tx,
            actor_id,
            "requeue",
            "fed_record",
            &id,
            super::audit::NONE,
            Some(&serde_json::json!({"record_id": id})),
        )
        .await?;
        out.requeued.push(id);
    }
    tx.commit().await?;
    Ok(out)
}

/// An offer that failed, for the record's row.
pub async fn record_attempt(
    pool: &SqlitePool,
    record_id: &str,
    error: &str,
) -> Result<(), sqlx::Error> {
    sqlx::query(
        "UPDATE fed_outbox SET attempts = attempts + 1, last_error = ? WHERE record_id = ?",
    )
    .bind(error)
    .bind(record_id)
    .execute(pool)
    .await?;
    Ok(())
}

/// A record central refused for good.
#[derive(Debug, Clone, FromRow)]
pub struct DeadLetter {
    pub record_id: String,
    pub kind: String,
    pub study_id: i64,
    pub reason: String,
    pub buried_at_ms: i64,
}

/// The outbox's depth, the dead letters' count, and the newest `limit` dead letters.
pub async fn status(
    pool: &SqlitePool,
    limit: i64,
) -> Result<(i64, i64, Vec<DeadLetter>), sqlx::Error> {
    let depth: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM fed_outbox")
        .fetch_one(pool)
        .await?;
    let dead: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM fed_dead_letters")
        .fetch_one(pool)
        .await?;
    let letters = sqlx::query_as(
        "SELECT record_id, kind, study_id, reason, buried_at_ms FROM fed_dead_letters \
         ORDER BY buried_at_ms DESC, record_id DESC LIMIT ?",
    )
    .bind(limit)
    .fetch_all(pool)
    .await?;
    Ok((depth, dead, letters))
}
