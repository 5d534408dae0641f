//! Curriculum modules, their mastery criteria, and each trainee's progress (recomputed from
//! the record: trials and ended tests).

use serde::Serialize;
use sqlx::{FromRow, SqlitePool};
use utoipa::ToSchema;

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct Module {
    pub id: i64,
    pub code: String,
    pub title: String,
    pub trainer: String,
    pub position: i64,
    pub description: String,
}

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct Criterion {
    pub id: i64,
    pub module_id: i64,
    pub code: String,
    pub description: String,
    pub metric: String,
    pub protocol: Option<String>,
    pub threshold: f64,
}

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct Progress {
    pub criterion_id: i64,
    pub module: String,
    pub criterion: String,
    pub value: f64,
    pub threshold: f64,
    pub met: bool,
}

pub async fn modules(pool: &SqlitePool) -> Result<(Vec<Module>, Vec<Criterion>), sqlx::Error> {
    let m = sqlx::query_as("SELECT id, code, title, trainer, position, description FROM curriculum_modules ORDER BY position")
        .fetch_all(pool)
        .await?;
    let c = sqlx::query_as("SELECT id, module_id, code, description, metric, protocol, threshold FROM mastery_criteria ORDER BY module_id, id")
        .fetch_all(pool)
        .await?;
    Ok((m, c))
}

/// Recomputes and stores `user_id`'s progress on every criterion.
pub async fn refresh_for(pool: &SqlitePool, user_id: i64) -> Result<Vec<Progress>, sqlx::Error> {
    #[derive(FromRow)]
    struct C {
        id: i64,
        module: String,
        code: String,
        trainer: String,
        metric: String,
        protocol: Option<String>,
        threshold: f64,
    }
    let criteria: Vec<C> = sqlx::query_as(
        "SELECT c.id, m.code AS module, c.code, m.trainer, c.metric, c.protocol, c.threshold \
         FROM mastery_criteria c JOIN curriculum_modules m ON m.id = c.module_id ORDER BY m.position, c.id",
    )
    .fetch_all(pool)
    .await?;
    let mut out = Vec::with_capacity(criteria.len());
    let mut tx = super::begin_write(pool).await?;
    for c in criteria {
        let value: f64 = match c.metric.as_str() {
            "practice_trials" => sqlx::query_scalar(
                "SELECT CAST(COUNT(*) AS REAL) FROM trials t JOIN devices d ON d.id = t.device_id \
                 LEFT JOIN practice_sessions ps ON ps.id = t.session_id \
                 WHERE t.trainee_id = ? AND d.trainer = ? AND (ps.mode IS NULL OR ps.mode = 'practice')",
            )
            .bind(user_id)
            .bind(&c.trainer)
            .fetch_one(&mut *tx)
            .await?,
            "test_agreement_pct" => sqlx::query_scalar(
                "SELECT COALESCE(MAX(pct), 0.0) FROM (SELECT 100.0 * SUM(i.judgment IS NOT NULL AND i.judgment = i.condition) / COUNT(*) AS pct \
                 FROM practice_sessions ps JOIN test_items i ON i.session_id = ps.id \
                 WHERE ps.trainee_id = ? AND ps.protocol = ? AND ps.status = 'ended' GROUP BY ps.id)",
            )
            .bind(user_id)
            .bind(&c.protocol)
            .fetch_one(&mut *tx)
            .await?,
            "sustained_clonus" => sqlx::query_scalar(
                "SELECT CAST(COALESCE(MAX(n), 0) AS REAL) FROM (SELECT COUNT(*) AS n FROM practice_sessions ps \
                 JOIN test_items i ON i.session_id = ps.id JOIN trials t ON t.id = i.trial_id \
                 WHERE ps.trainee_id = ? AND ps.protocol = ? AND t.outcome = 'sustained' GROUP BY ps.id)",
            )
            .bind(user_id)
            .bind(&c.protocol)
            .fetch_one(&mut *tx)
            .await?,
            _ => 0.0,
        };
        let met = value >= c.threshold;
        sqlx::query(
            "INSERT INTO curriculum_progress (user_id, criterion_id, value, met, updated_at_ms) VALUES (?, ?, ?, ?, ?) \
             ON CONFLICT (user_id, criterion_id) DO UPDATE SET value = excluded.value, met = excluded.met, updated_at_ms = excluded.updated_at_ms",
        )
        .bind(user_id)
        .bind(c.id)
        .bind(value)
        .bind(met)
        .bind(crate::clock::now_ms())
        .execute(&mut *tx)
        .await?;
        out.push(Progress {
            criterion_id: c.id,
            module: c.module,
            criterion: c.code,
            value,
            threshold: c.threshold,
            met,
        });
    }
    tx.commit().await?;
    Ok(out)
}
