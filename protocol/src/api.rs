//! The JSON bodies of the server's REST API (`/api/v1/…`): paths, requests and responses.
//! The server serialises and reads these very types and the web app reads and writes them,
//! so a field cannot drift between the two. With the `openapi` feature (the server's) each
//! derives its OpenAPI schema; the server's document (`GET /api/v1/openapi.json`) is built
//! from them. A request the server parses into its own domain types (an e-mail address, a
//! password) arrives here as a string and is parsed by the server right after.

pub mod analytics;
pub mod central;
pub mod studies;

pub use analytics::*;
pub use studies::*;

use crate::{Configuration, Role, SessionMode, TestProtocol};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Percent-encodes one path segment or query value (device ids are plain, but user input
/// such as a search string may not be).
pub fn encode_component(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                out.push(b as char)
            }
            _ => out.push_str(&format!("%{b:02X}")),
        }
    }
    out
}

pub const LOGIN_PATH: &str = "/api/v1/auth/login";
pub const LOGOUT_PATH: &str = "/api/v1/auth/logout";
pub const ME_PATH: &str = "/api/v1/auth/me";
pub const DEVICES_PATH: &str = "/api/v1/devices";
pub const DEVICE_ENROLMENTS_PATH: &str = "/api/v1/devices/enrolments";

/// One row of `GET /api/v1/devices/enrolments` (administrators): which signing key speaks for
/// which device, current and past. Enrolment itself is `server device enroll` on the server's
/// machine, so a device's private keys never pass through a browser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DeviceEnrolment {
    pub site: String,
    pub device: String,
    /// Unknown for an enrolment made before trainers were recorded.
    pub trainer: Option<crate::TrainerKind>,
    /// The first 16 hex digits of the device's Ed25519 public key.
    pub key_fingerprint: String,
    pub enrolled_at: String,
    pub revoked_at: Option<String>,
    pub revoked_reason: Option<String>,
}
pub const SESSIONS_PATH: &str = "/api/v1/sessions";
pub const TRIALS_PATH: &str = "/api/v1/trials";

/// `POST /api/v1/devices/{site}/{device}/commands` takes a `crate::Command` and answers
/// with a [`CommandAck`]. Device codes are unique per site only, hence the site.
pub fn device_commands_path(site: &str, device: &str) -> String {
    format!(
        "/api/v1/devices/{}/{}/commands",
        encode_component(site),
        encode_component(device)
    )
}

/// The live WebSocket of a device (`crate::LiveMessage` JSON text messages):
/// `/api/v1/devices/{id}/live`, with `?site=` so that a reader who sees two sites' devices
/// of the same id gets the right one.
pub fn device_live_path(site: &str, device: &str) -> String {
    format!(
        "/api/v1/devices/{}/live?site={}",
        encode_component(device),
        encode_component(site)
    )
}

/// The server's answer to a command: the device's acknowledgement (`crate::CommandReply`
/// without its schema version). A refusal arrives as an error status instead.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CommandAck {
    pub ok: bool,
    pub trial_id: Option<String>,
}

/// `{"error": {"code", "message", "field"}}`, the server's error body for every 4xx/5xx.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ErrorDetail {
    /// A stable machine-readable code (`invalid_field`, `not_found`, `unauthenticated`, ...).
    pub code: String,
    /// A sentence for people.
    pub message: String,
    /// The request field at fault (a JSON path such as `answers[2].score`), if any.
    pub field: Option<String>,
}

/// `POST /api/v1/auth/login`. The server parses `email` as an e-mail address and
/// `password` as 1–1024 bytes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct LoginRequest {
    #[cfg_attr(feature = "openapi", schema(format = "email"))]
    pub email: String,
    #[cfg_attr(feature = "openapi", schema(format = Password))]
    pub password: String,
}

/// Who the session belongs to, and the CSRF token to send on writes: `GET /api/v1/auth/me`
/// and the body of a successful login.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Me {
    pub id: i64,
    pub email: String,
    pub name: String,
    pub role: Role,
    /// The user's site code.
    pub site: String,
    pub site_id: i64,
    /// Send this as `X-CSRF-Token` on every POST, PUT, PATCH and DELETE.
    pub csrf_token: String,
}

