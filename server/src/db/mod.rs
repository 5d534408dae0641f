//! Every SQL statement of the server lives under this module; handlers call these functions.
//! Reads that are scoped to an actor take its [`Scope`] and push its condition into the
//! query, so read authorization is decided in one place (`scope.rs`).

pub mod analytics;
pub mod audit;
pub mod auth_sessions;
pub mod backup;
pub mod cohorts;
pub mod curriculum;
pub mod datasets;
pub mod devices;
pub mod enrolments;
pub mod export;
pub mod fed;
#[cfg(feature = "testkit")]
pub mod fixtures;
pub mod instruments;
pub mod parameter_sets;
mod scope;
pub mod sessions;
pub mod sites;
pub mod studies;
pub mod trials;
pub mod users;

pub use scope::{Scope, open_test_expr, push_not_open_test};

use anyhow::Context;
use serde::de::DeserializeOwned;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{QueryBuilder, Sqlite, SqlitePool, Transaction};
use std::path::Path;
use std::time::Duration;

/// The database file inside the data directory.
pub const DB_FILE: &str = "nmt.sqlite";

/// Opens (creating if needed) the database in `data_dir` and applies the migrations, after
/// copying it to `data_dir/backups/` when it has some to apply.
pub async fn connect(data_dir: &Path) -> anyhow::Result<SqlitePool> {
    std::fs::create_dir_all(data_dir)
        .with_context(|| format!("failed to create the data directory {}", data_dir.display()))?;
    let options = SqliteConnectOptions::new()
        .filename(data_dir.join(DB_FILE))
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .foreign_keys(true)
        .busy_timeout(Duration::from_secs(5));
    let pool = SqlitePoolOptions::new()
        .max_connections(8)
        .connect_with(options)
        .await
        .with_context(|| format!("failed to open the database in {}", data_dir.display()))?;
    let migrator = sqlx::migrate!("../migrations");
    backup::copy_before_migrating(&pool, data_dir, &migrator).await?;
    migrator
        .run(&pool)
        .await
        .context("failed to apply the database migrations")?;
    Ok(pool)
}

/// Wraps the sub-select that `inner` pushes so that its rows come back as one JSON array
/// (one array of `columns` per row, in `order_by` order if given) in a single value, for
/// [`decode_json_rows`]. sqlx's SQLite driver copies every value of every row and hands each
/// row across threads on its own; for reads of many rows that, not SQLite, is the cost
/// (see `benches/trial_history.rs`). `columns` and `order_by` name the sub-select's columns.
pub fn push_json_rows<'a>(
    q: &mut QueryBuilder<'a, Sqlite>,
    columns: &[&str],
    order_by: Option<&str>,
    inner: impl FnOnce(&mut QueryBuilder<'a, Sqlite>),
) {
    q.push("SELECT json_group_array(json_array(")
        .push(columns.join(", "))
        .push(")");
    if let Some(order_by) = order_by {
        q.push(" ORDER BY ").push(order_by);
    }
    q.push(") FROM (");
    inner(q);
    q.push(")");
}

/// Decodes the value of a [`push_json_rows`] query: rows as tuples, or as structs whose
/// fields are in `columns` order.
pub fn decode_json_rows<T: DeserializeOwned>(json: &str) -> Result<Vec<T>, sqlx::Error> {
    serde_json::from_str(json)
        .map_err(|e| sqlx::Error::Decode(format!("rows read as JSON did not decode: {e}").into()))
}

/// Starts a write transaction that takes SQLite's write lock up front (`BEGIN IMMEDIATE`), so
/// concurrent writers wait on the busy timeout instead of failing on a lock upgrade.
pub async fn begin_write(pool: &SqlitePool) -> Result<Transaction<'static, Sqlite>, sqlx::Error> {
    pool.begin_with("BEGIN IMMEDIATE").await
}

/// Puts `conn` in `synchronous=FULL`: each commit on it then fsyncs the WAL before it returns
/// (and so makes every earlier commit in the WAL durable too). For writes that are acknowledged
/// to someone who then forgets their copy; [`synchronous_normal`] puts it back. A connection
/// that goes back to the pool still in FULL (the future dropped midway) is merely slower.
pub async fn synchronous_full(conn: &mut sqlx::SqliteConnection) -> Result<(), sqlx::Error> {
    sqlx::query("PRAGMA synchronous = FULL")
        .execute(conn)
        .await
        .map(drop)
}

/// Puts `conn` back to the database's `synchronous=NORMAL` after [`synchronous_full`].
pub async fn synchronous_normal(conn: &mut sqlx::SqliteConnection) {
    if let Err(e) = sqlx::query("PRAGMA synchronous = NORMAL")
        .execute(conn)
        .await
    {
        tracing::warn!(error = %e, "a connection stays at synchronous=FULL");
    }
}

/// Whether an error is a UNIQUE or PRIMARY KEY violation (a duplicate).
pub fn is_unique_violation(e: &sqlx::Error) -> bool {
    matches!(e, sqlx::Error::Database(d) if d.is_unique_violation())
}

/// Whether an error is a FOREIGN KEY violation (a reference to something that is not there).
pub fn is_foreign_key_violation(e: &sqlx::Error) -> bool {
    matches!(e, sqlx::Error::Database(d) if d.is_foreign_key_violation())
}
