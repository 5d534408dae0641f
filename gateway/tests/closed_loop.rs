//! Closed-loop checks: the behaviour models rendered through the controller on the simulated
//! trainer (imperfections on), measured from the traces the way a bench engineer would.

use gateway::behavior::clonus::BeatCounter;
use gateway::control::ControllerKind;
use gateway::plant::trainee::APPROACH_S;
use gateway::rt::{RtEventKind, Sample};
use gateway::sim::{SimRun, SimSpec, run};
use protocol::ClonusState;
use protocol::ConditionId;
use protocol::Maneuver;

fn check(condition: ConditionId, maneuver: Maneuver, set: Option<&str>) -> SimRun {
    let mut spec = SimSpec::new(condition, maneuver, ControllerKind::FbFfDobHg).unwrap();
    if let Some(s) = set {
        spec.params = gateway::params::behavior_set(s).unwrap();
    }
    run(&spec).unwrap()
}

fn beats_from_angle(samples: &[Sample]) -> (u32, Option<f64>) {
    let mut c = BeatCounter::new(0.3, samples[0].angle_deg);
    for s in samples {
        c.step(s.t_s, s.angle_deg);
    }
    (c.beats, c.frequency_hz())
}

#[test]
fn clonus_sustains_at_6_hz_when_held_and_not_otherwise() {
    for set in ["ankle-day1", "ankle-day2"] {
        let r = check(ConditionId::Clonus, Maneuver::FastDorsiflexHold, Some(set));
        assert_eq!(
            r.trial.summary.clonus_state,
            Some(ClonusState::Sustained),
            "{set}: {:?}",
            r.trial
        );
        // Measure the oscillation from the angle trace during the hold.
        let hold: Vec<Sample> = r
            .samples
            .iter()
            .filter(|s| (APPROACH_S + 0.4..APPROACH_S + 3.2).contains(&s.t_s))
            .copied()
            .collect();
        let (beats, f) = beats_from_angle(&hold);
        assert!(beats >= 5, "{set}: {beats} beats");
        let f = f.unwrap();
        assert!((f - 6.0).abs() <= 0.3, "{set}: {f} Hz");
    }
    let cases = [
        (Maneuver::FastDorsiflexRelease, ClonusState::Unsustained),
        (Maneuver::SlowDorsiflex, ClonusState::NoClonus),
        (Maneuver::FastDorsiflexNoContact, ClonusState::NoClonus),
        (Maneuver::FastDorsiflexInverted, ClonusState::NoClonus),
    ];
    for (m, want) in cases {
        let r = check(ConditionId::Clonus, m, Some("ankle-day1"));
        assert_eq!(
            r.trial.summary.clonus_state,
            Some(want),
            "{m}: {:?}",
            r.trial
        );
    }
}

#[test]
fn tendon_taps_render_the_reflex_only_when_valid() {
    let r = check(ConditionId::Dtr(2), Maneuver::Tap, None);
    assert_eq!(r.trial.summary.reflex_triggered, Some(true));
    let peak = r.trial.summary.reflex_peak_torque_nm.unwrap();
    // Felt through the SEA (not just commanded): within 10 % of the model's 2.0 Nm.
    assert!((peak - 2.0).abs() < 0.2, "felt DTR 2 peak {peak}");
    let t = r.trial.summary.reflex_peak_time_ms.unwrap();
    assert!((200.0..320.0).contains(&t), "peak {t} ms after the tap");
    let r4 = check(ConditionId::Dtr(4), Maneuver::Tap, None);
    assert!(r4.trial.summary.reflex_peak_torque_nm.unwrap() > 2.5 * peak);
    for m in [
        Maneuver::TapWeak,
        Maneuver::TapOffAngle,
        Maneuver::TapOffSpot,
    ] {
        let r = check(ConditionId::Dtr(3), m, None);
        assert_eq!(r.trial.summary.reflex_triggered, Some(false), "{m}");
        assert!(
            r.events
                .iter()
                .any(|e| matches!(e.kind, RtEventKind::InvalidTap { .. })),
            "{m}"
        );
    }
}

#[test]
fn spasticity_catches_at_its_angle_only_on_a_fast_stretch() {
    for (mas, catch) in [(1u8, 110.0), (2, 80.0), (4, 80.0)] {
        let r = check(ConditionId::SpBiceps(mas), Maneuver::PassiveStretch, None);
        let got = r.trial.summary.catch_angle_deg.unwrap_or(f64::NAN);
        assert!((got - catch).abs() <= 3.0, "MAS {mas}: catch at {got}");
        let slow = check(ConditionId::SpBiceps(mas), Maneuver::SlowStretch, None);
        assert_eq!(
            slow.trial.summary.catch_angle_deg, None,
            "MAS {mas} slow stretch"
        );
    }
    let max = furthest_stretch_deg(2);
    assert!(max > 145.0, "MAS 2 reaches the full ROM, got {max}°");
}

