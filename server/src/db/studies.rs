//! Studies: a multi-site protocol with member sites, researchers and consenting participants.

use super::Scope;
use crate::domain::Page;
use protocol::api::{StudyParticipantView, StudySiteView};
use serde::Serialize;
use sqlx::{FromRow, QueryBuilder, Sqlite, SqliteConnection, SqlitePool};
use utoipa::ToSchema;

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct Study {
    pub id: i64,
    /// The study's global id (a UUID), the same at central and at every site.
    #[schema(value_type = String, format = Uuid)]
    pub global_id: String,
    /// Whether this site sends the study's consenting participants' records to central.
    pub federated: bool,
    pub code: String,
    pub title: String,
    pub lead_site_id: i64,
    pub sites: i64,
    pub participants: i64,
    /// Sample data, made at a demo's first start by simulated trainees (the web app labels
    /// it; it is never federated).
    pub sample: bool,
}

const SELECT: &str = "SELECT st.id, st.global_id, st.federated, st.code, st.title, st.lead_site_id, st.sample, \
     (SELECT COUNT(*) FROM study_sites ss WHERE ss.study_id = st.id) AS sites, \
     (SELECT COUNT(*) FROM study_participants sp WHERE sp.study_id = st.id AND sp.withdrawn_at_ms IS NULL) AS participants \
     FROM studies st WHERE ";

pub async fn list(pool: &SqlitePool, scope: &Scope, page: Page) -> Result<Vec<Study>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    q.push("(");
    scope.push_study_filter(&mut q, "st");
    q.push(") ORDER BY st.id LIMIT ")
        .push_bind(page.limit)
        .push(" OFFSET ")
        .push_bind(page.offset);
    q.build_query_as().fetch_all(pool).await
}

pub async fn get(pool: &SqlitePool, scope: &Scope, id: i64) -> Result<Option<Study>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    q.push("st.id = ").push_bind(id).push(" AND (");
    scope.push_study_filter(&mut q, "st");
    q.push(")");
    q.build_query_as().fetch_optional(pool).await
}

/// The study's identity across sites: its global id (made here unless central knows the
/// study already) and whether this site sends its records to central.
#[derive(Debug, Clone, Copy)]
pub struct Federation {
    pub global_id: uuid::Uuid,
    pub federated: bool,
    /// Sample data stays at its site: a sample study is never federated (the caller refuses
    /// both together).
    pub sample: bool,
}

pub async fn create(
    conn: &mut SqliteConnection,
    code: &str,
    title: &str,
    federation: Federation,
    site_id: i64,
    actor_id: i64,
    creator_is_researcher: bool,
) -> Result<i64, sqlx::Error> {
    let id: i64 = sqlx::query_scalar("INSERT INTO studies (code, title, global_id, federated, sample, lead_site_id, created_by, created_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?) RETURNING id")
        .bind(code)
        .bind(title)
        .bind(federation.global_id.to_string())
        .bind(federation.federated)
        .bind(federation.sample)
        .bind(site_id)
        .bind(actor_id)
        .bind(crate::clock::now_ms())
        .fetch_one(&mut *conn)
        .await?;
    sqlx::query("INSERT INTO study_sites (study_id, site_id) VALUES (?, ?)")
        .bind(id)
        .bind(site_id)
        .execute(&mut *conn)
        .await?;
    if creator_is_researcher {
        sqlx::query("INSERT INTO study_researchers (study_id, user_id) VALUES (?, ?)")
            .bind(id)
            .bind(actor_id)
            .execute(&mut *conn)
            .await?;
    }
    let after = serde_json::json!({"code": code, "title": title, "lead_site_id": site_id,
        "global_id": federation.global_id, "federated": federation.federated,
        "sample": federation.sample});
    super::audit::record(
        conn,
        Some(actor_id),
        "create",
        "study",
        &id.to_string(),
        super::audit::NONE,
        Some(&after),
    )
    .await?;
    Ok(id)
}

pub async fn is_researcher(
    pool: &SqlitePool,
    study_id: i64,
    user_id: i64,
) -> Result<bool, sqlx::Error> {
    sqlx::query_scalar(
        "SELECT EXISTS (SELECT 1 FROM study_researchers WHERE study_id = ? AND user_id = ?)",
    )
    .bind(study_id)
    .bind(user_id)
    .fetch_one(pool)
    .await
}

