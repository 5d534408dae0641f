//! Questionnaire instruments (versioned, never edited), their items and scale labels, and the
//! responses to them.

use super::Scope;
use crate::domain::Page;
use serde::Serialize;
use sqlx::{FromRow, QueryBuilder, Sqlite, SqliteConnection, SqlitePool};
use utoipa::ToSchema;

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct InstrumentRow {
    pub id: i64,
    pub code: String,
    pub version: i64,
    pub title: String,
    pub description: Option<String>,
    pub scale_min: i64,
    pub scale_max: i64,
    /// Null for the preloaded instruments, available at every site.
    pub site_id: Option<i64>,
    /// Whether any response uses it (then it can only be versioned).
    pub in_use: bool,
}

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct Item {
    pub id: i64,
    pub position: i64,
    pub code: String,
    pub prompt: String,
    pub item_group: Option<String>,
    pub required: bool,
}

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct ScaleLabel {
    pub value: i64,
    pub label: String,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Instrument {
    #[serde(flatten)]
    #[schema(inline)]
    pub instrument: InstrumentRow,
    pub items: Vec<Item>,
    pub scale_labels: Vec<ScaleLabel>,
}

const SELECT: &str = "SELECT i.id, i.code, i.version, i.title, i.description, i.scale_min, i.scale_max, i.site_id, \
     EXISTS (SELECT 1 FROM questionnaire_responses r WHERE r.instrument_id = i.id) AS in_use FROM instruments i WHERE ";

fn push_visible(q: &mut QueryBuilder<'_, Sqlite>, scope: &Scope) {
    q.push("(i.site_id IS NULL OR ");
    scope.push_site_filter(q, "i.site_id");
    q.push(")");
}

pub async fn list(
    pool: &SqlitePool,
    scope: &Scope,
    page: Page,
) -> Result<Vec<InstrumentRow>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    push_visible(&mut q, scope);
    q.push(" ORDER BY i.code, i.version LIMIT ")
        .push_bind(page.limit)
        .push(" OFFSET ")
        .push_bind(page.offset);
    q.build_query_as().fetch_all(pool).await
}

pub async fn get(
    conn: &mut SqliteConnection,
    scope: &Scope,
    id: i64,
) -> Result<Option<Instrument>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    q.push("i.id = ").push_bind(id).push(" AND ");
    push_visible(&mut q, scope);
    let Some(instrument): Option<InstrumentRow> =
        q.build_query_as().fetch_optional(&mut *conn).await?
    else {
        return Ok(None);
    };
    let items = sqlx::query_as("SELECT id, position, code, prompt, item_group, required FROM instrument_items WHERE instrument_id = ? ORDER BY position")
        .bind(id)
        .fetch_all(&mut *conn)
        .await?;
    let scale_labels = sqlx::query_as(
        "SELECT value, label FROM scale_labels WHERE instrument_id = ? ORDER BY value",
    )
    .bind(id)
    .fetch_all(&mut *conn)
    .await?;
    Ok(Some(Instrument {
        instrument,
        items,
        scale_labels,
    }))
}

pub struct NewItem<'a> {
    pub code: &'a str,
    pub prompt: &'a str,
    pub group: Option<&'a str>,
    pub required: bool,
}

/// Creates `code` at `version` with its items and labels.
#[allow(clippy::too_many_arguments)]
pub async fn create(
    conn: &mut SqliteConnection,
    scope: &Scope,
    code: &str,
    version: i64,
    title: &str,
    description: Option<&str>,
    site_id: i64,
    items: &[NewItem<'_>],
    labels: &[(i64, &str)],
    actor_id: i64,
) -> Result<Instrument, sqlx::Error> {
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO instruments (code, version, title, description, scale_min, scale_max, site_id, created_by, created_at_ms) \
         VALUES (?, ?, ?, ?, 1, 5, ?, ?, ?) RETURNING id",
    )
    .bind(code)
    .bind(version)
    .bind(title)
    .bind(description)
    .bind(site_id)
    .bind(actor_id)
    .bind(crate::clock::now_ms())
    .fetch_one(&mut *conn)
    .await?;
    for (i, it) in items.iter().enumerate() {
        sqlx::query("INSERT INTO instrument_items (instrument_id, position, code, prompt, item_group, required) VALUES (?, ?, ?, ?, ?, ?)")
            .bind(id)
            .bind(i64::try_from(i + 1).unwrap_or(i64::MAX))
            .bind(it.code)
            .bind(it.prompt)
            .bind(it.group)
            .bind(it.required)
            .execute(&mut *conn)
            .await?;
    }
    for (value, label) in labels {
        sqlx::query("INSERT INTO scale_labels (instrument_id, value, label) VALUES (?, ?, ?)")
            .bind(id)
            .bind(value)
            .bind(label)
            .execute(&mut *conn)
            .await?;
    }
    let created = get(conn, scope, id)
        .await?
        .ok_or(sqlx::Error::RowNotFound)?;
    super::audit::record(
        conn,
        Some(actor_id),
        "create",
        "instrument",
        &id.to_string(),
        super::audit::NONE,
        Some(&created),
    )
    .await?;
    Ok(created)
}

