//! Trials: one run of a maneuver on a device, with the condition and parameter set that
//! produced it, and its trace (stored apart, in `trial_traces`).
//!
//! [`insert_idempotent`] is the store for trial records arriving from gateways (ids are
//! UUIDv7 made at the origin, so a re-delivered trial is recognised and ignored).

use super::Scope;
use crate::clock::ms_to_rfc3339;
use crate::domain::{Configuration, Page, SessionMode};
use protocol::{ConditionId, TrainerKind};
use serde::{Deserialize, Serialize};
use sqlx::{FromRow, QueryBuilder, Sqlite, SqlitePool};
use utoipa::ToSchema;
use uuid::Uuid;

/// A trial to store, as the ingest (or a test) has it.
#[derive(Debug, Clone)]
pub struct TrialInsert {
    pub id: Uuid,
    /// Site and device codes as in the zenoh key; the device is created when unknown.
    pub site: String,
    pub device: String,
    pub trainer: TrainerKind,
    /// The practice session the trial belongs to. When `None`, the device's open session (if
    /// any) is used, and its trainee with it.
    pub session_id: Option<Uuid>,
    pub trainee_id: Option<i64>,
    pub condition: ConditionId,
    /// `name@version` of the parameter set.
    pub parameter_set: String,
    pub jitter_pct: f32,
    /// The per-trial variation actually drawn.
    pub jitter: Option<serde_json::Value>,
    pub attempt: Option<u32>,
    pub configuration: Option<Configuration>,
    pub maneuver: Option<String>,
    /// E.g. the clonus state (`no_clonus|unsustained|sustained`) or `reflex_triggered`.
    pub outcome: Option<String>,
    pub metrics: Option<serde_json::Value>,
    pub started_at_ms: i64,
    pub ended_at_ms: Option<i64>,
    pub sample_count: u64,
    /// Missing ticks in the stored trace.
    pub tick_gaps: u64,
    /// `(encoding, bytes)` of the trace, e.g. `("cbor+zstd", …)`.
    pub trace: Option<(String, Vec<u8>)>,
}

/// Why a gateway's trial record cannot be stored (the ingest counts and drops it).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecordError {
    #[error("`started_at` is not an RFC 3339 time: {0}")]
    StartedAt(String),
    #[error("{0}")]
    Key(#[from] protocol::keys::KeyError),
    #[error("`last_tick` {last} is before `first_tick` {first}")]
    Ticks { first: u64, last: u64 },
}

impl TrialInsert {
    /// Maps a gateway's `protocol::TrialRecord` to a row: the summary becomes `metrics` (and
    /// `outcome`: the clonus state, or `reflex_triggered`/`no_reflex`), the trace is stored as
    /// `cbor+zstd`. The session and trainee come from the device's open session, if any.
    pub fn from_record(r: &protocol::TrialRecord) -> Result<TrialInsert, RecordError> {
        protocol::keys::DeviceKey::new(&r.site, &r.device)?;
        let started_at_ms = crate::clock::rfc3339_to_ms(&r.started_at)
            .ok_or_else(|| RecordError::StartedAt(r.started_at.clone()))?;
        if r.last_tick < r.first_tick {
            return Err(RecordError::Ticks {
                first: r.first_tick,
                last: r.last_tick,
            });
        }
        // One tick is one millisecond.
        let duration_ms = i64::try_from(r.last_tick - r.first_tick).unwrap_or(i64::MAX);
        let outcome = r
            .summary
            .clonus_state
            .map(|c| c.as_str().to_owned())
            .or_else(|| {
                r.summary.reflex_triggered.map(|t| {
                    if t {
                        "reflex_triggered".to_owned()
                    } else {
                        "no_reflex".to_owned()
                    }
                })
            });
        Ok(TrialInsert {
            id: r.trial_id,
            site: r.site.clone(),
            device: r.device.clone(),
            trainer: r.trainer,
            session_id: None,
            trainee_id: None,
            condition: r.condition,
            parameter_set: r.parameter_set.clone(),
            jitter_pct: r.jitter_pct,
            jitter: serde_json::to_value(&r.jitter).ok(),
            attempt: None,
            configuration: None,
            maneuver: r.maneuver.map(|m| m.as_str().to_owned()),
            outcome,
            metrics: serde_json::to_value(&r.summary).ok(),
            started_at_ms,
            ended_at_ms: Some(started_at_ms.saturating_add(duration_ms)),
            sample_count: r.sample_count,
            tick_gaps: r.tick_gaps,
            trace: Some(("cbor+zstd".to_owned(), r.trace_zstd.clone())),
        })
    }
}