pub async fn has_site(pool: &SqlitePool, study_id: i64, site_id: i64) -> Result<bool, sqlx::Error> {
    sqlx::query_scalar(
        "SELECT EXISTS (SELECT 1 FROM study_sites WHERE study_id = ? AND site_id = ?)",
    )
    .bind(study_id)
    .bind(site_id)
    .fetch_one(pool)
    .await
}

/// Adds a row to a membership table (`study_sites` or `study_researchers`).
pub async fn add_member(
    conn: &mut SqliteConnection,
    table: Membership,
    study_id: i64,
    member_id: i64,
    actor_id: i64,
) -> Result<(), sqlx::Error> {
    let (sql, entity) = match table {
        Membership::Site => (
            "INSERT INTO study_sites (study_id, site_id) VALUES (?, ?)",
            "study_site",
        ),
        Membership::Researcher => (
            "INSERT INTO study_researchers (study_id, user_id) VALUES (?, ?)",
            "study_researcher",
        ),
    };
    sqlx::query(sql)
        .bind(study_id)
        .bind(member_id)
        .execute(&mut *conn)
        .await?;
    let after = serde_json::json!({"study_id": study_id, "member_id": member_id});
    super::audit::record(
        conn,
        Some(actor_id),
        "create",
        entity,
        &format!("{study_id}/{member_id}"),
        super::audit::NONE,
        Some(&after),
    )
    .await
}

#[derive(Debug, Clone, Copy)]
pub enum Membership {
    Site,
    Researcher,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Enrolment {
    pub study_id: i64,
    pub pseudonym: String,
    pub consent_version: String,
    pub consent_given_at: String,
}

pub async fn enrol(
    conn: &mut SqliteConnection,
    study_id: i64,
    user_id: i64,
    consent_version: &str,
    actor_id: i64,
) -> Result<Enrolment, sqlx::Error> {
    let pseudonym = format!("P-{}", &crate::auth::token::random_token()[..8]);
    let now = crate::clock::now_ms();
    sqlx::query(
        "INSERT INTO study_participants (study_id, user_id, pseudonym, consent_version, consent_given_at_ms, enrolled_by) VALUES (?, ?, ?, ?, ?, ?)",
    )
    .bind(study_id)
    .bind(user_id)
    .bind(&pseudonym)
    .bind(consent_version)
    .bind(now)
    .bind(actor_id)
    .execute(&mut *conn)
    .await?;
    let e = Enrolment {
        study_id,
        pseudonym,
        consent_version: consent_version.to_owned(),
        consent_given_at: crate::clock::ms_to_rfc3339(now),
    };
    super::audit::record(
        conn,
        Some(actor_id),
        "create",
        "study_participant",
        &format!("{study_id}/{user_id}"),
        super::audit::NONE,
        Some(&e),
    )
    .await?;
    super::fed::enqueue_participant(conn, study_id, user_id).await?;
    Ok(e)
}

/// Withdraws consent; returns false when there was no current consent.
pub async fn withdraw(
    conn: &mut SqliteConnection,
    study_id: i64,
    user_id: i64,
) -> Result<bool, sqlx::Error> {
    let now = crate::clock::now_ms();
    let n = sqlx::query("UPDATE study_participants SET withdrawn_at_ms = ? WHERE study_id = ? AND user_id = ? AND withdrawn_at_ms IS NULL")
        .bind(now)
        .bind(study_id)
        .bind(user_id)
        .execute(&mut *conn)
        .await?
        .rows_affected();
    if n == 1 {
        let after = serde_json::json!({"withdrawn": true});
        super::audit::record(
            conn,
            Some(user_id),
            "withdraw",
            "study_participant",
            &format!("{study_id}/{user_id}"),
            super::audit::NONE,
            Some(&after),
        )
        .await?;
        super::fed::enqueue_withdrawal(conn, study_id, user_id, now).await?;
    }
    Ok(n == 1)
}

/// A study's sites with their enrolment and consent counts, lead site first.
pub async fn sites(pool: &SqlitePool, study_id: i64) -> Result<Vec<StudySiteView>, sqlx::Error> {
    let rows: Vec<(i64, String, String, bool, i64, i64)> = sqlx::query_as(
        "SELECT s.id, s.code, s.name, s.id = st.lead_site_id, \
         (SELECT COUNT(*) FROM study_participants sp JOIN users u ON u.id = sp.user_id \
          WHERE sp.study_id = ss.study_id AND u.site_id = s.id), \
         (SELECT COUNT(*) FROM study_participants sp JOIN users u ON u.id = sp.user_id \
          WHERE sp.study_id = ss.study_id AND u.site_id = s.id AND sp.withdrawn_at_ms IS NOT NULL) \
         FROM study_sites ss JOIN sites s ON s.id = ss.site_id JOIN studies st ON st.id = ss.study_id \
         WHERE ss.study_id = ? ORDER BY s.id = st.lead_site_id DESC, s.code",
    )
    .bind(study_id)
    .fetch_all(pool)
    .await?;
    Ok(rows
        .into_iter()
        .map(
            |(site_id, code, name, lead, enrolled, withdrawn)| StudySiteView {
                site_id,
                code,
                name,
                lead,
                enrolled,
                consenting: enrolled - withdrawn,
                withdrawn,
            },
        )
        .collect())
}

/// Whose enrolments a reader of a study's participants sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParticipantsReader {
    /// Everyone's, by pseudonym only (a researcher of the study).
    Pseudonymous,
    /// Everyone's, with whom each pseudonym is (an administrator).
    Everyone,
    /// Those of one site's people, with who they are (an instructor enrols at their site).
    Site(i64),
    /// Only one's own (a participant).
    Own(i64),
}

