//! `pvrm_datasets` and `pvrm_dataset_series`: uploaded recording datasets, their analysis's
//! state and result. Reads are scoped through the dataset's study (`Scope::push_study_filter`).

use super::Scope;
use protocol::api::{DatasetResult, DatasetStatus, DatasetSummary, DatasetTrialSeries};
use sqlx::{FromRow, QueryBuilder, Sqlite, SqliteConnection, SqlitePool};

#[derive(FromRow)]
struct Row {
    id: i64,
    study_id: i64,
    uploaded_by: i64,
    file_name: String,
    dataset_sha256: String,
    size_bytes: i64,
    status: String,
    progress_done: i64,
    progress_total: i64,
    error: Option<String>,
    created_at_ms: i64,
    finished_at_ms: Option<i64>,
}

impl From<Row> for DatasetSummary {
    fn from(r: Row) -> Self {
        DatasetSummary {
            id: r.id,
            study_id: r.study_id,
            uploaded_by: r.uploaded_by,
            file_name: r.file_name,
            dataset_sha256: r.dataset_sha256,
            size_bytes: r.size_bytes,
            // The table's CHECK holds the column to the four words.
            status: DatasetStatus::parse(&r.status).unwrap_or(DatasetStatus::Failed),
            progress_done: r.progress_done,
            progress_total: r.progress_total,
            error: r.error,
            created_at_ms: r.created_at_ms,
            finished_at_ms: r.finished_at_ms,
        }
    }
}

const SELECT: &str = "SELECT d.id, d.study_id, d.uploaded_by, d.file_name, d.dataset_sha256, d.size_bytes, \
     d.status, d.progress_done, d.progress_total, d.error, d.created_at_ms, d.finished_at_ms \
     FROM pvrm_datasets d JOIN studies st ON st.id = d.study_id WHERE ";

/// A study's datasets, newest first.
pub async fn list(
    pool: &SqlitePool,
    scope: &Scope,
    study_id: i64,
) -> Result<Vec<DatasetSummary>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    q.push("d.study_id = ").push_bind(study_id).push(" AND (");
    scope.push_study_filter(&mut q, "st");
    q.push(") ORDER BY d.id DESC LIMIT 200");
    let rows: Vec<Row> = q.build_query_as().fetch_all(pool).await?;
    Ok(rows.into_iter().map(Into::into).collect())
}

/// One dataset, if its study is in scope.
pub async fn get(
    pool: &SqlitePool,
    scope: &Scope,
    id: i64,
) -> Result<Option<DatasetSummary>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    q.push("d.id = ").push_bind(id).push(" AND (");
    scope.push_study_filter(&mut q, "st");
    q.push(")");
    let row: Option<Row> = q.build_query_as().fetch_optional(pool).await?;
    Ok(row.map(Into::into))
}

/// The stored result tables of a dataset (call after [`get`] has checked the scope).
pub async fn result(pool: &SqlitePool, id: i64) -> Result<Option<DatasetResult>, sqlx::Error> {
    let json: Option<Option<String>> =
        sqlx::query_scalar("SELECT result_json FROM pvrm_datasets WHERE id = ?")
            .bind(id)
            .fetch_optional(pool)
            .await?;
    json.flatten()
        .map(|j| {
            serde_json::from_str(&j)
                .map_err(|e| sqlx::Error::Decode(format!("a dataset's result: {e}").into()))
        })
        .transpose()
}

/// `{dataset_sha256, levels}` of a finished dataset (call after [`get`]).
pub async fn levels(pool: &SqlitePool, id: i64) -> Result<Option<String>, sqlx::Error> {
    let json: Option<Option<String>> =
        sqlx::query_scalar("SELECT levels_json FROM pvrm_datasets WHERE id = ?")
            .bind(id)
            .fetch_optional(pool)
            .await?;
    Ok(json.flatten())
}

/// Trial `n`'s series (call after [`get`]).
pub async fn series(
    pool: &SqlitePool,
    id: i64,
    n: i64,
) -> Result<Option<DatasetTrialSeries>, sqlx::Error> {
    let json: Option<String> = sqlx::query_scalar(
        "SELECT series_json FROM pvrm_dataset_series WHERE dataset_id = ? AND n = ?",
    )
    .bind(id)
    .bind(n)
    .fetch_optional(pool)
    .await?;
    json.map(|j| {
        serde_json::from_str(&j)
            .map_err(|e| sqlx::Error::Decode(format!("a dataset's series: {e}").into()))
    })
    .transpose()
}

