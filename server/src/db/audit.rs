//! The audit log: one row per change, written in the same transaction as the change.

use serde::Serialize;
use sqlx::SqliteConnection;

/// Records a change. `before`/`after` are the entity's JSON views (None when created/deleted).
pub async fn record<B: Serialize, A: Serialize>(
    conn: &mut SqliteConnection,
    actor_id: Option<i64>,
    action: &str,
    entity: &str,
    entity_id: &str,
    before: Option<&B>,
    after: Option<&A>,
) -> Result<(), sqlx::Error> {
    let to_json = |v: Option<String>| v;
    let before = to_json(before.and_then(|b| serde_json::to_string(b).ok()));
    let after = to_json(after.and_then(|a| serde_json::to_string(a).ok()));
    sqlx::query(
        "INSERT INTO audit_log (at_ms, actor_id, action, entity, entity_id, before_json, after_json) \
         VALUES (?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(crate::clock::now_ms())
    .bind(actor_id)
    .bind(action)
    .bind(entity)
    .bind(entity_id)
    .bind(before)
    .bind(after)
    .execute(conn)
    .await?;
    Ok(())
}

/// Shorthand for "no JSON" in `record` calls.
pub const NONE: Option<&()> = None;

/// One audit row.
#[derive(Debug, Serialize, sqlx::FromRow, utoipa::ToSchema)]
pub struct AuditEntry {
    pub id: i64,
    pub at_ms: i64,
    pub actor_id: Option<i64>,
    pub action: String,
    pub entity: String,
    pub entity_id: String,
    pub before_json: Option<String>,
    pub after_json: Option<String>,
}

/// Newest first, optionally for one entity (and one id).
pub async fn list(
    pool: &sqlx::SqlitePool,
    entity: Option<&str>,
    entity_id: Option<&str>,
    page: crate::domain::Page,
) -> Result<Vec<AuditEntry>, sqlx::Error> {
    sqlx::query_as(
        "SELECT id, at_ms, actor_id, action, entity, entity_id, before_json, after_json FROM audit_log \
         WHERE (?1 IS NULL OR entity = ?1) AND (?2 IS NULL OR entity_id = ?2) ORDER BY id DESC LIMIT ?3 OFFSET ?4",
    )
    .bind(entity)
    .bind(entity_id)
    .bind(page.limit)
    .bind(page.offset)
    .fetch_all(pool)
    .await
}
