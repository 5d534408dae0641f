//! Practice sessions and the items of blind/classification tests.

use super::Scope;
use crate::clock::ms_to_rfc3339;
use crate::domain::{Configuration, Page, SessionMode, TestProtocol};
use protocol::ConditionId;
use serde::Serialize;
use sqlx::{FromRow, QueryBuilder, Sqlite, SqliteConnection, SqlitePool};
use utoipa::ToSchema;

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct SessionRow {
    pub id: String,
    pub site_id: i64,
    pub site: String,
    pub trainee_id: i64,
    pub instructor_id: Option<i64>,
    pub device_id: Option<i64>,
    /// Device code.
    pub device: Option<String>,
    pub study_id: Option<i64>,
    pub mode: String,
    pub configuration: Option<String>,
    pub protocol: Option<String>,
    /// The behaviour set its trials run on (`name` or `name@version`); null: the trainer's
    /// default.
    pub parameter_set: Option<String>,
    pub status: String,
    pub started_at_ms: i64,
    pub ended_at_ms: Option<i64>,
    /// The reader's study pseudonym for the trainee (researchers only).
    pub participant: Option<String>,
}

impl SessionRow {
    pub fn protocol(&self) -> Option<TestProtocol> {
        self.protocol.as_deref().and_then(|p| p.parse().ok())
    }
    pub fn is_open(&self) -> bool {
        self.status == "open"
    }
    pub fn started_at(&self) -> String {
        ms_to_rfc3339(self.started_at_ms)
    }
}

const COLUMNS: &str = "SELECT ps.id, ps.site_id, s.code AS site, ps.trainee_id, ps.instructor_id, ps.device_id, \
     d.code AS device, ps.study_id, ps.mode, ps.configuration, ps.protocol, ps.parameter_set, ps.status, ps.started_at_ms, ps.ended_at_ms, ";
const FROM: &str = " AS participant FROM practice_sessions ps JOIN sites s ON s.id = ps.site_id \
     LEFT JOIN devices d ON d.id = ps.device_id WHERE ";

/// The select of a scoped read: `participant` is the reader's pseudonym for the trainee
/// (researchers), null for others.
fn scoped_select(scope: &Scope) -> QueryBuilder<'static, Sqlite> {
    let mut q = QueryBuilder::<Sqlite>::new(COLUMNS);
    scope.push_pseudonym_expr(&mut q, "ps.trainee_id");
    q.push(FROM);
    q
}

pub struct NewSession<'a> {
    pub id: &'a str,
    pub site_id: i64,
    pub trainee_id: i64,
    pub instructor_id: Option<i64>,
    pub device_id: Option<i64>,
    pub study_id: Option<i64>,
    pub mode: SessionMode,
    pub configuration: Option<Configuration>,
    pub protocol: Option<TestProtocol>,
    pub parameter_set: Option<&'a str>,
    pub sequence: &'a [ConditionId],
}

pub async fn create(
    conn: &mut SqliteConnection,
    s: &NewSession<'_>,
    actor_id: i64,
) -> Result<SessionRow, sqlx::Error> {
    let now = crate::clock::now_ms();
    sqlx::query(
        "INSERT INTO practice_sessions (id, site_id, trainee_id, instructor_id, device_id, study_id, mode, configuration, \
         protocol, parameter_set, status, started_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'open', ?)",
    )
    .bind(s.id)
    .bind(s.site_id)
    .bind(s.trainee_id)
    .bind(s.instructor_id)
    .bind(s.device_id)
    .bind(s.study_id)
    .bind(s.mode.as_str())
    .bind(s.configuration.map(|c| c.as_str()))
    .bind(s.protocol.map(|p| p.as_str()))
    .bind(s.parameter_set)
    .bind(now)
    .execute(&mut *conn)
    .await?;
    for (i, c) in s.sequence.iter().enumerate() {
        sqlx::query("INSERT INTO test_items (session_id, position, condition, configuration) VALUES (?, ?, ?, ?)")
            .bind(s.id)
            .bind(i64::try_from(i + 1).unwrap_or(i64::MAX))
            .bind(c.to_string())
            .bind(s.configuration.map(|c| c.as_str()))
            .execute(&mut *conn)
            .await?;
    }
    let row = get_unscoped(conn, s.id)
        .await?
        .ok_or(sqlx::Error::RowNotFound)?;
    // The hidden sequence is audited as a count only; the log is readable by admins, but the
    // answer key has no business in it before the end.
    let after = serde_json::json!({"session": &row, "items": s.sequence.len()});
    super::audit::record(
        conn,
        Some(actor_id),
        "create",
        "practice_session",
        s.id,
        super::audit::NONE,
        Some(&after),
    )
    .await?;
    Ok(row)
}

pub async fn get_unscoped(
    conn: &mut SqliteConnection,
    id: &str,
) -> Result<Option<SessionRow>, sqlx::Error> {
    sqlx::query_as(&format!("{COLUMNS}NULL{FROM} ps.id = ?"))
        .bind(id)
        .fetch_optional(conn)
        .await
}

pub async fn get(
    pool: &SqlitePool,
    scope: &Scope,
    id: &str,
) -> Result<Option<SessionRow>, sqlx::Error> {
    let mut q = scoped_select(scope);
    q.push("ps.id = ").push_bind(id.to_owned()).push(" AND ");
    scope.push_own_records_filter(&mut q, "ps.trainee_id");
    q.build_query_as().fetch_optional(pool).await
}

