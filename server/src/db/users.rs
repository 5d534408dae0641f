//! Users, their roles and research profiles, invitations.

use super::Scope;
use crate::domain::{Degree, Email, JobTitle, Page, Role};
use serde::Serialize;
use sqlx::{FromRow, QueryBuilder, Sqlite, SqliteConnection, SqlitePool};
use utoipa::ToSchema;

/// A user as the API shows them.
#[derive(Debug, Clone, Serialize, FromRow, ToSchema)]
pub struct User {
    pub id: i64,
    pub email: String,
    pub name: String,
    /// `student`, `instructor`, `researcher` or `admin`.
    pub role: String,
    pub site_id: i64,
    /// The site's code.
    pub site: String,
    pub job_title: Option<String>,
    pub degree: Option<String>,
    pub experience_years: Option<i64>,
    pub assessments_per_month: Option<i64>,
    /// True until the user accepted their invitation (or a password-reset link).
    pub pending_invitation: bool,
    /// True while an administrator has the account disabled.
    pub disabled: bool,
}

const SELECT: &str = "SELECT u.id, u.email, u.name, u.role, u.site_id, s.code AS site, u.job_title, u.degree, \
     u.experience_years, u.assessments_per_month, (u.password_hash IS NULL) AS pending_invitation, \
     (u.disabled_at_ms IS NOT NULL) AS disabled FROM users u JOIN sites s ON s.id = u.site_id WHERE ";

/// The research profile, all optional.
#[derive(Debug, Clone, Default)]
pub struct Profile {
    pub job_title: Option<JobTitle>,
    pub degree: Option<Degree>,
    pub experience_years: Option<u8>,
    pub assessments_per_month: Option<u16>,
}

/// Id and password hash for a login.
/// The id of the user with this e-mail, whatever the actor's scope.
pub async fn id_by_email(
    conn: &mut SqliteConnection,
    email: &Email,
) -> Result<Option<i64>, sqlx::Error> {
    sqlx::query_scalar("SELECT id FROM users WHERE email = ?")
        .bind(email.as_str())
        .fetch_optional(&mut *conn)
        .await
}

pub async fn credentials(
    pool: &SqlitePool,
    email: &Email,
) -> Result<Option<(i64, Option<String>)>, sqlx::Error> {
    // A disabled user has no credentials: their login fails like a wrong password.
    sqlx::query_as(
        "SELECT id, CASE WHEN disabled_at_ms IS NULL THEN password_hash END FROM users WHERE email = ?",
    )
        .bind(email.as_str())
        .fetch_optional(pool)
        .await
}

pub async fn get_unscoped(
    conn: &mut SqliteConnection,
    id: i64,
) -> Result<Option<User>, sqlx::Error> {
    sqlx::query_as(&format!("{SELECT} u.id = ?"))
        .bind(id)
        .fetch_optional(conn)
        .await
}

pub async fn get(pool: &SqlitePool, scope: &Scope, id: i64) -> Result<Option<User>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    q.push("u.id = ").push_bind(id).push(" AND ");
    scope.push_user_filter(&mut q, "u.id", "u.site_id");
    q.build_query_as().fetch_optional(pool).await
}

pub async fn list(
    pool: &SqlitePool,
    scope: &Scope,
    role: Option<Role>,
    page: Page,
) -> Result<Vec<User>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(SELECT);
    scope.push_user_filter(&mut q, "u.id", "u.site_id");
    if let Some(role) = role {
        q.push(" AND u.role = ").push_bind(role.as_str());
    }
    q.push(" ORDER BY u.id LIMIT ")
        .push_bind(page.limit)
        .push(" OFFSET ")
        .push_bind(page.offset);
    q.build_query_as().fetch_all(pool).await
}

