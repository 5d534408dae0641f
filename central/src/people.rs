//! The SQL of central's own accounts (`people`), their studies (`study_researchers`) and their
//! server-side sessions (`web_sessions`). Every change is audited in the same transaction.

use sqlx::PgPool;
use time::OffsetDateTime;
use uuid::Uuid;

/// What a person may read at central.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The studies they belong to.
    Researcher,
    /// Every study.
    Admin,
}

impl Role {
    pub fn parse(raw: &str) -> Option<Role> {
        match raw {
            "researcher" => Some(Role::Researcher),
            "admin" => Some(Role::Admin),
            _ => None,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Role::Researcher => "researcher",
            Role::Admin => "admin",
        }
    }
}

/// A person as a login finds them.
#[derive(Debug, Clone)]
pub struct Login {
    pub id: i64,
    pub name: String,
    pub role: Role,
    pub password_hash: String,
    pub disabled: bool,
}

/// The person behind a live session.
#[derive(Debug, Clone)]
pub struct Actor {
    pub person_id: i64,
    pub email: String,
    pub name: String,
    pub role: Role,
    pub csrf_token: String,
}

/// How long a session lives from its login, and how long it may sit unused.
pub const SESSION_LIFETIME: time::Duration = time::Duration::hours(12);
pub const SESSION_IDLE: time::Duration = time::Duration::hours(2);

/// Adds a person (the e-mail address lower-cased); audited as `actor`.
pub async fn add(
    pool: &PgPool,
    email: &str,
    name: &str,
    role: Role,
    password_hash: &str,
    actor: &str,
) -> Result<i64, sqlx::Error> {
    let mut tx = pool.begin().await?;
    let (id,): (i64,) = sqlx::query_as(
        "INSERT INTO people (email, name, role, password_hash) VALUES ($1, $2, $3, $4) RETURNING id",
    )
    .bind(email.to_lowercase())
    .bind(name)
    .bind(role.as_str())
    .bind(password_hash)
    .fetch_one(&mut *tx)
    .await?;
    sqlx::query(
        "INSERT INTO audit (actor, action, entity, entity_id, detail) VALUES ($1, 'add', 'person', $2, $3)",
    )
    .bind(actor)
    .bind(id.to_string())
    .bind(serde_json::json!({ "role": role.as_str() }))
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(id)
}

/// Makes the person with `email` a researcher of `study`. `Ok(false)`: no such person or
/// study.
pub async fn add_researcher(
    pool: &PgPool,
    study: Uuid,
    email: &str,
    actor: &str,
) -> Result<bool, sqlx::Error> {
    let mut tx = pool.begin().await?;
    let person: Option<(i64,)> = sqlx::query_as("SELECT id FROM people WHERE email = $1")
        .bind(email.to_lowercase())
        .fetch_optional(&mut *tx)
        .await?;
    let known: Option<(Uuid,)> = sqlx::query_as("SELECT id FROM studies WHERE id = $1")
        .bind(study)
        .fetch_optional(&mut *tx)
        .await?;
    let (Some((person,)), Some(_)) = (person, known) else {
        return Ok(false);
    };
    sqlx::query("INSERT INTO study_researchers (study_id, person_id) VALUES ($1, $2) ON CONFLICT DO NOTHING")
        .bind(study)
        .bind(person)
        .execute(&mut *tx)
        .await?;
    sqlx::query(
        "INSERT INTO audit (actor, action, entity, entity_id, detail) VALUES ($1, 'add_researcher', 'study', $2, $3)",
    )
    .bind(actor)
    .bind(study.to_string())
    .bind(serde_json::json!({ "person": person }))
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(true)
}

/// The person a login names, if any.
pub async fn by_email(pool: &PgPool, email: &str) -> Result<Option<Login>, sqlx::Error> {
    let row: Option<(i64, String, String, String, bool)> = sqlx::query_as(
        "SELECT id, name, role, password_hash, disabled_at IS NOT NULL FROM people WHERE email = $1",
    )
    .bind(email)
    .fetch_optional(pool)
    .await?;
    Ok(row.and_then(|(id, name, role, password_hash, disabled)| {
        Some(Login {
            id,
            name,
            role: Role::parse(&role)?,
            password_hash,
            disabled,
        })
    }))
}

