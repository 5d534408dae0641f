//! Types shared by the gateway, the server and the web app.
//!
//! Everything here is plain data: no tokio, no zenoh, no I/O, so the crate compiles to wasm.
//! Wire messages are encoded as CBOR maps with a schema version field `v` (see
//! `protocol/README.md`); HTTP bodies use the same types through serde_json.

pub mod api;
pub mod condition;
pub mod fed;
pub mod keys;
pub mod sealed;
mod trace_codec;
pub mod trial;
pub mod vocab;
pub mod wire;

pub use condition::{Behavior, ConditionId, ParseConditionError, TrainerKind};
pub use sealed::Sealed;
pub use trace_codec::{MAX_TRACE_BYTES, TRACE_ENCODING, TraceError};
#[cfg(feature = "codec")]
pub use trace_codec::{decode_stored_trace, decode_trace, encode_trace};
pub use trial::*;
pub use vocab::{
    ClonusState, Configuration, Degree, JobTitle, Maneuver, Phase, Role, SessionMode, TestProtocol,
    UnknownValue,
};
pub use wire::*;