/// Creates a user; with `password_hash` None the user is invited (must accept before login).
#[allow(clippy::too_many_arguments)]
pub async fn create(
    conn: &mut SqliteConnection,
    email: &Email,
    name: &str,
    role: Role,
    site_id: i64,
    password_hash: Option<&str>,
    profile: &Profile,
    invited_by: Option<i64>,
    invite: Option<(&str, i64)>,
) -> Result<User, sqlx::Error> {
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO users (email, name, role, site_id, password_hash, job_title, degree, experience_years, \
         assessments_per_month, invited_by, invite_token_hash, invite_expires_at_ms, created_at_ms) \
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(email.as_str())
    .bind(name)
    .bind(role.as_str())
    .bind(site_id)
    .bind(password_hash)
    .bind(profile.job_title.map(|j| j.as_str()))
    .bind(profile.degree.map(|d| d.as_str()))
    .bind(profile.experience_years.map(i64::from))
    .bind(profile.assessments_per_month.map(i64::from))
    .bind(invited_by)
    .bind(invite.map(|i| i.0))
    .bind(invite.map(|i| i.1))
    .bind(crate::clock::now_ms())
    .fetch_one(&mut *conn)
    .await?;
    let user = get_unscoped(conn, id)
        .await?
        .ok_or(sqlx::Error::RowNotFound)?;
    super::audit::record(
        conn,
        invited_by,
        "create",
        "user",
        &id.to_string(),
        super::audit::NONE,
        Some(&user),
    )
    .await?;
    Ok(user)
}

/// Replaces the research profile of `id`.
pub async fn update_profile(
    conn: &mut SqliteConnection,
    id: i64,
    name: Option<&str>,
    profile: &Profile,
    actor_id: i64,
) -> Result<User, sqlx::Error> {
    let before = get_unscoped(conn, id)
        .await?
        .ok_or(sqlx::Error::RowNotFound)?;
    sqlx::query(
        "UPDATE users SET name = COALESCE(?, name), job_title = ?, degree = ?, experience_years = ?, \
         assessments_per_month = ? WHERE id = ?",
    )
    .bind(name)
    .bind(profile.job_title.map(|j| j.as_str()))
    .bind(profile.degree.map(|d| d.as_str()))
    .bind(profile.experience_years.map(i64::from))
    .bind(profile.assessments_per_month.map(i64::from))
    .bind(id)
    .execute(&mut *conn)
    .await?;
    let after = get_unscoped(conn, id)
        .await?
        .ok_or(sqlx::Error::RowNotFound)?;
    super::audit::record(
        conn,
        Some(actor_id),
        "update",
        "user",
        &id.to_string(),
        Some(&before),
        Some(&after),
    )
    .await?;
    Ok(after)
}

/// Accepts an invitation: sets the password of the user holding this unexpired token.
/// The stored password hash of a user (None: invited, not yet accepted).
pub async fn password_hash(pool: &SqlitePool, id: i64) -> Result<Option<String>, sqlx::Error> {
    sqlx::query_scalar("SELECT password_hash FROM users WHERE id = ?")
        .bind(id)
        .fetch_optional(pool)
        .await
        .map(Option::flatten)
}

/// Sets a user's password (the hash), audited without the hash.
pub async fn set_password(
    conn: &mut SqliteConnection,
    actor_id: i64,
    id: i64,
    password_hash: &str,
) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE users SET password_hash = ? WHERE id = ?")
        .bind(password_hash)
        .bind(id)
        .execute(&mut *conn)
        .await?;
    super::audit::record(
        conn,
        Some(actor_id),
        "password_change",
        "user",
        &id.to_string(),
        super::audit::NONE,
        super::audit::NONE,
    )
    .await
}

/// A user's role and whether they are disabled; None when there is no such user.
pub async fn account(
    conn: &mut SqliteConnection,
    id: i64,
) -> Result<Option<(String, bool)>, sqlx::Error> {
    sqlx::query_as("SELECT role, disabled_at_ms IS NOT NULL FROM users WHERE id = ?")
        .bind(id)
        .fetch_optional(conn)
        .await
}

/// Disables or re-enables a user and/or changes their role, audited with before and after.
pub async fn change_account(
    conn: &mut SqliteConnection,
    actor_id: i64,
    id: i64,
    disabled: Option<bool>,
    role: Option<Role>,
    now_ms: i64,
) -> Result<Option<(String, bool)>, sqlx::Error> {
    let Some(before) = account(&mut *conn, id).await? else {
        return Ok(None);
    };
    if let Some(d) = disabled {
        sqlx::query(
            "UPDATE users SET disabled_at_ms = CASE WHEN ? THEN COALESCE(disabled_at_ms, ?) END WHERE id = ?",
        )
        .bind(d)
        .bind(now_ms)
        .bind(id)
        .execute(&mut *conn)
        .await?;
    }
    if let Some(r) = role {
        sqlx::query("UPDATE users SET role = ? WHERE id = ?")
            .bind(r.as_str())
            .bind(id)
            .execute(&mut *conn)
            .await?;
    }
    let after = account(&mut *conn, id).await?;
    let view = |a: &(String, bool)| serde_json::json!({"role": a.0, "disabled": a.1});
    super::audit::record(
        conn,
        Some(actor_id),
        "account_change",
        "user",
        &id.to_string(),
        Some(&view(&before)),
        after.as_ref().map(view).as_ref(),
    )
    .await?;
    Ok(after)
}