/// `POST /api/v1/auth/password`: a new password, with the current one. Every other session of
/// the user ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ChangePassword {
    pub current_password: String,
    /// At least 12 characters, not one of the most common passwords.
    pub new_password: String,
}

/// `PATCH /api/v1/users/{id}/account` (administrators): disable or re-enable a user, change
/// their role. Disabling ends all of the user's sessions; a role change ends them too (each
/// session carries its role).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct AccountChange {
    #[serde(default)]
    pub disabled: Option<bool>,
    #[serde(default)]
    pub role: Option<Role>,
}

/// The answer of `PATCH /api/v1/users/{id}/account` and `DELETE /api/v1/users/{id}/sessions`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct AccountState {
    pub user_id: i64,
    pub role: Role,
    pub disabled: bool,
    /// Sessions ended by this request.
    pub sessions_revoked: u64,
}

/// `POST /api/v1/sessions`: a practice session, or a blind / classification test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct CreateSession {
    /// The trainee (default: the actor).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trainee_id: Option<i64>,
    /// Device code at the trainee's site.
    pub device: String,
    pub mode: SessionMode,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub configuration: Option<Configuration>,
    /// Required for `blind` and `classification`; `clonus-induction` runs in `practice` or
    /// `disclosed` mode.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub protocol: Option<TestProtocol>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub study_id: Option<i64>,
    /// The behaviour set the session's trials run on, `name` or `name@version` (e.g.
    /// `ankle-day1@1`, the research's Day 1 clonus set); default: the trainer's own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parameter_set: Option<String>,
}

/// Whether a session still runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum SessionStatus {
    Open,
    Ended,
}

/// A session as `GET /api/v1/sessions` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Session {
    pub id: String,
    pub site_id: i64,
    /// Site code of the session's device.
    pub site: String,
    /// The trainee's user id; null for researchers, who read `participant` instead.
    pub trainee_id: Option<i64>,
    /// The trainee's study pseudonym, for researchers (null for everyone else).
    #[serde(default)]
    pub participant: Option<String>,
    pub instructor_id: Option<i64>,
    pub device_id: Option<i64>,
    /// Device code.
    pub device: Option<String>,
    pub study_id: Option<i64>,
    pub mode: SessionMode,
    pub configuration: Option<Configuration>,
    pub protocol: Option<TestProtocol>,
    /// The behaviour set asked for at creation; null: the trainer's default.
    #[serde(default)]
    pub parameter_set: Option<String>,
    pub status: SessionStatus,
    pub started_at_ms: i64,
    pub ended_at_ms: Option<i64>,
}

impl Session {
    pub fn is_open(&self) -> bool {
        self.status == SessionStatus::Open
    }
}

/// A session with its test items and, once it has ended, its score: `GET /api/v1/sessions/{id}`,
/// `POST /api/v1/sessions` and `POST /api/v1/sessions/{id}/end`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SessionView {
    #[serde(flatten)]
    #[cfg_attr(feature = "openapi", schema(inline))]
    pub session: Session,
    /// RFC 3339.
    pub started_at: String,
    /// The test's items; conditions are null while hidden from the reader.
    pub items: Vec<ItemView>,
    /// Blind/classification score, once the test has ended.
    pub results: Option<TestResults>,
    /// Clonus induction per configuration (not blind, so always shown).
    pub clonus: Option<Vec<ClonusProgress>>,
}

impl SessionView {
    pub fn is_open(&self) -> bool {
        self.session.is_open()
    }
}

/// The score of an ended blind or classification test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TestResults {
    pub items: usize,
    pub judged: usize,
    pub correct: usize,
    /// Correct / items, in percent (unanswered items count as wrong).
    pub agreement_pct: f64,
    /// Per true condition: how often each answer was given (`"none"` for no answer).
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub confusion: BTreeMap<String, BTreeMap<String, usize>>,
    /// Per behaviour (lead_pipe, cogwheel, ...): % of items whose answer had the right
    /// behaviour, severity aside.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub behavior_classified_pct: BTreeMap<String, f64>,
}