/// The next version number of `code` (1 when new), and whether it exists.
pub async fn next_version(conn: &mut SqliteConnection, code: &str) -> Result<i64, sqlx::Error> {
    sqlx::query_scalar("SELECT COALESCE(MAX(version), 0) + 1 FROM instruments WHERE code = ?")
        .bind(code)
        .fetch_one(conn)
        .await
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Response {
    pub id: i64,
    pub submission_id: String,
    pub instrument_id: i64,
    /// Null for researchers (see `participant`).
    pub respondent_id: Option<i64>,
    pub participant: Option<String>,
    pub session_id: Option<String>,
    pub configuration: Option<String>,
    pub parameter_set: Option<String>,
    pub submitted_at: String,
    pub answers: Vec<Answer>,
}

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct Answer {
    /// The item's code.
    pub item: String,
    pub score: i64,
}

#[derive(FromRow)]
struct ResponseRow {
    id: i64,
    submission_id: String,
    instrument_id: i64,
    respondent_id: i64,
    participant: Option<String>,
    session_id: Option<String>,
    configuration: Option<String>,
    parameter_set: Option<String>,
    submitted_at_ms: i64,
}

pub struct NewResponse<'a> {
    pub submission_id: &'a str,
    pub instrument_id: i64,
    pub respondent_id: i64,
    pub site_id: i64,
    pub session_id: Option<&'a str>,
    pub configuration: Option<&'a str>,
    pub parameter_set: Option<&'a str>,
    /// `(item id, score)`.
    pub answers: &'a [(i64, i64)],
}

