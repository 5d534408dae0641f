//! Technique feedback on traces recorded from `gateway simulate` (see
//! `tests/fixtures/record.sh`): each maneuver is flagged for what it does wrong, and only
//! for that; the good maneuvers pass every metric.

use protocol::{ConditionId, TechniqueMetric, TraceColumns};
use technique::{Thresholds, evaluate, names};

fn fixture(name: &str) -> TraceColumns {
    let path = format!(
        "{}/tests/fixtures/{name}.json.zst",
        env!("CARGO_MANIFEST_DIR")
    );
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let json = zstd::decode_all(bytes.as_slice()).unwrap();
    serde_json::from_slice(&json).unwrap()
}

/// What the gateway's `simulate` summary said when the fixture was recorded.
fn recorded(name: &str) -> Vec<TechniqueMetric> {
    let path = format!(
        "{}/tests/fixtures/{name}.technique.json",
        env!("CARGO_MANIFEST_DIR")
    );
    serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap()
}

/// The one place the tests call the API: evaluates fixture `name` of `condition` and checks
/// that exactly the metrics in `failing` are not ok, that every metric in `present` is
/// reported, and that the result agrees with what the gateway reported at recording.
fn check(
    name: &str,
    condition: ConditionId,
    present: &[&str],
    failing: &[&str],
) -> Vec<TechniqueMetric> {
    let got =
        evaluate(&fixture(name), condition, &Thresholds::SEED).expect("a recorded trace grades");
    for p in present {
        assert!(
            got.iter().any(|m| m.metric == *p),
            "{name}: no {p} in {got:#?}"
        );
    }
    let bad: Vec<&str> = got
        .iter()
        .filter(|m| !m.ok)
        .map(|m| m.metric.as_str())
        .collect();
    assert_eq!(bad, failing, "{name}: failing metrics, in {got:#?}");
    for m in &got {
        assert!(!m.hint.is_empty() && m.value.is_finite(), "{name}: {m:?}");
    }
    // Same metrics and verdicts as the gateway's own summary of the full-precision trace.
    let gateway = recorded(name);
    let verdicts = |v: &[TechniqueMetric]| {
        v.iter()
            .map(|m| (m.metric.clone(), m.ok))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        verdicts(&got),
        verdicts(&gateway),
        "{name}: disagrees with the gateway"
    );
    for (a, b) in got.iter().zip(&gateway) {
        assert!(
            (a.value - b.value).abs() <= 0.02 * b.value.abs().max(1.0),
            "{name}: {a:?} vs {b:?}"
        );
    }
    got
}

fn metric<'a>(m: &'a [TechniqueMetric], name: &str) -> &'a TechniqueMetric {
    m.iter().find(|x| x.metric == name).unwrap()
}

const CLONUS: [&str; 4] = [
    names::PEAK_DORSIFLEXION_VELOCITY,
    names::TORQUE_HOLD,
    names::HAND_PLACEMENT,
    names::FOOT_INVERSION,
];
const TAP: [&str; 3] = [names::TAP_ANGLE, names::TAP_FORCE, names::TAP_SPOT];
const STRETCH: [&str; 4] = [
    names::STRETCH_VELOCITY,
    names::STRETCH_RANGE,
    names::STRETCH_DURATION,
    names::STRETCH_DIRECTION,
];

#[test]
fn a_fast_dorsiflexion_held_is_good_technique() {
    let m = check(
        "clonus_fast-dorsiflex-hold",
        ConditionId::Clonus,
        &CLONUS,
        &[],
    );
    assert!(metric(&m, names::PEAK_DORSIFLEXION_VELOCITY).value > 200.0);
}

#[test]
fn a_slow_dorsiflexion_is_flagged_too_slow() {
    let m = check(
        "clonus_slow-dorsiflex",
        ConditionId::Clonus,
        &CLONUS,
        // The slow stroke is not followed by a hold above 3 Nm either (as recorded).
        &[names::PEAK_DORSIFLEXION_VELOCITY, names::TORQUE_HOLD],
    );
    let v = metric(&m, names::PEAK_DORSIFLEXION_VELOCITY);
    assert!(
        v.value < 200.0 && v.hint.starts_with("dorsiflex faster"),
        "{v:?}"
    );
}

