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
    /// Security headers, the WebSocket origin rule, trusted proxies, the export stall limit.
    pub http: Arc<HttpConfig>,
    /// The federation outbox's delivery to central, if configured, and its figures.
    pub federation: Arc<FederationState>,
}

/// Whether the site delivers its federated studies' records to central, and how it goes.
#[derive(Default)]
pub struct FederationState {
    /// Central's hub id (`--central-hub`), when a delivery task runs.
    pub hub: Option<String>,
    pub stats: Arc<crate::link::FedStats>,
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

/// The HTTP edge's settings and its counters (used in `api/hardening.rs`).
#[derive(Debug, Default)]
pub struct HttpConfig {
    /// `Strict-Transport-Security` is sent only when cookies are `Secure` (HTTPS).
    pub hsts: bool,
    /// Origins beside the request's own that may open the live WebSocket (`https://host`).
    pub allowed_origins: Vec<String>,
    /// Peers whose `X-Forwarded-For` is believed.
    pub trusted_proxies: Vec<crate::domain::Cidr>,
    /// The `Content-Security-Policy` value.
    pub csp: String,
    /// Export bodies stop when their producer sends nothing for this long.
    pub export_stall: std::time::Duration,
    /// WebSocket handshakes refused for their `Origin`.
    pub origin_refused: std::sync::atomic::AtomicU64,
}
