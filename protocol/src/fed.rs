//! Federation: the de-identified study records a site server sends the coordinating centre
//! (`central`), and central's answer.
//!
//! A site writes each record of a consenting participant of a federated study to its outbox
//! when the record is made, already de-identified (the study pseudonym, never a name, e-mail
//! or user id), under a new `record_id` (UUIDv7). A delivery task offers it as a zenoh query on
//! `nmt/fed/v1/{site}/record` whose payload is a `Sealed` [`FedRecord`] signed by the site's
//! server (`server.{site}`); central stores it idempotently by `record_id` and replies with a
//! `Sealed` [`FedAck`] carrying the offer's nonce. The site deletes the record from its outbox
//! only on `stored: true`, moves it to its dead letters on a `permanent` refusal, and offers it
//! again later otherwise. The same `record_id` offered again with the same content is
//! acknowledged again; with other content it is refused and the first kept.
//!
//! The body mirrors the site's study export (`participants`, `trials`, `judgments`,
//! `responses`, `sessions`), with exact times as ms since the Unix epoch, plus withdrawals.

use crate::condition::{ConditionId, TrainerKind};
use crate::keys::KeyError;
use crate::trial::TrialSummary;
use crate::vocab::{Configuration, Degree, JobTitle, Maneuver, SessionMode, TestProtocol};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use uuid::Uuid;

/// The prefix of the federation's key space, apart from the devices' `nmt/v1`: nothing of the
/// device key space needs to cross a site's uplink.
pub const PREFIX: &str = "nmt/fed/v1";

/// The leaf a site offers records on.
pub const RECORD: &str = "record";

/// The largest sealed offer central reads; larger payloads are refused unread (a trial's
/// compressed trace is a few hundred kB).
pub const MAX_OFFER_BYTES: usize = 8 * 1024 * 1024;

/// `nmt/fed/v1/{site}/record`.
pub fn record_key(site: &str) -> Result<String, KeyError> {
    crate::keys::DeviceKey::new(site, RECORD)?;
    Ok(format!("{PREFIX}/{site}/{RECORD}"))
}

/// The site of `nmt/fed/v1/{site}/record`, if `key` is one.
pub fn site_of_record_key(key: &str) -> Option<&str> {
    let site = key
        .strip_prefix(PREFIX)?
        .strip_prefix('/')?
        .strip_suffix(RECORD)?
        .strip_suffix('/')?;
    crate::keys::DeviceKey::new(site, RECORD).ok()?;
    Some(site)
}

/// One de-identified record of one participant of one study at one site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FedRecord {
    pub v: u32,
    /// Made at the site when the record entered its outbox (UUIDv7): what exactly-once
    /// delivery is counted by.
    pub record_id: Uuid,
    /// The site's code, as in the key the record travels on.
    pub site: String,
    /// The study's global id, the same at central and at every site.
    pub study: Uuid,
    /// The participant's study pseudonym (`S-` and 24 lowercase hex digits), as the site's
    /// study export writes it.
    pub participant: String,
    pub body: FedBody,
}

/// What the record is (CBOR: a map of one key, the kind, to the record's fields).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FedBody {
    Participant(FedParticipant),
    /// Boxed: a trial is several times the size of any other record.
    Trial(Box<FedTrial>),
    Judgment(FedJudgment),
    Response(FedResponse),
    Session(FedSession),
    Withdrawal(FedWithdrawal),
}

impl FedBody {
    /// The kind's name (`trial`, `withdrawal`, …), as central's ledger records it.
    pub fn kind(&self) -> &'static str {
        match self {
            FedBody::Participant(_) => "participant",
            FedBody::Trial(_) => "trial",
            FedBody::Judgment(_) => "judgment",
            FedBody::Response(_) => "response",
            FedBody::Session(_) => "session",
            FedBody::Withdrawal(_) => "withdrawal",
        }
    }
}

/// Consent and the research profile (the study export's `participants.csv`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FedParticipant {
    pub consent_version: String,
    pub consent_given_at_unix_ms: i64,
    pub job_title: Option<JobTitle>,
    pub degree: Option<Degree>,
    pub experience_years: Option<u8>,
    pub assessments_per_month: Option<u32>,
}

