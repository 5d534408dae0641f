//! Authentication (passwords, server-side sessions, CSRF, login rate limiting) and the one
//! place authorization is decided (`policy`). Hashing, tokens and the login limiter are the
//! `webauth` crate's, shared with central.

pub mod actor;
pub mod cache;
pub mod policy;

pub use actor::Actor;
pub use webauth::{limiter, password, token};

/// Name of the session cookie (HttpOnly, SameSite=Strict, Path=/).
pub const SESSION_COOKIE: &str = "nmt_session";
/// Header every state-changing request must carry, equal to the session's CSRF token.
pub const CSRF_HEADER: &str = "x-csrf-token";
