//! The trial spool: a SQLite file on the gateway where every finished trial is written before
//! it is offered to the server, and from which it is deleted only once the server has
//! confirmed that it is stored. A gateway restarted with a full spool delivers it.
//!
//! A record the server refuses for good (bad content, a revoked device) moves to the
//! `dead_letters` table with the reason, so it cannot hold up the trials behind it; `gateway
//! spool list | retry | export` shows, requeues or writes them out.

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

/// A record the server refused for good.
#[derive(Debug, Clone, serde::Serialize, sqlx::FromRow)]
pub(super) struct DeadLetter {
    pub trial_id: String,
    pub spooled_at: String,
    pub refused_at: String,
    pub attempts: i64,
    pub reason: String,
    #[serde(skip)]
    pub payload: Vec<u8>,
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
        sqlx::query(
            "CREATE TABLE IF NOT EXISTS dead_letters (
                trial_id TEXT PRIMARY KEY NOT NULL,
                spooled_at TEXT NOT NULL,
                refused_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
                attempts INTEGER NOT NULL,
                reason TEXT NOT NULL,
                payload BLOB NOT NULL
            )",
        )
        .execute(&pool)
        .await
        .context("failed to create the dead-letter table")?;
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

    /// Moves a refused record out of the way, with why.
    pub(super) async fn bury(&self, trial_id: Uuid, reason: &str) -> anyhow::Result<()> {
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "INSERT OR REPLACE INTO dead_letters (trial_id, spooled_at, attempts, reason, payload) \
             SELECT trial_id, spooled_at, attempts + 1, ?, payload FROM spool WHERE trial_id = ?",
        )
        .bind(reason)
        .bind(trial_id.to_string())
        .execute(&mut *tx)
        .await?;
        sqlx::query("DELETE FROM spool WHERE trial_id = ?")
            .bind(trial_id.to_string())
            .execute(&mut *tx)
            .await?;
        tx.commit()
            .await
            .with_context(|| format!("failed to move trial {trial_id} to the dead letters"))
    }

    /// The dead letters, oldest first.
    pub(super) async fn dead_letters(&self) -> anyhow::Result<Vec<DeadLetter>> {
        let rows: Vec<DeadLetter> = sqlx::query_as(
            "SELECT trial_id, spooled_at, refused_at, attempts, reason, payload FROM dead_letters ORDER BY trial_id",
        )
        .fetch_all(&self.pool)
        .await?;
        Ok(rows)
    }

    /// Puts dead letters back in the spool (one, or all with `None`); how many.
    pub(super) async fn retry(&self, trial_id: Option<&str>) -> anyhow::Result<u64> {
        let mut tx = self.pool.begin().await?;
        let filter = if trial_id.is_some() {
            "WHERE trial_id = ?"
        } else {
            ""
        };
        let insert = format!(
            "INSERT OR IGNORE INTO spool (trial_id, spooled_at, attempts, payload) \
             SELECT trial_id, spooled_at, 0, payload FROM dead_letters {filter}"
        );
        let delete = format!("DELETE FROM dead_letters {filter}");
        let mut q = sqlx::query(&insert);
        if let Some(id) = trial_id {
            q = q.bind(id);
        }
        let n = q.execute(&mut *tx).await?.rows_affected();
        let mut d = sqlx::query(&delete);
        if let Some(id) = trial_id {
            d = d.bind(id);
        }
        d.execute(&mut *tx).await?;
        tx.commit().await?;
        Ok(n)
    }

    pub(super) async fn close(&self) {
        self.pool.close().await;
    }
}

/// A small record of `demo/arm-1` with a new id, for the link's tests.
#[cfg(test)]
pub(super) fn test_record() -> TrialRecord {
    use protocol::{ConditionId, SCHEMA_VERSION, TrainerKind, TrialSummary};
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

#[cfg(test)]
mod tests {
    use super::test_record as record;
    use super::*;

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

    #[tokio::test]
    async fn a_buried_record_leaves_the_queue_and_can_come_back() {
        let dir = tempfile::tempdir().unwrap();
        let spool = Spool::open(&dir.path().join("s.sqlite")).await.unwrap();
        let (a, b) = (record(), record());
        spool.put(&a).await.unwrap();
        spool.put(&b).await.unwrap();
        spool.bury(a.trial_id, "revoked").await.unwrap();
        let ids: Vec<_> = spool
            .pending(10)
            .await
            .unwrap()
            .iter()
            .map(|p| p.trial_id)
            .collect();
        assert_eq!(ids, vec![b.trial_id]);
        let dead = spool.dead_letters().await.unwrap();
        assert_eq!(dead.len(), 1);
        assert_eq!(dead[0].reason, "revoked");
        assert_eq!(
            protocol::decode::<TrialRecord>(&dead[0].payload).unwrap(),
            a
        );
        assert_eq!(spool.retry(Some(&a.trial_id.to_string())).await.unwrap(), 1);
        assert_eq!(spool.count().await.unwrap(), 2);
        assert!(spool.dead_letters().await.unwrap().is_empty());
    }
}