/// What makes a stored trial the same trial when its id is offered again.
#[derive(sqlx::FromRow)]
struct StoredIdentity {
    device: String,
    condition: String,
    started_at_ms: i64,
    sample_count: i64,
    data: Option<Vec<u8>>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InsertOutcome {
    Inserted,
    /// A trial with this id was already stored; nothing changed.
    Duplicate,
    /// The id is stored with other content: refused, the stored record kept.
    Conflict,
}

/// How a trial's commit is made durable before the trial is acked (`server --trial-sync`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum TrialSync {
    /// `synchronous=FULL` for the trial's write: the WAL is fsynced before the ack, so a power
    /// cut cannot lose a trial the gateway has deleted.
    #[default]
    Full,
    /// The database's `synchronous=NORMAL`: a power cut may lose the last acked trials
    /// (a crash of the process loses nothing). Only to measure what `Full` costs.
    Normal,
}

impl TrialSync {
    pub fn as_str(self) -> &'static str {
        match self {
            TrialSync::Full => "full",
            TrialSync::Normal => "normal",
        }
    }
}

impl std::fmt::Display for TrialSync {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for TrialSync {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "full" => Ok(TrialSync::Full),
            "normal" => Ok(TrialSync::Normal),
            _ => Err(format!("`{s}` is not a trial sync mode: full or normal")),
        }
    }
}

/// Stores a trial exactly once, durably: the commit is on disk (WAL fsynced) before this
/// returns, because the caller acks the trial and the gateway then deletes its copy. The rest
/// of the database runs under `synchronous=NORMAL` (a power cut may lose its last
/// transactions, never corrupt it); see [`super::synchronous_full`]. (The ingest calls
/// [`insert_with`] with the server's `--trial-sync`; tests call this.)
#[cfg(any(test, feature = "testkit"))]
pub async fn insert_idempotent(
    pool: &SqlitePool,
    t: &TrialInsert,
) -> Result<InsertOutcome, sqlx::Error> {
    insert_with(pool, t, TrialSync::Full).await
}

/// [`insert_idempotent`] with the durability `sync` asks for.
pub async fn insert_with(
    pool: &SqlitePool,
    t: &TrialInsert,
    sync: TrialSync,
) -> Result<InsertOutcome, sqlx::Error> {
    let mut conn = pool.acquire().await?;
    if sync == TrialSync::Normal {
        return insert_on(&mut conn, t).await;
    }
    super::synchronous_full(&mut conn).await?;
    let result = insert_on(&mut conn, t).await;
    super::synchronous_normal(&mut conn).await;
    result
}

