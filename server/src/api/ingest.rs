//! `GET /api/v1/ingest`: what the zenoh side received and dropped, for operators and tests.

use crate::api::error::ApiResult;
use crate::auth::Actor;
use crate::link::TraceStats;
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use std::sync::atomic::Ordering;

#[derive(Debug, serde::Serialize)]
pub struct IngestStats {
    pub malformed: u64,
    pub wrong_version: u64,
    pub shape: u64,
    pub bad_key: u64,
    pub mismatched: u64,
    /// Events and state replies refused because their seal did not verify.
    pub bad_seal: u64,
    pub dropped: u64,
    pub trials_stored: u64,
    pub trials_duplicate: u64,
    pub trials_refused: u64,
    /// Refused trial offers by reason (`bad_signature`, `not_enrolled`, `revoked`,
    /// `wrong_signer`, `not_sealed`, `conflicting_duplicate`, ...).
    pub trials_refused_by: std::collections::BTreeMap<&'static str, u64>,
    /// Stored trials whose device-sent summary disagreed with the server's reading of the
    /// trace, by field (`clonus_state`, `catch_angle_deg`, ...); the trace's reading is stored.
    pub trials_summary_corrected: std::collections::BTreeMap<&'static str, u64>,
    pub live_forwarded: u64,
    /// Live WebSocket handshakes refused for their `Origin`.
    pub live_origin_refused: u64,
    /// Trace frames, samples and lost ticks over all devices.
    pub trace_frames: u64,
    pub trace_samples: u64,
    pub trace_gap_ticks: u64,
    /// Per device (`site/device`).
    pub traces: Vec<DeviceTrace>,
}

#[derive(Debug, serde::Serialize)]
pub struct DeviceTrace {
    pub site: String,
    pub device: String,
    #[serde(flatten)]
    pub stats: TraceStats,
}

/// Any signed-in user may read the counters: they say nothing about people.
#[utoipa::path(get, path = "/api/v1/ingest", tag = "devices",
    description = "What the zenoh side received, stored and dropped, by cause; trace frames per device. Counters only: nothing about people or conditions.",
    responses((status = 200, description = "The counters (JSON object)", content_type = "application/json"),
              (status = 401, body = crate::api::error::ErrorBody)))]
pub async fn ingest(State(state): State<AppState>, _actor: Actor) -> ApiResult<Json<IngestStats>> {
    let c = &state.presence.counters;
    let get = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    let traces: Vec<DeviceTrace> = state
        .live
        .trace_stats()
        .into_iter()
        .map(|(k, stats)| DeviceTrace {
            site: k.site,
            device: k.device,
            stats,
        })
        .collect();
    Ok(Json(IngestStats {
        trace_frames: traces.iter().map(|t| t.stats.frames).sum(),
        trace_samples: traces.iter().map(|t| t.stats.samples).sum(),
        trace_gap_ticks: traces.iter().map(|t| t.stats.gap_ticks).sum(),
        traces,
        malformed: get(&c.malformed),
        wrong_version: get(&c.wrong_version),
        shape: get(&c.shape),
        bad_key: get(&c.bad_key),
        mismatched: get(&c.mismatched_state),
        bad_seal: get(&c.bad_seal),
        dropped: c.dropped(),
        trials_stored: get(&state.trials.stored),
        trials_duplicate: get(&state.trials.duplicates),
        trials_refused: get(&state.trials.refused),
        trials_refused_by: state.trials.refusals(),
        trials_summary_corrected: state.trials.corrections(),
        live_forwarded: get(&state.live.forwarded),
        live_origin_refused: get(&state.http.origin_refused),
    }))
}