pub async fn insert_response(
    conn: &mut SqliteConnection,
    r: &NewResponse<'_>,
) -> Result<i64, sqlx::Error> {
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO questionnaire_responses (submission_id, instrument_id, respondent_id, site_id, session_id, configuration, \
         parameter_set, submitted_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(r.submission_id)
    .bind(r.instrument_id)
    .bind(r.respondent_id)
    .bind(r.site_id)
    .bind(r.session_id)
    .bind(r.configuration)
    .bind(r.parameter_set)
    .bind(crate::clock::now_ms())
    .fetch_one(&mut *conn)
    .await?;
    for (item, score) in r.answers {
        sqlx::query("INSERT INTO response_answers (response_id, item_id, score) VALUES (?, ?, ?)")
            .bind(id)
            .bind(item)
            .bind(score)
            .execute(&mut *conn)
            .await?;
    }
    super::fed::enqueue_response(conn, id).await?;
    let after = serde_json::json!({"submission_id": r.submission_id, "instrument_id": r.instrument_id,
        "respondent_id": r.respondent_id, "answers": r.answers});
    super::audit::record(
        conn,
        Some(r.respondent_id),
        "create",
        "questionnaire_response",
        &id.to_string(),
        super::audit::NONE,
        Some(&after),
    )
    .await?;
    Ok(id)
}

fn push_response_select(q: &mut QueryBuilder<'_, Sqlite>, scope: &Scope) {
    q.push("SELECT r.id, r.submission_id, r.instrument_id, r.respondent_id, ");
    scope.push_pseudonym_expr(q, "r.respondent_id");
    q.push(" AS participant, r.session_id, r.configuration, r.parameter_set, r.submitted_at_ms FROM questionnaire_responses r WHERE ");
    scope.push_own_records_filter(q, "r.respondent_id");
}

async fn with_answers(
    pool: &SqlitePool,
    scope: &Scope,
    rows: Vec<ResponseRow>,
) -> Result<Vec<Response>, sqlx::Error> {
    let mut out = Vec::with_capacity(rows.len());
    for r in rows {
        let answers: Vec<Answer> = sqlx::query_as(
            "SELECT it.code AS item, a.score FROM response_answers a JOIN instrument_items it ON it.id = a.item_id \
             WHERE a.response_id = ? ORDER BY it.position",
        )
        .bind(r.id)
        .fetch_all(pool)
        .await?;
        out.push(Response {
            id: r.id,
            submission_id: r.submission_id,
            instrument_id: r.instrument_id,
            respondent_id: scope.identifies_trainees().then_some(r.respondent_id),
            participant: r.participant,
            session_id: r.session_id,
            configuration: r.configuration,
            parameter_set: r.parameter_set,
            submitted_at: crate::clock::ms_to_rfc3339(r.submitted_at_ms),
            answers,
        });
    }
    Ok(out)
}

pub async fn list_responses(
    pool: &SqlitePool,
    scope: &Scope,
    instrument: Option<i64>,
    respondent: Option<i64>,
    page: Page,
) -> Result<Vec<Response>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new("");
    push_response_select(&mut q, scope);
    if let Some(i) = instrument {
        q.push(" AND r.instrument_id = ").push_bind(i);
    }
    if let Some(u) = respondent {
        q.push(" AND r.respondent_id = ").push_bind(u);
    }
    q.push(" ORDER BY r.id DESC LIMIT ")
        .push_bind(page.limit)
        .push(" OFFSET ")
        .push_bind(page.offset);
    let rows: Vec<ResponseRow> = q.build_query_as().fetch_all(pool).await?;
    with_answers(pool, scope, rows).await
}

pub async fn get_response(
    pool: &SqlitePool,
    scope: &Scope,
    id: i64,
) -> Result<Option<Response>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new("");
    push_response_select(&mut q, scope);
    q.push(" AND r.id = ").push_bind(id);
    let rows: Vec<ResponseRow> = q.build_query_as().fetch_all(pool).await?;
    Ok(with_answers(pool, scope, rows).await?.into_iter().next())
}

/// Per item of an instrument: n, mean, SD and standard error of the visible responses.
#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct ItemSummary {
    pub item: String,
    pub n: i64,
    pub mean: Option<f64>,
    pub sd: Option<f64>,
    pub se: Option<f64>,
}

pub async fn summary(
    pool: &SqlitePool,
    scope: &Scope,
    instrument_id: i64,
) -> Result<Vec<ItemSummary>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(
        "SELECT it.code AS item, COUNT(a.score) AS n, AVG(a.score) AS mean, \
         SUM(a.score * a.score) AS sum_sq, SUM(a.score) AS sum FROM instrument_items it \
         LEFT JOIN response_answers a ON a.item_id = it.id AND a.response_id IN (SELECT r.id FROM questionnaire_responses r WHERE ",
    );
    scope.push_own_records_filter(&mut q, "r.respondent_id");
    q.push(") WHERE it.instrument_id = ")
        .push_bind(instrument_id)
        .push(" GROUP BY it.id ORDER BY it.position");
    #[derive(FromRow)]
    struct Agg {
        item: String,
        n: i64,
        mean: Option<f64>,
        sum_sq: Option<i64>,
        sum: Option<i64>,
    }
    let rows: Vec<Agg> = q.build_query_as().fetch_all(pool).await?;
    Ok(rows
        .into_iter()
        .map(|a| {
            let n = a.n as f64;
            // Sample standard deviation (n − 1).
            let sd = match (a.sum_sq, a.sum) {
                (Some(sq), Some(s)) if a.n > 1 => Some(
                    ((sq as f64 - (s as f64).powi(2) / n) / (n - 1.0))
                        .max(0.0)
                        .sqrt(),
                ),
                _ => None,
            };
            ItemSummary {
                item: a.item,
                n: a.n,
                mean: a.mean,
                sd,
                se: sd.map(|sd| sd / n.sqrt()),
            }
        })
        .collect())
}