/// An administrator's reset: the password is cleared (it stops working) and a one-time token
/// set, as for an invitation (`accept_invitation` then sets the new password).
pub async fn start_reset(
    conn: &mut SqliteConnection,
    actor_id: i64,
    id: i64,
    token_digest: &str,
    expires_at_ms: i64,
) -> Result<Option<User>, sqlx::Error> {
    let done = sqlx::query(
        "UPDATE users SET password_hash = NULL, invite_token_hash = ?, invite_expires_at_ms = ? WHERE id = ?",
    )
    .bind(token_digest)
    .bind(expires_at_ms)
    .bind(id)
    .execute(&mut *conn)
    .await?
    .rows_affected();
    if done == 0 {
        return Ok(None);
    }
    super::audit::record(
        conn,
        Some(actor_id),
        "password_reset",
        "user",
        &id.to_string(),
        super::audit::NONE,
        super::audit::NONE,
    )
    .await?;
    get_unscoped(conn, id).await
}

/// Whether an unused, unexpired invitation has this token digest (read before any hashing).
pub async fn invitation_open(
    pool: &SqlitePool,
    token_digest: &str,
    now_ms: i64,
) -> Result<bool, sqlx::Error> {
    sqlx::query_scalar(
        "SELECT EXISTS (SELECT 1 FROM users WHERE invite_token_hash = ? AND invite_expires_at_ms > ? \
         AND password_hash IS NULL)",
    )
    .bind(token_digest)
    .bind(now_ms)
    .fetch_one(pool)
    .await
}

pub async fn accept_invitation(
    conn: &mut SqliteConnection,
    token_digest: &str,
    password_hash: &str,
    now_ms: i64,
) -> Result<Option<User>, sqlx::Error> {
    let id: Option<i64> = sqlx::query_scalar(
        "UPDATE users SET password_hash = ?, invite_token_hash = NULL, invite_expires_at_ms = NULL \
         WHERE invite_token_hash = ? AND invite_expires_at_ms > ? AND password_hash IS NULL RETURNING id",
    )
    .bind(password_hash)
    .bind(token_digest)
    .bind(now_ms)
    .fetch_optional(&mut *conn)
    .await?;
    let Some(id) = id else { return Ok(None) };
    let user = get_unscoped(conn, id).await?;
    super::audit::record(
        conn,
        Some(id),
        "accept_invitation",
        "user",
        &id.to_string(),
        super::audit::NONE,
        user.as_ref(),
    )
    .await?;
    Ok(user)
}

/// Whether the scope may see `user_id`'s records as a trainee (policy's own-records rule).
pub async fn trainee_visible(
    pool: &SqlitePool,
    scope: &Scope,
    user_id: i64,
) -> Result<bool, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new("SELECT EXISTS (SELECT 1 FROM users u WHERE u.id = ");
    q.push_bind(user_id).push(" AND ");
    scope.push_own_records_filter(&mut q, "u.id");
    q.push(")");
    q.build_query_scalar().fetch_one(pool).await
}

/// The site of a user, unscoped (for authorization decisions, never shown).
pub async fn site_of(pool: &SqlitePool, user_id: i64) -> Result<Option<i64>, sqlx::Error> {
    sqlx::query_scalar("SELECT site_id FROM users WHERE id = ?")
        .bind(user_id)
        .fetch_optional(pool)
        .await
}

/// The role of a user, unscoped (for authorization decisions, never shown).
pub async fn role_of(pool: &SqlitePool, user_id: i64) -> Result<Option<String>, sqlx::Error> {
    sqlx::query_scalar("SELECT role FROM users WHERE id = ?")
        .bind(user_id)
        .fetch_optional(pool)
        .await
}