async fn insert_on(
    conn: &mut sqlx::SqliteConnection,
    t: &TrialInsert,
) -> Result<InsertOutcome, sqlx::Error> {
    use sqlx::Connection as _;
    let id = t.id.to_string();
    let mut tx = conn.begin_with("BEGIN IMMEDIATE").await?;
    let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM trials WHERE id = ?")
        .bind(&id)
        .fetch_optional(&mut *tx)
        .await?;
    if exists.is_some() {
        // The same id again: a lost ack, or a restarted gateway. Only the same content is a
        // duplicate; anything else is a different record under a stored id, and is refused.
        let stored: Option<StoredIdentity> = sqlx::query_as(
            "SELECT d.code AS device, t.condition, t.started_at_ms, t.sample_count, tt.data \
             FROM trials t JOIN devices d ON d.id = t.device_id \
             LEFT JOIN trial_traces tt ON tt.trial_id = t.id WHERE t.id = ?",
        )
        .bind(&id)
        .fetch_optional(&mut *tx)
        .await?;
        let same = stored.is_some_and(|s| {
            s.device == t.device
                && s.condition == t.condition.to_string()
                && s.started_at_ms == t.started_at_ms
                && s.sample_count == i64::try_from(t.sample_count).unwrap_or(i64::MAX)
                && s.data.as_deref() == t.trace.as_ref().map(|(_, d)| d.as_slice())
        });
        return Ok(if same {
            InsertOutcome::Duplicate
        } else {
            InsertOutcome::Conflict
        });
    }
    let site_id = super::sites::ensure(&mut tx, &t.site, None).await?;
    let now = crate::clock::now_ms();
    let device_id: i64 = sqlx::query_scalar(
        "INSERT INTO devices (site_id, code, trainer, first_seen_at_ms, last_seen_at_ms) VALUES (?, ?, ?, ?, ?) \
         ON CONFLICT (site_id, code) DO UPDATE SET last_seen_at_ms = MAX(COALESCE(last_seen_at_ms, 0), excluded.last_seen_at_ms) \
         RETURNING id",
    )
    .bind(site_id)
    .bind(&t.device)
    .bind(t.trainer.as_str())
    .bind(now)
    .bind(now)
    .fetch_one(&mut *tx)
    .await?;

    let (session_id, trainee_id) = match (t.session_id, t.trainee_id) {
        (Some(s), trainee) => {
            let owner: Option<i64> =
                sqlx::query_scalar("SELECT trainee_id FROM practice_sessions WHERE id = ?")
                    .bind(s.to_string())
                    .fetch_optional(&mut *tx)
                    .await?;
            match owner {
                Some(owner) => (Some(s.to_string()), trainee.or(Some(owner))),
                // A session the server does not know: keep the trial, unattributed.
                None => (None, trainee),
            }
        }
        (None, trainee) => {
            // A test item names its trial from the moment it is presented: a trial that
            // arrives late (the gateway was offline, or redelivers) belongs to its test, even
            // when the test has ended and another session is now open on the device.
            let item: Option<(String, i64)> = sqlx::query_as(
                "SELECT ti.session_id, ps.trainee_id FROM test_items ti \
                 JOIN practice_sessions ps ON ps.id = ti.session_id WHERE ti.trial_id = ?",
            )
            .bind(&id)
            .fetch_optional(&mut *tx)
            .await?;
            let session: Option<(String, i64)> = match item {
                Some(item) => Some(item),
                None => {
                    sqlx::query_as(
                        "SELECT id, trainee_id FROM practice_sessions \
                         WHERE device_id = ? AND status = 'open' ORDER BY started_at_ms DESC LIMIT 1",
                    )
                    .bind(device_id)
                    .fetch_optional(&mut *tx)
                    .await?
                }
            };
            match session {
                Some((s, owner)) => (Some(s), trainee.or(Some(owner))),
                None => (None, trainee),
            }
        }
    };

    sqlx::query(
        "INSERT INTO trials (id, device_id, site_id, session_id, trainee_id, condition, parameter_set, jitter_pct, \
         jitter_json, attempt, configuration, maneuver, outcome, metrics_json, started_at_ms, ended_at_ms, \
         sample_count, tick_gaps, created_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(&id)
    .bind(device_id)
    .bind(site_id)
    .bind(&session_id)
    .bind(trainee_id)
    .bind(t.condition.to_string())
    .bind(&t.parameter_set)
    .bind(f64::from(t.jitter_pct))
    .bind(t.jitter.as_ref().map(|j| j.to_string()))
    .bind(t.attempt.map(i64::from))
    .bind(t.configuration.map(|c| c.as_str()))
    .bind(&t.maneuver)
    .bind(&t.outcome)
    .bind(t.metrics.as_ref().map(|m| m.to_string()))
    .bind(t.started_at_ms)
    .bind(t.ended_at_ms)
    .bind(i64::try_from(t.sample_count).unwrap_or(i64::MAX))
    .bind(i64::try_from(t.tick_gaps).unwrap_or(i64::MAX))
    .bind(now)
    .execute(&mut *tx)
    .await?;
    if let Some((encoding, data)) = &t.trace {
        sqlx::query("INSERT INTO trial_traces (trial_id, encoding, data) VALUES (?, ?, ?)")
            .bind(&id)
            .bind(encoding)
            .bind(data)
            .execute(&mut *tx)
            .await?;
    }
    let summary = serde_json::json!({
        "site": t.site, "device": t.device, "condition": t.condition.to_string(),
        "parameter_set": t.parameter_set, "session_id": session_id, "trainee_id": trainee_id,
        "sample_count": t.sample_count, "tick_gaps": t.tick_gaps,
    });
    super::audit::record(
        &mut tx,
        None,
        "create",
        "trial",
        &id,
        super::audit::NONE,
        Some(&summary),
    )
    .await?;
    // Test items know their trial from the moment they are presented (the server chose the
    // id), so a test trial needs no linking here.
    super::fed::enqueue_trial(&mut tx, &id).await?;
    tx.commit().await?;
    Ok(InsertOutcome::Inserted)
}

/// A trial as the API shows it. While its session is an open blind or classification test,
/// the trainee sees `hidden: true` and no condition, parameter set, jitter, outcome or
/// metrics (any of them could give the answer away).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Trial {
    pub id: String,
    /// Device code and site code.
    pub device: String,
    pub site: String,
    pub session_id: Option<String>,
    /// The trainee's user id; null for researchers (see `participant`) and for trials with no
    /// trainee.
    pub trainee_id: Option<i64>,
    /// The trainee's study pseudonym (researchers only).
    pub participant: Option<String>,
    pub mode: Option<String>,
    /// Null while hidden.
    pub condition: Option<String>,
    pub parameter_set: Option<String>,
    pub jitter_pct: Option<f64>,
    pub jitter: Option<serde_json::Value>,
    pub attempt: Option<i64>,
    pub configuration: Option<String>,
    pub maneuver: Option<String>,
    pub outcome: Option<String>,
    pub metrics: Option<serde_json::Value>,
    pub judgment: Option<String>,
    /// RFC 3339.
    pub started_at: String,
    pub ended_at: Option<String>,
    pub sample_count: i64,
    pub tick_gaps: i64,
    /// True while the condition is withheld from this reader.
    pub hidden: bool,
}

