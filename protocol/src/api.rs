//! The JSON bodies of the server's REST API (`/api/v1/…`) as the web app reads and writes
//! them: paths, requests and responses. Plain serde types, wasm-compatible, so that the
//! dashboard never redefines a wire type. The server's OpenAPI document
//! (`GET /api/v1/openapi.json`) is the reference; its handlers keep their own structs
//! (they derive the OpenAPI schema), with the same field names as here.

use serde::{Deserialize, Serialize};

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
/// without its schema version). A refusal normally arrives as an error status instead.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CommandAck {
    pub ok: bool,
    #[serde(default)]
    pub trial_id: Option<String>,
    #[serde(default)]
    pub reason: Option<String>,
}

/// `{"error": {"code", "message", "field"}}`, the server's error body for every 4xx/5xx.
#[derive(Debug, Clone, Deserialize)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, Deserialize)]
pub struct ErrorDetail {
    pub code: String,
    pub message: String,
    #[serde(default)]
    pub field: Option<String>,
}

/// `POST /api/v1/auth/login`.
#[derive(Debug, Clone, Serialize)]
pub struct LoginRequest {
    pub email: String,
    pub password: String,
}

/// What a login response may carry besides the cookie: the CSRF token, at the top level or
/// beside the user.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct LoginResponse {
    #[serde(default)]
    pub csrf_token: Option<String>,
}

/// Who is logged in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Student,
    Instructor,
    Researcher,
    Admin,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Student => "student",
            Role::Instructor => "instructor",
            Role::Researcher => "researcher",
            Role::Admin => "admin",
        }
    }

    /// Instructors and admins run devices and see cohorts.
    pub fn teaches(self) -> bool {
        matches!(self, Role::Instructor | Role::Admin)
    }

    /// Researchers and admins see studies and exports.
    pub fn researches(self) -> bool {
        matches!(self, Role::Researcher | Role::Admin)
    }
}

/// `GET /api/v1/auth/me` (200), also the user part of the login response.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Me {
    pub id: i64,
    pub email: String,
    pub name: String,
    pub role: Role,
    /// The user's site: its code as a string, or an object with `code` and `name`.
    #[serde(default)]
    pub site: serde_json::Value,
    #[serde(default)]
    pub csrf_token: Option<String>,
}

impl Me {
    /// The site as people read it.
    pub fn site_label(&self) -> String {
        value_label(&self.site)
    }
}

/// Text for a JSON value that is a plain string or an object naming itself (`name`, `code`).
pub fn value_label(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Object(o) => ["name", "code", "id"]
            .iter()
            .find_map(|k| o.get(*k))
            .map(value_label)
            .unwrap_or_default(),
        serde_json::Value::Null => String::new(),
        other => other.to_string(),
    }
}

/// `POST /api/v1/sessions`: a practice session, or a blind / classification test.
#[derive(Debug, Clone, Serialize)]
pub struct CreateSession {
    /// The trainee; the server takes the logged-in user when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trainee_id: Option<i64>,
    /// Device code at the trainee's site.
    pub device: String,
    /// `practice`, `blind`, `disclosed` or `classification`.
    pub mode: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub configuration: Option<String>,
    /// `arm-classification`, `dtr-blind` or `clonus-induction`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub protocol: Option<String>,
}

/// A session as `GET/POST /api/v1/sessions…` return it (the fields the pages read).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct SessionView {
    pub id: String,
    /// Site code of the session's device.
    #[serde(default)]
    pub site: String,
    pub trainee_id: i64,
    #[serde(default)]
    pub device: Option<String>,
    pub mode: String,
    #[serde(default)]
    pub protocol: Option<String>,
    /// `open` or `ended`.
    pub status: String,
    #[serde(default)]
    pub started_at: Option<String>,
    #[serde(default)]
    pub items: Vec<ItemView>,
    /// The score, once a blind or classification test has ended.
    #[serde(default)]
    pub results: Option<TestResults>,
    /// Clonus induction: progress per configuration.
    #[serde(default)]
    pub clonus: Option<Vec<ClonusProgress>>,
}

/// The score of an ended blind or classification test.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TestResults {
    pub items: usize,
    pub judged: usize,
    pub correct: usize,
    /// Correct / items, in percent.
    pub agreement_pct: f64,
}

/// Clonus induction per configuration (seated, supine, ...).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ClonusProgress {
    pub configuration: String,
    pub attempts: usize,
    pub sustained: usize,
    /// 1-based attempt of the first sustained clonus.
    #[serde(default)]
    pub attempts_to_first_success: Option<usize>,
    pub done: bool,
}

/// `GET /api/v1/cohorts` (and `/cohorts/{id}`, which adds `member_ids`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CohortView {
    pub id: i64,
    pub name: String,
    pub instructor_id: i64,
    pub members: i64,
    #[serde(default)]
    pub member_ids: Vec<i64>,
}

/// `GET /api/v1/studies`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct StudyView {
    pub id: i64,
    pub code: String,
    pub title: String,
    pub sites: i64,
    pub participants: i64,
}

impl SessionView {
    pub fn is_open(&self) -> bool {
        self.status == "open"
    }
}

/// One item of a test; `condition` is null while it is hidden from the reader.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ItemView {
    pub position: i64,
    pub presented: bool,
    #[serde(default)]
    pub trial_id: Option<String>,
    #[serde(default)]
    pub judgment: Option<String>,
    #[serde(default)]
    pub condition: Option<String>,
    #[serde(default)]
    pub correct: Option<bool>,
    #[serde(default)]
    pub outcome: Option<String>,
}

/// `POST /api/v1/sessions/{id}/next`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Presented {
    pub position: i64,
    #[serde(default)]
    pub total: Option<i64>,
    pub trial_id: String,
}

/// `POST /api/v1/sessions/{id}/judgments`.
#[derive(Debug, Clone, Serialize)]
pub struct JudgmentRequest {
    pub position: i64,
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
    pub mode: Option<String>,
    /// Null while the condition is withheld from this reader (blind tests).
    #[serde(default)]
    pub condition: Option<String>,
    #[serde(default)]
    pub parameter_set: Option<String>,
    #[serde(default)]
    pub maneuver: Option<String>,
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
    pub trainer: String,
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
    pub protocol: Option<String>,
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
    fn me_reads_with_a_site_code_or_object() {
        let a: Me = serde_json::from_str(
            r#"{"id":1,"email":"s@demo.local","name":"Sam","role":"student","site":"demo","csrf_token":"t"}"#,
        )
        .unwrap();
        assert_eq!((a.role, a.site_label().as_str()), (Role::Student, "demo"));
        assert_eq!(a.csrf_token.as_deref(), Some("t"));
        let b: Me = serde_json::from_str(
            r#"{"id":2,"email":"i@demo.local","name":"Ida","role":"instructor","site":{"code":"demo","name":"Demo hospital"}}"#,
        )
        .unwrap();
        assert_eq!(b.site_label(), "Demo hospital");
        assert!(b.role.teaches() && !b.role.researches());
    }
}
