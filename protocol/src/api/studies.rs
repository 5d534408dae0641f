//! A study's sites and participants as its pages show them: enrolment and consent per site,
//! and the participants' consent records. A researcher reads participants by pseudonym only
//! (`user_id` and `name` are null for them); an administrator or instructor, who enrols people,
//! also sees whom a pseudonym belongs to; a participant sees only their own row.

use serde::{Deserialize, Serialize};

/// `GET /api/v1/studies/{id}/sites` (and `POST` adds one).
pub fn study_sites_path(study_id: i64) -> String {
    format!("/api/v1/studies/{study_id}/sites")
}

/// `GET /api/v1/studies/{id}/participants` (and `POST` enrols one).
pub fn study_participants_path(study_id: i64) -> String {
    format!("/api/v1/studies/{study_id}/participants")
}

/// `POST /api/v1/studies/{id}/researchers`.
pub fn study_researchers_path(study_id: i64) -> String {
    format!("/api/v1/studies/{study_id}/researchers")
}

/// `DELETE`: the caller withdraws their own consent.
pub fn study_withdraw_path(study_id: i64) -> String {
    format!("/api/v1/studies/{study_id}/participants/me")
}

/// `POST /api/v1/studies`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CreateStudyRequest {
    /// The protocol's code (unique), e.g. `clonus-2026`.
    pub code: String,
    pub title: String,
    /// Sample data (the demo's simulated trainees): labelled in the web app, never federated.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub sample: bool,
    /// The study's global id when central knows it already (a multi-site study); the site
    /// makes one otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub global_id: Option<uuid::Uuid>,
    /// Whether the site sends its consenting participants' records to central (default:
    /// whether `global_id` is given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub federated: Option<bool>,
}

/// `POST /api/v1/studies/{id}/sites`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AddSiteRequest {
    pub site_id: i64,
}

/// `POST /api/v1/studies/{id}/researchers`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AddResearcherRequest {
    pub user_id: i64,
}

/// `POST /api/v1/studies/{id}/participants`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnrolRequest {
    /// Default: the caller (self-enrolment with consent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub user_id: Option<i64>,
    /// The consent form's version the participant agreed to.
    pub consent_version: String,
}

/// The answer of an enrolment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnrolmentView {
    pub study_id: i64,
    pub pseudonym: String,
    pub consent_version: String,
    pub consent_given_at: String,
}

/// One site of a study with its enrolment and consent counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct StudySiteView {
    pub site_id: i64,
    pub code: String,
    pub name: String,
    /// Whether this is the study's lead site (the one it was created at).
    pub lead: bool,
    /// Participants enrolled at this site, consenting or not.
    pub enrolled: i64,
    /// Of them, those whose consent is current.
    pub consenting: i64,
    /// Of them, those who withdrew.
    pub withdrawn: i64,
}

/// One participant's enrolment and consent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct StudyParticipantView {
    pub pseudonym: String,
    /// The participant's site code.
    pub site: String,
    pub consent_version: String,
    /// RFC 3339.
    pub consent_given_at: String,
    /// RFC 3339; null while consent is current.
    pub withdrawn_at: Option<String>,
    /// Null for researchers, who read participants by pseudonym only.
    pub user_id: Option<i64>,
    /// Null for researchers.
    pub name: Option<String>,
}

impl StudyParticipantView {
    pub fn consenting(&self) -> bool {
        self.withdrawn_at.is_none()
    }
}

pub const SITES_PATH: &str = "/api/v1/sites";

/// `GET /api/v1/sites`: a site as a list shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SiteView {
    pub id: i64,
    pub code: String,
    pub name: String,
}