#[derive(FromRow)]
struct ParticipantRow {
    pseudonym: String,
    site: String,
    consent_version: String,
    consent_given_at_ms: i64,
    withdrawn_at_ms: Option<i64>,
    user_id: i64,
    name: String,
}

/// The participants of `study_id` that `reader` may see, in enrolment order.
pub async fn participants(
    pool: &SqlitePool,
    study_id: i64,
    reader: ParticipantsReader,
    page: Page,
) -> Result<Vec<StudyParticipantView>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(
        "SELECT sp.pseudonym, s.code AS site, sp.consent_version, sp.consent_given_at_ms, \
         sp.withdrawn_at_ms, u.id AS user_id, u.name \
         FROM study_participants sp JOIN users u ON u.id = sp.user_id JOIN sites s ON s.id = u.site_id \
         WHERE sp.study_id = ",
    );
    q.push_bind(study_id);
    match reader {
        ParticipantsReader::Pseudonymous | ParticipantsReader::Everyone => {}
        ParticipantsReader::Site(site_id) => {
            q.push(" AND u.site_id = ").push_bind(site_id);
        }
        ParticipantsReader::Own(user_id) => {
            q.push(" AND u.id = ").push_bind(user_id);
        }
    }
    q.push(" ORDER BY sp.consent_given_at_ms, sp.pseudonym LIMIT ")
        .push_bind(page.limit)
        .push(" OFFSET ")
        .push_bind(page.offset);
    let rows: Vec<ParticipantRow> = q.build_query_as().fetch_all(pool).await?;
    let identified = reader != ParticipantsReader::Pseudonymous;
    Ok(rows
        .into_iter()
        .map(|r| StudyParticipantView {
            pseudonym: r.pseudonym,
            site: r.site,
            consent_version: r.consent_version,
            consent_given_at: crate::clock::ms_to_rfc3339(r.consent_given_at_ms),
            withdrawn_at: r.withdrawn_at_ms.map(crate::clock::ms_to_rfc3339),
            user_id: identified.then_some(r.user_id),
            name: identified.then_some(r.name),
        })
        .collect())
}

/// Whether `user_id` is a participant of `study_id` with current consent.
pub async fn has_consent(
    pool: &SqlitePool,
    study_id: i64,
    user_id: i64,
) -> Result<bool, sqlx::Error> {
    sqlx::query_scalar(
        "SELECT EXISTS (SELECT 1 FROM study_participants WHERE study_id = ? AND user_id = ? AND withdrawn_at_ms IS NULL)",
    )
    .bind(study_id)
    .bind(user_id)
    .fetch_one(pool)
    .await
}
