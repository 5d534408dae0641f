//! Technique feedback on the server: the stored summary's `technique` list is recomputed from
//! the trial's own trace with the `technique` crate, the implementation the gateway uses, so a
//! trial from an older gateway (or one that sent none) gets the same feedback.

use protocol::{TechniqueMetric, TrialRecord};
use technique::{TechniqueError, Thresholds, evaluate};

/// Why a record's trace gives no technique feedback.
#[derive(Debug, thiserror::Error)]
pub enum FeedbackError {
    #[error(transparent)]
    Trace(#[from] protocol::TraceError),
    #[error(transparent)]
    Shape(#[from] TechniqueError),
}

/// The technique feedback of a record's trace.
pub fn of_record(r: &TrialRecord) -> Result<Vec<TechniqueMetric>, FeedbackError> {
    let trace = protocol::decode_trace(&r.trace_zstd)?;
    Ok(evaluate(&trace, r.condition, &Thresholds::SEED)?)
}

/// Replaces the record's technique list with the one computed from its trace. When that fails
/// the gateway's list is left as it came and the error says why (the ingest refuses a record
/// whose trace cannot be read at all).
pub fn recompute(r: &mut TrialRecord) -> Result<(), FeedbackError> {
    r.summary.technique = of_record(r)?;
    Ok(())
}
