//! Cohorts (a group of trainees with their instructor) and membership.

use super::Scope;
use crate::domain::Page;
use serde::Serialize;
use sqlx::{FromRow, QueryBuilder, Sqlite, SqliteConnection, SqlitePool};
use utoipa::ToSchema;

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct Cohort {
    pub id: i64,
    pub site_id: i64,
    pub name: String,
    pub instructor_id: i64,
    pub members: i64,
}

const SELECT: &str = "SELECT c.id, c.site_id, c.name, c.instructor_id, \
     (SELECT COUNT(*) FROM cohort_members m WHERE m.cohort_id = c.id) AS members FROM cohorts c WHERE ";

pub async fn list(
    pool: &SqlitePool,
    scope: &Scope,
    page: Page,
) -> Result<Vec<Cohort>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    scope.push_cohort_filter(&mut q, "c");
    q.push(" ORDER BY c.id LIMIT ")
        .push_bind(page.limit)
        .push(" OFFSET ")
        .push_bind(page.offset);
    q.build_query_as().fetch_all(pool).await
}

pub async fn get(pool: &SqlitePool, scope: &Scope, id: i64) -> Result<Option<Cohort>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    q.push("c.id = ").push_bind(id).push(" AND ");
    scope.push_cohort_filter(&mut q, "c");
    q.build_query_as().fetch_optional(pool).await
}

async fn get_unscoped(conn: &mut SqliteConnection, id: i64) -> Result<Option<Cohort>, sqlx::Error> {
    sqlx::query_as(&format!("{SELECT} c.id = ?"))
        .bind(id)
        .fetch_optional(conn)
        .await
}

/// Member user ids of a cohort.
pub async fn members(pool: &SqlitePool, id: i64) -> Result<Vec<i64>, sqlx::Error> {
    sqlx::query_scalar("SELECT user_id FROM cohort_members WHERE cohort_id = ? ORDER BY user_id")
        .bind(id)
        .fetch_all(pool)
        .await
}

pub async fn create(
    conn: &mut SqliteConnection,
    site_id: i64,
    name: &str,
    instructor_id: i64,
    actor_id: i64,
) -> Result<Cohort, sqlx::Error> {
    let id: i64 = sqlx::query_scalar("INSERT INTO cohorts (site_id, name, instructor_id, created_at_ms) VALUES (?, ?, ?, ?) RETURNING id")
        .bind(site_id)
        .bind(name)
        .bind(instructor_id)
        .bind(crate::clock::now_ms())
        .fetch_one(&mut *conn)
        .await?;
    let c = get_unscoped(conn, id)
        .await?
        .ok_or(sqlx::Error::RowNotFound)?;
    super::audit::record(
        conn,
        Some(actor_id),
        "create",
        "cohort",
        &id.to_string(),
        super::audit::NONE,
        Some(&c),
    )
    .await?;
    Ok(c)
}

/// The id of the cohort `name` at the site, creating it with `instructor_id` when it is
/// missing (unaudited: for seeding).
pub async fn ensure(
    conn: &mut SqliteConnection,
    site_id: i64,
    name: &str,
    instructor_id: i64,
    now_ms: i64,
) -> Result<i64, sqlx::Error> {
    sqlx::query_scalar(
        "INSERT INTO cohorts (site_id, name, instructor_id, created_at_ms) VALUES (?, ?, ?, ?) \
         ON CONFLICT (site_id, name) DO UPDATE SET name = excluded.name RETURNING id",
    )
    .bind(site_id)
    .bind(name)
    .bind(instructor_id)
    .bind(now_ms)
    .fetch_one(&mut *conn)
    .await
}

/// Adds a member unless they already are one (unaudited: for seeding).
pub async fn ensure_member(
    conn: &mut SqliteConnection,
    cohort_id: i64,
    user_id: i64,
    now_ms: i64,
) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT OR IGNORE INTO cohort_members (cohort_id, user_id, added_at_ms) VALUES (?, ?, ?)",
    )
    .bind(cohort_id)
    .bind(user_id)
    .bind(now_ms)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

pub async fn add_member(
    conn: &mut SqliteConnection,
    cohort_id: i64,
    user_id: i64,
    actor_id: i64,
) -> Result<(), sqlx::Error> {
    sqlx::query("INSERT INTO cohort_members (cohort_id, user_id, added_at_ms) VALUES (?, ?, ?)")
        .bind(cohort_id)
        .bind(user_id)
        .bind(crate::clock::now_ms())
        .execute(&mut *conn)
        .await?;
    let after = serde_json::json!({"cohort_id": cohort_id, "user_id": user_id});
    super::audit::record(
        conn,
        Some(actor_id),
        "create",
        "cohort_member",
        &format!("{cohort_id}/{user_id}"),
        super::audit::NONE,
        Some(&after),
    )
    .await
}

pub async fn remove_member(
    conn: &mut SqliteConnection,
    cohort_id: i64,
    user_id: i64,
    actor_id: i64,
) -> Result<bool, sqlx::Error> {
    let n = sqlx::query("DELETE FROM cohort_members WHERE cohort_id = ? AND user_id = ?")
        .bind(cohort_id)
        .bind(user_id)
        .execute(&mut *conn)
        .await?
        .rows_affected();
    if n == 1 {
        let before = serde_json::json!({"cohort_id": cohort_id, "user_id": user_id});
        super::audit::record(
            conn,
            Some(actor_id),
            "delete",
            "cohort_member",
            &format!("{cohort_id}/{user_id}"),
            Some(&before),
            super::audit::NONE,
        )
        .await?;
    }
    Ok(n == 1)
}

/// Whether `user_id` is in a cohort `instructor_id` instructs.
pub async fn is_instructed_by(
    pool: &SqlitePool,
    user_id: i64,
    instructor_id: i64,
) -> Result<bool, sqlx::Error> {
    sqlx::query_scalar(
        "SELECT EXISTS (SELECT 1 FROM cohort_members cm JOIN cohorts c ON c.id = cm.cohort_id \
         WHERE cm.user_id = ? AND c.instructor_id = ?)",
    )
    .bind(user_id)
    .bind(instructor_id)
    .fetch_one(pool)
    .await
}