/// Clonus induction per configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ClonusProgress {
    pub configuration: Configuration,
    pub attempts: usize,
    pub sustained: usize,
    /// 1-based attempt of the first sustained clonus.
    pub attempts_to_first_success: Option<usize>,
    pub done: bool,
}

/// A cohort as `GET /api/v1/cohorts` lists it and `POST /api/v1/cohorts` creates it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Cohort {
    pub id: i64,
    pub site_id: i64,
    pub name: String,
    pub instructor_id: i64,
    /// How many trainees it has.
    pub members: i64,
}

/// `GET /api/v1/cohorts/{id}`: the cohort with its members.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CohortView {
    #[serde(flatten)]
    #[cfg_attr(feature = "openapi", schema(inline))]
    pub cohort: Cohort,
    pub member_ids: Vec<i64>,
}

/// `GET /api/v1/studies`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct StudyView {
    pub id: i64,
    /// The study's global id, the same at central and at every site.
    pub global_id: uuid::Uuid,
    /// Whether this site sends the study's consenting participants' records to central.
    pub federated: bool,
    pub code: String,
    pub title: String,
    pub sites: i64,
    pub participants: i64,
    /// Sample data, made at a demo's first start by simulated trainees on the simulated
    /// trainers: no real person took part.
    #[serde(default)]
    pub sample: bool,
}

/// `GET /api/v1/federation` (admins): the site's outbox to central.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FederationView {
    /// Whether a delivery task runs (`--central-hub` and `--central-key` given).
    pub delivering: bool,
    /// The hub whose seal (`central.{hub}`) acknowledges records, when delivering.
    pub hub: Option<String>,
    /// Records waiting for central's ack.
    pub outbox_depth: i64,
    /// Records central acknowledged as stored since the server started.
    pub delivered: u64,
    /// Offers that failed (no answer, a retryable refusal, an ack not sealed by central)
    /// since the server started.
    pub failed_attempts: u64,
    /// The last failure's words, if any since the server started.
    pub last_error: Option<String>,
    /// Records central refused for good, newest first (at most 100).
    pub dead_letters: Vec<FedDeadLetter>,
    /// How many there are in all.
    pub dead_letter_count: i64,
}

/// A record central refused for good, kept at the site with central's reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FedDeadLetter {
    pub record_id: uuid::Uuid,
    /// `trial`, `judgment`, `response`, `session`, `participant` or `withdrawal`.
    pub kind: String,
    pub study_id: i64,
    pub reason: String,
    /// RFC 3339.
    pub buried_at: String,
}

/// One item of a test; `condition` is null while it is hidden from the reader.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ItemView {
    pub position: i64,
    pub presented: bool,
    pub trial_id: Option<String>,
    pub configuration: Option<Configuration>,
    /// The condition id the trainee answered.
    pub judgment: Option<String>,
    /// Null while the test is open and the reader is the trainee.
    pub condition: Option<String>,
    pub correct: Option<bool>,
    pub outcome: Option<String>,
}

/// `POST /api/v1/sessions/{id}/next`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct NextRequest {
    /// Clonus induction only: the configuration of this attempt (default: the session's, or
    /// seated).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub configuration: Option<Configuration>,
    /// The maneuver a simulated trainer's virtual trainee performs in this trial (a person on
    /// hardware ignores it); it must be one for the protocol's trainer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub maneuver: Option<crate::Maneuver>,
}

/// The answer to `POST /api/v1/sessions/{id}/next`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Presented {
    pub position: i64,
    /// Items in the test (null for clonus induction, which runs until done).
    pub total: Option<i64>,
    /// The trial the device was told to start.
    pub trial_id: String,
}

/// `POST /api/v1/sessions/{id}/judgments`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct JudgmentRequest {
    pub position: i64,
    /// The condition the trainee believes they felt.
    #[cfg_attr(feature = "openapi", schema(value_type = String))]
    pub judgment: crate::ConditionId,
}

