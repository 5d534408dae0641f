//! Devices (trainers), keyed by site and device code as their gateways name them.

use super::Scope;
use crate::clock::ms_to_rfc3339;
use protocol::{DeviceInfo, TrainerKind};
use sqlx::{FromRow, QueryBuilder, Sqlite, SqlitePool};

#[derive(Debug, Clone, FromRow)]
pub struct DeviceRow {
    pub id: i64,
    pub site_id: i64,
    pub site: String,
    pub code: String,
    pub trainer: String,
    pub last_seen_at_ms: Option<i64>,
}

impl DeviceRow {
    pub fn trainer(&self) -> TrainerKind {
        self.trainer.parse().unwrap_or(TrainerKind::Arm)
    }

    pub fn info(&self, online: bool) -> DeviceInfo {
        DeviceInfo {
            id: self.code.clone(),
            site: self.site.clone(),
            trainer: self.trainer(),
            online,
            last_seen_at: self.last_seen_at_ms.map(ms_to_rfc3339),
        }
    }
}

const SELECT: &str = "SELECT d.id, d.site_id, s.code AS site, d.code, d.trainer, d.last_seen_at_ms \
                      FROM devices d JOIN sites s ON s.id = d.site_id WHERE ";

/// Inserts or updates a device seen on zenoh, creating its site when unknown.
pub async fn upsert(
    pool: &SqlitePool,
    site: &str,
    code: &str,
    trainer: TrainerKind,
    now_ms: i64,
) -> Result<i64, sqlx::Error> {
    let mut tx = super::begin_write(pool).await?;
    let site_id = super::sites::ensure(&mut tx, site, None).await?;
    let before: Option<(i64, String)> =
        sqlx::query_as("SELECT id, trainer FROM devices WHERE site_id = ? AND code = ?")
            .bind(site_id)
            .bind(code)
            .fetch_optional(&mut *tx)
            .await?;
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO devices (site_id, code, trainer, first_seen_at_ms, last_seen_at_ms) VALUES (?, ?, ?, ?, ?) \
         ON CONFLICT (site_id, code) DO UPDATE SET trainer = excluded.trainer, last_seen_at_ms = excluded.last_seen_at_ms \
         RETURNING id",
    )
    .bind(site_id)
    .bind(code)
    .bind(trainer.as_str())
    .bind(now_ms)
    .bind(now_ms)
    .fetch_one(&mut *tx)
    .await?;
    // Audit what changes the record (new devices, a changed trainer kind), not every sighting.
    let after = serde_json::json!({"site": site, "code": code, "trainer": trainer.as_str()});
    match before {
        None => {
            super::audit::record(
                &mut tx,
                None,
                "create",
                "device",
                &id.to_string(),
                super::audit::NONE,
                Some(&after),
            )
            .await?
        }
        Some((_, old)) if old != trainer.as_str() => {
            let b = serde_json::json!({"site": site, "code": code, "trainer": old});
            super::audit::record(
                &mut tx,
                None,
                "update",
                "device",
                &id.to_string(),
                Some(&b),
                Some(&after),
            )
            .await?
        }
        Some(_) => {}
    }
    tx.commit().await?;
    Ok(id)
}

/// Records that a device was seen now (when it goes offline).
pub async fn touch(
    pool: &SqlitePool,
    site: &str,
    code: &str,
    now_ms: i64,
) -> Result<(), sqlx::Error> {
    sqlx::query(
        "UPDATE devices SET last_seen_at_ms = ? \
         WHERE code = ? AND site_id = (SELECT id FROM sites WHERE code = ?)",
    )
    .bind(now_ms)
    .bind(code)
    .bind(site)
    .execute(pool)
    .await?;
    Ok(())
}

/// Devices the scope may see, ordered by site and code.
pub async fn list(
    pool: &SqlitePool,
    scope: &Scope,
    limit: i64,
    offset: i64,
) -> Result<Vec<DeviceRow>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    scope.push_site_filter(&mut q, "d.site_id");
    q.push(" ORDER BY s.code, d.code LIMIT ")
        .push_bind(limit)
        .push(" OFFSET ")
        .push_bind(offset);
    q.build_query_as().fetch_all(pool).await
}

/// Devices with this code that the scope may see (one per site).
pub async fn find_by_code(
    pool: &SqlitePool,
    scope: &Scope,
    code: &str,
    site: Option<&str>,
) -> Result<Vec<DeviceRow>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    q.push("d.code = ").push_bind(code.to_owned()).push(" AND ");
    if let Some(site) = site {
        q.push("s.code = ").push_bind(site.to_owned()).push(" AND ");
    }
    scope.push_site_filter(&mut q, "d.site_id");
    q.push(" ORDER BY s.code");
    q.build_query_as().fetch_all(pool).await
}
