//! Authentication (passwords, server-side sessions, CSRF, login rate limiting) and the one
//! place authorization is decided (`policy`).

pub mod actor;
pub mod cache;
pub mod limiter;
pub mod password;
pub mod policy;
pub mod token;

pub use actor::Actor;

/// Name of the session cookie (HttpOnly, SameSite=Strict, Path=/).
pub const SESSION_COOKIE: &str = "nmt_session";
/// Header every state-changing request must carry, equal to the session's CSRF token.
pub const CSRF_HEADER: &str = "x-csrf-token";