/// A stored trial as `GET /api/v1/trials` and `GET /api/v1/trials/{id}` return it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TrialView {
    pub id: String,
    pub device: String,
    pub site: String,
    #[serde(default)]
    pub session_id: Option<String>,
    #[serde(default)]
    pub trainee_id: Option<i64>,
    #[serde(default)]
    pub mode: Option<SessionMode>,
    /// Null while the condition is withheld from this reader (blind tests).
    #[serde(default)]
    pub condition: Option<String>,
    #[serde(default)]
    pub parameter_set: Option<String>,
    #[serde(default)]
    pub maneuver: Option<crate::Maneuver>,
    #[serde(default)]
    pub outcome: Option<String>,
    /// The gateway's `crate::TrialSummary`, as stored.
    #[serde(default)]
    pub metrics: Option<serde_json::Value>,
    #[serde(default)]
    pub judgment: Option<String>,
    pub started_at: String,
    #[serde(default)]
    pub ended_at: Option<String>,
    #[serde(default)]
    pub sample_count: i64,
    #[serde(default)]
    pub tick_gaps: i64,
    #[serde(default)]
    pub hidden: bool,
}

impl TrialView {
    /// The trial's summary with its technique feedback, when the server has it.
    pub fn summary(&self) -> Option<crate::TrialSummary> {
        self.metrics
            .as_ref()
            .and_then(|m| serde_json::from_value(m.clone()).ok())
    }

    /// The condition as people read it, or why it is not shown.
    pub fn condition_label(&self) -> String {
        match self.condition.as_deref() {
            Some(c) => c
                .parse::<crate::ConditionId>()
                .map(|c| c.label())
                .unwrap_or_else(|_| c.to_string()),
            None if self.hidden => "hidden until the test ends".into(),
            None => "unknown".into(),
        }
    }
}

pub const INSTRUMENTS_PATH: &str = "/api/v1/instruments";
pub const RESPONSES_PATH: &str = "/api/v1/responses";
pub const CURRICULUM_PATH: &str = "/api/v1/curriculum";
pub const PROGRESS_PATH: &str = "/api/v1/curriculum/progress";
pub const USERS_PATH: &str = "/api/v1/users";
pub const PARAMETER_SETS_PATH: &str = "/api/v1/parameter-sets";
pub const COHORTS_PATH: &str = "/api/v1/cohorts";
pub const STUDIES_PATH: &str = "/api/v1/studies";
pub const FEDERATION_PATH: &str = "/api/v1/federation";

/// A questionnaire as `GET /api/v1/instruments` lists it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct InstrumentRow {
    pub id: i64,
    pub code: String,
    pub version: i64,
    pub title: String,
    #[serde(default)]
    pub description: Option<String>,
    pub scale_min: i64,
    pub scale_max: i64,
}

/// `GET /api/v1/instruments/{id}`: the questionnaire with its items and scale labels.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Instrument {
    #[serde(flatten)]
    pub instrument: InstrumentRow,
    pub items: Vec<InstrumentItem>,
    #[serde(default)]
    pub scale_labels: Vec<ScaleLabel>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct InstrumentItem {
    pub id: i64,
    pub position: i64,
    pub code: String,
    pub prompt: String,
    #[serde(default)]
    pub item_group: Option<String>,
    pub required: bool,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ScaleLabel {
    pub value: i64,
    pub label: String,
}

/// `POST /api/v1/responses`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubmitResponse {
    /// Made once per filled-in form, so a retried submission is recognised as one.
    pub submission_id: String,
    pub instrument_id: i64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub session_id: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub configuration: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub parameter_set: Option<String>,
    pub answers: Vec<Answer>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Answer {
    /// The item's code.
    pub item: String,
    pub score: i64,
}

/// A stored response (`POST`/`GET /api/v1/responses`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ResponseView {
    pub id: i64,
    pub instrument_id: i64,
    pub submitted_at: String,
    #[serde(default)]
    pub answers: Vec<Answer>,
}

/// `GET /api/v1/instruments/{id}/summary`: per item, over the responses the reader may see.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ItemSummary {
    pub item: String,
    pub n: i64,
    #[serde(default)]
    pub mean: Option<f64>,
    #[serde(default)]
    pub sd: Option<f64>,
    #[serde(default)]
    pub se: Option<f64>,
}

