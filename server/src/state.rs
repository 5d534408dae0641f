//! The application state every handler can reach: pools and shared services, cheap to clone.

use crate::auth::cache::SessionCache;
use crate::auth::limiter::LoginLimiter;
use crate::auth::password::HashParams;
use crate::link::{DeviceLink, LiveHub, Presence, TrialCounters};
use axum::extract::FromRef;
use sqlx::SqlitePool;
use std::sync::Arc;
use std::time::Duration;

#[derive(Clone)]
pub struct AppState {
    pub db: SqlitePool,
    pub auth: Arc<AuthConfig>,
    pub limiter: Arc<LoginLimiter>,
    /// Recently resolved sessions (a bounded, 2-second cache in front of `auth_sessions`).
    pub sessions: Arc<SessionCache>,
    pub presence: Presence,
    pub link: Arc<dyn DeviceLink>,
    /// Live trace and event fan-out to WebSocket clients.
    pub live: LiveHub,
    /// Trials stored from zenoh, duplicates acknowledged, offers refused.
    pub trials: Arc<TrialCounters>,
    /// Bounds on a dataset upload and its analysis.
    pub datasets: crate::datasets::DatasetLimits,
}

/// How sessions and passwords are made.
#[derive(Debug, Clone)]
pub struct AuthConfig {
    pub session_ttl: Duration,
    /// A session unused this long ends (zero: never), beside its absolute `session_ttl`.
    pub session_idle: Duration,
    pub secure_cookies: bool,
    pub hash_params: HashParams,
}

impl AuthConfig {
    /// [`AuthConfig::session_idle`] in milliseconds, as the session lookup takes it.
    pub fn idle_ms(&self) -> i64 {
        i64::try_from(self.session_idle.as_millis()).unwrap_or(i64::MAX)
    }
}

impl FromRef<AppState> for Arc<AuthConfig> {
    fn from_ref(s: &AppState) -> Self {
        s.auth.clone()
    }
}

impl FromRef<AppState> for SqlitePool {
    fn from_ref(s: &AppState) -> Self {
        s.db.clone()
    }
}

impl FromRef<AppState> for Presence {
    fn from_ref(s: &AppState) -> Self {
        s.presence.clone()
    }
}

impl FromRef<AppState> for Arc<SessionCache> {
    fn from_ref(s: &AppState) -> Self {
        s.sessions.clone()
    }
}
