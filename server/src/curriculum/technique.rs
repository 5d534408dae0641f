//! Technique feedback on the server: the stored summary's `technique` list is recomputed from
//! the trial's own trace with `protocol::technique`, the implementation the gateway uses, so a
//! trial from an older gateway (or one that sent none) gets the same feedback.

use protocol::technique::{TechniqueError, Thresholds, evaluate};
use protocol::{TechniqueMetric, TraceColumns, TrialRecord};

#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("the trace is not a zstd frame: {0}")]
    Zstd(#[from] std::io::Error),
    #[error("the trace is not CBOR of trace columns: {0}")]
    Cbor(#[from] protocol::DecodeError),
    #[error(transparent)]
    Shape(#[from] TechniqueError),
}

/// Decodes a trial record's `trace_zstd`.
pub fn decode_trace(zstd_bytes: &[u8]) -> Result<TraceColumns, TraceError> {
    let cbor = zstd::decode_all(zstd_bytes)?;
    Ok(protocol::decode(&cbor)?)
}

/// The technique feedback of a record's trace.
pub fn of_record(r: &TrialRecord) -> Result<Vec<TechniqueMetric>, TraceError> {
    let trace = decode_trace(&r.trace_zstd)?;
    Ok(evaluate(&trace, r.condition, &Thresholds::SEED)?)
}

/// Replaces the record's technique list with the one computed from its trace. A trace that
/// cannot be read leaves the gateway's list as it came (the record is still stored: the
/// trace is kept for inspection) and returns why.
pub fn recompute(r: &mut TrialRecord) -> Result<(), TraceError> {
    r.summary.technique = of_record(r)?;
    Ok(())
}