/// A stored trial with the site's reading of its trace (`trials.csv`, plus the trace).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FedTrial {
    /// The gateway's id of the trial (UUIDv7).
    pub trial_id: Uuid,
    /// The trainer's device code at its site (names a machine, not a person).
    pub device: String,
    pub trainer: TrainerKind,
    pub session_id: Option<Uuid>,
    pub mode: Option<SessionMode>,
    pub condition: ConditionId,
    /// `name@version`.
    pub parameter_set: String,
    pub jitter_pct: f64,
    pub jitter: BTreeMap<String, f64>,
    pub attempt: Option<u32>,
    pub configuration: Option<Configuration>,
    pub maneuver: Option<Maneuver>,
    pub started_at_unix_ms: i64,
    pub ended_at_unix_ms: Option<i64>,
    pub sample_count: u64,
    pub tick_gaps: u64,
    /// The site's summary, recomputed from the trace when the site stored the trial.
    pub summary: TrialSummary,
    /// The full-rate trace, as the site stores it (`cbor+zstd` of a `TraceColumns`).
    #[serde(with = "serde_bytes")]
    pub trace_zstd: Vec<u8>,
}

/// One item of a blind or classification test and its judgment (`judgments.csv`), sent once
/// the test has ended, so that no hidden condition leaves the site while a test is open.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FedJudgment {
    pub session_id: Uuid,
    pub protocol: Option<TestProtocol>,
    pub position: u32,
    pub condition: ConditionId,
    pub judgment: Option<ConditionId>,
    pub configuration: Option<Configuration>,
    pub trial_id: Option<Uuid>,
    pub presented_at_unix_ms: Option<i64>,
    pub judged_at_unix_ms: Option<i64>,
}

/// A questionnaire response with its answers (`responses.csv`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FedResponse {
    /// The client's id of the submission (unique at its site).
    pub submission_id: String,
    /// The instrument's code and version.
    pub instrument: String,
    pub instrument_version: u32,
    pub scale_min: i16,
    pub scale_max: i16,
    pub session_id: Option<Uuid>,
    pub configuration: Option<Configuration>,
    pub parameter_set: Option<String>,
    pub submitted_at_unix_ms: i64,
    pub answers: Vec<FedAnswer>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FedAnswer {
    /// The item's code within the instrument.
    pub item: String,
    /// Which condition or level the item is asked about, if any.
    pub item_group: Option<String>,
    pub score: i16,
}

/// A practice or test session, sent when it ends (`sessions.csv`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FedSession {
    pub session_id: Uuid,
    pub device: Option<String>,
    pub mode: SessionMode,
    pub protocol: Option<TestProtocol>,
    pub configuration: Option<Configuration>,
    pub started_at_unix_ms: i64,
    pub ended_at_unix_ms: Option<i64>,
}

/// The participant withdrew their consent at the site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FedWithdrawal {
    pub withdrawn_at_unix_ms: i64,
}

/// Central's answer to an offer, sealed by central with the offer's nonce.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FedAck {
    pub v: u32,
    pub record_id: Uuid,
    /// True once the record is durably stored (also when it was stored before).
    pub stored: bool,
    /// Why it was not stored (`stored == false`).
    pub reason: Option<String>,
    /// The refusal will not change on a retry: the site moves the record to its dead letters.
    pub permanent: bool,
}

/// Why a decoded record is not a record central can store.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct FedError {
    pub field: &'static str,
    pub reason: String,
}

fn bad(field: &'static str, reason: impl Into<String>) -> FedError {
    FedError {
        field,
        reason: reason.into(),
    }
}

/// Free text fields (codes, versions, parameter sets) are at most this long.
pub const MAX_TEXT: usize = 128;
/// A questionnaire has at most this many answers.
pub const MAX_ANSWERS: usize = 500;

fn text(field: &'static str, s: &str) -> Result<(), FedError> {
    if s.is_empty() || s.len() > MAX_TEXT || s.chars().any(char::is_control) {
        return Err(bad(
            field,
            format!("1–{MAX_TEXT} characters without control characters"),
        ));
    }
    Ok(())
}

fn chunk(field: &'static str, s: &str) -> Result<(), FedError> {
    crate::keys::DeviceKey::new(s, "x")
        .map(|_| ())
        .map_err(|e| bad(field, e.to_string()))
}

