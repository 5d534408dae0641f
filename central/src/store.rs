//! Every SQL statement of central, on PostgreSQL (`central/migrations/`).
//!
//! [`store`] is the one writer of study records: it keeps the exactly-once ledger
//! (`fed_records`), the participant's site and consent, and the typed tables, in one
//! transaction per record.

use protocol::fed::{FedBody, FedRecord};
use sqlx::postgres::{PgPool, PgPoolOptions};
use sqlx::{Postgres, Row, Transaction};
use time::OffsetDateTime;
use uuid::Uuid;

/// Central's migrations, applied at start.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations");

/// A pool on `url` with the migrations applied.
pub async fn connect(url: &str) -> anyhow::Result<PgPool> {
    use anyhow::Context;
    let pool = PgPoolOptions::new()
        .max_connections(16)
        .acquire_timeout(std::time::Duration::from_secs(10))
        .connect(url)
        .await
        .context("failed to connect to PostgreSQL")?;
    MIGRATOR
        .run(&pool)
        .await
        .context("failed to apply central's migrations")?;
    Ok(pool)
}

/// What a withdrawal does to the participant's records at central.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnWithdrawal {
    Delete,
    Exclude,
}

impl OnWithdrawal {
    pub fn as_str(self) -> &'static str {
        match self {
            OnWithdrawal::Delete => "delete",
            OnWithdrawal::Exclude => "exclude",
        }
    }
}

/// A site as central knows it: its server's signing key, unless revoked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SiteRow {
    pub code: String,
    pub server_key_hex: String,
    pub revoked: bool,
}

/// Registers a site, or replaces its server's key (rotation); audited.
pub async fn add_site(
    pool: &PgPool,
    code: &str,
    name: &str,
    server_key_hex: &str,
    actor: &str,
) -> Result<(), sqlx::Error> {
    let mut tx = pool.begin().await?;
    sqlx::query(
        "INSERT INTO sites (code, name, server_key_hex) VALUES ($1, $2, $3) \
         ON CONFLICT (code) DO UPDATE SET name = EXCLUDED.name, \
         server_key_hex = EXCLUDED.server_key_hex, revoked_at = NULL",
    )
    .bind(code)
    .bind(name)
    .bind(server_key_hex)
    .execute(&mut *tx)
    .await?;
    audit(
        &mut tx,
        actor,
        "register",
        "site",
        code,
        serde_json::json!({"name": name, "server_key_hex": server_key_hex}),
    )
    .await?;
    tx.commit().await
}

/// Revokes a site: its server's seals are refused from the next key refresh on; audited.
/// Returns false when no such site is registered.
pub async fn revoke_site(pool: &PgPool, code: &str, actor: &str) -> Result<bool, sqlx::Error> {
    let mut tx = pool.begin().await?;
    let found =
        sqlx::query("UPDATE sites SET revoked_at = COALESCE(revoked_at, now()) WHERE code = $1")
            .bind(code)
            .execute(&mut *tx)
            .await?
            .rows_affected()
            == 1;
    if found {
        audit(
            &mut tx,
            actor,
            "revoke",
            "site",
            code,
            serde_json::json!({}),
        )
        .await?;
    }
    tx.commit().await?;
    Ok(found)
}

pub async fn sites(pool: &PgPool) -> Result<Vec<SiteRow>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT code, server_key_hex, revoked_at IS NOT NULL AS revoked FROM sites ORDER BY code",
    )
    .fetch_all(pool)
    .await?;
    rows.iter()
        .map(|r| {
            Ok(SiteRow {
                code: r.try_get("code")?,
                server_key_hex: r.try_get("server_key_hex")?,
                revoked: r.try_get("revoked")?,
            })
        })
        .collect()
}

