//! Sites (hospitals, schools): the unit every query is scoped by.

use super::Scope;
use crate::domain::Page;
use serde::Serialize;
use sqlx::{FromRow, QueryBuilder, Sqlite, SqliteConnection, SqlitePool};
use utoipa::ToSchema;

#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct Site {
    pub id: i64,
    pub code: String,
    pub name: String,
}

/// The site's id, creating the row (named after its code) when it is unknown.
pub async fn ensure(
    conn: &mut SqliteConnection,
    code: &str,
    actor_id: Option<i64>,
) -> Result<i64, sqlx::Error> {
    if let Some((id,)) = sqlx::query_as::<_, (i64,)>("SELECT id FROM sites WHERE code = ?")
        .bind(code)
        .fetch_optional(&mut *conn)
        .await?
    {
        return Ok(id);
    }
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO sites (code, name, created_at_ms) VALUES (?, ?, ?) RETURNING id",
    )
    .bind(code)
    .bind(code)
    .bind(crate::clock::now_ms())
    .fetch_one(&mut *conn)
    .await?;
    let after = Site {
        id,
        code: code.to_owned(),
        name: code.to_owned(),
    };
    super::audit::record(
        conn,
        actor_id,
        "create",
        "site",
        &id.to_string(),
        super::audit::NONE,
        Some(&after),
    )
    .await?;
    Ok(id)
}

/// Gives a site `name` if it still carries its code as its name (as `ensure` made it).
pub async fn name_if_unnamed(
    conn: &mut SqliteConnection,
    site_id: i64,
    name: &str,
) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE sites SET name = ? WHERE id = ? AND name = code")
        .bind(name)
        .bind(site_id)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

pub async fn create(
    conn: &mut SqliteConnection,
    code: &str,
    name: &str,
    actor_id: i64,
) -> Result<Site, sqlx::Error> {
    let site: Site = sqlx::query_as(
        "INSERT INTO sites (code, name, created_at_ms) VALUES (?, ?, ?) RETURNING id, code, name",
    )
    .bind(code)
    .bind(name)
    .bind(crate::clock::now_ms())
    .fetch_one(&mut *conn)
    .await?;
    super::audit::record(
        conn,
        Some(actor_id),
        "create",
        "site",
        &site.id.to_string(),
        super::audit::NONE,
        Some(&site),
    )
    .await?;
    Ok(site)
}

pub async fn list(pool: &SqlitePool, scope: &Scope, page: Page) -> Result<Vec<Site>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new("SELECT s.id, s.code, s.name FROM sites s WHERE ");
    scope.push_site_filter(&mut q, "s.id");
    q.push(" ORDER BY s.id LIMIT ")
        .push_bind(page.limit)
        .push(" OFFSET ")
        .push_bind(page.offset);
    q.build_query_as().fetch_all(pool).await
}

pub async fn get(pool: &SqlitePool, scope: &Scope, id: i64) -> Result<Option<Site>, sqlx::Error> {
    let mut q =
        QueryBuilder::<Sqlite>::new("SELECT s.id, s.code, s.name FROM sites s WHERE s.id = ");
    q.push_bind(id).push(" AND ");
    scope.push_site_filter(&mut q, "s.id");
    q.build_query_as().fetch_optional(pool).await
}
