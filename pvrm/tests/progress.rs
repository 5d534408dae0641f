//! The analysis reports its progress per subject and stops when the callback says so (what a
//! server's time limit uses); rigidity and healthy subjects are reported, not extracted.

use pvrm::synth::{self, SynthConfig};
use pvrm::{AnalysisConfig, AnalysisError, Cancelled, Dataset, Decision, Limits, Rule};
use std::ops::ControlFlow;

fn dataset() -> Dataset {
    let cfg = SynthConfig {
        subjects_per_level: 1,
        mas_levels: vec![3],
        rigidity_and_healthy: true,
        fast_per_muscle: 1,
        slow_cycles: 0,
        ..SynthConfig::default()
    };
    Dataset::from_files(synth::cohort(&cfg).files, &Limits::default()).unwrap()
}

#[test]
fn progress_is_reported_and_a_break_stops_the_analysis() {
    let ds = dataset();
    assert_eq!(ds.subjects.len(), 8); // MAS 3, lead-pipe 1–3, cogwheel 1–3, healthy
    let mut seen = vec![];
    let a = pvrm::analyze(&ds, &AnalysisConfig::default(), |done, total| {
        seen.push((done, total));
        ControlFlow::Continue(())
    })
    .unwrap();
    assert_eq!(seen, (0..=8).map(|d| (d, 8)).collect::<Vec<_>>());
    // Only the spasticity subject is extracted; the others say why not.
    assert_eq!(a.levels.len(), 1);
    for s in &a.subjects[1..] {
        for t in &s.trials {
            assert!(
                matches!(
                    t.decision,
                    Decision::Excluded {
                        rule: Rule::NotSpasticity | Rule::NoLevel,
                        ..
                    }
                ),
                "{} {}: {:?}",
                s.subject,
                t.trial,
                t.decision
            );
        }
    }
    let stopped = pvrm::analyze(&ds, &AnalysisConfig::default(), |done, _| {
        if done >= 3 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    assert_eq!(
        stopped,
        Err(AnalysisError::Cancelled(Cancelled { done: 3, total: 8 }))
    );
}

/// Inclusion rule a: a subject with an elbow contracture is excluded, every trial saying so.
#[test]
fn a_contracture_excludes_the_subject() {
    let cfg = SynthConfig {
        subjects_per_level: 1,
        mas_levels: vec![2],
        fast_per_muscle: 1,
        slow_cycles: 0,
        ..SynthConfig::default()
    };
    let files: Vec<(String, Vec<u8>)> = synth::cohort(&cfg)
        .files
        .into_iter()
        .map(|(p, b)| {
            if p.ends_with("subject.toml") {
                let t = String::from_utf8(b)
                    .unwrap()
                    .replace("contracture = false", "contracture = true");
                (p, t.into_bytes())
            } else {
                (p, b)
            }
        })
        .collect();
    let ds = Dataset::from_files(files, &Limits::default()).unwrap();
    assert!(ds.subjects[0].info.contracture);
    let a = pvrm::analyze(&ds, &AnalysisConfig::default(), |_, _| {
        ControlFlow::Continue(())
    })
    .unwrap();
    assert!(a.levels.is_empty());
    assert!(!a.subjects[0].trials.is_empty());
    for t in &a.subjects[0].trials {
        assert!(matches!(
            t.decision,
            Decision::Excluded {
                rule: Rule::Contracture,
                ..
            }
        ));
    }
}