pub async fn list(
    pool: &SqlitePool,
    scope: &Scope,
    trainee: Option<i64>,
    page: Page,
) -> Result<Vec<SessionRow>, sqlx::Error> {
    let mut q = scoped_select(scope);
    scope.push_own_records_filter(&mut q, "ps.trainee_id");
    if let Some(t) = trainee {
        q.push(" AND ps.trainee_id = ").push_bind(t);
    }
    q.push(" ORDER BY ps.started_at_ms DESC, ps.id DESC LIMIT ")
        .push_bind(page.limit);
    q.push(" OFFSET ").push_bind(page.offset);
    q.build_query_as().fetch_all(pool).await
}

#[derive(Debug, Clone, FromRow)]
pub struct ItemRow {
    pub position: i64,
    pub condition: String,
    pub configuration: Option<String>,
    pub trial_id: Option<String>,
    pub presented_at_ms: Option<i64>,
    pub judgment: Option<String>,
    /// The outcome of the item's trial, once stored.
    pub outcome: Option<String>,
}

pub async fn items(
    conn: &mut SqliteConnection,
    session_id: &str,
) -> Result<Vec<ItemRow>, sqlx::Error> {
    sqlx::query_as(
        "SELECT i.position, i.condition, i.configuration, i.trial_id, i.presented_at_ms, i.judgment, \
         t.outcome FROM test_items i LEFT JOIN trials t ON t.id = i.trial_id WHERE i.session_id = ? ORDER BY i.position",
    )
    .bind(session_id)
    .fetch_all(conn)
    .await
}

/// Appends an item (clonus-induction attempts are not drawn in advance).
pub async fn append_item(
    conn: &mut SqliteConnection,
    session_id: &str,
    condition: ConditionId,
    configuration: Option<Configuration>,
) -> Result<i64, sqlx::Error> {
    sqlx::query_scalar(
        "INSERT INTO test_items (session_id, position, condition, configuration) \
         VALUES (?, (SELECT COALESCE(MAX(position), 0) + 1 FROM test_items WHERE session_id = ?), ?, ?) RETURNING position",
    )
    .bind(session_id)
    .bind(session_id)
    .bind(condition.to_string())
    .bind(configuration.map(|c| c.as_str()))
    .fetch_one(conn)
    .await
}

pub async fn mark_presented(
    conn: &mut SqliteConnection,
    session_id: &str,
    position: i64,
    trial_id: &str,
    actor_id: i64,
) -> Result<bool, sqlx::Error> {
    let n = sqlx::query(
        "UPDATE test_items SET presented_at_ms = ?, trial_id = ? \
         WHERE session_id = ? AND position = ? AND presented_at_ms IS NULL",
    )
    .bind(crate::clock::now_ms())
    .bind(trial_id)
    .bind(session_id)
    .bind(position)
    .execute(&mut *conn)
    .await?
    .rows_affected();
    if n == 0 {
        return Ok(false);
    }
    let after = serde_json::json!({"position": position, "trial_id": trial_id});
    super::audit::record(
        conn,
        Some(actor_id),
        "present",
        "test_item",
        &format!("{session_id}/{position}"),
        super::audit::NONE,
        Some(&after),
    )
    .await?;
    Ok(true)
}

pub async fn record_judgment(
    conn: &mut SqliteConnection,
    session_id: &str,
    position: i64,
    judgment: &str,
    actor_id: i64,
) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE test_items SET judgment = ?, judged_at_ms = ? WHERE session_id = ? AND position = ? AND judgment IS NULL")
        .bind(judgment)
        .bind(crate::clock::now_ms())
        .bind(session_id)
        .bind(position)
        .execute(&mut *conn)
        .await?;
    sqlx::query("UPDATE trials SET judgment = ? WHERE id = (SELECT trial_id FROM test_items WHERE session_id = ? AND position = ?)")
        .bind(judgment)
        .bind(session_id)
        .bind(position)
        .execute(&mut *conn)
        .await?;
    let after = serde_json::json!({"position": position, "judgment": judgment});
    super::audit::record(
        conn,
        Some(actor_id),
        "judge",
        "test_item",
        &format!("{session_id}/{position}"),
        super::audit::NONE,
        Some(&after),
    )
    .await
}

pub async fn end(
    conn: &mut SqliteConnection,
    session_id: &str,
    actor_id: i64,
) -> Result<bool, sqlx::Error> {
    let before = get_unscoped(conn, session_id).await?;
    let n = sqlx::query("UPDATE practice_sessions SET status = 'ended', ended_at_ms = ? WHERE id = ? AND status = 'open'")
        .bind(crate::clock::now_ms())
        .bind(session_id)
        .execute(&mut *conn)
        .await?
        .rows_affected();
    if n == 1 {
        let after = get_unscoped(conn, session_id).await?;
        super::audit::record(
            conn,
            Some(actor_id),
            "end",
            "practice_session",
            session_id,
            before.as_ref(),
            after.as_ref(),
        )
        .await?;
        // The study records of the session, and of a test its items and held-back trials.
        super::fed::enqueue_ended_session(conn, session_id).await?;
    }
    Ok(n == 1)
}

/// Whether a test (a session with a protocol) is open on the device.
pub async fn device_has_open_test(pool: &SqlitePool, device_id: i64) -> Result<bool, sqlx::Error> {
    sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM practice_sessions WHERE device_id = ? AND status = 'open' AND protocol IS NOT NULL)")
        .bind(device_id)
        .fetch_one(pool)
        .await
}

/// Open sessions on a device (at most one is allowed).
pub async fn open_on_device(
    conn: &mut SqliteConnection,
    device_id: i64,
) -> Result<i64, sqlx::Error> {
    sqlx::query_scalar(
        "SELECT COUNT(*) FROM practice_sessions WHERE device_id = ? AND status = 'open'",
    )
    .bind(device_id)
    .fetch_one(conn)
    .await
}
