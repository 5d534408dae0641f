//! The HTTP edge: one module per resource, all routes assembled here.

pub mod analytics;
pub mod audit;
pub mod auth;
pub mod cohorts;
pub mod curriculum;
pub mod datasets;
pub mod devices;
pub mod error;
pub mod exports;
pub mod extract;
pub mod federation;
pub mod hardening;
pub mod health;
pub mod ingest;
pub mod instruments;
pub mod live;
pub mod middleware;
pub mod openapi;
pub mod parameter_sets;
pub mod sessions;
pub mod sites;
pub mod studies;
pub mod trials;
pub mod users;

use crate::state::AppState;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{StatusCode, Uri};
use axum::routing::{delete, get, patch, post, put};
use error::ApiError;
use std::path::Path;
use tower_http::services::{ServeDir, ServeFile};
use tower_http::trace::TraceLayer;

/// The whole application: `/api/…` and the web bundle with SPA fallback.
pub fn router(state: AppState, web_dir: &Path, max_body_bytes: usize) -> Router {
    let v1 = Router::new()
        .route("/auth/login", post(auth::login))
        .route("/auth/logout", post(auth::logout))
        .route("/auth/me", get(auth::me))
        .route("/auth/accept-invite", post(auth::accept_invite))
        .route("/auth/password", post(auth::change_password))
        .route("/sites", get(sites::list).post(sites::create))
        .route("/sites/{id}", get(sites::get))
        .route("/users", get(users::list).post(users::invite))
        .route("/users/me", patch(users::update_me))
        .route("/users/{id}", get(users::get))
        .route("/users/{id}/account", patch(users::change_account))
        .route("/users/{id}/sessions", delete(users::revoke_sessions))
        .route("/users/{id}/password-reset", post(users::reset_password))
        .route("/cohorts", get(cohorts::list).post(cohorts::create))
        .route("/cohorts/{id}", get(cohorts::get))
        .route("/cohorts/{id}/members", post(cohorts::add_member))
        .route(
            "/cohorts/{id}/members/{user_id}",
            delete(cohorts::remove_member),
        )
        .route(
            "/cohorts/{id}/curriculum/progress",
            get(curriculum::cohort_progress),
        )
        .route(
            "/cohorts/{id}/curriculum/criteria/{criterion}",
            put(curriculum::set_criterion),
        )
        .route("/devices", get(devices::list))
        .route("/devices/enrolments", get(devices::enrolments))
        .route("/devices/{site}/{device}/commands", post(devices::command))
        // The router needs one name per position: `{site}` here is the device id (the contract's
        // `/devices/{id}/live`), resolved within the actor's scope.
        .route("/devices/{site}/live", get(live::live))
        // Likewise `{site}` is the device id here (the contract's `/devices/{id}/commands`).
        .route("/devices/{site}/commands", post(devices::command_by_id))
        .route("/ingest", get(ingest::ingest))
        .route("/federation", get(federation::status))
        .route(
            "/parameter-sets",
            get(parameter_sets::list).post(parameter_sets::create),
        )
        .route("/parameter-sets/{id}", get(parameter_sets::get))
        .route("/sessions", get(sessions::list).post(sessions::create))
        .route("/sessions/{id}", get(sessions::get))
        .route("/sessions/{id}/next", post(sessions::next))
        .route("/sessions/{id}/judgments", post(sessions::judge))
        .route("/sessions/{id}/end", post(sessions::end))
        .route("/trials", get(trials::list))
        .route("/trials/{id}", get(trials::get))
        .route("/trials/{id}/trace", get(trials::trace))
        .route(
            "/instruments",
            get(instruments::list).post(instruments::create),
        )
        .route("/instruments/{id}", get(instruments::get))
        .route("/instruments/{id}/versions", post(instruments::new_version))
        .route("/instruments/{id}/summary", get(instruments::summary))
        .route(
            "/responses",
            get(instruments::list_responses).post(instruments::submit),
        )
        .route("/responses/{id}", get(instruments::get_response))
        .route("/curriculum", get(curriculum::modules))
        .route("/curriculum/progress", get(curriculum::progress))
        .route("/studies", get(studies::list).post(studies::create))
        .route("/studies/{id}", get(studies::get))
        .route(
            "/studies/{id}/sites",
            get(studies::sites).post(studies::add_site),
        )
        .route("/studies/{id}/researchers", post(studies::add_researcher))
        .route(
            "/studies/{id}/participants",
            get(studies::participants).post(studies::enrol),
        )
        .route("/studies/{id}/participants/me", delete(studies::withdraw))
        // A dataset upload is the one body allowed past the general limit.
        .route(
            "/studies/{id}/datasets",
            get(datasets::list)
                .post(datasets::upload)
                .layer(DefaultBodyLimit::max(crate::datasets::MAX_UPLOAD_BYTES)),
        )
        .route("/datasets/{id}", get(datasets::get))
        .route("/datasets/{id}/trials/{n}/series", get(datasets::series))
        .route(
            "/datasets/{id}/parameter-set",
            post(datasets::create_parameter_set),
        )
        .route("/audit", get(audit::list))
        .route("/analytics/classification", get(analytics::classification))
        .route("/analytics/reflex", get(analytics::reflex))
        .route("/analytics/clonus", get(analytics::clonus))
        .route("/analytics/likert", get(analytics::likert))
        .route("/analytics/ttest", get(analytics::ttest))
        .route(
            "/analytics/learning-curves",
            get(analytics::learning_curves),
        )
        .route("/exports/xapi.json", get(exports::xapi))
        .route("/exports/{file}", get(exports::entity_csv))
        .route("/exports/trials/{id}/trace.csv", get(exports::trace_csv))
        .route("/exports/studies/{id}/{file}", get(exports::study_csv))
        .route("/openapi.json", get(openapi::document));

    let api = Router::new()
        .route("/api/health", get(health::health))
        .nest("/api/v1", v1)
        .route("/api/v1", axum::routing::any(api_not_found))
        .route("/api/v1/{*rest}", axum::routing::any(api_not_found))
        .route("/api", axum::routing::any(api_not_found))
        .route("/api/{*rest}", axum::routing::any(api_not_found))
        .method_not_allowed_fallback(method_not_allowed)
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            middleware::resolve_actor,
        ))
        .layer(DefaultBodyLimit::max(max_body_bytes));

    let index = web_dir.join("index.html");
    let web = ServeDir::new(web_dir)
        .precompressed_gzip()
        .fallback(ServeFile::new(index).precompressed_gzip());

    api.fallback_service(web)
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            hardening::security_headers,
        ))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

async fn api_not_found(uri: Uri) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "not_found",
        format!("no API endpoint at {}", uri.path()),
    )
}

async fn method_not_allowed(uri: Uri) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        format!("{} does not take this method", uri.path()),
    )
}
