//! Server-side login sessions.

use crate::auth::Actor;
use sqlx::{FromRow, SqlitePool};

#[derive(FromRow)]
struct ActorRow {
    user_id: i64,
    email: String,
    name: String,
    role: String,
    site_id: i64,
    site_code: String,
    csrf_token: String,
    token_hash: String,
    last_seen: i64,
}

/// Stores a new session for `user_id`.
pub async fn create(
    pool: &SqlitePool,
    token_digest: &str,
    csrf_token: &str,
    user_id: i64,
    now_ms: i64,
    expires_at_ms: i64,
) -> Result<(), sqlx::Error> {
    let mut tx = super::begin_write(pool).await?;
    // Expired sessions are swept whenever a new one is made.
    sqlx::query("DELETE FROM auth_sessions WHERE expires_at_ms <= ?")
        .bind(now_ms)
        .execute(&mut *tx)
        .await?;
    sqlx::query(
        "INSERT INTO auth_sessions (token_hash, user_id, csrf_token, created_at_ms, expires_at_ms) VALUES (?, ?, ?, ?, ?)",
    )
    .bind(token_digest)
    .bind(user_id)
    .bind(csrf_token)
    .bind(now_ms)
    .bind(expires_at_ms)
    .execute(&mut *tx)
    .await?;
    tx.commit().await
}

/// How often a session's last use is written (its idle clock has this resolution).
const TOUCH_EVERY_MS: i64 = 30_000;

/// The actor of a session that has neither expired nor been idle for `idle_ms` (0: no idle
/// timeout), of a user who is not disabled. Marks the session used.
pub async fn lookup(
    pool: &SqlitePool,
    token_digest: &str,
    idle_ms: i64,
) -> Result<Option<Actor>, sqlx::Error> {
    let now = crate::clock::now_ms();
    let idle_since = if idle_ms > 0 { now - idle_ms } else { i64::MIN };
    let row: Option<ActorRow> = sqlx::query_as(
        "SELECT u.id AS user_id, u.email, u.name, u.role, u.site_id, s.code AS site_code, a.csrf_token, a.token_hash, \
         COALESCE(a.last_seen_at_ms, a.created_at_ms) AS last_seen \
         FROM auth_sessions a JOIN users u ON u.id = a.user_id JOIN sites s ON s.id = u.site_id \
         WHERE a.token_hash = ? AND a.expires_at_ms > ? AND u.disabled_at_ms IS NULL \
         AND COALESCE(a.last_seen_at_ms, a.created_at_ms) > ?",
    )
    .bind(token_digest)
    .bind(now)
    .bind(idle_since)
    .fetch_optional(pool)
    .await?;
    let row = match row {
        Some(r) => {
            if now - r.last_seen >= TOUCH_EVERY_MS {
                sqlx::query("UPDATE auth_sessions SET last_seen_at_ms = ? WHERE token_hash = ?")
                    .bind(now)
                    .bind(token_digest)
                    .execute(pool)
                    .await?;
            }
            Some(r)
        }
        None => None,
    };
    Ok(row.and_then(|r| {
        Some(Actor {
            user_id: r.user_id,
            email: r.email,
            name: r.name,
            role: r.role.parse().ok()?,
            site_id: r.site_id,
            site_code: r.site_code,
            csrf_token: r.csrf_token,
            session_digest: r.token_hash,
        })
    }))
}

/// Ends every session of `user_id` but `except` (the caller's own, on a password change);
/// how many.
pub async fn revoke_user(
    conn: &mut sqlx::SqliteConnection,
    user_id: i64,
    except: Option<&str>,
) -> Result<u64, sqlx::Error> {
    sqlx::query("DELETE FROM auth_sessions WHERE user_id = ? AND token_hash IS NOT ?")
        .bind(user_id)
        .bind(except)
        .execute(conn)
        .await
        .map(|r| r.rows_affected())
}

pub async fn delete(pool: &SqlitePool, token_digest: &str) -> Result<(), sqlx::Error> {
    sqlx::query("DELETE FROM auth_sessions WHERE token_hash = ?")
        .bind(token_digest)
        .execute(pool)
        .await?;
    Ok(())
}
