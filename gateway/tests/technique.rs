//! `simulate` in-process: its technique list is the `technique` crate on the trial's own trace,
//! agrees with the trial record the link would send, and matches the recorded fixtures the
//! technique crate's tests grade (`technique/tests/fixtures`).

use gateway::control::ControllerKind;
use gateway::record::{trace_columns, wire_summary};
use gateway::sim::{self, SimSpec, SummaryJson};
use protocol::Maneuver;
use protocol::{ConditionId, TechniqueMetric, TraceColumns};
use technique::{Thresholds, evaluate};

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
    assert_eq!(
        evaluate(&trace, condition, &Thresholds::SEED).unwrap(),
        summary.summary.technique
    );
    // The committed fixture of this maneuver grades the same way.
    let name = format!("{condition}_{maneuver}");
    let bytes = std::fs::read(fixtures().join(format!("{name}.json.zst"))).unwrap();
    let recorded: TraceColumns =
        serde_json::from_slice(&zstd::decode_all(bytes.as_slice()).unwrap()).unwrap();
    let from_fixture = evaluate(&recorded, condition, &Thresholds::SEED).unwrap();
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
        // A slow stroke is also never followed by a hold above 3 Nm: both are flagged.
        (
            "clonus",
            "slow-dorsiflex",
            &["peak_dorsiflexion_velocity_dps", "torque_above_threshold_s"],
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
