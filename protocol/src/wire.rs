//! Wire messages between gateways and servers (CBOR over zenoh) and the HTTP view of devices.
//!
//! Every zenoh payload is a CBOR map carrying `v` = [`SCHEMA_VERSION`]. Field names are the
//! same in CBOR and JSON, and every physical quantity says its unit in its name.

use crate::condition::{ConditionId, TrainerKind};
use serde::{Deserialize, Serialize, de::DeserializeOwned};
use uuid::Uuid;

/// The schema version written into the `v` field of every zenoh payload.
pub const SCHEMA_VERSION: u32 = 1;

/// Samples per trace frame: 20 ticks at 1 kHz, published at 50 Hz.
pub const SAMPLES_PER_FRAME: usize = 20;

/// A batch of consecutive full-rate samples from one device, column-wise.
/// Sample `i` of every column was taken at tick `first_tick + i`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceFrame {
    pub v: u32,
    pub device: String,
    /// The trial these samples belong to, if one is running.
    pub trial_id: Option<Uuid>,
    /// Tick number (1 ms each since the gateway's loop started) of the first sample.
    pub first_tick: u64,
    /// Wall-clock time (gateway clock, ns since the Unix epoch) of the first sample's tick, when
    /// the gateway knows it; sample `i` was taken 1 ms × `i` later. Lets a client align traces
    /// and measure how old a sample is when it arrives. Absent in frames of older gateways.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_tick_unix_ns: Option<u64>,
    pub angle_deg: Vec<f32>,
    pub velocity_dps: Vec<f32>,
    pub torque_desired_nm: Vec<f32>,
    pub torque_user_nm: Vec<f32>,
    pub torque_estimated_nm: Vec<f32>,
}

impl TraceFrame {
    pub fn len(&self) -> usize {
        self.angle_deg.len()
    }
    pub fn is_empty(&self) -> bool {
        self.angle_deg.is_empty()
    }
}

/// What happened on a device.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    TrialStarted,
    TrialEnded,
    ClonusTriggered,
    ClonusBeat,
    ClonusSustained,
    ValidTap,
    InvalidTap,
    Catch,
    Fault,
    FaultCleared,
    EStop,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    pub v: u32,
    pub device: String,
    pub tick: u64,
    pub kind: EventKind,
    pub trial_id: Option<Uuid>,
    /// Free text for people (the fault's cause, the beat count, ...).
    pub detail: Option<String>,
}

/// Answer of the `state` queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviceState {
    pub v: u32,
    pub site: String,
    pub device: String,
    pub trainer: TrainerKind,
    pub condition: ConditionId,
    pub parameter_set: String,
    /// Per-trial random variation of the model parameters, in percent (0 = none).
    pub jitter_pct: f32,
    pub trial_id: Option<Uuid>,
    pub estopped: bool,
    pub fault: Option<String>,
    pub tick: u64,
}

/// A command to a gateway, sent on its `cmd` queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Command {
    SelectCondition {
        condition: ConditionId,
        /// `name` or `name@version`; null: the trainer's default set.
        parameter_set: Option<String>,
        /// The named set's own text in the gateway's parameter-file format, when the set was
        /// made on the server (from a recording dataset, issue 20) and so is not built into
        /// the gateway. The server fills it from its store (a client's value is replaced);
        /// the gateway validates it with its own range checks and acts only when its
        /// `name@version` is the one asked for. Absent (older peers): the gateway's built-in
        /// set of that name, as before.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        parameter_set_toml: Option<String>,
    },
    StartTrial {
        /// Chosen by the caller so that retries are idempotent; the gateway makes one if absent.
        trial_id: Option<Uuid>,
        maneuver: Option<String>,
    },
    StopTrial,
    SetJitter {
        jitter_pct: f32,
    },
    EStop,
    ResetEStop,
}

/// The payload a command body carries on the wire: the command plus the schema version.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandEnvelope {
    pub v: u32,
    #[serde(flatten)]
    pub command: Command,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandReply {
    pub v: u32,
    pub ok: bool,
    /// Why a command was refused (`ok == false`).
    pub reason: Option<String>,
    pub trial_id: Option<Uuid>,
}

/// A device as the server's HTTP API shows it (`GET /api/v1/devices`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DeviceInfo {
    pub id: String,
    pub site: String,
    pub trainer: TrainerKind,
    pub online: bool,
    /// RFC 3339 time the device was last seen online, if ever.
    pub last_seen_at: Option<String>,
}

