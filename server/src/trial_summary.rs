//! A stored trial's summary is the server's own reading of its trace, not the device's word:
//! technique feedback (the `technique` crate, the implementation the gateway uses) and the
//! outcome (`technique::outcome`: tracking error, peak torque, clonus state and beats, the
//! reflex, the catch angle), plus the sample count and tick range. Pure: the caller decodes
//! nothing and reads nothing from the database; it passes the parameter set's JSON when the
//! server knows the set.

use protocol::{TrialRecord, TrialSummary};
use technique::{Outcome, OutcomeRules, TechniqueError, Thresholds};

/// Why a record's trace gives no summary.
#[derive(Debug, thiserror::Error)]
pub enum SummaryError {
    /// The trace cannot be read at all (corrupt, or past `MAX_TRACE_BYTES`).
    #[error(transparent)]
    Trace(#[from] protocol::TraceError),
    /// The trace reads, but its columns disagree.
    #[error(transparent)]
    Shape(#[from] TechniqueError),
}

/// The outcome rules of a parameter set (its `clonus` table), the seed's where the set does
/// not say or says something out of range.
pub fn rules_from_params(params: Option<&serde_json::Value>) -> OutcomeRules {
    let clonus = params.and_then(|p| p.get("clonus"));
    let field = |name: &str| clonus.and_then(|c| c.get(name));
    OutcomeRules {
        sustained_beats: field("sustained_beats")
            .and_then(serde_json::Value::as_u64)
            .filter(|n| (1..=100).contains(n))
            .map_or(OutcomeRules::SEED.sustained_beats, |n| n as u32),
        beat_hysteresis_deg: field("beat_hysteresis_deg")
            .and_then(serde_json::Value::as_f64)
            .filter(|h| *h > 0.0 && *h <= 10.0)
            .unwrap_or(OutcomeRules::SEED.beat_hysteresis_deg),
    }
}

/// The technique thresholds of a trial: the set's values of [`technique::TRIAL_PARAMS`]
/// (`{"clonus": {"sustain_torque_nm": 2.0, …}, "dtr": {"tap_threshold_n": [..]}}`) times
/// the factors the trial's jitter drew for them; the seed's where the server does not know
/// the set or the set says something unusable.
pub fn thresholds_from_params(params: Option<&serde_json::Value>, r: &TrialRecord) -> Thresholds {
    let param = |name: &str, level: Option<usize>| -> Option<f64> {
        let (table, field) = name.split_once('.')?;
        let v = params?.get(table)?.get(field)?;
        match level {
            None => v.as_f64(),
            Some(i) => v.get(i)?.as_f64(),
        }
    };
    Thresholds::for_trial(r.condition, param, |name| r.jitter.get(name).copied())
}

/// Replaces the record's summary, sample count and tick range with what its trace says, and
/// returns the names of the fields where the device had said otherwise.
pub fn recompute(
    r: &mut TrialRecord,
    rules: &OutcomeRules,
    thresholds: &Thresholds,
) -> Result<Vec<&'static str>, SummaryError> {
    let trace = protocol::decode_trace(&r.trace_zstd)?;
    let technique = technique::evaluate(&trace, r.condition, thresholds)?;
    let o = technique::outcome(&trace, r.condition, rules)?;
    let ours = summary(o, technique);
    let mut differ = differences(&r.summary, &ours);
    let sample_count = trace.len() as u64;
    let (first_tick, last_tick) = match (trace.tick.first(), trace.tick.last()) {
        (Some(&a), Some(&b)) => (a, b),
        _ => (r.first_tick, r.first_tick),
    };
    let gaps = trace.tick_gaps();
    for (name, sent, read) in [
        ("sample_count", r.sample_count, sample_count),
        ("first_tick", r.first_tick, first_tick),
        ("last_tick", r.last_tick, last_tick),
        ("tick_gaps", r.tick_gaps, gaps),
    ] {
        if sent != read {
            differ.push(name);
        }
    }
    r.summary = ours;
    r.sample_count = sample_count;
    r.first_tick = first_tick;
    r.last_tick = last_tick;
    r.tick_gaps = gaps;
    Ok(differ)
}

fn summary(o: Outcome, technique: Vec<protocol::TechniqueMetric>) -> TrialSummary {
    TrialSummary {
        rmse_nm: Some(o.rmse_nm),
        max_abs_torque_nm: Some(o.max_abs_torque_nm),
        clonus_state: o.clonus_state,
        clonus_beats: o.clonus_beats,
        clonus_frequency_hz: o.clonus_frequency_hz,
        reflex_triggered: o.reflex_triggered,
        reflex_peak_torque_nm: o.reflex_peak_torque_nm,
        reflex_peak_time_ms: o.reflex_peak_time_ms,
        reflex_duration_ms: o.reflex_duration_ms,
        catch_angle_deg: o.catch_angle_deg,
        technique,
    }
}

/// The fields where a device's summary says something else than the trace. Figures are the
/// trace's f32 columns against the loop's f64 sums, so a small relative difference is no
/// disagreement; states, counts and verdicts must match exactly.
fn differences(sent: &TrialSummary, ours: &TrialSummary) -> Vec<&'static str> {
    let close = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => (a - b).abs() <= 1e-3 * (1.0 + a.abs().max(b.abs())),
        (None, None) => true,
        _ => false,
    };
    let mut d = vec![];
    let figures = [
        ("rmse_nm", sent.rmse_nm, ours.rmse_nm),
        (
            "max_abs_torque_nm",
            sent.max_abs_torque_nm,
            ours.max_abs_torque_nm,
        ),
        (
            "clonus_frequency_hz",
            sent.clonus_frequency_hz,
            ours.clonus_frequency_hz,
        ),
        (
            "reflex_peak_torque_nm",
            sent.reflex_peak_torque_nm,
            ours.reflex_peak_torque_nm,
        ),
        (
            "reflex_peak_time_ms",
            sent.reflex_peak_time_ms,
            ours.reflex_peak_time_ms,
        ),
        (
            "reflex_duration_ms",
            sent.reflex_duration_ms,
            ours.reflex_duration_ms,
        ),
        (
            "catch_angle_deg",
            sent.catch_angle_deg,
            ours.catch_angle_deg,
        ),
    ];
    d.extend(
        figures
            .into_iter()
            .filter(|(_, a, b)| !close(*a, *b))
            .map(|(n, _, _)| n),
    );
    if sent.clonus_state != ours.clonus_state {
        d.push("clonus_state");
    }
    if sent.clonus_beats != ours.clonus_beats {
        d.push("clonus_beats");
    }
    if sent.reflex_triggered != ours.reflex_triggered {
        d.push("reflex_triggered");
    }
    // An older gateway sends no technique list; that is not a disagreement.
    let verdicts = |s: &TrialSummary| -> Vec<(String, bool)> {
        s.technique
            .iter()
            .map(|m| (m.metric.clone(), m.ok))
            .collect()
    };
    if !sent.technique.is_empty() && verdicts(sent) != verdicts(ours) {
        d.push("technique");
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_sets_clonus_rules_are_used_and_nonsense_falls_back_to_the_seed() {
        assert_eq!(rules_from_params(None), OutcomeRules::SEED);
        let p = json!({"clonus": {"sustained_beats": 7, "beat_hysteresis_deg": 0.3}});
        assert_eq!(
            rules_from_params(Some(&p)),
            OutcomeRules {
                sustained_beats: 7,
                beat_hysteresis_deg: 0.3
            }
        );
        let bad = json!({"clonus": {"sustained_beats": 0, "beat_hysteresis_deg": "x"}});
        assert_eq!(rules_from_params(Some(&bad)), OutcomeRules::SEED);
    }

    #[test]
    fn small_float_differences_are_agreement_and_a_state_is_not() {
        let a = TrialSummary {
            rmse_nm: Some(0.123456),
            clonus_state: Some(protocol::ClonusState::Unsustained),
            clonus_beats: Some(3),
            ..TrialSummary::default()
        };
        let mut b = a.clone();
        b.rmse_nm = Some(0.1234561);
        assert!(differences(&a, &b).is_empty());
        b.clonus_state = Some(protocol::ClonusState::Sustained);
        b.clonus_beats = Some(6);
        assert_eq!(differences(&a, &b), vec!["clonus_state", "clonus_beats"]);
    }
}
