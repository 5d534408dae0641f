//! The OpenAPI document, generated from the handlers' annotations.

use axum::Json;
use utoipa::OpenApi;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "Neurologic-exam trainer platform API",
        description = "Sites, users, cohorts, devices, sessions, trials, questionnaires, curriculum, studies, analytics and exports. Errors are `{\"error\": {\"code\", \"message\", \"field\"}}`. Writes need the `X-CSRF-Token` header of the session."
    ),
    paths(
        super::health::health,
        super::auth::login,
        super::auth::logout,
        super::auth::me,
        super::auth::accept_invite,
        super::auth::change_password,
        super::devices::list, super::devices::enrolments, super::devices::command, super::devices::command_by_id,
        super::sites::list, super::sites::get, super::sites::create,
        super::users::list, super::users::get, super::users::invite, super::users::update_me,
        super::users::change_account, super::users::revoke_sessions, super::users::reset_password,
        super::cohorts::list, super::cohorts::get, super::cohorts::create, super::cohorts::add_member, super::cohorts::remove_member,
        super::parameter_sets::list, super::parameter_sets::get, super::parameter_sets::create,
        super::sessions::list, super::sessions::get, super::sessions::create, super::sessions::next, super::sessions::judge, super::sessions::end,
        super::trials::list, super::trials::get, super::trials::trace,
        super::instruments::list, super::instruments::get, super::instruments::create, super::instruments::new_version, super::instruments::summary,
        super::instruments::submit, super::instruments::list_responses, super::instruments::get_response,
        super::curriculum::modules, super::curriculum::progress, super::curriculum::cohort_progress, super::curriculum::set_criterion,
        super::studies::list, super::studies::get, super::studies::create, super::studies::add_site, super::studies::add_researcher,
        super::studies::enrol, super::studies::withdraw, super::studies::sites, super::studies::participants,
        super::datasets::upload, super::datasets::list, super::datasets::get, super::datasets::series, super::datasets::create_parameter_set,
        super::audit::list,
        super::ingest::ingest,
        super::federation::status,
        super::analytics::classification, super::analytics::reflex, super::analytics::clonus,
        super::analytics::likert, super::analytics::ttest, super::analytics::learning_curves,
        super::exports::entity_csv, super::exports::study_csv, super::exports::trace_csv, super::exports::xapi,
        document,
    ),
    components(schemas(protocol::api::ErrorBody, protocol::api::ErrorDetail)),
    modifiers(&SessionCookie),
    security(("session_cookie" = []))
)]
pub struct ApiDoc;

#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "meta", responses((status = 200, description = "This document")))]
pub async fn document() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}

/// Declares the session cookie as the API's security scheme.
struct SessionCookie;

impl utoipa::Modify for SessionCookie {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{ApiKey, ApiKeyValue, SecurityScheme};
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "session_cookie",
            SecurityScheme::ApiKey(ApiKey::Cookie(ApiKeyValue::new(
                crate::auth::SESSION_COOKIE,
            ))),
        );
        components.add_security_scheme(
            "csrf_header",
            SecurityScheme::ApiKey(ApiKey::Header(ApiKeyValue::new("X-CSRF-Token"))),
        );
    }
}

#[cfg(test)]
mod tests {
    /// Every string the document lists as an allowed value, wherever it stands.
    fn enum_values(node: &serde_json::Value, out: &mut Vec<String>) {
        match node {
            serde_json::Value::Object(map) => {
                for (key, value) in map {
                    if key == "enum"
                        && let Some(values) = value.as_array()
                    {
                        out.extend(values.iter().filter_map(|v| v.as_str().map(str::to_owned)));
                    }
                    enum_values(value, out);
                }
            }
            serde_json::Value::Array(items) => items.iter().for_each(|v| enum_values(v, out)),
            _ => {}
        }
    }

    /// The document lists the words the server accepts (`"arm-classification"`), not the Rust
    /// variant names (`"ArmClassification"`): utoipa misses a `serde(rename)` whose string came
    /// through a macro as an opaque `literal`. `NMT_OPENAPI_DUMP=path` also writes the document
    /// to `path`, to compare two versions of it.
    #[test]
    fn the_document_lists_the_wire_words_of_every_vocabulary() {
        use utoipa::OpenApi;
        let doc = serde_json::to_value(super::ApiDoc::openapi()).unwrap();
        let mut values = Vec::new();
        enum_values(&doc, &mut values);
        for word in protocol::SessionMode::ALL
            .iter()
            .map(|m| m.as_str())
            .chain(protocol::TestProtocol::ALL.iter().map(|p| p.as_str()))
        {
            assert!(
                values.iter().any(|v| v == word),
                "`{word}` is not in the document"
            );
        }
        let variant_names: Vec<&String> = values
            .iter()
            .filter(|v| v.chars().any(|c| c.is_ascii_uppercase()))
            .collect();
        assert!(
            variant_names.is_empty(),
            "Rust names in the document: {variant_names:?}"
        );
        if let Ok(path) = std::env::var("NMT_OPENAPI_DUMP") {
            std::fs::write(path, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
        }
    }
}
