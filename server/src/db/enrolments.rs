//! Device enrolments: which signing key speaks for which device, and which were revoked.

use sqlx::SqlitePool;

#[derive(Debug, Clone, PartialEq, Eq, sqlx::FromRow)]
pub struct Enrolment {
    pub site_code: String,
    pub device_code: String,
    pub trainer: Option<String>,
    pub signing_key_hex: String,
    pub enrolled_at_ms: i64,
    pub revoked_at_ms: Option<i64>,
    pub revoked_reason: Option<String>,
}

/// Records `key_hex` as the device's current key; a previous current key is revoked as rotated.
pub async fn enroll(
    db: &SqlitePool,
    site: &str,
    device: &str,
    trainer: Option<&str>,
    key_hex: &str,
) -> Result<(), sqlx::Error> {
    let now = crate::clock::now_ms();
    let mut tx = super::begin_write(db).await?;
    sqlx::query(
        "UPDATE device_enrolments SET revoked_at_ms = ?, revoked_reason = 'rotated' \
         WHERE site_code = ? AND device_code = ? AND revoked_at_ms IS NULL",
    )
    .bind(now)
    .bind(site)
    .bind(device)
    .execute(&mut *tx)
    .await?;
    sqlx::query(
        "INSERT INTO device_enrolments (site_code, device_code, trainer, signing_key_hex, enrolled_at_ms) \
         VALUES (?, ?, ?, ?, ?)",
    )
    .bind(site)
    .bind(device)
    .bind(trainer)
    .bind(key_hex)
    .bind(now)
    .execute(&mut *tx)
    .await?;
    tx.commit().await
}

/// Revokes the device's current key; false when it had none.
pub async fn revoke(
    db: &SqlitePool,
    site: &str,
    device: &str,
    reason: &str,
) -> Result<bool, sqlx::Error> {
    let done = sqlx::query(
        "UPDATE device_enrolments SET revoked_at_ms = ?, revoked_reason = ? \
         WHERE site_code = ? AND device_code = ? AND revoked_at_ms IS NULL",
    )
    .bind(crate::clock::now_ms())
    .bind(reason)
    .bind(site)
    .bind(device)
    .execute(db)
    .await?;
    Ok(done.rows_affected() > 0)
}

/// Every enrolment, current and past, oldest first.
pub async fn list(db: &SqlitePool) -> Result<Vec<Enrolment>, sqlx::Error> {
    sqlx::query_as(
        "SELECT site_code, device_code, trainer, signing_key_hex, enrolled_at_ms, revoked_at_ms, revoked_reason \
         FROM device_enrolments ORDER BY id",
    )
    .fetch_all(db)
    .await
}

/// A cheap fingerprint of the table: changes whenever a device is enrolled or revoked.
pub async fn generation(db: &SqlitePool) -> Result<(i64, i64), sqlx::Error> {
    sqlx::query_as(
        "SELECT COALESCE(MAX(id), 0), COALESCE(SUM(revoked_at_ms IS NOT NULL), 0) FROM device_enrolments",
    )
    .fetch_one(db)
    .await
}

/// Sites the server has heard of (its own, by default, are these).
pub async fn site_codes(db: &SqlitePool) -> Result<Vec<String>, sqlx::Error> {
    sqlx::query_scalar(
        "SELECT code FROM sites UNION SELECT site_code FROM device_enrolments ORDER BY 1",
    )
    .fetch_all(db)
    .await
}