/// `GET /api/v1/curriculum`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Curriculum {
    pub modules: Vec<Module>,
    pub criteria: Vec<Criterion>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Module {
    pub id: i64,
    pub code: String,
    pub title: String,
    pub trainer: crate::TrainerKind,
    pub position: i64,
    pub description: String,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Criterion {
    pub id: i64,
    pub module_id: i64,
    pub code: String,
    pub description: String,
    pub metric: String,
    #[serde(default)]
    pub protocol: Option<TestProtocol>,
    pub threshold: f64,
}

/// `GET /api/v1/curriculum/progress`: one row per mastery criterion.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Progress {
    pub criterion_id: i64,
    pub module: String,
    pub criterion: String,
    pub value: f64,
    pub threshold: f64,
    pub met: bool,
}

/// A user as `GET /api/v1/users` lists them.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct UserView {
    pub id: i64,
    pub email: String,
    pub name: String,
    pub role: Role,
    pub site: String,
    /// True until the user set a password through their invitation or reset link.
    #[serde(default)]
    pub pending_invitation: bool,
    /// True while an administrator has the account disabled.
    #[serde(default)]
    pub disabled: bool,
}

pub const ACCEPT_INVITE_PATH: &str = "/api/v1/auth/accept-invite";
pub const PASSWORD_PATH: &str = "/api/v1/auth/password";
pub const AUDIT_PATH: &str = "/api/v1/audit";

/// `PATCH` here with an [`AccountChange`].
pub fn user_account_path(user_id: i64) -> String {
    format!("{USERS_PATH}/{user_id}/account")
}

/// `DELETE` here ends every session of the user.
pub fn user_sessions_path(user_id: i64) -> String {
    format!("{USERS_PATH}/{user_id}/sessions")
}

/// `POST` here (administrators) answers an [`InvitationView`] with a one-time reset token.
pub fn user_password_reset_path(user_id: i64) -> String {
    format!("{USERS_PATH}/{user_id}/password-reset")
}

/// `DELETE` here removes the member.
pub fn cohort_member_path(cohort_id: i64, user_id: i64) -> String {
    format!("{COHORTS_PATH}/{cohort_id}/members/{user_id}")
}

/// `POST /api/v1/users` as the web app sends it (the server parses each field into its domain
/// type and names the one it refuses).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InviteRequest {
    pub email: String,
    pub name: String,
    pub role: Role,
}

/// The answer of `POST /api/v1/users` and `POST /api/v1/users/{id}/password-reset`: the token
/// is shown once and never stored in the clear.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct InvitationView {
    pub user: UserView,
    pub invite_token: String,
    pub expires_at: String,
}

/// `POST /api/v1/auth/accept-invite`: an invitation's or a reset's token and the new password
/// (the server's policy: at least 12 characters, not a common password).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AcceptInviteRequest {
    pub token: String,
    pub password: String,
}

/// `POST /api/v1/cohorts`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CreateCohortRequest {
    pub name: String,
    /// Required when an administrator creates it; an instructor's own by default.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub instructor_id: Option<i64>,
}

/// `POST /api/v1/cohorts/{id}/members`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AddMemberRequest {
    pub user_id: i64,
}

/// One row of `GET /api/v1/audit` (newest first).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct AuditEntryView {
    pub id: i64,
    pub at_ms: i64,
    pub actor_id: Option<i64>,
    pub action: String,
    pub entity: String,
    pub entity_id: String,
    pub before_json: Option<String>,
    pub after_json: Option<String>,
}

/// `GET /api/v1/parameter-sets`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ParameterSetView {
    pub id: i64,
    pub label: String,
    pub trainer: crate::TrainerKind,
    #[serde(default)]
    pub description: Option<String>,
}

/// `GET|HEAD /api/v1/exports/…`: streamed exports (no `Content-Length`). Every response
/// carries [`TOTAL_ROWS_HEADER`]; `HEAD` or `?count_only=true` answer with the count only.
pub const EXPORTS_PATH: &str = "/api/v1/exports";

/// The header giving the rows an export's body holds: CSV records after the header line, or
/// xAPI statements.
pub const TOTAL_ROWS_HEADER: &str = "X-Total-Rows";

