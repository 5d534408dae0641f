//! The typed actor: who is making this request. Resolved once per request by
//! `api::middleware` from the session cookie; handlers take `Actor` as an argument, and a
//! request without a valid session never reaches a handler that needs one (401). The read scope
//! its queries run under is `Actor::scope` (in `db::Scope`).

use crate::domain::Role;

#[derive(Debug, Clone)]
pub struct Actor {
    pub user_id: i64,
    pub email: String,
    pub name: String,
    pub role: Role,
    pub site_id: i64,
    pub site_code: String,
    /// The session's CSRF token (returned by login and `me`, required on writes).
    pub csrf_token: String,
    /// SHA-256 of the session token (the `auth_sessions` key), for logout.
    pub session_digest: String,
}
