//! A trial in the wire's terms, from what the rt loop produced: the full-rate trace
//! ([`TickSample`], [`TraceRecorder`]) and the summary with its technique feedback
//! ([`wire_summary`]). The link builds trial records from it and `sim` the `simulate`
//! summary, so both say the same thing about a trial.

use crate::rt::{Sample, TrialEnd};
use protocol::{ConditionId, SCHEMA_VERSION, TechniqueMetric, TraceColumns};

/// One tick's worth of what the link publishes and records.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickSample {
    pub tick: u64,
    pub angle_deg: f32,
    pub velocity_dps: f32,
    pub torque_desired_nm: f32,
    pub torque_user_nm: f32,
    pub torque_estimated_nm: f32,
    pub motor_current_a: f32,
    pub phase: u8,
    pub fsr_contact_mask: u8,
    pub inversion_deg: f32,
    pub tap_force_n: f32,
    pub tap_along_mm: f32,
    pub tap_across_mm: f32,
}

impl TickSample {
    /// The rt sample as the link publishes and records it (f32 columns).
    pub fn from_sample(s: &Sample) -> Self {
        TickSample {
            tick: s.tick,
            angle_deg: s.angle_deg as f32,
            velocity_dps: s.velocity_dps as f32,
            torque_desired_nm: s.torque_desired_nm as f32,
            torque_user_nm: s.torque_user_nm as f32,
            torque_estimated_nm: s.torque_estimated_nm as f32,
            motor_current_a: s.motor_current_a as f32,
            phase: s.phase.code(),
            fsr_contact_mask: s.fsr_contact_mask,
            inversion_deg: s.inversion_deg as f32,
            tap_force_n: s.tap_force_n as f32,
            tap_along_mm: s.tap_position_mm[0] as f32,
            tap_across_mm: s.tap_position_mm[1] as f32,
        }
    }
}

/// Records a trial's full-rate trace.
#[derive(Default)]
pub struct TraceRecorder {
    columns: TraceColumns,
}

impl TraceRecorder {
    pub fn new() -> Self {
        TraceRecorder {
            columns: TraceColumns {
                v: SCHEMA_VERSION,
                ..Default::default()
            },
        }
    }

    pub fn push(&mut self, s: &TickSample) {
        let c = &mut self.columns;
        c.tick.push(s.tick);
        c.angle_deg.push(s.angle_deg);
        c.velocity_dps.push(s.velocity_dps);
        c.torque_desired_nm.push(s.torque_desired_nm);
        c.torque_user_nm.push(s.torque_user_nm);
        c.torque_estimated_nm.push(s.torque_estimated_nm);
        c.motor_current_a.push(s.motor_current_a);
        c.phase.push(s.phase);
        c.fsr_contact_mask.push(s.fsr_contact_mask);
        c.inversion_deg.push(s.inversion_deg);
        c.tap_force_n.push(s.tap_force_n);
        c.tap_along_mm.push(s.tap_along_mm);
        c.tap_across_mm.push(s.tap_across_mm);
    }

    pub fn columns(&self) -> &TraceColumns {
        &self.columns
    }

    /// The trace as the trial record carries it: zstd-compressed CBOR.
    pub fn finish(self) -> (TraceColumns, Vec<u8>) {
        let zstd = protocol::encode_trace(&self.columns);
        (self.columns, zstd)
    }
}

/// The trace exactly as the link records it for a trial record (f32 columns).
pub fn trace_columns(samples: &[Sample]) -> TraceColumns {
    let mut r = TraceRecorder::new();
    for s in samples {
        r.push(&TickSample::from_sample(s));
    }
    r.columns
}

/// Technique feedback from the trial's full-rate trace: the `technique` crate, the one
/// implementation the server uses too. A trace it cannot grade (it never happens for a
/// recorded one) gives no feedback rather than failing the trial.
pub fn technique(
    condition: ConditionId,
    trace: &TraceColumns,
    thresholds: &technique::Thresholds,
) -> Vec<TechniqueMetric> {
    technique::evaluate(trace, condition, thresholds).unwrap_or_default()
}

/// The wire summary of an ended trial, with its technique list computed from the recorded
/// trace.
pub fn wire_summary(end: &TrialEnd, trace: &TraceColumns) -> protocol::TrialSummary {
    protocol::TrialSummary {
        technique: technique(end.condition, trace, &end.thresholds),
        ..end.summary.clone()
    }
}

/// A sample whose angle grows with its tick, for the tests of everything that batches or
/// records samples.
#[cfg(test)]
pub(crate) fn test_sample(tick: u64) -> TickSample {
    TickSample {
        tick,
        angle_deg: tick as f32 * 0.1,
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(tick: u64) -> TickSample {
        test_sample(tick)
    }

    #[test]
    fn traces_compress_and_decode_back() {
        let mut r = TraceRecorder::new();
        for t in 0..3000 {
            let mut s = sample(t);
            s.torque_user_nm = (t as f32 * 0.01).sin();
            r.push(&s);
        }
        let (cols, z) = r.finish();
        assert_eq!(cols.len(), 3000);
        assert_eq!(cols.tick_gaps(), 0);
        let back = protocol::decode_trace(&z).unwrap();
        assert_eq!(back, cols);
        assert!(
            z.len() < protocol::encode(&cols).len() / 2,
            "{} bytes",
            z.len()
        );
    }
}