/// A new dataset, `queued`, with its subject count as the progress total.
#[allow(clippy::too_many_arguments)]
pub async fn create(
    conn: &mut SqliteConnection,
    study_id: i64,
    actor_id: i64,
    file_name: &str,
    dataset_sha256: &str,
    size_bytes: i64,
    subjects: i64,
) -> Result<i64, sqlx::Error> {
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO pvrm_datasets (study_id, uploaded_by, file_name, dataset_sha256, size_bytes, status, progress_total, created_at_ms) \
         VALUES (?, ?, ?, ?, ?, 'queued', ?, ?) RETURNING id",
    )
    .bind(study_id)
    .bind(actor_id)
    .bind(file_name)
    .bind(dataset_sha256)
    .bind(size_bytes)
    .bind(subjects)
    .bind(crate::clock::now_ms())
    .fetch_one(&mut *conn)
    .await?;
    let after = serde_json::json!({"study_id": study_id, "file_name": file_name, "dataset_sha256": dataset_sha256, "size_bytes": size_bytes});
    super::audit::record(
        conn,
        Some(actor_id),
        "create",
        "pvrm_dataset",
        &id.to_string(),
        super::audit::NONE,
        Some(&after),
    )
    .await?;
    Ok(id)
}

pub async fn start(pool: &SqlitePool, id: i64) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE pvrm_datasets SET status = 'running' WHERE id = ?")
        .bind(id)
        .execute(pool)
        .await
        .map(drop)
}

pub async fn progress(
    pool: &SqlitePool,
    id: i64,
    done: usize,
    total: usize,
) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE pvrm_datasets SET progress_done = ?, progress_total = ? WHERE id = ?")
        .bind(done as i64)
        .bind(total as i64)
        .bind(id)
        .execute(pool)
        .await
        .map(drop)
}

/// Stores the result and the series, `done`.
pub async fn finish(
    pool: &SqlitePool,
    id: i64,
    result: &DatasetResult,
    series: &[DatasetTrialSeries],
    levels_json: &serde_json::Value,
) -> Result<(), sqlx::Error> {
    let mut tx = super::begin_write(pool).await?;
    for s in series {
        let json = serde_json::to_string(s).map_err(|e| sqlx::Error::Encode(Box::new(e)))?;
        sqlx::query(
            "INSERT INTO pvrm_dataset_series (dataset_id, n, series_json) VALUES (?, ?, ?)",
        )
        .bind(id)
        .bind(s.n as i64)
        .bind(json)
        .execute(&mut *tx)
        .await?;
    }
    let result = serde_json::to_string(result).map_err(|e| sqlx::Error::Encode(Box::new(e)))?;
    sqlx::query(
        "UPDATE pvrm_datasets SET status = 'done', result_json = ?, levels_json = ?, finished_at_ms = ? WHERE id = ?",
    )
    .bind(result)
    .bind(levels_json.to_string())
    .bind(crate::clock::now_ms())
    .bind(id)
    .execute(&mut *tx)
    .await?;
    tx.commit().await
}

pub async fn fail(pool: &SqlitePool, id: i64, error: &str) -> Result<(), sqlx::Error> {
    sqlx::query(
        "UPDATE pvrm_datasets SET status = 'failed', error = ?, finished_at_ms = ? WHERE id = ?",
    )
    .bind(error)
    .bind(crate::clock::now_ms())
    .bind(id)
    .execute(pool)
    .await
    .map(drop)
}

/// At start-up: an analysis the last run did not finish will never finish.
pub async fn fail_unfinished(pool: &SqlitePool) -> Result<u64, sqlx::Error> {
    sqlx::query(
        "UPDATE pvrm_datasets SET status = 'failed', error = 'the server stopped during the analysis; upload the dataset again', finished_at_ms = ? \
         WHERE status IN ('queued', 'running')",
    )
    .bind(crate::clock::now_ms())
    .execute(pool)
    .await
    .map(|r| r.rows_affected())
}
