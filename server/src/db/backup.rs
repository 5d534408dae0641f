//! Copies of the database: `server backup` (an online, consistent copy while the server runs),
//! `server restore` (one put back, with the server stopped), and the copy the server takes
//! before it applies a migration.
//!
//! Every copy is made with `VACUUM INTO`, which reads the database inside one read
//! transaction: in WAL mode writers go on meanwhile, and the copy is the database as of the
//! moment that transaction began (every commit before it, none after). The copy is written
//! beside its destination, checked (`PRAGMA integrity_check`), fsynced, and only then renamed
//! into place, so a destination that exists is a whole, checked copy.

use super::DB_FILE;
use anyhow::{Context, ensure};
use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The lock file a running server holds in its data directory (see [`hold_data_dir`]).
const LOCK_FILE: &str = "nmt.lock";

/// Where the server keeps the copies it takes before migrating, inside the data directory.
pub const BACKUPS_DIR: &str = "backups";

/// What a copy holds, for the operator's log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CopyReport {
    pub path: PathBuf,
    pub bytes: u64,
    pub trials: i64,
    pub users: i64,
    /// The newest migration applied in the copy.
    pub schema_version: i64,
}

/// An exclusive lock on the data directory, held for as long as the server runs; `restore`
/// refuses to replace a database under a running server. It is SQLite's own lock on a small
/// file beside the database (`nmt.lock`, `locking_mode=EXCLUSIVE`, kept from the first write
/// until the connection closes), so the operating system drops it when the process ends,
/// however it ends.
pub struct DataDirLock {
    _conn: sqlx::SqliteConnection,
}

/// Takes the data directory's lock, or fails within 2 s if another process holds it.
pub async fn hold_data_dir(data_dir: &Path) -> anyhow::Result<DataDirLock> {
    use sqlx::{ConnectOptions as _, Connection as _};
    let path = data_dir.join(LOCK_FILE);
    let held = async {
        let mut conn = SqliteConnectOptions::new()
            .filename(&path)
            .create_if_missing(true)
            .journal_mode(sqlx::sqlite::SqliteJournalMode::Delete)
            .locking_mode(sqlx::sqlite::SqliteLockingMode::Exclusive)
            // A lock a process of ours has just let go of (an `Application` dropped and
            // built again) is closed on sqlx's worker thread a moment later: wait that long.
            .busy_timeout(Duration::from_secs(2))
            .connect()
            .await?;
        conn.begin_with("BEGIN EXCLUSIVE").await?.commit().await?;
        Ok::<_, sqlx::Error>(conn)
    }
    .await;
    match held {
        Ok(conn) => Ok(DataDirLock { _conn: conn }),
        Err(e) => Err(e).with_context(|| {
            format!(
                "another server is running on {} (it holds {})",
                data_dir.display(),
                path.display()
            )
        }),
    }
}

/// `server backup --to FILE`: an online copy of the database in `data_dir`, safe while the
/// server runs and writes. Refuses to overwrite `to`.
pub async fn backup(data_dir: &Path, to: &Path) -> anyhow::Result<CopyReport> {
    let db = data_dir.join(DB_FILE);
    ensure!(db.is_file(), "no database at {}", db.display());
    ensure!(
        !to.exists(),
        "{} exists already: give a new file",
        to.display()
    );
    // Opened without migrating: a backup copies what is there, whatever its schema.
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(
            SqliteConnectOptions::new()
                .filename(&db)
                .busy_timeout(Duration::from_secs(30)),
        )
        .await
        .with_context(|| format!("failed to open {}", db.display()))?;
    let report = vacuum_into(&pool, to).await;
    pool.close().await;
    report
}

/// `server restore FILE`: replaces the database in `data_dir` by a copy, with the server
/// stopped. The copy is checked first, and must not be of a newer schema than this server
/// knows; the database it replaces (with its WAL) is moved to `data_dir/backups/`, not deleted.
pub async fn restore(data_dir: &Path, from: &Path) -> anyhow::Result<CopyReport> {
    std::fs::create_dir_all(data_dir)
        .with_context(|| format!("failed to create {}", data_dir.display()))?;
    let _lock = hold_data_dir(data_dir)
        .await
        .context("stop the server before restoring")?;
    let report = check_copy(from).await?;
    let newest_known = sqlx::migrate!("../migrations")
        .iter()
        .map(|m| m.version)
        .max()
        .unwrap_or(0);
    ensure!(
        report.schema_version <= newest_known,
        "{} is of schema {} and this server knows up to {newest_known}: restore it with a newer server",
        from.display(),
        report.schema_version
    );
    let db = data_dir.join(DB_FILE);
    let incoming = data_dir.join(format!("{DB_FILE}.restoring"));
    std::fs::copy(from, &incoming)
        .with_context(|| format!("failed to copy {} in", from.display()))?;
    fsync(&incoming)?;
    if db.exists() {
        let aside = data_dir.join(BACKUPS_DIR).join(format!(
            "replaced-by-restore-{}",
            file_stamp(crate::clock::now_ms())
        ));
        std::fs::create_dir_all(&aside)
            .with_context(|| format!("failed to create {}", aside.display()))?;
        for suffix in ["", "-wal", "-shm"] {
            let f = data_dir.join(format!("{DB_FILE}{suffix}"));
            if f.exists() {
                std::fs::rename(&f, aside.join(format!("{DB_FILE}{suffix}")))
                    .with_context(|| format!("failed to move {} aside", f.display()))?;
            }
        }
        tracing::info!(to = %aside.display(), "the replaced database is kept");
    }
    std::fs::rename(&incoming, &db).with_context(|| format!("failed to put {}", db.display()))?;
    fsync_dir(data_dir)?;
    Ok(CopyReport { path: db, ..report })
}