/// Registers a study under its global id with its participating sites; audited.
pub async fn add_study(
    pool: &PgPool,
    id: Uuid,
    code: &str,
    title: &str,
    on_withdrawal: OnWithdrawal,
    sites: &[&str],
    actor: &str,
) -> Result<(), sqlx::Error> {
    let mut tx = pool.begin().await?;
    sqlx::query("INSERT INTO studies (id, code, title, on_withdrawal) VALUES ($1, $2, $3, $4)")
        .bind(id)
        .bind(code)
        .bind(title)
        .bind(on_withdrawal.as_str())
        .execute(&mut *tx)
        .await?;
    for site in sites {
        sqlx::query("INSERT INTO study_sites (study_id, site) VALUES ($1, $2)")
            .bind(id)
            .bind(*site)
            .execute(&mut *tx)
            .await?;
    }
    audit(
        &mut tx,
        actor,
        "register",
        "study",
        &id.to_string(),
        serde_json::json!({"code": code, "title": title, "sites": sites,
                           "on_withdrawal": on_withdrawal.as_str()}),
    )
    .await?;
    tx.commit().await
}

/// Appends to the audit trail.
pub async fn audit(
    tx: &mut Transaction<'_, Postgres>,
    actor: &str,
    action: &str,
    entity: &str,
    entity_id: &str,
    detail: serde_json::Value,
) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT INTO audit (actor, action, entity, entity_id, detail) VALUES ($1, $2, $3, $4, $5)",
    )
    .bind(actor)
    .bind(action)
    .bind(entity)
    .bind(entity_id)
    .bind(detail)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

/// What [`store`] did with a record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Stored {
    /// Stored now.
    Inserted,
    /// The same id with the same content was stored before: nothing changed.
    Duplicate,
    /// The same id was stored before with other content: refused, the first kept.
    Conflict,
    /// Not stored; `permanent` when a retry cannot change that.
    Refused {
        reason: &'static str,
        message: String,
        permanent: bool,
    },
}

fn refused(reason: &'static str, message: impl Into<String>, permanent: bool) -> Stored {
    Stored::Refused {
        reason,
        message: message.into(),
        permanent,
    }
}

