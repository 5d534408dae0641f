//! Parameter sets: named, versioned, immutable once used (a trigger refuses changes).

use crate::domain::Page;
use serde::Serialize;
use sqlx::{FromRow, SqliteConnection, SqlitePool};
use utoipa::ToSchema;

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ParameterSet {
    pub id: i64,
    pub name: String,
    pub version: i64,
    /// `name@version`, as gateways report it and trials record it.
    pub label: String,
    pub trainer: String,
    #[schema(value_type = Object)]
    pub params: serde_json::Value,
    pub description: Option<String>,
    /// Whether a trial used this set (it can then never change).
    pub in_use: bool,
}

#[derive(FromRow)]
struct Row {
    id: i64,
    name: String,
    version: i64,
    label: String,
    trainer: String,
    params_json: String,
    description: Option<String>,
    in_use: bool,
}

impl From<Row> for ParameterSet {
    fn from(r: Row) -> Self {
        ParameterSet {
            id: r.id,
            name: r.name,
            version: r.version,
            label: r.label,
            trainer: r.trainer,
            params: serde_json::from_str(&r.params_json).unwrap_or(serde_json::Value::Null),
            description: r.description,
            in_use: r.in_use,
        }
    }
}

const SELECT: &str = "SELECT p.id, p.name, p.version, p.label, p.trainer, p.params_json, p.description, \
     EXISTS (SELECT 1 FROM trials t WHERE t.parameter_set = p.label) AS in_use FROM parameter_sets p";

pub async fn list(
    pool: &SqlitePool,
    name: Option<&str>,
    page: Page,
) -> Result<Vec<ParameterSet>, sqlx::Error> {
    let rows: Vec<Row> = sqlx::query_as(&format!(
        "{SELECT} WHERE (?1 IS NULL OR p.name = ?1) ORDER BY p.name, p.version LIMIT ?2 OFFSET ?3"
    ))
    .bind(name)
    .bind(page.limit)
    .bind(page.offset)
    .fetch_all(pool)
    .await?;
    Ok(rows.into_iter().map(Into::into).collect())
}

pub async fn get(
    conn: &mut SqliteConnection,
    id: i64,
) -> Result<Option<ParameterSet>, sqlx::Error> {
    let row: Option<Row> = sqlx::query_as(&format!("{SELECT} WHERE p.id = ?"))
        .bind(id)
        .fetch_optional(conn)
        .await?;
    Ok(row.map(Into::into))
}

/// The parameters of the set a trial names (`name@version`), when the server knows it.
pub async fn params_of_label(
    pool: &SqlitePool,
    label: &str,
) -> Result<Option<serde_json::Value>, sqlx::Error> {
    let json: Option<String> =
        sqlx::query_scalar("SELECT params_json FROM parameter_sets WHERE label = ?")
            .bind(label)
            .fetch_optional(pool)
            .await?;
    Ok(json
        .and_then(|j| serde_json::from_str(&j).ok())
        .or_else(|| builtin_params(label)))
}

/// The gateways' built-in behaviour sets, the very files the gateway embeds: a trial
/// recorded under one of them is read by the server (outcome rules, technique thresholds)
/// against the values the gateway rendered and graded it with, not against the research's
/// defaults.
const BUILTIN_SETS: [&str; 4] = [
    include_str!("../../../gateway/params/ankle-day1.toml"),
    include_str!("../../../gateway/params/ankle-day2.toml"),
    include_str!("../../../gateway/params/ankle-kp18.toml"),
    include_str!("../../../gateway/params/arm-default.toml"),
];

/// The values of the built-in set `label` (`name@version`) as JSON tables, if it is one.
fn builtin_params(label: &str) -> Option<serde_json::Value> {
    BUILTIN_SETS.iter().find_map(|text| {
        let t: toml::Table = toml::from_str(text).ok()?;
        let name = t.get("name")?.as_str()?;
        let version = t.get("version")?.as_integer()?;
        if format!("{name}@{version}") != label {
            return None;
        }
        serde_json::to_value(&t).ok()
    })
}

