//! `GET /api/v1/federation`: the site's outbox to central (issue 16), for admins: how many
//! records wait, how many were delivered since the start, the dead letters with central's
//! reasons, and the last failure.

use super::error::ApiResult;
use crate::auth::Actor;
use crate::auth::policy::{Action, authorize};
use crate::state::AppState;
use axum::Json;
use axum::extract::State;
use protocol::api::{FedDeadLetter, FederationView};
use std::sync::atomic::Ordering;

/// Dead letters listed (the newest); `dead_letter_count` has them all.
const DEAD_LETTERS_SHOWN: i64 = 100;

#[utoipa::path(get, path = "/api/v1/federation", tag = "federation",
    responses((status = 200, body = FederationView), (status = 403, body = super::error::ErrorBody)))]
pub async fn status(
    State(state): State<AppState>,
    actor: Actor,
) -> ApiResult<Json<FederationView>> {
    authorize(&actor, Action::ReadFederation)?;
    let (depth, dead, letters) = crate::db::fed::status(&state.db, DEAD_LETTERS_SHOWN).await?;
    let stats = &state.federation.stats;
    Ok(Json(FederationView {
        delivering: state.federation.hub.is_some(),
        hub: state.federation.hub.clone(),
        outbox_depth: depth,
        delivered: stats.delivered.load(Ordering::Relaxed),
        failed_attempts: stats.failed_attempts.load(Ordering::Relaxed),
        last_error: stats.last_error(),
        dead_letters: letters
            .into_iter()
            .map(|d| FedDeadLetter {
                record_id: uuid::Uuid::parse_str(&d.record_id).unwrap_or_default(),
                kind: d.kind,
                study_id: d.study_id,
                reason: d.reason,
                buried_at: crate::clock::ms_to_rfc3339(d.buried_at_ms),
            })
            .collect(),
        dead_letter_count: dead,
    }))
}
