//! Trial records: what a gateway delivers to the server, exactly once, when a trial ends.
//!
//! A gateway makes the `trial_id` (UUIDv7) when the trial starts, writes the finished record
//! to its local spool, then offers it with a zenoh query on `nmt/v1/{site}/{device}/trial`
//! (the record is the query's payload). The server stores it idempotently and replies with a
//! [`TrialAck`]; only then does the gateway delete it from the spool.

use crate::condition::{ConditionId, TrainerKind};
use crate::vocab::{ClonusState, Maneuver};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use uuid::Uuid;

/// One finished trial with its summary and its full-rate trace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    pub v: u32,
    pub trial_id: Uuid,
    pub site: String,
    pub device: String,
    pub trainer: TrainerKind,
    pub condition: ConditionId,
    /// The named, versioned parameter set that produced the trial (`name@version`).
    pub parameter_set: String,
    /// Requested per-trial variation, in percent.
    pub jitter_pct: f32,
    /// The multiplier actually applied to each jittered parameter (1.0 = unchanged).
    pub jitter: BTreeMap<String, f64>,
    /// The virtual trainee's maneuver, when a simulated trainee ran the trial.
    pub maneuver: Option<Maneuver>,
    /// Wall-clock start, RFC 3339 UTC.
    pub started_at: String,
    pub first_tick: u64,
    pub last_tick: u64,
    /// Samples in the trace.
    pub sample_count: u64,
    /// Ticks between `first_tick` and `last_tick` with no sample.
    pub tick_gaps: u64,
    pub summary: TrialSummary,
    /// The full-rate trace: zstd-compressed CBOR of a [`TraceColumns`].
    #[serde(with = "serde_bytes")]
    pub trace_zstd: Vec<u8>,
}

/// The contract's summary fields; `None` where they do not apply to the condition.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrialSummary {
    pub rmse_nm: Option<f64>,
    pub max_abs_torque_nm: Option<f64>,
    pub clonus_state: Option<ClonusState>,
    pub clonus_beats: Option<u32>,
    pub clonus_frequency_hz: Option<f64>,
    pub reflex_triggered: Option<bool>,
    pub reflex_peak_torque_nm: Option<f64>,
    pub reflex_peak_time_ms: Option<f64>,
    pub reflex_duration_ms: Option<f64>,
    pub catch_angle_deg: Option<f64>,
    pub technique: Vec<TechniqueMetric>,
}

/// One item of technique feedback.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TechniqueMetric {
    pub metric: String,
    pub value: f64,
    pub threshold: f64,
    pub unit: String,
    pub ok: bool,
    /// Plain-language advice for the trainee.
    pub hint: String,
}

/// A trace at rest: one column per signal, sample `i` taken at tick `first_tick + ticks[i]`
/// offsets are implied by `ticks`, which lets gaps show.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TraceColumns {
    pub v: u32,
    /// Absolute tick of each sample (1 ms each), strictly increasing.
    pub tick: Vec<u64>,
    pub angle_deg: Vec<f32>,
    pub velocity_dps: Vec<f32>,
    pub torque_desired_nm: Vec<f32>,
    pub torque_user_nm: Vec<f32>,
    pub torque_estimated_nm: Vec<f32>,
    pub motor_current_a: Vec<f32>,
    /// The behaviour model's phase per sample (model-specific small integers).
    pub phase: Vec<u8>,
    /// Ankle: bit `i` set when plantar FSR `i` (of 8) was above the contact threshold.
    /// Added after v1 shipped: empty when an older gateway recorded the trace.
    #[serde(default)]
    pub fsr_contact_mask: Vec<u8>,
    /// Ankle: inversion/eversion angle, inversion negative (empty from older gateways).
    #[serde(default)]
    pub inversion_deg: Vec<f32>,
    /// Ankle: calibrated, unfiltered tendon load-cell force (empty from older gateways).
    #[serde(default)]
    pub tap_force_n: Vec<f32>,
    /// Ankle: where the hammer is relative to the sweet spot's centre, along the tendon, mm.
    #[serde(default)]
    pub tap_along_mm: Vec<f32>,
    /// Ankle: the same, across the tendon, mm.
    #[serde(default)]
    pub tap_across_mm: Vec<f32>,
}

impl TraceColumns {
    pub fn len(&self) -> usize {
        self.tick.len()
    }
    pub fn is_empty(&self) -> bool {
        self.tick.is_empty()
    }
    /// Missing ticks between the first and the last sample.
    pub fn tick_gaps(&self) -> u64 {
        match (self.tick.first(), self.tick.last()) {
            (Some(a), Some(b)) => (b - a + 1).saturating_sub(self.tick.len() as u64),
            _ => 0,
        }
    }
}

/// The server's answer to a trial offer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialAck {
    pub v: u32,
    pub trial_id: Uuid,
    /// True once the record is durably stored (also when it was already stored).
    pub stored: bool,
    /// Why it was not stored (`stored == false`).
    pub reason: Option<String>,
    /// The refusal will not change on a retry (bad content, a revoked or unknown signer): the
    /// gateway moves the record to its dead letters instead of offering it again. False (and
    /// absent from older servers) when the gateway should keep it and retry later.
    #[serde(default)]
    pub permanent: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{SCHEMA_VERSION, decode, encode};

    #[test]
    fn gaps_count_missing_ticks() {
        let mut t = TraceColumns {
            v: SCHEMA_VERSION,
            tick: vec![10, 11, 12, 13],
            ..Default::default()
        };
        assert_eq!(t.tick_gaps(), 0);
        t.tick = vec![10, 11, 14];
        assert_eq!(t.tick_gaps(), 2);
        t.tick.clear();
        assert_eq!(t.tick_gaps(), 0);
    }

    #[test]
    fn records_round_trip_and_carry_bytes_compactly() {
        let r = TrialRecord {
            v: SCHEMA_VERSION,
            trial_id: Uuid::now_v7(),
            site: "demo".into(),
            device: "arm-1".into(),
            trainer: TrainerKind::Arm,
            condition: ConditionId::Cogwheel(2),
            parameter_set: "arm-default@1".into(),
            jitter_pct: 10.0,
            jitter: [("tau_avg_nm".to_string(), 1.04)].into_iter().collect(),
            maneuver: Some(Maneuver::PassiveStretch),
            started_at: "2026-12-13T10:00:00Z".into(),
            first_tick: 0,
            last_tick: 999,
            sample_count: 1000,
            tick_gaps: 0,
            summary: TrialSummary::default(),
            trace_zstd: vec![200; 1000],
        };
        let bytes = encode(&r);
        // A byte string costs one byte per byte; an array of integers would cost up to two.
        assert!(bytes.len() < 1700, "{} bytes", bytes.len());
        assert_eq!(decode::<TrialRecord>(&bytes).unwrap(), r);
    }
}
