//! The audit log: one row per change, written in the same transaction as the change, and
//! one per event that changes nothing but must be known (logins, failed logins, exports,
//! device commands). Append-only: triggers refuse UPDATE and DELETE (migration 3), and each
//! row carries `hash` = SHA-256 over its fields and the previous row's hash (migration 9, `20250101000009_audit_chain_accounts.sql`), so
//! an edit of the file outside the server shows in [`verify`].

use serde::Serialize;
use sha2::{Digest, Sha256};
use sqlx::{SqliteConnection, SqlitePool};

/// The chained hash of one row, hex.
#[allow(clippy::too_many_arguments)]
fn row_hash(
    id: i64,
    at_ms: i64,
    actor_id: Option<i64>,
    action: &str,
    entity: &str,
    entity_id: &str,
    before: Option<&str>,
    after: Option<&str>,
    prev_hash: Option<&str>,
) -> String {
    let fields = serde_json::json!([
        id, at_ms, actor_id, action, entity, entity_id, before, after, prev_hash
    ]);
    Sha256::digest(fields.to_string().as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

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
    let before = before.and_then(|b| serde_json::to_string(b).ok());
    let after = after.and_then(|a| serde_json::to_string(a).ok());
    // The writer holds the write lock (every caller is in a write transaction), so the last
    // row read here is still the last when this one is inserted.
    let last: Option<(i64, Option<String>)> =
        sqlx::query_as("SELECT id, hash FROM audit_log ORDER BY id DESC LIMIT 1")
            .fetch_optional(&mut *conn)
            .await?;
    let id = last.as_ref().map_or(1, |(id, _)| id + 1);
    let prev_hash = last.and_then(|(_, h)| h);
    let at_ms = crate::clock::now_ms();
    let hash = row_hash(
        id,
        at_ms,
        actor_id,
        action,
        entity,
        entity_id,
        before.as_deref(),
        after.as_deref(),
        prev_hash.as_deref(),
    );
    sqlx::query(
        "INSERT INTO audit_log (id, at_ms, actor_id, action, entity, entity_id, before_json, after_json, \
         prev_hash, hash) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(id)
    .bind(at_ms)
    .bind(actor_id)
    .bind(action)
    .bind(entity)
    .bind(entity_id)
    .bind(before)
    .bind(after)
    .bind(prev_hash)
    .bind(hash)
    .execute(conn)
    .await?;
    Ok(())
}

/// Records an event in its own write transaction (a login, an export, a device command):
/// `details` is its JSON (`after_json`).
pub async fn event<D: Serialize>(
    pool: &SqlitePool,
    actor_id: Option<i64>,
    action: &str,
    entity: &str,
    entity_id: &str,
    details: Option<&D>,
) -> Result<(), sqlx::Error> {
    let mut tx = super::begin_write(pool).await?;
    record(&mut tx, actor_id, action, entity, entity_id, NONE, details).await?;
    tx.commit().await
}

/// What [`verify`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Verified {
    /// Rows whose hash was recomputed and matched.
    pub chained: u64,
    /// Rows from before the chain began (no hash).
    pub before_chain: u64,
    /// The first row that does not fit the chain, and why.
    pub broken: Option<(i64, String)>,
}

/// Recomputes the chain over the whole log, oldest first.
pub async fn verify(pool: &SqlitePool) -> Result<Verified, sqlx::Error> {
    type Row = (
        i64,
        i64,
        Option<i64>,
        String,
        String,
        String,
        Option<String>,
        Option<String>,
        Option<String>,
        Option<String>,
    );
    let rows: Vec<Row> = sqlx::query_as(
        "SELECT id, at_ms, actor_id, action, entity, entity_id, before_json, after_json, prev_hash, hash \
         FROM audit_log ORDER BY id",
    )
    .fetch_all(pool)
    .await?;
    let mut v = Verified {
        chained: 0,
        before_chain: 0,
        broken: None,
    };
    let mut prev: Option<(i64, Option<String>)> = None;
    for (id, at_ms, actor_id, action, entity, entity_id, before, after, prev_hash, hash) in rows {
        let Some(hash) = hash else {
            if v.chained > 0 {
                v.broken = Some((id, "a row without a hash after the chain began".into()));
                return Ok(v);
            }
            v.before_chain += 1;
            prev = Some((id, None));
            continue;
        };
        if let Some((prev_id, _)) = &prev
            && id != prev_id + 1
        {
            v.broken = Some((id, format!("rows {}..{} are missing", prev_id + 1, id - 1)));
            return Ok(v);
        }
        let expected_prev = prev.as_ref().and_then(|(_, h)| h.clone());
        if prev_hash != expected_prev {
            v.broken = Some((id, "it does not name the previous row's hash".into()));
            return Ok(v);
        }
        let recomputed = row_hash(
            id,
            at_ms,
            actor_id,
            &action,
            &entity,
            &entity_id,
            before.as_deref(),
            after.as_deref(),
            prev_hash.as_deref(),
        );
        if recomputed != hash {
            v.broken = Some((id, "its content does not match its hash".into()));
            return Ok(v);
        }
        v.chained += 1;
        prev = Some((id, Some(hash)));
    }
    Ok(v)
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
