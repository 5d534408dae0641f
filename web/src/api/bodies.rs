//! HTTP bodies the dashboard reads and writes that `protocol` does not hold (yet).
//!
//! These are plain JSON shapes of the server's REST API, not zenoh wire messages; each is
//! meant to move into `protocol` once the server uses the same struct, so that the two
//! programs cannot drift apart. Until then the server's OpenAPI document is the reference
//! and the field names here follow it.

use serde::{Deserialize, Serialize};

pub const LOGIN_PATH: &str = "/api/v1/auth/login";
pub const LOGOUT_PATH: &str = "/api/v1/auth/logout";
pub const ME_PATH: &str = "/api/v1/auth/me";
pub const DEVICES_PATH: &str = "/api/v1/devices";

/// `{"error": {"code", "message", "field"}}`, the server's error body for every 4xx/5xx.
#[derive(Debug, Clone, Deserialize)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, Deserialize)]
pub struct ErrorDetail {
    pub code: String,
    pub message: String,
    #[serde(default)]
    pub field: Option<String>,
}

/// `POST /api/v1/auth/login`.
#[derive(Debug, Clone, Serialize)]
pub struct LoginRequest {
    pub email: String,
    pub password: String,
}

/// What a login response may carry besides the cookie: the CSRF token, at the top level or
/// beside the user.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct LoginResponse {
    #[serde(default)]
    pub csrf_token: Option<String>,
}

/// Who is logged in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Student,
    Instructor,
    Researcher,
    Admin,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Student => "student",
            Role::Instructor => "instructor",
            Role::Researcher => "researcher",
            Role::Admin => "admin",
        }
    }

    /// Instructors and admins run devices and see cohorts.
    pub fn teaches(self) -> bool {
        matches!(self, Role::Instructor | Role::Admin)
    }

    /// Researchers and admins see studies and exports.
    pub fn researches(self) -> bool {
        matches!(self, Role::Researcher | Role::Admin)
    }
}

/// `GET /api/v1/auth/me` (200), also the user part of the login response.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Me {
    pub id: i64,
    pub email: String,
    pub name: String,
    pub role: Role,
    /// The user's site: its code as a string, or an object with `code` and `name`.
    #[serde(default)]
    pub site: serde_json::Value,
    #[serde(default)]
    pub csrf_token: Option<String>,
}

impl Me {
    /// The site as people read it.
    pub fn site_label(&self) -> String {
        value_label(&self.site)
    }
}

/// Text for a JSON value that is a plain string or an object naming itself (`name`, `code`).
pub fn value_label(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Object(o) => ["name", "code", "id"]
            .iter()
            .find_map(|k| o.get(*k))
            .map(value_label)
            .unwrap_or_default(),
        serde_json::Value::Null => String::new(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn me_reads_with_a_site_code_or_object() {
        let a: Me = serde_json::from_str(
            r#"{"id":1,"email":"s@demo.local","name":"Sam","role":"student","site":"demo","csrf_token":"t"}"#,
        )
        .unwrap();
        assert_eq!((a.role, a.site_label().as_str()), (Role::Student, "demo"));
        assert_eq!(a.csrf_token.as_deref(), Some("t"));
        let b: Me = serde_json::from_str(
            r#"{"id":2,"email":"i@demo.local","name":"Ida","role":"instructor","site":{"code":"demo","name":"Demo hospital"}}"#,
        )
        .unwrap();
        assert_eq!(b.site_label(), "Demo hospital");
        assert!(b.role.teaches() && !b.role.researches());
    }
}