/// The files of a study's de-identified export, as `GET /api/v1/exports/studies/{id}/{file}`
/// names them (the server answers 404 naming the same list for any other name).
pub const STUDY_EXPORT_FILES: &[&str] = &[
    "participants.csv",
    "trials.csv",
    "judgments.csv",
    "responses.csv",
    "sessions.csv",
];

/// The xAPI statements export (a JSON array, one statement per line).
pub const XAPI_EXPORT_FILE: &str = "xapi.json";

/// `GET /api/v1/exports/studies/{id}/{file}`.
pub fn study_export_path(study_id: i64, file: &str) -> String {
    format!(
        "{EXPORTS_PATH}/studies/{study_id}/{}",
        encode_component(file)
    )
}

/// `GET /api/v1/exports/xapi.json?study={id}`: the xAPI statements of one study's consenting
/// participants, named by the reader's pseudonyms.
pub fn study_xapi_path(study_id: i64) -> String {
    format!("{EXPORTS_PATH}/{XAPI_EXPORT_FILE}?study={study_id}")
}

/// The answer of an export asked with `?count_only=true`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExportCount {
    pub rows: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn me_reads_as_the_server_writes_it() {
        let me: Me = serde_json::from_str(
            r#"{"id":1,"email":"s@demo.local","name":"Sam","role":"student","site":"demo","site_id":1,"csrf_token":"t"}"#,
        )
        .unwrap();
        assert_eq!((me.role, me.site.as_str()), (Role::Student, "demo"));
        assert_eq!(me.csrf_token, "t");
    }

    #[test]
    fn a_session_view_flattens_its_session() {
        let v = SessionView {
            session: Session {
                id: "s1".into(),
                site_id: 1,
                site: "demo".into(),
                trainee_id: Some(3),
                participant: None,
                instructor_id: None,
                device_id: Some(2),
                device: Some("ankle-1".into()),
                study_id: None,
                mode: SessionMode::Practice,
                configuration: Some(Configuration::Seated),
                protocol: Some(TestProtocol::ClonusInduction),
                parameter_set: Some("ankle-day1@1".into()),
                status: SessionStatus::Open,
                started_at_ms: 0,
                ended_at_ms: None,
            },
            started_at: "1970-01-01T00:00:00Z".into(),
            items: vec![],
            results: None,
            clonus: None,
        };
        let json = serde_json::to_value(&v).unwrap();
        assert_eq!(json["mode"], "practice");
        assert_eq!(json["protocol"], "clonus-induction");
        assert_eq!(json["status"], "open");
        assert_eq!(serde_json::from_value::<SessionView>(json).unwrap(), v);
    }
}

// ---- pvrm datasets (issue 20) ----

/// `POST` a zip of a recording dataset (raw `application/zip` body, `?file_name=`) to a
/// study; `GET` lists the study's datasets.
pub fn study_datasets_path(study_id: i64) -> String {
    format!("/api/v1/studies/{study_id}/datasets")
}

/// `GET` one dataset: its state and, once done, its result tables.
pub fn dataset_path(id: i64) -> String {
    format!("/api/v1/datasets/{id}")
}

/// `GET` the plotting series of the dataset's trial `n` (its index in the trial table).
pub fn dataset_series_path(id: i64, n: usize) -> String {
    format!("/api/v1/datasets/{id}/trials/{n}/series")
}

/// `POST` a [`CreateDatasetParameterSet`]: the next version of the named set, made from the
/// dataset's per-level result.
pub fn dataset_parameter_set_path(id: i64) -> String {
    format!("/api/v1/datasets/{id}/parameter-set")
}

/// Where a dataset's analysis is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum DatasetStatus {
    Queued,
    Running,
    Done,
    Failed,
}

impl DatasetStatus {
    pub const ALL: [DatasetStatus; 4] = [
        DatasetStatus::Queued,
        DatasetStatus::Running,
        DatasetStatus::Done,
        DatasetStatus::Failed,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            DatasetStatus::Queued => "queued",
            DatasetStatus::Running => "running",
            DatasetStatus::Done => "done",
            DatasetStatus::Failed => "failed",
        }
    }

    /// The status of its word (the table's CHECK holds it to these).
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.as_str() == s)
    }

    /// Whether the analysis has ended (done or failed).
    pub fn is_final(self) -> bool {
        matches!(self, DatasetStatus::Done | DatasetStatus::Failed)
    }
}