/// The furthest elbow angle of a passive stretch of the biceps at `mas`.
fn furthest_stretch_deg(mas: u8) -> f64 {
    let r = check(ConditionId::SpBiceps(mas), Maneuver::PassiveStretch, None);
    r.samples
        .iter()
        .map(|s| s.angle_deg)
        .fold(f64::MIN, f64::max)
}

/// MAS 4's ROM ends at 130° (table 4.1): the bumper (0.3 Nm/°) engages there, and the
/// examiner, pressing with an 8 Nm effort against a post-catch tone of ~7 Nm, feels the firm
/// end within a few degrees and turns back. MAS 3 (θROM 150°) under the same examiner goes on.
#[test]
fn spasticity_mas4_stops_at_130() {
    let max = furthest_stretch_deg(4);
    assert!((129.0..=135.0).contains(&max), "MAS 4 reached {max}°");
    let mas3 = furthest_stretch_deg(3);
    assert!(mas3 > 140.0, "MAS 3 stopped at {mas3}°");
}

/// Dominant frequency (1–20 Hz) of a signal, by a direct DFT scan after removing its
/// least-squares line (a slow stretch sweeps the gravity torque: left in, that trend's leakage
/// fills the lowest bins).
fn dominant_hz(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    let k_mean = (n - 1.0) / 2.0;
    let x_mean = x.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (k, v) in x.iter().enumerate() {
        sxy += (k as f64 - k_mean) * (v - x_mean);
        sxx += (k as f64 - k_mean).powi(2);
    }
    let slope = sxy / sxx;
    let detrended: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(k, v)| v - x_mean - slope * (k as f64 - k_mean))
        .collect();
    let x = &detrended[..];
    let mean = 0.0;
    let mut best = (0.0, 0.0);
    let mut f = 1.0;
    while f <= 20.0 {
        let (mut re, mut im) = (0.0, 0.0);
        for (k, v) in x.iter().enumerate() {
            let w = 2.0 * std::f64::consts::PI * f * k as f64 * 1e-3;
            re += (v - mean) * w.cos();
            im += (v - mean) * w.sin();
        }
        if re * re + im * im > best.1 {
            best = (f, re * re + im * im);
        }
        f += 0.05;
    }
    best.0
}

#[test]
fn cogwheel_torque_felt_by_the_trainee_is_modulated_at_6_hz() {
    let r = check(ConditionId::Cogwheel(2), Maneuver::SlowStretch, None);
    // During the slow stretch the velocity is steady for seconds: look at the felt torque.
    let felt: Vec<f64> = r
        .samples
        .iter()
        .filter(|s| (APPROACH_S + 1.5..APPROACH_S + 4.5).contains(&s.t_s))
        .map(|s| s.torque_user_nm)
        .collect();
    let f = dominant_hz(&felt);
    assert!((f - 6.0).abs() <= 0.2, "cogwheel modulation at {f} Hz");
}

/// Issue 19: the ankle as the seed ran it. Held at the −5° tap posture before the tap, the
/// (3.1) command with the seed's signs is ≈ 2.58 Nm (the benchtop's "roughly 2 Nm"); the
/// ankle's feedback is on the spring torque (2.4), so the trainer's estimate — the spring — carries
/// the command, and the hand feels it plus the foot's own weight (`mf g l cos θ`, 0.72 Nm).
/// Before, the command was 4.0 Nm and the estimate took the foot's weight out.
#[test]
fn the_pre_tap_ankle_renders_3_1_through_its_spring() {
    let r = check(ConditionId::Dtr(2), Maneuver::Tap, None);
    let still: Vec<&Sample> = r
        .samples
        .iter()
        .filter(|s| (APPROACH_S + 0.2..APPROACH_S + 0.45).contains(&s.t_s))
        .collect();
    let n = still.len() as f64;
    let mean = |f: &dyn Fn(&Sample) -> f64| still.iter().map(|s| f(s)).sum::<f64>() / n;
    let angle = mean(&|s| s.angle_deg);
    let desired = mean(&|s| s.torque_desired_nm);
    let spring = mean(&|s| s.torque_estimated_nm);
    let felt = mean(&|s| s.torque_user_nm);
    assert!((angle + 5.0).abs() < 1.0, "held at {angle}°");
    let want = 0.15 * (17.0 - angle) - 1.06 * 9.81 * 0.07 * angle.to_radians().cos();
    assert!(
        (desired - want).abs() <= 0.1 * want,
        "{desired} vs (3.1) {want}"
    );
    assert!(
        (spring - desired).abs() < 0.1,
        "spring {spring} vs {desired}"
    );
    let weight = 1.06 * 9.81 * 0.07 * angle.to_radians().cos();
    assert!(
        (felt - spring - weight).abs() < 0.15,
        "felt {felt}, spring {spring}, weight {weight}"
    );
}