/// A time of the record; out of PostgreSQL's range is refused with the record.
struct Times(Option<&'static str>);

impl Times {
    fn at(&mut self, field: &'static str, ms: i64) -> OffsetDateTime {
        match OffsetDateTime::from_unix_timestamp_nanos(i128::from(ms) * 1_000_000) {
            Ok(t) if t.year() >= 1970 && t.year() < 10_000 => t,
            _ => {
                self.0.get_or_insert(field);
                OffsetDateTime::UNIX_EPOCH
            }
        }
    }
    fn opt(&mut self, field: &'static str, ms: Option<i64>) -> Option<OffsetDateTime> {
        ms.map(|ms| self.at(field, ms))
    }
}

fn word<T: std::fmt::Display>(v: &Option<T>) -> Option<String> {
    v.as_ref().map(|x| x.to_string())
}

/// Stores `record` exactly once (`content_sha256` is the hash of its CBOR; `signer` the
/// name it was sealed under, for the audit trail). Refuses a record of a study central does
/// not know or its site does not take part in (not permanent: the study may be registered
/// later), of a pseudonym another site owns, or of a withdrawn participant.
pub async fn store(
    pool: &PgPool,
    record: &FedRecord,
    content_sha256: &[u8; 32],
    signer: &str,
) -> Result<Stored, sqlx::Error> {
    let mut tx = pool.begin().await?;
    let study: Option<(String, bool)> = sqlx::query_as(
        "SELECT st.on_withdrawal, EXISTS (SELECT 1 FROM study_sites ss WHERE ss.study_id = st.id AND ss.site = $2) \
         FROM studies st WHERE st.id = $1",
    )
    .bind(record.study)
    .bind(&record.site)
    .fetch_optional(&mut *tx)
    .await?;
    let on_withdrawal = match study {
        None => {
            return Ok(refused(
                "unknown_study",
                format!("central does not know study {}", record.study),
                false,
            ));
        }
        Some((_, false)) => {
            return Ok(refused(
                "site_not_in_study",
                format!(
                    "site {} does not take part in study {}",
                    record.site, record.study
                ),
                false,
            ));
        }
        Some((w, true)) if w == "exclude" => OnWithdrawal::Exclude,
        Some(_) => OnWithdrawal::Delete,
    };
    let kind = record.body.kind();
    let fresh = sqlx::query(
        "INSERT INTO fed_records (record_id, site, study_id, pseudonym, kind, content_sha256) \
         VALUES ($1, $2, $3, $4, $5, $6) ON CONFLICT (record_id) DO NOTHING",
    )
    .bind(record.record_id)
    .bind(&record.site)
    .bind(record.study)
    .bind(&record.participant)
    .bind(kind)
    .bind(&content_sha256[..])
    .execute(&mut *tx)
    .await?
    .rows_affected()
        == 1;
    if !fresh {
        let (site, hash): (String, Vec<u8>) =
            sqlx::query_as("SELECT site, content_sha256 FROM fed_records WHERE record_id = $1")
                .bind(record.record_id)
                .fetch_one(&mut *tx)
                .await?;
        if site == record.site && hash == content_sha256 {
            return Ok(Stored::Duplicate);
        }
        audit(
            &mut tx,
            signer,
            "refuse_conflicting_duplicate",
            "fed_record",
            &record.record_id.to_string(),
            serde_json::json!({"site": record.site, "kind": kind}),
        )
        .await?;
        tx.commit().await?;
        return Ok(Stored::Conflict);
    }
    sqlx::query(
        "INSERT INTO participants (study_id, pseudonym, site) VALUES ($1, $2, $3) \
         ON CONFLICT (study_id, pseudonym) DO NOTHING",
    )
    .bind(record.study)
    .bind(&record.participant)
    .bind(&record.site)
    .execute(&mut *tx)
    .await?;
    // Locks the participant, so a withdrawal and a record of theirs never interleave.
    let (owner, withdrawn): (String, bool) = sqlx::query_as(
        "SELECT site, withdrawn_at IS NOT NULL FROM participants \
         WHERE study_id = $1 AND pseudonym = $2 FOR UPDATE",
    )
    .bind(record.study)
    .bind(&record.participant)
    .fetch_one(&mut *tx)
    .await?;
    if owner != record.site {
        return Ok(refused(
            "participant_of_another_site",
            format!("participant {} belongs to site {owner}", record.participant),
            true,
        ));
    }
    let is_withdrawal = matches!(record.body, FedBody::Withdrawal(_));
    if withdrawn && !is_withdrawal {
        return Ok(refused(
            "withdrawn",
            format!(
                "participant {} has withdrawn from the study",
                record.participant
            ),
            true,
        ));
    }
    let mut times = Times(None);
    let (id, study, site, who) = (
        record.record_id,
        record.study,
        record.site.as_str(),
        record.participant.as_str(),
    );
    let entity_added = match &record.body {
        FedBody::Participant(p) => {
            let given = times.at("consent_given_at_unix_ms", p.consent_given_at_unix_ms);
            sqlx::query(
                "UPDATE participants SET consent_version = $3, consent_given_at = $4, job_title = $5, \
                 degree = $6, experience_years = $7, assessments_per_month = $8 \
                 WHERE study_id = $1 AND pseudonym = $2",
            )
            .bind(study)
            .bind(who)
            .bind(&p.consent_version)
            .bind(given)
            .bind(word(&p.job_title))
            .bind(word(&p.degree))
            .bind(p.experience_years.map(i32::from))
            .bind(p.assessments_per_month.map(|n| n.min(i32::MAX as u32) as i32))
            .execute(&mut *tx)
            .await?;
            true
        }
        FedBody::Trial(t) => {
            let started = times.at("started_at_unix_ms", t.started_at_unix_ms);
            let ended = times.opt("ended_at_unix_ms", t.ended_at_unix_ms);
            let (Ok(samples), Ok(gaps)) =
                (i64::try_from(t.sample_count), i64::try_from(t.tick_gaps))
            else {
                return Ok(refused(
                    "invalid",
                    "sample_count or tick_gaps is too large",
                    true,
                ));
            };
            let added = sqlx::query(
                "INSERT INTO trials (trial_id, record_id, study_id, site, pseudonym, device, trainer, session_id, \
                 mode, condition, parameter_set, jitter_pct, jitter, attempt, configuration, maneuver, outcome, \
                 summary, started_at, ended_at, sample_count, tick_gaps) VALUES \
                 ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20, $21, $22) \
                 ON CONFLICT (trial_id) DO NOTHING",
            )
            .bind(t.trial_id)
            .bind(id)
            .bind(study)
            .bind(site)
            .bind(who)
            .bind(&t.device)
            .bind(t.trainer.as_str())
            .bind(t.session_id)
            .bind(word(&t.mode))
            .bind(t.condition.to_string())
            .bind(&t.parameter_set)
            .bind(t.jitter_pct)
            .bind(serde_json::to_value(&t.jitter).unwrap_or_default())
            .bind(t.attempt.map(|a| a.min(i32::MAX as u32) as i32))
            .bind(word(&t.configuration))
            .bind(word(&t.maneuver))
            .bind(protocol::fed::trial_outcome(&t.summary))
            .bind(serde_json::to_value(&t.summary).unwrap_or_default())
            .bind(started)
            .bind(ended)
            .bind(samples)
            .bind(gaps)
            .execute(&mut *tx)
            .await?
            .rows_affected()
                == 1;
            if added {
                sqlx::query(
                    "INSERT INTO trial_traces (trial_id, encoding, data) VALUES ($1, $2, $3)",
                )
                .bind(t.trial_id)
                .bind(protocol::TRACE_ENCODING)
                .bind(&t.trace_zstd)
                .execute(&mut *tx)
                .await?;
            }
            added
        }
        FedBody::Judgment(j) => {
            let presented = times.opt("presented_at_unix_ms", j.presented_at_unix_ms);
            let judged = times.opt("judged_at_unix_ms", j.judged_at_unix_ms);
            sqlx::query(
                "INSERT INTO test_items (session_id, position, record_id, study_id, site, pseudonym, protocol, \
                 condition, judgment, configuration, trial_id, presented_at, judged_at) VALUES \
                 ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13) ON CONFLICT (session_id, position) DO NOTHING",
            )
            .bind(j.session_id)
            .bind(j.position.min(i32::MAX as u32) as i32)
            .bind(id)
            .bind(study)
            .bind(site)
            .bind(who)
            .bind(word(&j.protocol))
            .bind(j.condition.to_string())
            .bind(word(&j.judgment))
            .bind(word(&j.configuration))
            .bind(j.trial_id)
            .bind(presented)
            .bind(judged)
            .execute(&mut *tx)
            .await?
            .rows_affected()
                == 1
        }
        FedBody::Response(r) => {
            let submitted = times.at("submitted_at_unix_ms", r.submitted_at_unix_ms);
            let added = sqlx::query(
                "INSERT INTO responses (site, submission_id, record_id, study_id, pseudonym, instrument, \
                 instrument_version, scale_min, scale_max, session_id, configuration, parameter_set, submitted_at) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13) \
                 ON CONFLICT (site, submission_id) DO NOTHING",
            )
            .bind(site)
            .bind(&r.submission_id)
            .bind(id)
            .bind(study)
            .bind(who)
            .bind(&r.instrument)
            .bind(r.instrument_version.min(i32::MAX as u32) as i32)
            .bind(r.scale_min)
            .bind(r.scale_max)
            .bind(r.session_id)
            .bind(word(&r.configuration))
            .bind(&r.parameter_set)
            .bind(submitted)
            .execute(&mut *tx)
            .await?
            .rows_affected()
                == 1;
            if added {
                for a in &r.answers {
                    sqlx::query(
                        "INSERT INTO response_answers (site, submission_id, item, item_group, score) \
                         VALUES ($1, $2, $3, $4, $5)",
                    )
                    .bind(site)
                    .bind(&r.submission_id)
                    .bind(&a.item)
                    .bind(&a.item_group)
                    .bind(a.score)
                    .execute(&mut *tx)
                    .await?;
                }
            }
            added
        }
        FedBody::Session(s) => {
            let started = times.at("started_at_unix_ms", s.started_at_unix_ms);
            let ended = times.opt("ended_at_unix_ms", s.ended_at_unix_ms);
            sqlx::query(
                "INSERT INTO sessions (session_id, record_id, study_id, site, pseudonym, device, mode, protocol, \
                 configuration, started_at, ended_at) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11) \
                 ON CONFLICT (session_id) DO NOTHING",
            )
            .bind(s.session_id)
            .bind(id)
            .bind(study)
            .bind(site)
            .bind(who)
            .bind(&s.device)
            .bind(s.mode.as_str())
            .bind(word(&s.protocol))
            .bind(word(&s.configuration))
            .bind(started)
            .bind(ended)
            .execute(&mut *tx)
            .await?
            .rows_affected()
                == 1
        }
        FedBody::Withdrawal(w) => {
            let at = times.at("withdrawn_at_unix_ms", w.withdrawn_at_unix_ms);
            if times.0.is_none() {
                withdraw(&mut tx, record, at, on_withdrawal, signer).await?;
            }
            true
        }
    };
    if let Some(field) = times.0 {
        return Ok(refused(
            "invalid",
            format!("{field} is outside the years 1970–9999"),
            true,
        ));
    }
    if !entity_added {
        // Another record id already brought this trial, item, response or session: the site
        // wrote it to its outbox twice. Refused for good, so it shows in its dead letters.
        return Ok(refused(
            "duplicate_entity",
            format!("another record already brought this {kind}"),
            true,
        ));
    }
    tx.commit().await?;
    Ok(Stored::Inserted)
}

/// Marks the participant withdrawn and deletes (or, by the study's setting, keeps and
/// excludes) their records; audited.
async fn withdraw(
    tx: &mut Transaction<'_, Postgres>,
    record: &FedRecord,
    at: OffsetDateTime,
    on_withdrawal: OnWithdrawal,
    signer: &str,
) -> Result<(), sqlx::Error> {
    let (study, who) = (record.study, record.participant.as_str());
    let mut affected = 0_u64;
    for table in ["trials", "test_items", "responses", "sessions"] {
        let sql = match on_withdrawal {
            OnWithdrawal::Delete => {
                format!("DELETE FROM {table} WHERE study_id = $1 AND pseudonym = $2")
            }
            OnWithdrawal::Exclude => format!(
                "SELECT COUNT(*) FROM (SELECT 1 FROM {table} WHERE study_id = $1 AND pseudonym = $2) AS n"
            ),
        };
        affected += match on_withdrawal {
            OnWithdrawal::Delete => sqlx::query(&sql)
                .bind(study)
                .bind(who)
                .execute(&mut **tx)
                .await?
                .rows_affected(),
            OnWithdrawal::Exclude => {
                let n: i64 = sqlx::query_scalar(&sql)
                    .bind(study)
                    .bind(who)
                    .fetch_one(&mut **tx)
                    .await?;
                n.max(0) as u64
            }
        };
    }
    let profile = match on_withdrawal {
        // With the records, the profile goes too: the pseudonym stays, to refuse later records.
        OnWithdrawal::Delete => {
            ", consent_version = NULL, consent_given_at = NULL, job_title = NULL, degree = NULL, \
             experience_years = NULL, assessments_per_month = NULL"
        }
        OnWithdrawal::Exclude => "",
    };
    sqlx::query(&format!(
        "UPDATE participants SET withdrawn_at = COALESCE(withdrawn_at, $3){profile} \
         WHERE study_id = $1 AND pseudonym = $2"
    ))
    .bind(study)
    .bind(who)
    .bind(at)
    .execute(&mut **tx)
    .await?;
    let action = match on_withdrawal {
        OnWithdrawal::Delete => "deleted",
        OnWithdrawal::Exclude => "excluded",
    };
    let affected = i64::try_from(affected).unwrap_or(i64::MAX);
    sqlx::query(
        "INSERT INTO withdrawals (record_id, study_id, site, pseudonym, withdrawn_at, action, records_affected) \
         VALUES ($1, $2, $3, $4, $5, $6, $7)",
    )
    .bind(record.record_id)
    .bind(study)
    .bind(&record.site)
    .bind(who)
    .bind(at)
    .bind(action)
    .bind(affected)
    .execute(&mut **tx)
    .await?;
    audit(
        tx,
        signer,
        "withdraw",
        "participant",
        &format!("{study}/{who}"),
        serde_json::json!({"site": record.site, "records": action, "records_affected": affected}),
    )
    .await
}
