//! `--seed-demo`: the demo site (`demo`, or `--demo-site CODE`) and its four users (password
//! `demo`). Idempotent: users that
//! exist are left as they are.

use crate::auth::password::{self, HashParams};
use crate::db;
use crate::domain::{Email, Role};
use anyhow::Context;
use sqlx::SqlitePool;

pub const DEMO_SITE: &str = "demo";
pub const DEMO_PASSWORD: &str = "demo";

/// `(e-mail, name, role)` of the demo users.
pub const DEMO_USERS: &[(&str, &str, Role)] = &[
    ("student@demo.local", "Demo Student", Role::Student),
    ("instructor@demo.local", "Demo Instructor", Role::Instructor),
    ("researcher@demo.local", "Demo Researcher", Role::Researcher),
    ("admin@demo.local", "Demo Admin", Role::Admin),
];

pub async fn seed_demo(pool: &SqlitePool, params: HashParams, site: &str) -> anyhow::Result<()> {
    protocol::fed::record_key(site)
        .map_err(|e| anyhow::anyhow!("--demo-site `{site}` is not a site code: {e}"))?;
    let hash = password::hash(DEMO_PASSWORD.to_owned(), params).await?;
    let mut tx = db::begin_write(pool)
        .await
        .context("failed to begin the seeding transaction")?;
    let site_id = db::sites::ensure(&mut tx, site, None)
        .await
        .context("failed to seed the demo site")?;
    let name = if site == DEMO_SITE {
        "Demo site".to_owned()
    } else {
        format!("Demo site {site}")
    };
    db::sites::name_if_unnamed(&mut tx, site_id, &name)
        .await
        .context("failed to name the demo site")?;
    let mut ids = Vec::new();
    for (email, name, role) in DEMO_USERS {
        let email = Email::parse(email).map_err(|e| anyhow::anyhow!("bad demo e-mail: {e}"))?;
        let existing = db::users::id_by_email(&mut tx, &email).await?;
        let id = match existing {
            Some(id) => id,
            None => {
                db::users::create(
                    &mut tx,
                    &email,
                    name,
                    *role,
                    site_id,
                    Some(&hash),
                    &Default::default(),
                    None,
                    None,
                )
                .await
                .with_context(|| format!("failed to seed {email}"))?
                .id
            }
        };
        ids.push((*role, id));
    }
    // The demo instructor teaches a cohort with the demo student in it.
    let instructor = ids
        .iter()
        .find(|(r, _)| *r == Role::Instructor)
        .map(|x| x.1);
    let student = ids.iter().find(|(r, _)| *r == Role::Student).map(|x| x.1);
    if let (Some(instructor), Some(student)) = (instructor, student) {
        let now = crate::clock::now_ms();
        let cohort = db::cohorts::ensure(&mut tx, site_id, "Demo cohort", instructor, now)
            .await
            .context("failed to seed the demo cohort")?;
        db::cohorts::ensure_member(&mut tx, cohort, student, now)
            .await
            .context("failed to seed the demo cohort's member")?;
    }
    tx.commit()
        .await
        .context("failed to commit the demo seed")?;
    tracing::info!(
        site,
        users = DEMO_USERS.len(),
        "demo site seeded (password `demo`)"
    );
    Ok(())
}

/// `server admin create`: an administrator at `site` (created if new), with `password`.
pub async fn create_admin(
    pool: &SqlitePool,
    params: HashParams,
    email: &str,
    name: &str,
    site: &str,
    password: &crate::domain::NewPassword,
) -> anyhow::Result<db::users::User> {
    let email = Email::parse(email).map_err(|e| anyhow::anyhow!("e-mail: {}", e.0))?;
    crate::domain::SiteCode::parse(site).map_err(|e| anyhow::anyhow!("site: {}", e.0))?;
    let hash = password::hash(password.expose().to_owned(), params).await?;
    let mut tx = db::begin_write(pool).await?;
    if db::users::id_by_email(&mut tx, &email).await?.is_some() {
        anyhow::bail!("a user {email} exists already");
    }
    let site_id = db::sites::ensure(&mut tx, site, None).await?;
    let user = db::users::create(
        &mut tx,
        &email,
        name,
        Role::Admin,
        site_id,
        Some(&hash),
        &Default::default(),
        None,
        None,
    )
    .await
    .context("failed to create the administrator")?;
    tx.commit().await?;
    Ok(user)
}
