//! The trial spool: a SQLite file on the gateway where every finished trial is written before
//! it is offered to the server, and from which it is deleted only once the server has
//! confirmed that it is stored. A gateway restarted with a full spool delivers it.

use anyhow::Context;
use protocol::TrialRecord;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqliteSynchronous};
use std::path::Path;
use std::str::FromStr;
use uuid::Uuid;

#[derive(Clone)]
pub(super) struct Spool {
    pool: SqlitePool,
}

/// A spooled record with its delivery bookkeeping.
#[derive(Debug, Clone)]
pub(super) struct Spooled {
    pub trial_id: Uuid,
    pub payload: Vec<u8>,
    /// Failed offers so far: kept in the spool for diagnosis (only the tests read it here).
    #[allow(dead_code)]
    pub attempts: i64,
}

impl Spool {
    /// Opens (creating if needed) the spool file. Writes are durable (`synchronous = FULL`).
    pub(super) async fn open(path: &Path) -> anyhow::Result<Spool> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("failed to create {}", dir.display()))?;
        }
        let options = SqliteConnectOptions::from_str("sqlite://")?
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(std::time::Duration::from_secs(5));
        let pool = sqlx::pool::PoolOptions::new()
            .max_connections(1)
            .connect_with(options)
            .await
            .with_context(|| format!("failed to open the spool {}", path.display()))?;
        sqlx::query(
            "CREATE TABLE IF NOT EXISTS spool (
                trial_id TEXT PRIMARY KEY NOT NULL,
                spooled_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
                attempts INTEGER NOT NULL DEFAULT 0,
                payload BLOB NOT NULL
            )",
        )
        .execute(&pool)
        .await
        .context("failed to create the spool table")?;
        Ok(Spool { pool })
    }

    /// Stores a finished trial. Storing the same trial twice keeps the first copy.
    pub(super) async fn put(&self, record: &TrialRecord) -> anyhow::Result<()> {
        let payload = protocol::encode(record);
        sqlx::query("INSERT OR IGNORE INTO spool (trial_id, payload) VALUES (?, ?)")
            .bind(record.trial_id.to_string())
            .bind(payload)
            .execute(&self.pool)
            .await
            .with_context(|| format!("failed to spool trial {}", record.trial_id))?;
        Ok(())
    }

    /// The oldest undelivered records first (UUIDv7 ids sort by creation time).
    pub(super) async fn pending(&self, limit: i64) -> anyhow::Result<Vec<Spooled>> {
        let rows: Vec<(String, Vec<u8>, i64)> = sqlx::query_as(
            "SELECT trial_id, payload, attempts FROM spool ORDER BY trial_id LIMIT ?",
        )
        .bind(limit)
        .fetch_all(&self.pool)
        .await
        .context("failed to read the spool")?;
        rows.into_iter()
            .map(|(id, payload, attempts)| {
                Ok(Spooled {
                    trial_id: Uuid::parse_str(&id).context("corrupt trial id in the spool")?,
                    payload,
                    attempts,
                })
            })
            .collect()
    }

    pub(super) async fn count(&self) -> anyhow::Result<i64> {
        let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM spool")
            .fetch_one(&self.pool)
            .await?;
        Ok(n)
    }

    pub(super) async fn record_attempt(&self, trial_id: Uuid) -> anyhow::Result<()> {
        sqlx::query("UPDATE spool SET attempts = attempts + 1 WHERE trial_id = ?")
            .bind(trial_id.to_string())
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Deletes a record the server confirmed.
    pub(super) async fn remove(&self, trial_id: Uuid) -> anyhow::Result<()> {
        sqlx::query("DELETE FROM spool WHERE trial_id = ?")
            .bind(trial_id.to_string())
            .execute(&self.pool)
            .await
            .with_context(|| format!("failed to delete delivered trial {trial_id}"))?;
        Ok(())
    }

    pub(super) async fn close(&self) {
        self.pool.close().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{ConditionId, SCHEMA_VERSION, TrainerKind, TrialSummary};

    fn record() -> TrialRecord {
        TrialRecord {
            v: SCHEMA_VERSION,
            trial_id: Uuid::now_v7(),
            site: "demo".into(),
            device: "arm-1".into(),
            trainer: TrainerKind::Arm,
            condition: ConditionId::Healthy,
            parameter_set: "arm-default@1".into(),
            jitter_pct: 0.0,
            jitter: Default::default(),
            maneuver: None,
            started_at: "2026-12-13T00:00:00Z".into(),
            first_tick: 0,
            last_tick: 9,
            sample_count: 10,
            tick_gaps: 0,
            summary: TrialSummary::default(),
            trace_zstd: vec![1, 2, 3],
        }
    }

    #[tokio::test]
    async fn records_survive_a_reopen_until_removed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("spool.sqlite");
        let (a, b) = (record(), record());
        {
            let spool = Spool::open(&path).await.unwrap();
            spool.put(&a).await.unwrap();
            spool.put(&b).await.unwrap();
            spool.put(&a).await.unwrap(); // a retry of the same trial is not a second trial
            spool.close().await;
        }
        let spool = Spool::open(&path).await.unwrap();
        let pending = spool.pending(10).await.unwrap();
        assert_eq!(
            pending.iter().map(|p| p.trial_id).collect::<Vec<_>>(),
            vec![a.trial_id, b.trial_id]
        );
        let back: TrialRecord = protocol::decode(&pending[0].payload).unwrap();
        assert_eq!(back, a);
        spool.record_attempt(a.trial_id).await.unwrap();
        assert_eq!(spool.pending(1).await.unwrap()[0].attempts, 1);
        spool.remove(a.trial_id).await.unwrap();
        assert_eq!(spool.count().await.unwrap(), 1);
    }
}
