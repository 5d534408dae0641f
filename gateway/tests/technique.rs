//! `simulate` in-process: its technique list is the `technique` crate on the trial's own trace,
//! agrees with the trial record the link would send, and matches the recorded fixtures the
//! technique crate's tests grade (`technique/tests/fixtures`).

use gateway::control::ControllerKind;
use gateway::record::{trace_columns, wire_summary};
use gateway::sim::{self, SimSpec, SummaryJson};
use protocol::Maneuver;
use protocol::{ConditionId, TechniqueMetric, TraceColumns};
use technique::evaluate;

fn fixtures() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../technique/tests/fixtures")
}

fn verdicts(v: &[TechniqueMetric]) -> Vec<(String, bool)> {
    v.iter().map(|m| (m.metric.clone(), m.ok)).collect()
}

/// Runs `maneuver` on `condition` as `simulate` does (default controller, seed 1) and checks
/// the technique list three ways; returns the failing metrics.
fn check(condition: &str, maneuver: &str) -> Vec<String> {
    let condition: ConditionId = condition.parse().unwrap();
    let m: Maneuver = maneuver.parse().unwrap();
    let spec = SimSpec::new(condition, m, ControllerKind::FbFfDobHg).unwrap();
    let run = sim::run(&spec).unwrap();
    let summary = SummaryJson::new(&run, &spec.params);
    let trace = trace_columns(&run.samples);
    // The trial record the link sends carries the same list.
    assert_eq!(
        wire_summary(&run.trial, &trace).technique,
        summary.summary.technique,
        "{condition} {maneuver}"
    );
    // Graded against the trial's own set (its thresholds travel with the trial).
    assert_eq!(
        evaluate(&trace, condition, &run.trial.thresholds).unwrap(),
        summary.summary.technique
    );
    // The committed fixture of this maneuver grades the same way.
    let name = format!("{condition}_{maneuver}");
    let bytes = std::fs::read(fixtures().join(format!("{name}.json.zst"))).unwrap();
    let recorded: TraceColumns =
        serde_json::from_slice(&zstd::decode_all(bytes.as_slice()).unwrap()).unwrap();
    let from_fixture = evaluate(&recorded, condition, &run.trial.thresholds).unwrap();
    assert_eq!(
        verdicts(&from_fixture),
        verdicts(&summary.summary.technique),
        "{name}"
    );
    summary
        .summary
        .technique
        .iter()
        .filter(|t| !t.ok)
        .map(|t| t.metric.clone())
        .collect()
}

#[test]
fn simulate_flags_each_faulty_maneuver_and_passes_the_good_ones() {
    let cases: [(&str, &str, &[&str]); 7] = [
        ("clonus", "fast-dorsiflex-hold", &[]),
        // A slow stroke is flagged for its speed; the 2 s it then holds the foot at 20° DF
        // is above the default Day-2 set's 2 Nm sustaining torque (against Day 1's 3 Nm,
        // graded before issue 19 whatever the set, it was flagged too).
        (
            "clonus",
            "slow-dorsiflex",
            &["peak_dorsiflexion_velocity_dps"],
        ),
        (
            "clonus",
            "fast-dorsiflex-release",
            &["torque_above_threshold_s"],
        ),
        ("dtr-2", "tap", &[]),
        ("dtr-2", "tap-off-angle", &["ankle_angle_at_tap_deg"]),
        ("sp-biceps-2", "passive-stretch", &[]),
        (
            "sp-biceps-2",
            "slow-stretch",
            &["stretch_velocity_dps", "stretch_duration_s"],
        ),
    ];
    for (condition, maneuver, failing) in cases {
        assert_eq!(
            check(condition, maneuver),
            failing,
            "{condition} {maneuver}"
        );
    }
}

/// Issue 19: technique is graded against the trial's own set, not Day 1's table 2.1. A Day-2
/// clonus trial (sustaining torque 2 Nm) whose trainee held 2.5 Nm for 1.5 s held enough; the
/// same trace from a Day-1 trial (3 Nm) did not.
#[test]
fn a_day2_trial_sustaining_2_5_nm_is_graded_as_enough() {
    let hold = |set: &str| {
        let mut spec = SimSpec::new(
            ConditionId::Clonus,
            Maneuver::FastDorsiflexHold,
            ControllerKind::FbFfDobHg,
        )
        .unwrap();
        spec.params = gateway::params::behavior_set(set).unwrap();
        let run = sim::run(&spec).unwrap();
        let mut trace = trace_columns(&run.samples);
        for (i, t) in trace.torque_estimated_nm.iter_mut().enumerate() {
            *t = if (300..1800).contains(&i) { 2.5 } else { 0.0 };
        }
        let m = wire_summary(&run.trial, &trace)
            .technique
            .into_iter()
            .find(|m| m.metric == technique::names::TORQUE_HOLD)
            .unwrap();
        (m, run.trial.thresholds.clonus_torque_nm)
    };
    let (day2, nm) = hold("ankle-day2");
    assert!(day2.ok && nm == 2.0, "{day2:?} {nm}");
    let (day1, nm) = hold("ankle-day1");
    assert!(!day1.ok && nm == 3.0, "{day1:?} {nm}");
}
