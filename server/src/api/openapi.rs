//! The OpenAPI document, generated from the handlers' annotations.

use axum::Json;
use utoipa::OpenApi;

#[derive(OpenApi)]
#[openapi(
    info(title = "Neurologic-exam trainer platform API", description = "Sites, users, cohorts, devices, sessions, trials, questionnaires, curriculum and studies. Errors are `{\"error\": {\"code\", \"message\", \"field\"}}`. Writes need the `X-CSRF-Token` header of the session."),
    paths(
        super::health::health,
        super::auth::login, super::auth::logout, super::auth::me, super::auth::accept_invite,
        super::devices::list,
    ),
    components(schemas(super::error::ErrorBody, super::error::ErrorDetail))
)]
pub struct ApiDoc;

#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "meta", responses((status = 200, description = "This document")))]
pub async fn document() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}