#[test]
fn letting_go_after_the_stroke_is_flagged_short_on_torque() {
    let m = check(
        "clonus_fast-dorsiflex-release",
        ConditionId::Clonus,
        &CLONUS,
        &[names::TORQUE_HOLD],
    );
    assert!(metric(&m, names::TORQUE_HOLD).value < 1.0);
}

#[test]
fn an_inverted_foot_is_flagged() {
    check(
        "clonus_fast-dorsiflex-inverted",
        ConditionId::Clonus,
        &CLONUS,
        // As recorded, the inverted maneuver also never holds 3 Nm after its stroke.
        &[names::TORQUE_HOLD, names::FOOT_INVERSION],
    );
}

#[test]
fn a_hand_off_the_forefoot_is_flagged() {
    let m = check(
        "clonus_fast-dorsiflex-no-contact",
        ConditionId::Clonus,
        &CLONUS,
        // As with the inverted foot, clonus is never triggered, so nothing resists the push
        // and the torque never holds 3 Nm after the stroke.
        &[names::TORQUE_HOLD, names::HAND_PLACEMENT],
    );
    assert_eq!(metric(&m, names::HAND_PLACEMENT).value, 0.0);
}

#[test]
fn a_valid_tap_is_good_technique() {
    let m = check("dtr-2_tap", ConditionId::Dtr(2), &TAP, &[]);
    let a = metric(&m, names::TAP_ANGLE);
    assert!((-10.0..=0.0).contains(&a.value), "{a:?}");
}

#[test]
fn a_tap_with_the_foot_plantarflexed_is_off_the_window() {
    let m = check(
        "dtr-2_tap-off-angle",
        ConditionId::Dtr(2),
        &TAP,
        &[names::TAP_ANGLE],
    );
    let a = metric(&m, names::TAP_ANGLE);
    assert!(a.value > 0.0 && a.hint.contains("plantarflexion"), "{a:?}");
}

#[test]
fn weak_and_off_spot_taps_are_flagged() {
    let m = check(
        "dtr-2_tap-weak",
        ConditionId::Dtr(2),
        &TAP,
        &[names::TAP_FORCE],
    );
    assert!(metric(&m, names::TAP_FORCE).value < 13.0);
    check(
        "dtr-2_tap-off-spot",
        ConditionId::Dtr(2),
        &TAP,
        &[names::TAP_SPOT],
    );
}

#[test]
fn a_passive_stretch_is_good_technique() {
    let m = check(
        "sp-biceps-2_passive-stretch",
        ConditionId::SpBiceps(2),
        &STRETCH,
        &[],
    );
    assert_eq!(metric(&m, names::STRETCH_DIRECTION).value, 1.0);
    // Triceps spasticity is tested by the flexion half of the same maneuver.
    // At MAS 3 the triceps' catch stops the virtual trainee's flexion half after ~46° in
    // ~0.5 s (it cannot push through), and the feedback says so: range and duration flagged.
    let m = check(
        "sp-triceps-3_passive-stretch",
        ConditionId::SpTriceps(3),
        &STRETCH,
        &[names::STRETCH_RANGE, names::STRETCH_DURATION],
    );
    assert_eq!(metric(&m, names::STRETCH_DIRECTION).value, -1.0);
    check(
        "lr-2_passive-stretch",
        ConditionId::LeadPipe(2),
        &STRETCH,
        &[],
    );
}

#[test]
fn a_slow_stretch_is_below_60_dps_and_too_long() {
    let m = check(
        "sp-biceps-2_slow-stretch",
        ConditionId::SpBiceps(2),
        &STRETCH,
        &[names::STRETCH_VELOCITY, names::STRETCH_DURATION],
    );
    let v = metric(&m, names::STRETCH_VELOCITY);
    assert!(
        v.value < 60.0 && v.hint.starts_with("stretch faster"),
        "{v:?}"
    );
}

#[test]
fn an_arm_trace_graded_as_an_ankle_trial_lacks_ankle_columns_but_does_not_fail() {
    // Arm traces carry no ankle columns: their metrics are left out, nothing panics.
    let m = evaluate(
        &fixture("lr-2_passive-stretch"),
        ConditionId::Dtr(3),
        &Thresholds::SEED,
    )
    .unwrap();
    assert!(m.is_empty(), "{m:?}");
    let m = evaluate(
        &fixture("lr-2_passive-stretch"),
        ConditionId::Clonus,
        &Thresholds::SEED,
    )
    .unwrap();
    assert_eq!(m.len(), 2, "{m:?}");
}