/// When migrations are pending on an existing database, copies it to
/// `data_dir/backups/nmt-before-migration-…sqlite` first; a new database needs no copy.
/// Returns the copy made, if any.
pub async fn copy_before_migrating(
    pool: &SqlitePool,
    data_dir: &Path,
    migrator: &sqlx::migrate::Migrator,
) -> anyhow::Result<Option<CopyReport>> {
    let has_table: bool = sqlx::query_scalar(
        "SELECT EXISTS (SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = '_sqlx_migrations')",
    )
    .fetch_one(pool)
    .await?;
    if !has_table {
        return Ok(None);
    }
    let applied: Vec<i64> =
        sqlx::query_scalar("SELECT version FROM _sqlx_migrations WHERE success = 1")
            .fetch_all(pool)
            .await?;
    let pending: Vec<i64> = migrator
        .iter()
        .filter(|m| m.migration_type.is_up_migration() && !applied.contains(&m.version))
        .map(|m| m.version)
        .collect();
    if pending.is_empty() {
        return Ok(None);
    }
    let dir = data_dir.join(BACKUPS_DIR);
    std::fs::create_dir_all(&dir).with_context(|| format!("failed to create {}", dir.display()))?;
    let at = applied.iter().copied().max().unwrap_or(0);
    let to = dir.join(format!(
        "nmt-before-migration-{at}-{}.sqlite",
        file_stamp(crate::clock::now_ms())
    ));
    let report = vacuum_into(pool, &to)
        .await
        .context("failed to copy the database before migrating it")?;
    tracing::info!(
        copy = %to.display(),
        from_version = at,
        pending = pending.len(),
        "database copied before migrating"
    );
    Ok(Some(report))
}

/// `VACUUM INTO` a file beside `to`, checked and fsynced, then renamed to `to`.
async fn vacuum_into(pool: &SqlitePool, to: &Path) -> anyhow::Result<CopyReport> {
    let partial = partial_path(to);
    let _ = std::fs::remove_file(&partial);
    let target = partial
        .to_str()
        .context("the backup path must be valid UTF-8")?
        .to_owned();
    let made = sqlx::query("VACUUM INTO ?")
        .bind(&target)
        .execute(pool)
        .await
        .with_context(|| format!("failed to write {}", partial.display()));
    let checked = match made {
        Ok(_) => check_copy(&partial).await,
        Err(e) => Err(e),
    };
    let report = match checked.and_then(|r| fsync(&partial).map(|()| r)) {
        Ok(r) => r,
        Err(e) => {
            let _ = std::fs::remove_file(&partial);
            return Err(e);
        }
    };
    std::fs::rename(&partial, to).with_context(|| format!("failed to write {}", to.display()))?;
    if let Some(parent) = to.parent().filter(|p| !p.as_os_str().is_empty()) {
        fsync_dir(parent)?;
    }
    Ok(CopyReport {
        path: to.to_path_buf(),
        ..report
    })
}

/// Opens a copy read-only and checks it: `PRAGMA integrity_check` must say `ok`, and it must
/// be one of ours (it has the migrations table and trials).
pub async fn check_copy(path: &Path) -> anyhow::Result<CopyReport> {
    ensure!(path.is_file(), "no file at {}", path.display());
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(
            SqliteConnectOptions::new()
                .filename(path)
                .read_only(true)
                .immutable(true),
        )
        .await
        .with_context(|| format!("failed to open {}", path.display()))?;
    let result = async {
        let integrity: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
            .fetch_all(&pool)
            .await?;
        ensure!(
            integrity == ["ok"],
            "{} fails its integrity check: {}",
            path.display(),
            integrity.join("; ")
        );
        let schema_version: i64 =
            sqlx::query_scalar("SELECT COALESCE(MAX(version), 0) FROM _sqlx_migrations")
                .fetch_one(&pool)
                .await
                .with_context(|| format!("{} is not a database of this server", path.display()))?;
        let trials: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM trials")
            .fetch_one(&pool)
            .await?;
        let users: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM users")
            .fetch_one(&pool)
            .await?;
        Ok(CopyReport {
            path: path.to_path_buf(),
            bytes: std::fs::metadata(path).map(|m| m.len()).unwrap_or(0),
            trials,
            users,
            schema_version,
        })
    }
    .await;
    pool.close().await;
    result
}

