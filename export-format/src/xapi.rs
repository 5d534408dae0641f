//! xAPI 1.0.3 statements (pure): a trial becomes `attempted` (practice), or `passed` /
//! `failed` (a judged test item); a questionnaire answer becomes `answered`.
//!
//! - actor: an Agent identified by `account {homePage, name}` (the user id, or the study
//!   pseudonym for researchers) — never a name or an e-mail address;
//! - verbs: the ADL verb IRIs `http://adlnet.gov/expapi/verbs/{attempted,passed,failed,answered}`;
//! - object: one activity id per condition (`{home}/xapi/activities/conditions/{id}`), or per
//!   questionnaire item (`{home}/xapi/activities/instruments/{code}/v{version}/items/{item}`);
//! - result: `success` where the record decides it, `score` (judged items 0/1; answers the
//!   Likert score with its scale), `duration` as ISO 8601 (`PT1.234S`);
//! - context.registration: the practice session's UUID; timestamp: RFC 3339;
//! - id: derived from the record, so a re-export repeats it.

use protocol::ConditionId;
use serde_json::{Value, json};
use sha2::{Digest, Sha256};
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;

/// RFC 3339 of a time in milliseconds since the Unix epoch (the number itself if out of range).
pub fn ms_to_rfc3339(ms: i64) -> String {
    OffsetDateTime::from_unix_timestamp_nanos(i128::from(ms) * 1_000_000)
        .ok()
        .and_then(|t| t.format(&Rfc3339).ok())
        .unwrap_or_else(|| ms.to_string())
}

pub const ADL_VERBS: &str = "http://adlnet.gov/expapi/verbs/";

fn verb(name: &str) -> Value {
    json!({"id": format!("{ADL_VERBS}{name}"), "display": {"en-US": name}})
}

fn actor(home: &str, name: &str) -> Value {
    json!({"objectType": "Agent", "account": {"homePage": home, "name": name}})
}

/// ISO 8601 duration of a number of milliseconds (`PT12.345S`).
pub fn iso_duration(ms: i64) -> String {
    let ms = ms.max(0);
    let (s, frac) = (ms / 1000, ms % 1000);
    if frac == 0 {
        format!("PT{s}S")
    } else {
        format!("PT{s}.{frac:03}S")
    }
}

/// The statement id: a UUID with version-4 bits over the SHA-256 of a key (`trial:{id}`,
/// `answer:{response}:{item}`), so re-exporting gives the same ids (an LRS then recognises
/// duplicates) and strict validators that accept only RFC 4122 versions 1–5 accept it.
fn derived_id(key: &str) -> String {
    let digest = Sha256::digest(key.as_bytes());
    let mut bytes = [0_u8; 16];
    bytes.copy_from_slice(&digest[..16]);
    uuid::Builder::from_random_bytes(bytes)
        .into_uuid()
        .to_string()
}

fn registration(session_id: Option<&str>) -> Value {
    let mut ctx = json!({"platform": "nmt neurologic-exam trainer"});
    if let Some(s) = session_id.and_then(|s| uuid::Uuid::parse_str(s).ok()) {
        ctx["registration"] = json!(s.to_string());
    }
    ctx
}

/// A trial as the xAPI export reads it.
pub struct TrialFacts<'a> {
    pub participant: &'a str,
    pub trial_id: &'a str,
    pub session_id: Option<&'a str>,
    pub mode: Option<&'a str>,
    pub condition: &'a str,
    pub judgment: Option<&'a str>,
    pub outcome: Option<&'a str>,
    pub started_at_ms: i64,
    pub ended_at_ms: Option<i64>,
}