/// A dataset as listed: who sent what, and how far its analysis is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DatasetSummary {
    pub id: i64,
    pub study_id: i64,
    pub uploaded_by: i64,
    pub file_name: String,
    /// The library's SHA-256 over the dataset's files, hex.
    pub dataset_sha256: String,
    /// The zip's size.
    pub size_bytes: i64,
    pub status: DatasetStatus,
    /// Subjects analysed so far, of `progress_total`.
    pub progress_done: i64,
    pub progress_total: i64,
    /// Why the analysis failed (time limit, configuration), when it did.
    pub error: Option<String>,
    pub created_at_ms: i64,
    pub finished_at_ms: Option<i64>,
}

/// A dataset and, once its analysis is done, the result tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DatasetView {
    pub dataset: DatasetSummary,
    pub result: Option<DatasetResult>,
}

/// The analysis's tables: every stretch trial with its decision, per subject, per MAS level
/// with the research's values beside.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DatasetResult {
    pub trials: Vec<DatasetTrialRow>,
    pub subjects: Vec<DatasetSubjectRow>,
    pub levels: Vec<DatasetLevelRow>,
}

/// One stretch trial (MVIC trials are not listed). Numbers a trial did not yield are null.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DatasetTrialRow {
    /// Its index here, the `n` of its series' path.
    pub n: usize,
    pub subject: String,
    pub trial: String,
    /// `biceps` or `triceps` (the stretched muscle); null for a slow trial.
    pub muscle: Option<String>,
    pub mas: Option<u8>,
    pub included: bool,
    /// The library's rule that dropped the trial (`little_catch`, `voluntary_contraction`, …).
    pub rule: Option<String>,
    pub reason: Option<String>,
    pub peak_velocity_dps: Option<f64>,
    pub catch_angle_deg: Option<f64>,
    pub h_nm_per_rad_s: Option<f64>,
    pub q: Option<f64>,
    /// Whether a plotting series is stored for it.
    pub has_series: bool,
}

/// One subject's muscle group: means over its included trials.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DatasetSubjectRow {
    pub subject: String,
    pub muscle: String,
    pub mas: u8,
    pub n_trials: usize,
    pub catch_angle_deg: Option<f64>,
    pub h_nm_per_rad_s: Option<f64>,
    pub q: Option<f64>,
}

/// One MAS level: mean ± SD over the subject × muscle means, and the research's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DatasetLevelRow {
    pub mas: u8,
    pub n_subjects: usize,
    pub n_trials: usize,
    pub catch_angle_deg: MeanSd,
    pub h_nm_per_rad_s: MeanSd,
    pub q: MeanSd,
    /// The research's pooled values (§4.2B(5)) at this level, when it has them.
    pub research_catch_angle_deg: Option<MeanSd>,
    pub research_h: Option<MeanSd>,
    pub research_q: Option<MeanSd>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MeanSd {
    pub mean: Option<f64>,
    pub sd: Option<f64>,
}

/// A stretch trial's series for a plot, on one time axis (100 Hz), from the library.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DatasetTrialSeries {
    pub n: usize,
    pub subject: String,
    pub trial: String,
    pub t_s: Vec<f64>,
    /// θE: 180° is a straight arm.
    pub elbow_angle_deg: Vec<f64>,
    pub elbow_velocity_dps: Vec<f64>,
    /// (5.3) the muscle's torque, positive toward flexion.
    pub torque_muscle_nm: Vec<f64>,
    /// The stretched muscle's sEMG envelope at the same times, when the trial has one.
    pub emg_envelope_mv: Option<Vec<f64>>,
    /// The catch (peak stretch speed, where the catch angle is read), s on `t_s`.
    pub catch_time_s: Option<f64>,
    /// Where the torque has fallen 10 % of the catch amplitude, s on `t_s`.
    pub release_time_s: Option<f64>,
}

/// `POST /api/v1/datasets/{id}/parameter-set`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct CreateDatasetParameterSet {
    /// The set's name (1–40 characters, no `@`); a new version when it exists.
    pub name: String,
}