fn partial_path(to: &Path) -> PathBuf {
    let mut name = to.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    to.with_file_name(name)
}

/// A time as a file name may hold it: `20261217T052900Z`.
fn file_stamp(ms: i64) -> String {
    crate::clock::ms_to_rfc3339(ms)
        .chars()
        .take(19)
        .filter(|c| *c != '-' && *c != ':')
        .collect::<String>()
        + "Z"
}

fn fsync(path: &Path) -> anyhow::Result<()> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .with_context(|| format!("failed to fsync {}", path.display()))
}

fn fsync_dir(dir: &Path) -> anyhow::Result<()> {
    // A directory opened read-only can be fsynced on Linux; it makes the rename durable.
    std::fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .with_context(|| format!("failed to fsync {}", dir.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::borrow::Cow;

    async fn open(dir: &Path) -> SqlitePool {
        std::fs::create_dir_all(dir).unwrap();
        SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(
                SqliteConnectOptions::new()
                    .filename(dir.join(DB_FILE))
                    .create_if_missing(true),
            )
            .await
            .unwrap()
    }

    fn copies(dir: &Path) -> Vec<PathBuf> {
        std::fs::read_dir(dir.join(BACKUPS_DIR))
            .map(|r| r.filter_map(|e| e.ok().map(|e| e.path())).collect())
            .unwrap_or_default()
    }

    #[tokio::test]
    async fn a_database_with_pending_migrations_is_copied_before_they_run() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("data");
        // A database at the first migration, as an older server left it.
        let all = sqlx::migrate!("../migrations");
        let first = sqlx::migrate::Migrator {
            migrations: Cow::Owned(all.migrations[..1].to_vec()),
            ..sqlx::migrate!("../migrations")
        };
        let pool = open(&dir).await;
        first.run(&pool).await.unwrap();
        pool.close().await;

        let pool = super::super::connect(&dir).await.unwrap();
        pool.close().await;
        let made = copies(&dir);
        assert_eq!(made.len(), 1, "one copy before migrating: {made:?}");
        let copy = check_copy(&made[0]).await.unwrap();
        assert_eq!(copy.schema_version, all.migrations[0].version);

        // Up to date now: the next start copies nothing.
        let pool = super::super::connect(&dir).await.unwrap();
        pool.close().await;
        assert_eq!(copies(&dir).len(), 1);
    }

    #[tokio::test]
    async fn a_new_database_is_not_copied() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("data");
        let pool = super::super::connect(&dir).await.unwrap();
        pool.close().await;
        assert!(copies(&dir).is_empty());
    }

    #[tokio::test]
    async fn a_backup_restores_and_the_replaced_database_is_kept() {
        let tmp = tempfile::tempdir().unwrap();
        let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
        let pool = super::super::connect(&a).await.unwrap();
        sqlx::query("INSERT INTO sites (code, name, created_at_ms) VALUES ('s1', 'Site one', 0)")
            .execute(&pool)
            .await
            .unwrap();
        let file = tmp.path().join("copy.sqlite");
        let made = backup(&a, &file).await.unwrap();
        assert!(
            backup(&a, &file).await.is_err(),
            "a backup never overwrites"
        );
        pool.close().await;

        let pool = super::super::connect(&b).await.unwrap();
        pool.close().await;
        let restored = restore(&b, &file).await.unwrap();
        assert_eq!(restored.schema_version, made.schema_version);
        let pool = super::super::connect(&b).await.unwrap();
        let sites: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM sites WHERE code = 's1'")
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(sites, 1);
        pool.close().await;
        let kept = copies(&b);
        assert_eq!(
            kept.len(),
            1,
            "the replaced database is moved aside: {kept:?}"
        );
        assert!(kept[0].join(DB_FILE).is_file());
    }

    #[tokio::test]
    async fn restore_refuses_under_a_running_server_and_a_damaged_copy() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("data");
        let pool = super::super::connect(&dir).await.unwrap();
        let file = tmp.path().join("copy.sqlite");
        backup(&dir, &file).await.unwrap();
        pool.close().await;
        {
            let _running = hold_data_dir(&dir).await.unwrap();
            let e = restore(&dir, &file).await.unwrap_err();
            assert!(format!("{e:#}").contains("stop the server"), "{e:#}");
        }
        let junk = tmp.path().join("junk.sqlite");
        std::fs::write(&junk, b"not a database at all, only some bytes").unwrap();
        assert!(restore(&dir, &junk).await.is_err());
    }
}
