//! Blind and classification tests as the research ran them (shared/models.md §5): drawing
//! the randomised sequence, and scoring the judgments once the test has ended.
//!
//! - `arm-classification`: the 15 arm conditions once each, in random order → confusion
//!   matrix and % classified per behaviour (seed ch. 4);
//! - `dtr-blind`: 9 trials, 3 per DTR level, in random order → agreement % (seed ch. 3);
//! - `clonus-induction`: attempts until sustained clonus at least 3 times per configuration
//!   (seated, supine), recording attempts to first success (seed ch. 2).

use crate::domain::{Configuration, TestProtocol};
pub use protocol::api::{ClonusProgress, TestResults};
use protocol::{Behavior, ConditionId, TrainerKind};
use rand::Rng;
use rand::seq::SliceRandom;
use std::collections::BTreeMap;

/// Sustained clonus needed per configuration in a clonus-induction test.
pub const SUSTAINED_PER_CONFIGURATION: usize = 3;
/// Attempts per configuration after which a clonus-induction test stops drawing.
pub const MAX_CLONUS_ATTEMPTS: usize = 30;

/// The hidden sequence of a test; empty for clonus induction (its attempts are open-ended).
pub fn draw_sequence(protocol: TestProtocol, rng: &mut impl Rng) -> Vec<ConditionId> {
    let mut seq = match protocol {
        TestProtocol::ArmClassification => TrainerKind::Arm.conditions(),
        TestProtocol::DtrBlind => (2..=4)
            .flat_map(|l| std::iter::repeat_n(ConditionId::Dtr(l), 3))
            .collect(),
        TestProtocol::ClonusInduction => Vec::new(),
    };
    seq.shuffle(rng);
    seq
}

/// One item of a finished test.
#[derive(Debug, Clone)]
pub struct Scored {
    pub truth: ConditionId,
    /// The trainee's answer (a condition id), if they gave one.
    pub judgment: Option<String>,
}

fn behavior_name(b: Behavior) -> String {
    serde_json::to_value(b)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

pub fn score(items: &[Scored]) -> TestResults {
    let mut confusion: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    let mut by_behavior: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    let (mut judged, mut correct) = (0, 0);
    for it in items {
        let answer = it
            .judgment
            .as_deref()
            .and_then(|j| j.parse::<ConditionId>().ok());
        if it.judgment.is_some() {
            judged += 1;
        }
        if answer == Some(it.truth) {
            correct += 1;
        }
        let col = it.judgment.clone().unwrap_or_else(|| "none".into());
        *confusion
            .entry(it.truth.to_string())
            .or_default()
            .entry(col)
            .or_default() += 1;
        let e = by_behavior
            .entry(behavior_name(it.truth.behavior()))
            .or_default();
        e.1 += 1;
        if answer.map(|a| a.behavior()) == Some(it.truth.behavior()) {
            e.0 += 1;
        }
    }
    let pct = |n: usize, d: usize| {
        if d == 0 {
            0.0
        } else {
            100.0 * n as f64 / d as f64
        }
    };
    TestResults {
        items: items.len(),
        judged,
        correct,
        agreement_pct: pct(correct, items.len()),
        confusion,
        behavior_classified_pct: by_behavior
            .into_iter()
            .map(|(k, (ok, n))| (k, pct(ok, n)))
            .collect(),
    }
}

/// Attempts in order, as `(configuration, outcome)`; outcome `None` while the trial is out.
pub fn clonus_progress(attempts: &[(Configuration, Option<String>)]) -> Vec<ClonusProgress> {
    Configuration::ALL
        .iter()
        .map(|&c| {
            let mine: Vec<_> = attempts.iter().filter(|(cc, _)| *cc == c).collect();
            let is_sustained = |o: &Option<String>| o.as_deref() == Some("sustained");
            let sustained = mine.iter().filter(|(_, o)| is_sustained(o)).count();
            ClonusProgress {
                configuration: c,
                attempts: mine.len(),
                sustained,
                attempts_to_first_success: mine
                    .iter()
                    .position(|(_, o)| is_sustained(o))
                    .map(|i| i + 1),
                done: sustained >= SUSTAINED_PER_CONFIGURATION,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn sequences_match_the_research_protocols() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let arm = draw_sequence(TestProtocol::ArmClassification, &mut rng);
        assert_eq!(arm.len(), 15);
        let mut sorted = arm.clone();
        sorted.sort();
        let mut all = TrainerKind::Arm.conditions();
        all.sort();
        assert_eq!(sorted, all, "each arm condition once");
        assert_ne!(arm, TrainerKind::Arm.conditions(), "shuffled");

        let dtr = draw_sequence(TestProtocol::DtrBlind, &mut rng);
        assert_eq!(dtr.len(), 9);
        for l in 2..=4 {
            assert_eq!(dtr.iter().filter(|c| **c == ConditionId::Dtr(l)).count(), 3);
        }
        assert!(draw_sequence(TestProtocol::ClonusInduction, &mut rng).is_empty());
    }

    fn check(items: &[(&str, Option<&str>)], agreement_pct: f64, behavior: &[(&str, f64)]) {
        let scored: Vec<Scored> = items
            .iter()
            .map(|(t, j)| Scored {
                truth: t.parse().unwrap(),
                judgment: j.map(str::to_owned),
            })
            .collect();
        let r = score(&scored);
        assert!((r.agreement_pct - agreement_pct).abs() < 1e-9, "{r:?}");
        for (b, pct) in behavior {
            assert!(
                (r.behavior_classified_pct[*b] - pct).abs() < 1e-9,
                "{b}: {r:?}"
            );
        }
    }

    #[test]
    fn scoring() {
        check(
            &[
                ("lr-1", Some("lr-1")),
                ("lr-2", Some("lr-3")),
                ("cr-1", None),
                ("healthy", Some("healthy")),
            ],
            50.0,
            &[("lead_pipe", 100.0), ("cogwheel", 0.0), ("healthy", 100.0)],
        );
        check(
            &[
                ("dtr-2", Some("dtr-2")),
                ("dtr-3", Some("dtr-3")),
                ("dtr-4", Some("bogus")),
            ],
            200.0 / 3.0,
            &[("tendon_reflex", 200.0 / 3.0)],
        );
        check(&[], 0.0, &[]);
        let r = score(&[Scored {
            truth: ConditionId::Cogwheel(2),
            judgment: Some("lr-2".into()),
        }]);
        assert_eq!(r.confusion["cr-2"]["lr-2"], 1);
    }

    #[test]
    fn clonus_progress_counts_per_configuration() {
        use Configuration::*;
        let s = |c, o: &str| (c, Some(o.to_owned()));
        let p = clonus_progress(&[
            s(Seated, "no_clonus"),
            s(Seated, "sustained"),
            s(Seated, "unsustained"),
            s(Seated, "sustained"),
            s(Seated, "sustained"),
            s(Supine, "sustained"),
            (Supine, None),
        ]);
        assert_eq!(
            p[0],
            ClonusProgress {
                configuration: Seated,
                attempts: 5,
                sustained: 3,
                attempts_to_first_success: Some(2),
                done: true
            }
        );
        assert_eq!(p[1].attempts, 2);
        assert_eq!(p[1].sustained, 1);
        assert!(!p[1].done);
    }
}