/// One row of the history read. The list reads a whole page as one JSON array of these,
/// each a JSON array of the columns in [`ROW_COLUMNS`] order (so the field order here must
/// match it); a single trial is read as an ordinary row.
#[derive(Debug, FromRow, Deserialize)]
struct TrialRow {
    id: String,
    device: String,
    site: String,
    session_id: Option<String>,
    trainee_id: Option<i64>,
    participant: Option<String>,
    mode: Option<String>,
    condition: String,
    parameter_set: String,
    jitter_pct: f64,
    jitter_json: Option<String>,
    attempt: Option<i64>,
    configuration: Option<String>,
    maneuver: Option<String>,
    outcome: Option<String>,
    metrics_json: Option<String>,
    judgment: Option<String>,
    started_at_ms: i64,
    ended_at_ms: Option<i64>,
    sample_count: i64,
    tick_gaps: i64,
    #[serde(deserialize_with = "bool_from_int")]
    hidden: bool,
}

/// The columns of [`push_select`], in [`TrialRow`]'s field order.
const ROW_COLUMNS: [&str; 22] = [
    "id",
    "device",
    "site",
    "session_id",
    "trainee_id",
    "participant",
    "mode",
    "condition",
    "parameter_set",
    "jitter_pct",
    "jitter_json",
    "attempt",
    "configuration",
    "maneuver",
    "outcome",
    "metrics_json",
    "judgment",
    "started_at_ms",
    "ended_at_ms",
    "sample_count",
    "tick_gaps",
    "hidden",
];

/// SQLite has no boolean: `hidden` arrives as 0 or 1.
fn bool_from_int<'de, D: serde::Deserializer<'de>>(d: D) -> Result<bool, D::Error> {
    Ok(i64::deserialize(d)? != 0)
}

