//! One dataset's analysis: queued behind the others (one at a time, since it takes a core),
//! run on a blocking thread, its progress written into the row after each subject, stopped
//! by its progress callback when [`super::ANALYSIS_TIME_LIMIT`] passes.

use crate::db;
use sqlx::SqlitePool;
use std::ops::ControlFlow;
use std::time::{Duration, Instant};
use tokio::sync::Semaphore;

/// One analysis at a time: the machine's other work (the 1 kHz trainers' server) keeps the
/// rest of the cores.
static RUNNING: Semaphore = Semaphore::const_new(1);

/// Runs the analysis of dataset `id` (its row exists, `queued`) and stores its outcome.
pub async fn run(pool: SqlitePool, id: i64, dataset: pvrm::Dataset, time_limit: Duration) {
    let Ok(_permit) = RUNNING.acquire().await else {
        return;
    };
    if let Err(e) = run_inner(&pool, id, dataset, time_limit).await {
        tracing::error!(dataset = id, error = ?e, "a dataset's analysis failed");
        let _ = db::datasets::fail(&pool, id, "the server failed; the cause is logged").await;
    }
}

async fn run_inner(
    pool: &SqlitePool,
    id: i64,
    dataset: pvrm::Dataset,
    time_limit: Duration,
) -> anyhow::Result<()> {
    db::datasets::start(pool, id).await?;
    let handle = tokio::runtime::Handle::current();
    let p = pool.clone();
    let started = Instant::now();
    let outcome = tokio::task::spawn_blocking(move || {
        let config = pvrm::AnalysisConfig {
            keep_series: true,
            ..pvrm::AnalysisConfig::default()
        };
        let analysis = pvrm::analyze(&dataset, &config, |done, total| {
            // A failed progress write only makes the figure stale; the analysis goes on.
            if let Err(e) = handle.block_on(db::datasets::progress(&p, id, done, total)) {
                tracing::warn!(dataset = id, error = %e, "could not write a dataset's progress");
            }
            if started.elapsed() > time_limit {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        });
        analysis.map(|a| super::tables(&a))
    })
    .await?;
    match outcome {
        Ok(tables) => {
            db::datasets::finish(
                pool,
                id,
                &tables.result,
                &tables.series,
                &tables.levels_json,
            )
            .await?;
            tracing::info!(
                dataset = id,
                seconds = started.elapsed().as_secs_f64(),
                "dataset analysed"
            );
        }
        Err(pvrm::AnalysisError::Cancelled(c)) => {
            let why = format!(
                "the analysis passed its time limit of {} s after {} of {} subjects",
                time_limit.as_secs(),
                c.done,
                c.total
            );
            tracing::warn!(dataset = id, "{why}");
            db::datasets::fail(pool, id, &why).await?;
        }
        Err(e) => db::datasets::fail(pool, id, &e.to_string()).await?,
    }
    Ok(())
}