/// Why a payload could not be decoded. The server counts these per kind.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("not valid CBOR: {0}")]
    Malformed(String),
    #[error("schema version {found:?} where {SCHEMA_VERSION} was expected")]
    WrongVersion { found: Option<u64> },
    #[error("CBOR does not match the message's shape: {0}")]
    Shape(String),
}

impl DecodeError {
    /// A short stable name for counting and logging.
    pub fn kind(&self) -> &'static str {
        match self {
            DecodeError::Malformed(_) => "malformed",
            DecodeError::WrongVersion { .. } => "wrong_version",
            DecodeError::Shape(_) => "shape",
        }
    }
}

/// Encodes a message as CBOR.
pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    let mut out = Vec::with_capacity(256);
    // Writing into a Vec cannot fail, and our types always serialise.
    ciborium::into_writer(msg, &mut out).expect("CBOR encoding into a Vec never fails");
    out
}

/// The largest zenoh payload decoded (the bus refuses larger messages too).
pub const MAX_PAYLOAD_BYTES: usize = 16 * 1024 * 1024;

/// How deeply CBOR may nest: our messages nest three levels; a hostile payload of a million
/// nested arrays is refused before it can exhaust the stack.
pub const MAX_CBOR_DEPTH: usize = 16;

/// Decodes a CBOR message, checking its size, nesting and schema version first. Nothing is
/// built from a payload before those checks: the version is read without building a value
/// tree, then the message is decoded straight into its type.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    decode_within(bytes, MAX_PAYLOAD_BYTES)
}

