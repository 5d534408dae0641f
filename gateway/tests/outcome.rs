//! The server recomputes a trial's outcome from its trace (`technique::outcome`) instead of
//! believing the summary a device sends. That is fair to an honest gateway only if the trace
//! says what the loop measured: on every condition, every maneuver of its trainer and a few
//! seeds, the outcome from the recorded trace equals the loop's own summary.

use gateway::control::ControllerKind;
use gateway::record::trace_columns;
use gateway::sim::{self, SimSpec};
use protocol::{ConditionId, Maneuver, TrialSummary};
use technique::{Outcome, OutcomeRules, outcome};

fn close(a: Option<f64>, b: Option<f64>, tol: f64) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs())),
        (None, None) => true,
        _ => false,
    }
}

/// What differs between the loop's summary and the trace's outcome, as readable lines.
fn differences(loop_: &TrialSummary, trace: &Outcome) -> Vec<String> {
    let mut d = vec![];
    let mut f = |name: &str, a: Option<f64>, b: Option<f64>, tol: f64| {
        if !close(a, b, tol) {
            d.push(format!("{name}: loop {a:?}, trace {b:?}"));
        }
    };
    // f32 columns against the loop's f64 sums.
    f("rmse_nm", loop_.rmse_nm, Some(trace.rmse_nm), 1e-5);
    f(
        "max_abs_torque_nm",
        loop_.max_abs_torque_nm,
        Some(trace.max_abs_torque_nm),
        1e-6,
    );
    f(
        "clonus_frequency_hz",
        loop_.clonus_frequency_hz,
        trace.clonus_frequency_hz,
        1e-9,
    );
    f(
        "reflex_peak_torque_nm",
        loop_.reflex_peak_torque_nm,
        trace.reflex_peak_torque_nm,
        1e-3,
    );
    f(
        "reflex_peak_time_ms",
        loop_.reflex_peak_time_ms,
        trace.reflex_peak_time_ms,
        0.0,
    );
    f(
        "reflex_duration_ms",
        loop_.reflex_duration_ms,
        trace.reflex_duration_ms,
        0.0,
    );
    f(
        "catch_angle_deg",
        loop_.catch_angle_deg,
        trace.catch_angle_deg,
        1e-6,
    );
    if loop_.clonus_state != trace.clonus_state {
        d.push(format!(
            "clonus_state: loop {:?}, trace {:?}",
            loop_.clonus_state, trace.clonus_state
        ));
    }
    if loop_.clonus_beats != trace.clonus_beats {
        d.push(format!(
            "clonus_beats: loop {:?}, trace {:?}",
            loop_.clonus_beats, trace.clonus_beats
        ));
    }
    if loop_.reflex_triggered != trace.reflex_triggered {
        d.push(format!(
            "reflex_triggered: loop {:?}, trace {:?}",
            loop_.reflex_triggered, trace.reflex_triggered
        ));
    }
    d
}

#[test]
fn the_outcome_recomputed_from_the_trace_equals_the_loops_on_every_condition() {
    let mut failures = vec![];
    let mut runs = 0;
    let mut sustained = 0;
    let mut triggered = 0;
    let mut catches = 0;
    for condition in ConditionId::all() {
        for maneuver in Maneuver::for_trainer(condition.trainer()) {
            for seed in [1, 7] {
                let mut spec =
                    SimSpec::new(condition, maneuver, ControllerKind::FbFfDobHg).unwrap();
                spec.seed = seed;
                // Jitter changes the models' numbers; the outcome's rules stay the set's.
                spec.jitter_pct = if seed == 7 { 10.0 } else { 0.0 };
                let run = sim::run(&spec).unwrap();
                let trace = trace_columns(&run.samples);
                let o = outcome(&trace, condition, &OutcomeRules::SEED).unwrap();
                runs += 1;
                sustained += usize::from(o.clonus_state == Some(protocol::ClonusState::Sustained));
                triggered += usize::from(o.reflex_triggered == Some(true));
                catches += usize::from(o.catch_angle_deg.is_some());
                let d = differences(&run.trial.summary, &o);
                if !d.is_empty() {
                    failures.push(format!(
                        "{condition} {maneuver} seed {seed}: {}",
                        d.join("; ")
                    ));
                }
            }
        }
    }
    println!(
        "{runs} trials: {sustained} sustained clonus, {triggered} reflexes, {catches} catches"
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // The comparison covered the outcomes that matter, not only trials where nothing happens.
    assert!(
        sustained >= 2 && triggered >= 2 && catches >= 8,
        "{sustained} {triggered} {catches}"
    );
}

/// Rewrites `server/tests/api/fixtures/*.trace.zst`: traces in the stored `cbor+zstd` form a
/// trial record carries, which the server's tests offer with true and false summaries. Run
/// by hand when the simulation changes on purpose:
/// `cargo test -p gateway --test outcome -- --ignored record_the_server_fixtures`.
#[test]
#[ignore = "writes the committed fixtures"]
fn record_the_server_fixtures() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../server/tests/api/fixtures");
    std::fs::create_dir_all(&dir).unwrap();
    for (condition, maneuver) in [
        ("clonus", "fast-dorsiflex-hold"),
        ("clonus", "slow-dorsiflex"),
        ("sp-biceps-2", "passive-stretch"),
    ] {
        let spec = SimSpec::new(
            condition.parse().unwrap(),
            maneuver.parse().unwrap(),
            ControllerKind::FbFfDobHg,
        )
        .unwrap();
        let run = sim::run(&spec).unwrap();
        let trace = trace_columns(&run.samples);
        std::fs::write(
            dir.join(format!("{condition}_{maneuver}.trace.zst")),
            protocol::encode_trace(&trace),
        )
        .unwrap();
    }
}
