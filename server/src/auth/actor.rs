//! The typed actor: who is making this request. Resolved once per request by
//! `auth::middleware` from the session cookie; handlers take `Actor` as an argument, and a
//! request without a valid session never reaches a handler that needs one (401).

use crate::api::error::ApiError;
use crate::auth::policy::Scope;
use crate::domain::Role;
use axum::extract::FromRequestParts;
use axum::http::request::Parts;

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

impl Actor {
    /// The read scope this actor's queries run under.
    pub fn scope(&self) -> Scope {
        Scope {
            user_id: self.user_id,
            role: self.role,
            site_id: self.site_id,
        }
    }
}

impl<S: Send + Sync> FromRequestParts<S> for Actor {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        parts
            .extensions
            .get::<Actor>()
            .cloned()
            .ok_or_else(ApiError::unauthenticated)
    }
}
