//! Round trip: synthetic cohort → analysis → `pvrm params` → the gateway's own loader and
//! range checks → `gateway::sim` renders each MAS level's biceps catch at the recovered angle.
//!
//! The rendered catch angle is measured on the simulated trace: **onset** is the elbow angle
//! at the first tick the model is in its catch phase, where the rendered catch torque starts
//! its rise (the spasticity model ramps it as a raised cosine over `edge_ms` = 120 ms, and
//! the test checks the desired torque does rise from there); the angle where the rise has
//! reached **90 %** of its peak is reported beside it. Onset is where the model put the catch,
//! so it is what must match the parameter set's angle (± 3°); the 90 % angle is later by the
//! stretch's speed times ~70 ms.

use gateway::control::ControllerKind;
use gateway::params::{BehaviorParams, Loaded};
use gateway::sim::{self, SimSpec};
use protocol::{ConditionId, Maneuver, Phase};
use pvrm::synth::{self, SynthConfig};
use pvrm::{AnalysisConfig, Dataset, Limits};
use std::ops::ControlFlow;

#[test]
fn synth_analyze_params_gateway_renders_the_recovered_catch() {
    let cfg = SynthConfig {
        seed: 11,
        subjects_per_level: 4,
        slow_cycles: 0,
        ..SynthConfig::default()
    };
    let cohort = synth::cohort(&cfg);
    let ds = Dataset::from_files(cohort.files, &Limits::default()).unwrap();
    let analysis = pvrm::analyze(&ds, &AnalysisConfig::default(), |_, _| {
        ControlFlow::Continue(())
    })
    .unwrap();
    // Through the JSON `pvrm analyze --format json` writes and `pvrm params` reads.
    let json = serde_json::to_string(&analysis).unwrap();
    let input: pvrm::LevelsInput = serde_json::from_str(&json).unwrap();
    let text = pvrm::parameter_set(&input, "pvrm-synth-test", pvrm::ARM_DEFAULT).unwrap();
    assert!(
        text.contains(&analysis.dataset_sha256),
        "provenance names the dataset"
    );

    // The gateway's own loader and range checks.
    let loaded = gateway::params::parse("pvrm-synth-test.toml", &text).unwrap();
    let Loaded::Behavior(set) = loaded else {
        panic!("a behaviour set");
    };
    assert_eq!(set.name, "pvrm-synth-test");
    let BehaviorParams::Arm(arm) = set.behavior else {
        panic!("an arm set");
    };
    let base = match gateway::params::behavior_set("arm-default")
        .unwrap()
        .behavior
    {
        BehaviorParams::Arm(a) => a,
        BehaviorParams::Ankle(_) => unreachable!(),
    };
    // Everything but the three spasticity arrays is the base set's.
    assert_eq!(arm.forearm, base.forearm);
    assert_eq!(arm.lead_pipe, base.lead_pipe);
    assert_eq!(arm.spasticity.d_deg, base.spasticity.d_deg);

    println!("MAS  set catch  rendered onset  rendered 90 %   (deg)");
    for l in &analysis.levels {
        let i = usize::from(l.mas - 1);
        let want = arm.spasticity.catch_angle_deg[i];
        assert!(
            (want - l.catch_angle_deg.mean).abs() < 0.05,
            "the set carries the mean"
        );
        assert!((arm.spasticity.h_nm_per_rad_s[i] - l.h_nm_per_rad_s.mean).abs() < 5e-4);
        assert!((arm.spasticity.q[i] - l.q.mean).abs() < 5e-4);

        let mut spec = SimSpec::new(
            ConditionId::SpBiceps(l.mas),
            Maneuver::PassiveStretch,
            ControllerKind::FbFfDobHg,
        )
        .unwrap();
        spec.params = set.clone();
        let run = sim::run(&spec).unwrap();
        let s = &run.samples;
        let k0 = s
            .iter()
            .position(|x| x.phase == Phase::Catch)
            .unwrap_or_else(|| panic!("MAS {}: no catch rendered", l.mas));
        let before = s[k0 - 1].torque_desired_nm;
        let k_end = (k0..s.len())
            .find(|&k| s[k].phase != Phase::Catch)
            .unwrap_or(s.len());
        let peak = s[k0..k_end]
            .iter()
            .map(|x| x.torque_desired_nm)
            .fold(f64::MIN, f64::max);
        assert!(peak - before > 1.0, "MAS {}: the catch torque rises", l.mas);
        let k90 = (k0..k_end)
            .find(|&k| s[k].torque_desired_nm - before >= 0.9 * (peak - before))
            .unwrap();
        let (onset, at90) = (s[k0].angle_deg, s[k90].angle_deg);
        println!("{:>3}  {want:>9.1}  {onset:>14.1}  {at90:>13.1}", l.mas);
        assert!(
            (onset - want).abs() <= 3.0,
            "MAS {}: rendered onset {onset:.1}° vs the set's {want:.1}°",
            l.mas
        );
    }
}