/// Whether `p` has the study pseudonym's form, `S-` and 24 lowercase hex digits.
pub fn is_pseudonym(p: &str) -> bool {
    p.strip_prefix("S-").is_some_and(|h| {
        h.len() == 24
            && h.bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    })
}

impl FedRecord {
    /// Checks what the types cannot: the site's and devices' codes, the pseudonym's form,
    /// text lengths, times that run forwards, scores within their scale.
    pub fn check(&self) -> Result<(), FedError> {
        chunk("site", &self.site)?;
        if !is_pseudonym(&self.participant) {
            return Err(bad(
                "participant",
                "not a study pseudonym (`S-` and 24 lowercase hex digits)",
            ));
        }
        let ordered = |field: &'static str, a: i64, b: Option<i64>| match b {
            Some(b) if b < a => Err(bad(field, "ends before it starts")),
            _ => Ok(()),
        };
        match &self.body {
            FedBody::Participant(p) => text("consent_version", &p.consent_version),
            FedBody::Trial(t) => {
                chunk("device", &t.device)?;
                text("parameter_set", &t.parameter_set)?;
                if t.condition.trainer() != t.trainer {
                    return Err(bad("condition", "not a condition of the trial's trainer"));
                }
                if !t.jitter_pct.is_finite() || t.jitter.values().any(|f| !f.is_finite()) {
                    return Err(bad("jitter", "not a finite number"));
                }
                for k in t.jitter.keys() {
                    text("jitter", k)?;
                }
                if t.trace_zstd.is_empty() {
                    return Err(bad("trace_zstd", "a trial carries its trace"));
                }
                ordered("ended_at_unix_ms", t.started_at_unix_ms, t.ended_at_unix_ms)
            }
            FedBody::Judgment(j) => {
                if j.position == 0 {
                    return Err(bad("position", "positions start at 1"));
                }
                Ok(())
            }
            FedBody::Response(r) => {
                text("submission_id", &r.submission_id)?;
                text("instrument", &r.instrument)?;
                if let Some(p) = &r.parameter_set {
                    text("parameter_set", p)?;
                }
                if r.scale_min >= r.scale_max {
                    return Err(bad("scale_max", "the scale is empty"));
                }
                if r.answers.is_empty() || r.answers.len() > MAX_ANSWERS {
                    return Err(bad("answers", format!("1–{MAX_ANSWERS} answers")));
                }
                for a in &r.answers {
                    text("item", &a.item)?;
                    if let Some(g) = &a.item_group {
                        text("item_group", g)?;
                    }
                    if !(r.scale_min..=r.scale_max).contains(&a.score) {
                        return Err(bad("score", "outside the instrument's scale"));
                    }
                }
                let mut items: Vec<&str> = r.answers.iter().map(|a| a.item.as_str()).collect();
                items.sort_unstable();
                if items.windows(2).any(|w| w[0] == w[1]) {
                    return Err(bad("answers", "an item is answered twice"));
                }
                Ok(())
            }
            FedBody::Session(s) => {
                if let Some(d) = &s.device {
                    chunk("device", d)?;
                }
                ordered("ended_at_unix_ms", s.started_at_unix_ms, s.ended_at_unix_ms)
            }
            FedBody::Withdrawal(_) => Ok(()),
        }
    }
}