/// Opens a session (the token's digest, its CSRF token) and audits the login.
pub async fn open_session(
    pool: &PgPool,
    person_id: i64,
    token_sha256: &str,
    csrf_token: &str,
    client: &str,
) -> Result<(), sqlx::Error> {
    let mut tx = pool.begin().await?;
    let expires = OffsetDateTime::now_utc() + SESSION_LIFETIME;
    sqlx::query(
        "INSERT INTO web_sessions (token_sha256, person_id, csrf_token, expires_at) VALUES ($1, $2, $3, $4)",
    )
    .bind(token_sha256)
    .bind(person_id)
    .bind(csrf_token)
    .bind(expires)
    .execute(&mut *tx)
    .await?;
    // Sessions past their time are of no use to anyone; a login is a fine moment to drop them.
    sqlx::query(
        "DELETE FROM web_sessions WHERE expires_at < now() OR last_seen_at < now() - $1::interval",
    )
    .bind(format!("{} seconds", SESSION_IDLE.whole_seconds()))
    .execute(&mut *tx)
    .await?;
    sqlx::query(
        "INSERT INTO audit (actor, action, entity, entity_id, detail) VALUES ($1, 'login', 'person', $2, $3)",
    )
    .bind(format!("person:{person_id}"))
    .bind(person_id.to_string())
    .bind(serde_json::json!({ "client": client }))
    .execute(&mut *tx)
    .await?;
    tx.commit().await
}

/// The live session with this token digest, touched; `None` when unknown, expired, idle too
/// long, or its person is disabled.
pub async fn session(pool: &PgPool, token_sha256: &str) -> Result<Option<Actor>, sqlx::Error> {
    let row: Option<(i64, String, String, String, String)> = sqlx::query_as(
        "UPDATE web_sessions s SET last_seen_at = now() FROM people p \
         WHERE s.token_sha256 = $1 AND p.id = s.person_id AND p.disabled_at IS NULL \
           AND s.expires_at > now() AND s.last_seen_at > now() - $2::interval \
         RETURNING p.id, p.email, p.name, p.role, s.csrf_token",
    )
    .bind(token_sha256)
    .bind(format!("{} seconds", SESSION_IDLE.whole_seconds()))
    .fetch_optional(pool)
    .await?;
    Ok(row.and_then(|(person_id, email, name, role, csrf_token)| {
        Some(Actor {
            person_id,
            email,
            name,
            role: Role::parse(&role)?,
            csrf_token,
        })
    }))
}

/// Ends a session (logout).
pub async fn end_session(pool: &PgPool, token_sha256: &str) -> Result<(), sqlx::Error> {
    sqlx::query("DELETE FROM web_sessions WHERE token_sha256 = $1")
        .bind(token_sha256)
        .execute(pool)
        .await?;
    Ok(())
}

/// Whether `actor` may read `study` (admins every study, researchers their own). A study they
/// may not read is answered as if it did not exist.
pub async fn can_read_study(
    pool: &PgPool,
    actor: &Actor,
    study: Uuid,
) -> Result<bool, sqlx::Error> {
    let (ok,): (bool,) = sqlx::query_as(
        "SELECT EXISTS (SELECT 1 FROM studies st WHERE st.id = $1 AND ($3 OR EXISTS \
           (SELECT 1 FROM study_researchers r WHERE r.study_id = st.id AND r.person_id = $2)))",
    )
    .bind(study)
    .bind(actor.person_id)
    .bind(actor.role == Role::Admin)
    .fetch_one(pool)
    .await?;
    Ok(ok)
}

/// The studies `actor` reads, by code.
pub async fn readable_studies(pool: &PgPool, actor: &Actor) -> Result<Vec<Uuid>, sqlx::Error> {
    let rows: Vec<(Uuid,)> = sqlx::query_as(
        "SELECT st.id FROM studies st WHERE $2 OR EXISTS \
           (SELECT 1 FROM study_researchers r WHERE r.study_id = st.id AND r.person_id = $1) \
         ORDER BY st.code",
    )
    .bind(actor.person_id)
    .bind(actor.role == Role::Admin)
    .fetch_all(pool)
    .await?;
    Ok(rows.into_iter().map(|(id,)| id).collect())
}