impl TrialRow {
    fn into_view(self, identifies: bool) -> Trial {
        let h = self.hidden;
        let json = |s: Option<String>| s.and_then(|s| serde_json::from_str(&s).ok());
        Trial {
            id: self.id,
            device: self.device,
            site: self.site,
            session_id: self.session_id,
            trainee_id: if identifies { self.trainee_id } else { None },
            participant: self.participant,
            mode: self.mode,
            condition: (!h).then_some(self.condition),
            parameter_set: (!h).then_some(self.parameter_set),
            jitter_pct: (!h).then_some(self.jitter_pct),
            jitter: if h { None } else { json(self.jitter_json) },
            attempt: self.attempt,
            configuration: self.configuration,
            maneuver: self.maneuver,
            outcome: if h { None } else { self.outcome },
            metrics: if h { None } else { json(self.metrics_json) },
            judgment: self.judgment,
            started_at: ms_to_rfc3339(self.started_at_ms),
            ended_at: self.ended_at_ms.map(ms_to_rfc3339),
            sample_count: self.sample_count,
            tick_gaps: self.tick_gaps,
            hidden: h,
        }
    }
}

/// Filters of the trial history.
#[derive(Debug, Clone, Default)]
pub struct TrialFilter {
    /// A device by code, and by site code where two sites use the same device code.
    pub device: Option<DeviceRef>,
    pub trainee_id: Option<i64>,
    pub session_id: Option<String>,
    pub condition: Option<ConditionId>,
    pub mode: Option<SessionMode>,
    pub from_ms: Option<i64>,
    pub to_ms: Option<i64>,
}

/// A device as the API names it.
#[derive(Debug, Clone)]
pub struct DeviceRef {
    pub code: String,
    pub site: Option<String>,
}

/// `CROSS JOIN` keeps `trials` the outer loop (SQLite does not reorder it), so the history
/// walks a `*_history` index newest-first and stops at the limit (see migration 0004).
fn push_select(q: &mut QueryBuilder<'_, Sqlite>, scope: &Scope, index: Option<&str>) {
    q.push("SELECT t.id, d.code AS device, s.code AS site, t.session_id, t.trainee_id, ");
    scope.push_pseudonym_expr(q, "t.trainee_id");
    q.push(
        " AS participant, ps.mode, t.condition, t.parameter_set, t.jitter_pct, t.jitter_json, t.attempt, \
         t.configuration, t.maneuver, t.outcome, t.metrics_json, t.judgment, t.started_at_ms, t.ended_at_ms, \
         t.sample_count, t.tick_gaps, \
         (",
    );
    // The reader's own running test (`scope::OPEN_TEST_SESSIONS`); others see its condition.
    q.push(super::open_test_expr("t.session_id"))
        .push(" AND t.trainee_id IS ")
        .push_bind(scope.user_id);
    q.push(
        ") AS hidden \
         FROM trials t ",
    );
    // With statistics saying one device holds most trials, SQLite may prefer a full scan and
    // a sort of the whole history to walking the index; the hint keeps reads O(limit).
    if let Some(index) = index {
        q.push("INDEXED BY ").push(index).push(" ");
    }
    q.push(
        "CROSS JOIN devices d ON d.id = t.device_id CROSS JOIN sites s ON s.id = t.site_id \
         LEFT JOIN practice_sessions ps ON ps.id = t.session_id WHERE ",
    );
    scope.push_trainee_filter(q, "t.trainee_id", "t.site_id");
}