/// [`decode`] with another size limit (a stored trace may be larger than a zenoh payload).
pub fn decode_within<T: DeserializeOwned>(
    bytes: &[u8],
    max_bytes: usize,
) -> Result<T, DecodeError> {
    if bytes.len() > max_bytes {
        return Err(DecodeError::Malformed(format!(
            "{} bytes is over the {max_bytes}-byte limit",
            bytes.len()
        )));
    }
    #[derive(Deserialize)]
    struct VersionOnly {
        #[serde(default)]
        v: Option<ciborium::Value>,
    }
    let classify = |e: ciborium::de::Error<std::io::Error>| match e {
        ciborium::de::Error::Semantic(_, msg) => DecodeError::Shape(msg),
        other => DecodeError::Malformed(other.to_string()),
    };
    let version = match ciborium::de::from_reader_with_recursion_limit::<VersionOnly, _>(
        bytes,
        MAX_CBOR_DEPTH,
    ) {
        Ok(head) => head
            .v
            .map(|v| v.as_integer().and_then(|i| u64::try_from(i).ok())),
        // Valid CBOR that is not a map has no version to read; anything else is not CBOR.
        Err(ciborium::de::Error::Semantic(..)) => {
            ciborium::de::from_reader_with_recursion_limit::<serde::de::IgnoredAny, _>(
                bytes,
                MAX_CBOR_DEPTH,
            )
            .map_err(|e| DecodeError::Malformed(e.to_string()))?;
            None
        }
        Err(e) => return Err(classify(e)),
    };
    match version {
        Some(Some(v)) if v == u64::from(SCHEMA_VERSION) => {}
        Some(found) => return Err(DecodeError::WrongVersion { found }),
        None => return Err(DecodeError::WrongVersion { found: None }),
    }
    ciborium::de::from_reader_with_recursion_limit(bytes, MAX_CBOR_DEPTH).map_err(classify)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> TraceFrame {
        TraceFrame {
            v: SCHEMA_VERSION,
            device: "arm-1".into(),
            trial_id: Some(Uuid::now_v7()),
            first_tick: 1000,
            first_tick_unix_ns: Some(1_765_000_000_000_000_000),
            angle_deg: vec![1.0; SAMPLES_PER_FRAME],
            velocity_dps: vec![2.0; SAMPLES_PER_FRAME],
            torque_desired_nm: vec![3.0; SAMPLES_PER_FRAME],
            torque_user_nm: vec![4.0; SAMPLES_PER_FRAME],
            torque_estimated_nm: vec![5.0; SAMPLES_PER_FRAME],
        }
    }

    #[test]
    fn frames_round_trip() {
        let f = frame();
        let back: TraceFrame = decode(&encode(&f)).unwrap();
        assert_eq!(back, f);
    }

    #[test]
    fn commands_round_trip_with_their_tag() {
        let c = CommandEnvelope {
            v: SCHEMA_VERSION,
            command: Command::SelectCondition {
                condition: ConditionId::SpBiceps(2),
                parameter_set: Some("arm-default@1".into()),
                parameter_set_toml: None,
            },
        };
        let back: CommandEnvelope = decode(&encode(&c)).unwrap();
        assert_eq!(back, c);
        let json = serde_json::to_value(&c).unwrap();
        assert_eq!(json["cmd"], "select_condition");
        assert_eq!(json["condition"], "sp-biceps-2");
        assert!(
            json.get("parameter_set_toml").is_none(),
            "absent, as older peers send it"
        );
    }

    /// A set's text rides along without breaking either side of an older peer: the old form
    /// decodes to `None`, and the new form, read as the old, loses only the text.
    #[test]
    fn select_condition_with_a_set_text_is_backwards_compatible() {
        let old = serde_json::json!({"v": 1, "cmd": "select_condition", "condition": "sp-biceps-2", "parameter_set": "pvrm-x@1"});
        let back: CommandEnvelope = serde_json::from_value(old).unwrap();
        assert!(matches!(
            back.command,
            Command::SelectCondition {
                parameter_set_toml: None,
                ..
            }
        ));
        #[derive(Deserialize)]
        #[serde(tag = "cmd", rename_all = "snake_case")]
        enum OldCommand {
            SelectCondition {
                condition: ConditionId,
                parameter_set: Option<String>,
            },
        }
        let new = CommandEnvelope {
            v: SCHEMA_VERSION,
            command: Command::SelectCondition {
                condition: ConditionId::SpBiceps(2),
                parameter_set: Some("pvrm-x@1".into()),
                parameter_set_toml: Some("name = \"pvrm-x\"\n".into()),
            },
        };
        #[derive(Deserialize)]
        struct OldEnvelope {
            #[allow(dead_code)]
            v: u32,
            #[serde(flatten)]
            command: OldCommand,
        }
        let OldCommand::SelectCondition {
            condition,
            parameter_set,
        } = decode::<OldEnvelope>(&encode(&new)).unwrap().command;
        assert_eq!(condition, ConditionId::SpBiceps(2));
        assert_eq!(parameter_set.as_deref(), Some("pvrm-x@1"));
    }

    #[test]
    fn deep_nesting_and_oversize_payloads_are_refused_before_building_anything() {
        // {"v": 1, "x": [[[[...]]]]} nested a million deep: 1 MB of 0x81 bytes.
        let mut deep = vec![0xa2, 0x61, b'v', 0x01, 0x61, b'x'];
        deep.extend(std::iter::repeat_n(0x81u8, 1_000_000));
        deep.push(0x00);
        assert_eq!(decode::<TraceFrame>(&deep).unwrap_err().kind(), "malformed");
        let big = vec![0u8; MAX_PAYLOAD_BYTES + 1];
        assert_eq!(decode::<TraceFrame>(&big).unwrap_err().kind(), "malformed");
    }

    #[test]
    fn bad_payloads_are_classified() {
        assert_eq!(
            decode::<TraceFrame>(&[0xff, 0x00, 0x13])
                .unwrap_err()
                .kind(),
            "malformed"
        );
        let mut f = frame();
        f.v = 99;
        assert_eq!(
            decode::<TraceFrame>(&encode(&f)).unwrap_err().kind(),
            "wrong_version"
        );
        let bytes = encode(&frame());
        assert_eq!(
            decode::<TraceFrame>(&bytes[..bytes.len() / 2])
                .unwrap_err()
                .kind(),
            "malformed"
        );
        let ev = Event {
            v: SCHEMA_VERSION,
            device: "d".into(),
            tick: 1,
            kind: EventKind::Catch,
            trial_id: None,
            detail: None,
        };
        assert_eq!(
            decode::<TraceFrame>(&encode(&ev)).unwrap_err().kind(),
            "shape"
        );
    }
}

/// One message of the live WebSocket (`GET /api/v1/devices/{id}/live`), sent as JSON text.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum LiveMessage {
    /// A batch of full-rate samples.
    Frame(TraceFrame),
    /// Something happened on the device.
    Event(Event),
    /// This client fell behind and `count` frames were dropped for it since the last notice.
    Lost { count: u64 },
    /// Frames and events are withheld from this client from now on, until a `resumed`
    /// message: a blind or classification test runs on the device and the trace would give
    /// its hidden condition away. `reason` is `blind_test`.
    Withheld { reason: String },
    /// The live stream continues after a `withheld` period.
    Resumed,
}

#[cfg(test)]
mod live_tests {
    use super::*;

    #[test]
    fn live_messages_are_tagged_json() {
        let m = LiveMessage::Lost { count: 3 };
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(json, r#"{"type":"lost","count":3}"#);
        let back: LiveMessage = serde_json::from_str(&json).unwrap();
        assert_eq!(back, m);
    }
}