/// A trial's outcome as the research reports it: the clonus state, else whether a reflex was
/// triggered (`reflex_triggered` / `no_reflex`); the site's trial table stores the same.
pub fn trial_outcome(summary: &TrialSummary) -> Option<&'static str> {
    summary.clonus_state.map(|c| c.as_str()).or_else(|| {
        summary
            .reflex_triggered
            .map(|t| if t { "reflex_triggered" } else { "no_reflex" })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{SCHEMA_VERSION, decode, encode};

    fn record(body: FedBody) -> FedRecord {
        FedRecord {
            v: SCHEMA_VERSION,
            record_id: Uuid::now_v7(),
            site: "site-a".into(),
            study: Uuid::now_v7(),
            participant: "S-0123456789abcdef01234567".into(),
            body,
        }
    }

    fn trial() -> FedTrial {
        FedTrial {
            trial_id: Uuid::now_v7(),
            device: "ankle-1".into(),
            trainer: TrainerKind::Ankle,
            session_id: None,
            mode: Some(SessionMode::Practice),
            condition: ConditionId::Clonus,
            parameter_set: "ankle-default@1".into(),
            jitter_pct: 0.0,
            jitter: BTreeMap::new(),
            attempt: None,
            configuration: Some(Configuration::Seated),
            maneuver: Some(Maneuver::FastDorsiflexHold),
            started_at_unix_ms: 1_800_000_000_000,
            ended_at_unix_ms: Some(1_800_000_005_000),
            sample_count: 5000,
            tick_gaps: 0,
            summary: TrialSummary::default(),
            trace_zstd: vec![1, 2, 3],
        }
    }

    #[test]
    fn keys_name_the_site_and_nothing_else() {
        assert_eq!(record_key("site-a").unwrap(), "nmt/fed/v1/site-a/record");
        assert_eq!(
            site_of_record_key("nmt/fed/v1/site-a/record"),
            Some("site-a")
        );
        for bad in [
            "nmt/fed/v1/*/record",
            "nmt/fed/v1/a/b/record",
            "nmt/v1/site-a/record",
            "nmt/fed/v1/site-a/recordx",
            "nmt/fed/v1//record",
        ] {
            assert_eq!(site_of_record_key(bad), None, "{bad}");
        }
        assert!(record_key("Site A").is_err());
    }

    #[test]
    fn records_round_trip_with_their_kind_as_the_key() {
        let r = record(FedBody::Trial(Box::new(trial())));
        let bytes = encode(&r);
        assert_eq!(decode::<FedRecord>(&bytes).unwrap(), r);
        let v: ciborium::Value = ciborium::from_reader(&bytes[..]).unwrap();
        let body = v
            .as_map()
            .unwrap()
            .iter()
            .find(|(k, _)| k.as_text() == Some("body"))
            .unwrap()
            .1
            .clone();
        assert_eq!(body.as_map().unwrap()[0].0.as_text(), Some("trial"));
        let w = record(FedBody::Withdrawal(FedWithdrawal {
            withdrawn_at_unix_ms: 5,
        }));
        assert_eq!(decode::<FedRecord>(&encode(&w)).unwrap(), w);
    }

    #[test]
    fn check_refuses_what_the_types_let_through() {
        assert_eq!(record(FedBody::Trial(Box::new(trial()))).check(), Ok(()));
        let mut r = record(FedBody::Trial(Box::new(trial())));
        r.participant = "alice@example.org".into();
        assert_eq!(r.check().unwrap_err().field, "participant");
        let mut t = trial();
        t.condition = ConditionId::Healthy;
        assert_eq!(
            record(FedBody::Trial(Box::new(t)))
                .check()
                .unwrap_err()
                .field,
            "condition"
        );
        let mut t = trial();
        t.ended_at_unix_ms = Some(0);
        assert!(record(FedBody::Trial(Box::new(t))).check().is_err());
        let resp = |score: i16, item: &str| FedResponse {
            submission_id: "sub-1".into(),
            instrument: "realism".into(),
            instrument_version: 1,
            scale_min: 1,
            scale_max: 5,
            session_id: None,
            configuration: None,
            parameter_set: None,
            submitted_at_unix_ms: 1,
            answers: vec![
                FedAnswer {
                    item: "q1".into(),
                    item_group: None,
                    score,
                },
                FedAnswer {
                    item: item.into(),
                    item_group: Some("lr-1".into()),
                    score: 3,
                },
            ],
        };
        assert_eq!(record(FedBody::Response(resp(5, "q2"))).check(), Ok(()));
        assert_eq!(
            record(FedBody::Response(resp(6, "q2")))
                .check()
                .unwrap_err()
                .field,
            "score"
        );
        assert_eq!(
            record(FedBody::Response(resp(2, "q1")))
                .check()
                .unwrap_err()
                .field,
            "answers"
        );
        let mut r = record(FedBody::Withdrawal(FedWithdrawal {
            withdrawn_at_unix_ms: 1,
        }));
        r.site = "a/b".into();
        assert_eq!(r.check().unwrap_err().field, "site");
    }

    #[test]
    fn pseudonyms_have_one_form() {
        assert!(is_pseudonym("S-0123456789abcdef01234567"));
        assert!(!is_pseudonym("S-0123456789ABCDEF01234567"));
        assert!(!is_pseudonym("S-0123"));
        assert!(!is_pseudonym("12"));
    }
}