fn push_list<'a>(q: &mut QueryBuilder<'a, Sqlite>, scope: &Scope, f: &'a TrialFilter, page: Page) {
    // Device codes are unique per site, so the device is one device unless an admin (who sees
    // every site) names it without its site.
    let one_device = f
        .device
        .as_ref()
        .is_some_and(|d| d.site.is_some() || !scope.is_admin());
    let index = match (&f.device, f.trainee_id) {
        (_, Some(_)) => Some("trials_trainee_history"),
        (Some(_), None) if one_device => Some("trials_device_history"),
        _ => None,
    };
    push_select(q, scope, index);
    if let Some(device) = &f.device {
        // The device's id is looked up in the same statement (not a query of its own first),
        // with the scope's site filter as in `devices::find_by_code`. `=` on one device lets
        // the read walk that device's index and stop at the limit; `IN` would sort.
        q.push(if one_device {
            " AND t.device_id = ("
        } else {
            " AND t.device_id IN ("
        });
        q.push("SELECT fd.id FROM devices fd JOIN sites fs ON fs.id = fd.site_id WHERE fd.code = ")
            .push_bind(device.code.as_str());
        if let Some(site) = &device.site {
            q.push(" AND fs.code = ").push_bind(site.as_str());
        }
        q.push(" AND ");
        scope.push_site_filter(q, "fd.site_id");
        q.push(")");
    }
    if let Some(t) = f.trainee_id {
        q.push(" AND t.trainee_id = ").push_bind(t);
    }
    if let Some(s) = &f.session_id {
        q.push(" AND t.session_id = ").push_bind(s.clone());
    }
    if let Some(c) = f.condition {
        // Filtering by condition must not reveal hidden trials' conditions either.
        q.push(" AND t.condition = ").push_bind(c.to_string());
        q.push(" AND NOT (")
            .push(super::open_test_expr("t.session_id"))
            .push(" AND t.trainee_id IS ")
            .push_bind(scope.user_id)
            .push(")");
    }
    if let Some(m) = f.mode {
        q.push(" AND ps.mode = ").push_bind(m.as_str());
    }
    if let Some(from) = f.from_ms {
        q.push(" AND t.started_at_ms >= ").push_bind(from);
    }
    if let Some(to) = f.to_ms {
        q.push(" AND t.started_at_ms < ").push_bind(to);
    }
    q.push(" ORDER BY t.started_at_ms DESC, t.id DESC LIMIT ")
        .push_bind(page.limit);
    q.push(" OFFSET ").push_bind(page.offset);
}

/// The trial history the scope may see, newest first.
pub async fn list(
    pool: &SqlitePool,
    scope: &Scope,
    f: &TrialFilter,
    page: Page,
) -> Result<Vec<Trial>, sqlx::Error> {
    // The whole page comes back as one row holding one JSON array: one value crosses from
    // SQLite's connection thread instead of 22 per trial, each copied and sent on its own,
    // which was most of the read's cost (see `benches/trial_history.rs`).
    let mut q = QueryBuilder::<Sqlite>::new("");
    super::push_json_rows(
        &mut q,
        &ROW_COLUMNS,
        Some("started_at_ms DESC, id DESC"),
        |q| push_list(q, scope, f, page),
    );
    let page_json: String = q.build_query_scalar().fetch_one(pool).await?;
    let rows: Vec<TrialRow> = super::decode_json_rows(&page_json)?;
    let identifies = scope.identifies_trainees();
    Ok(rows.into_iter().map(|r| r.into_view(identifies)).collect())
}

/// `EXPLAIN QUERY PLAN` of [`list`], for benchmarks and tuning.
#[cfg(feature = "testkit")]
pub async fn explain_list(
    pool: &SqlitePool,
    scope: &Scope,
    f: &TrialFilter,
    page: Page,
) -> Result<Vec<String>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new("EXPLAIN QUERY PLAN ");
    push_list(&mut q, scope, f, page);
    let rows: Vec<(i64, i64, i64, String)> = q.build_query_as().fetch_all(pool).await?;
    Ok(rows.into_iter().map(|r| r.3).collect())
}

pub async fn get(pool: &SqlitePool, scope: &Scope, id: &str) -> Result<Option<Trial>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new("");
    push_select(&mut q, scope, None);
    q.push(" AND t.id = ").push_bind(id.to_owned());
    let row: Option<TrialRow> = q.build_query_as().fetch_optional(pool).await?;
    Ok(row.map(|r| r.into_view(scope.identifies_trainees())))
}

/// The stored trace of a trial, `(encoding, bytes)`, read without any scope: callers first
/// read the trial itself through [`get`], which applies the actor's scope.
pub async fn trace_blob(
    pool: &SqlitePool,
    id: &str,
) -> Result<Option<(String, Vec<u8>)>, sqlx::Error> {
    sqlx::query_as("SELECT encoding, data FROM trial_traces WHERE trial_id = ?")
        .bind(id.to_owned())
        .fetch_optional(pool)
        .await
}