pub fn trial_statement(home: &str, t: &TrialFacts<'_>) -> Value {
    let label = t
        .condition
        .parse::<ConditionId>()
        .map(|c| c.label())
        .unwrap_or_else(|_| t.condition.to_owned());
    let judged_test = matches!(t.mode, Some("blind" | "classification")) && t.judgment.is_some();
    let mut result = serde_json::Map::new();
    let verb_name = if judged_test {
        let correct = t.judgment == Some(t.condition);
        result.insert("success".into(), json!(correct));
        result.insert(
            "score".into(),
            json!({"raw": u8::from(correct), "min": 0, "max": 1, "scaled": if correct { 1.0 } else { 0.0 }}),
        );
        if let Some(j) = t.judgment {
            result.insert("response".into(), json!(j));
        }
        if correct { "passed" } else { "failed" }
    } else {
        match t.outcome {
            Some("sustained" | "reflex_triggered") => {
                result.insert("success".into(), json!(true));
            }
            Some("no_clonus" | "unsustained" | "no_reflex") => {
                result.insert("success".into(), json!(false));
            }
            _ => {}
        }
        "attempted"
    };
    if let Some(end) = t.ended_at_ms {
        result.insert(
            "duration".into(),
            json!(iso_duration(end - t.started_at_ms)),
        );
    }
    let id = derived_id(&format!("trial:{}", t.trial_id));
    let mut s = json!({
        "id": id,
        "actor": actor(home, t.participant),
        "verb": verb(verb_name),
        "object": {
            "objectType": "Activity",
            "id": format!("{home}/xapi/activities/conditions/{}", t.condition),
            "definition": {
                "name": {"en-US": label},
                "type": "http://adlnet.gov/expapi/activities/simulation"
            }
        },
        "context": registration(t.session_id),
        "timestamp": ms_to_rfc3339(t.started_at_ms),
    });
    if !result.is_empty() {
        s["result"] = Value::Object(result);
    }
    s
}

/// A questionnaire answer as the xAPI export reads it.
pub struct AnswerFacts<'a> {
    pub participant: &'a str,
    /// What names this answer for good, for the statement id: a site's `{response}:{item}`
    /// ids, central's `{site}:{submission}:{item}`.
    pub answer_key: String,
    pub instrument: &'a str,
    pub version: i64,
    pub item: &'a str,
    pub prompt: &'a str,
    pub score: i64,
    pub scale_min: i64,
    pub scale_max: i64,
    pub session_id: Option<&'a str>,
    pub submitted_at_ms: i64,
}

pub fn answer_statement(home: &str, a: &AnswerFacts<'_>) -> Value {
    let span = (a.scale_max - a.scale_min).max(1) as f64;
    json!({
        "id": derived_id(&format!("answer:{}", a.answer_key)),
        "actor": actor(home, a.participant),
        "verb": verb("answered"),
        "object": {
            "objectType": "Activity",
            "id": format!("{home}/xapi/activities/instruments/{}/v{}/items/{}", a.instrument, a.version, a.item),
            "definition": {
                "name": {"en-US": a.prompt},
                "type": "http://adlnet.gov/expapi/activities/question"
            }
        },
        "result": {
            "response": a.score.to_string(),
            "score": {"raw": a.score, "min": a.scale_min, "max": a.scale_max,
                      "scaled": ((a.score - a.scale_min) as f64 / span).clamp(0.0, 1.0)}
        },
        "context": registration(a.session_id),
        "timestamp": ms_to_rfc3339(a.submitted_at_ms),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_are_iso_8601() {
        assert_eq!(iso_duration(0), "PT0S");
        assert_eq!(iso_duration(1234), "PT1.234S");
        assert_eq!(iso_duration(60_000), "PT60S");
        assert_eq!(iso_duration(-5), "PT0S");
    }

    #[test]
    fn judged_items_pass_or_fail() {
        let mut t = TrialFacts {
            participant: "7",
            trial_id: "0190a3c4-0000-7000-8000-000000000001",
            session_id: Some("0190a3c4-0000-7000-8000-000000000002"),
            mode: Some("classification"),
            condition: "lr-2",
            judgment: Some("lr-2"),
            outcome: None,
            started_at_ms: 1_700_000_000_000,
            ended_at_ms: Some(1_700_000_002_500),
        };
        let s = trial_statement("https://nmt.example", &t);
        assert_eq!(s["verb"]["id"], "http://adlnet.gov/expapi/verbs/passed");
        assert_eq!(s["result"]["success"], true);
        assert_eq!(s["result"]["duration"], "PT2.500S");
        assert_eq!(
            s["context"]["registration"],
            "0190a3c4-0000-7000-8000-000000000002"
        );
        assert_eq!(s["actor"]["account"]["name"], "7");
        t.judgment = Some("cr-2");
        assert_eq!(
            trial_statement("h", &t)["verb"]["id"],
            "http://adlnet.gov/expapi/verbs/failed"
        );
        t.mode = Some("practice");
        t.outcome = Some("sustained");
        let s = trial_statement("h", &t);
        assert_eq!(s["verb"]["id"], "http://adlnet.gov/expapi/verbs/attempted");
        assert_eq!(s["result"]["success"], true);
    }
}