/// Creates the next version of `name` (1 when new).
pub async fn create_version(
    conn: &mut SqliteConnection,
    name: &str,
    trainer: &str,
    params: &serde_json::Value,
    description: Option<&str>,
    actor_id: i64,
) -> Result<ParameterSet, sqlx::Error> {
    let version = next_version(conn, name).await?;
    insert(
        conn,
        NewSet {
            name,
            version,
            trainer,
            params,
            description,
            gateway_toml: None,
            source_dataset_id: None,
        },
        actor_id,
    )
    .await
}

/// The version a new set named `name` gets (1 when new); call inside the write transaction
/// that inserts it.
pub async fn next_version(conn: &mut SqliteConnection, name: &str) -> Result<i64, sqlx::Error> {
    sqlx::query_scalar("SELECT COALESCE(MAX(version), 0) + 1 FROM parameter_sets WHERE name = ?")
        .bind(name)
        .fetch_one(&mut *conn)
        .await
}

/// A set to store.
pub struct NewSet<'a> {
    pub name: &'a str,
    pub version: i64,
    pub trainer: &'a str,
    pub params: &'a serde_json::Value,
    pub description: Option<&'a str>,
    /// Its text in the gateway's parameter-file format, sent with the command that selects it.
    pub gateway_toml: Option<&'a str>,
    pub source_dataset_id: Option<i64>,
}

/// Stores `set` (its version from [`next_version`]) and audits it.
pub async fn insert(
    conn: &mut SqliteConnection,
    set: NewSet<'_>,
    actor_id: i64,
) -> Result<ParameterSet, sqlx::Error> {
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO parameter_sets (name, version, label, trainer, params_json, description, gateway_toml, source_dataset_id, created_by, created_at_ms) \
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(set.name)
    .bind(set.version)
    .bind(format!("{}@{}", set.name, set.version))
    .bind(set.trainer)
    .bind(set.params.to_string())
    .bind(set.description)
    .bind(set.gateway_toml)
    .bind(set.source_dataset_id)
    .bind(actor_id)
    .bind(crate::clock::now_ms())
    .fetch_one(&mut *conn)
    .await?;
    let stored = get(conn, id).await?.ok_or(sqlx::Error::RowNotFound)?;
    super::audit::record(
        conn,
        Some(actor_id),
        "create",
        "parameter_set",
        &id.to_string(),
        super::audit::NONE,
        Some(&stored),
    )
    .await?;
    Ok(stored)
}

/// The label and gateway text of the set `id` names (`name@version`, or `name`: its newest
/// version), when the server stores a text for it; `None` for the gateways' built-in sets.
pub async fn gateway_text(
    pool: &SqlitePool,
    id: &str,
) -> Result<Option<(String, String)>, sqlx::Error> {
    sqlx::query_as(
        "SELECT label, gateway_toml FROM parameter_sets \
         WHERE gateway_toml IS NOT NULL AND (label = ?1 OR name = ?1) ORDER BY version DESC LIMIT 1",
    )
    .bind(id)
    .fetch_optional(pool)
    .await
}

#[cfg(test)]
mod builtin_tests {
    use super::builtin_params;

    #[test]
    fn the_gateways_built_in_sets_are_known_by_label() {
        let day2 = builtin_params("ankle-day2@1").expect("ankle-day2@1");
        assert_eq!(day2["clonus"]["sustain_torque_nm"].as_f64(), Some(2.0));
        let arm = builtin_params("arm-default@4").expect("arm-default@4");
        assert!(arm["spasticity"]["velocity_gate_dps"].as_f64().is_some());
        assert!(
            builtin_params("arm-default@1").is_none(),
            "an older version is not this file"
        );
        assert!(builtin_params("nope@1").is_none());
    }
}
