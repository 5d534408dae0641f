//! Recovery: on a synthetic cohort (10 subjects per MAS level, realistic noise), the
//! per-level catch angle within ±3°, H within ±10 % and Q within ±0.05 of the truth, the truth
//! of a level being the mean of its subjects' own parameters (those the level's mean is over).
//! Prints the truth-vs-recovered table (`cargo test -p pvrm --test recovery -- --nocapture`).
//!
//! Synthetic subjects are the generator's, not patients: this shows the pipeline inverts the
//! generator, nothing about patients.

use pvrm::synth::{self, SynthConfig, TruthSubject};
use pvrm::{AnalysisConfig, Dataset, Decision, Limits, ProcessConfig, Rule};
use std::ops::ControlFlow;

fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = xs.collect();
    v.iter().sum::<f64>() / v.len() as f64
}

struct Row {
    mas: u8,
    n: usize,
    n_q: usize,
    truth: [f64; 3],
    got: [f64; 3],
    q_literal: f64,
}

fn recover(cohort: &synth::Cohort, process: ProcessConfig) -> Vec<Row> {
    let ds = Dataset::from_files(cohort.files.clone(), &Limits::default()).unwrap();
    let config = AnalysisConfig {
        process,
        ..AnalysisConfig::default()
    };
    let a = pvrm::analyze(&ds, &config, |_, _| ControlFlow::Continue(())).unwrap();
    let truth = |id: &str| -> &TruthSubject { cohort.truth.iter().find(|t| t.id == id).unwrap() };
    a.levels
        .iter()
        .map(|l| {
            // The subjects behind this level's means.
            let units: Vec<(&TruthSubject, bool)> = a
                .subjects
                .iter()
                .flat_map(|s| s.means.iter().map(move |m| (s, m)))
                .filter(|(_, m)| m.mas == l.mas)
                .map(|(s, m)| (truth(&s.subject), m.q.is_some()))
                .collect();
            Row {
                mas: l.mas,
                n: l.n_subjects,
                n_q: units.iter().filter(|u| u.1).count(),
                truth: [
                    mean(units.iter().map(|u| u.0.catch_angle_deg)),
                    mean(units.iter().map(|u| u.0.h_nm_per_rad_s)),
                    mean(units.iter().filter(|u| u.1).map(|u| u.0.q)),
                ],
                got: [l.catch_angle_deg.mean, l.h_nm_per_rad_s.mean, l.q.mean],
                q_literal: l.q_literal.mean,
            }
        })
        .collect()
}

fn print(title: &str, rows: &[Row]) {
    println!("{title}");
    println!(
        "MAS  n  n(Q) | catch deg truth  got    diff | H Nm/(rad/s) truth  got   diff  | Q truth  got    diff   | Q literal"
    );
    for r in rows {
        println!(
            "{:>3} {:>3} {:>4}  |   {:>6.1} {:>6.1} {:>+6.1}  |   {:>6.3} {:>6.3} {:>+6.1} % |  {:>5.3} {:>6.3} {:>+7.3} | {:>6.3}",
            r.mas,
            r.n,
            r.n_q,
            r.truth[0],
            r.got[0],
            r.got[0] - r.truth[0],
            r.truth[1],
            r.got[1],
            100.0 * (r.got[1] / r.truth[1] - 1.0),
            r.truth[2],
            r.got[2],
            r.got[2] - r.truth[2],
            r.q_literal
        );
    }
}

#[test]
fn a_synthetic_cohort_is_recovered_per_level() {
    let cfg = SynthConfig {
        seed: 7,
        subjects_per_level: 10,
        slow_cycles: 1,
        ..SynthConfig::default()
    };
    let cohort = synth::cohort(&cfg);
    let rows = recover(&cohort, ProcessConfig::default());
    print(
        "default processing (kinematics at 15 Hz, Q from (4.5)-(4.6))",
        &rows,
    );
    // The seed's 4 Hz kinematics, for the note (not asserted: see pvrm/README.md).
    print(
        "the seed's 4 Hz kinematics (ProcessConfig::LITERAL), for comparison",
        &recover(&cohort, ProcessConfig::LITERAL),
    );
    assert_eq!(rows.len(), 4);
    for r in &rows {
        assert_eq!(
            r.n, 10,
            "MAS {}: every subject's spastic group counts",
            r.mas
        );
        assert!(
            (r.got[0] - r.truth[0]).abs() <= 3.0,
            "MAS {} catch angle",
            r.mas
        );
        assert!(
            (r.got[1] / r.truth[1] - 1.0).abs() <= 0.10,
            "MAS {} H",
            r.mas
        );
        assert!((r.got[2] - r.truth[2]).abs() <= 0.05, "MAS {} Q", r.mas);
    }
}

/// Every trial dropped says why; the rules fire on the trials made to break them.
#[test]
fn dropped_trials_say_why() {
    let cfg = SynthConfig {
        seed: 3,
        subjects_per_level: 1,
        mas_levels: vec![2],
        slow_cycles: 1,
        voluntary_trials: 1,
        gated_trials: 1,
        ..SynthConfig::default()
    };
    let cohort = synth::cohort(&cfg);
    let ds = Dataset::from_files(cohort.files, &Limits::default()).unwrap();
    let a = pvrm::analyze(&ds, &AnalysisConfig::default(), |_, _| {
        ControlFlow::Continue(())
    })
    .unwrap();
    let s = &a.subjects[0];
    println!("{}", pvrm::trial_table(&a));

    let rule = |trial: &str| match &s.trials.iter().find(|t| t.trial == trial).unwrap().decision {
        Decision::Included => None,
        Decision::Excluded { rule, reason } => {
            assert!(!reason.is_empty());
            Some(*rule)
        }
    };
    // Subject 0 is spastic in the biceps: its first fast trial had a voluntary contraction,
    // its second was stretched below vL; the triceps is MAS 0.
    assert_eq!(rule("fast-biceps-1"), Some(Rule::VoluntaryContraction));
    assert_eq!(rule("fast-biceps-2"), Some(Rule::ClinicianSpeed));
    assert_eq!(rule("fast-biceps-3"), None);
    assert_eq!(rule("fast-triceps-1"), Some(Rule::NoLevel));
    assert_eq!(rule("slow-1"), Some(Rule::ClinicianSpeed));
    assert_eq!(s.means.len(), 1);
    assert_eq!(s.means[0].n_trials, 1);
}
