//! Mastery on seeded histories: every rule is replayed one trial (or judgment) at a time and
//! must be met exactly at the step that satisfies it, not one before.

use super::*;

#[derive(Debug, Clone)]
enum Step {
    Trial(TrialFact),
    Judged(JudgmentFact),
}

fn clonus(session: &str, configuration: &str, outcome: &str) -> Step {
    Step::Trial(TrialFact {
        at_ms: 0,
        session: Some(session.into()),
        configuration: Some(configuration.into()),
        condition: "clonus".into(),
        outcome: Some(outcome.into()),
    })
}

fn judged(session: &str, protocol: &str, condition: &str, judgment: &str) -> Step {
    Step::Judged(JudgmentFact {
        at_ms: 0,
        session: session.into(),
        protocol: Some(protocol.into()),
        condition: condition.into(),
        judgment: judgment.into(),
    })
}

/// The one place that drives [`evaluate`]: replays `steps` and returns, for `criterion`, the
/// 1-based step at which it was first met (checking it stays met after) and the final value.
fn replay(modules: &[Module], criterion: &str, steps: &[Step]) -> (Option<usize>, f64) {
    let mut h = History::default();
    let mut first = None;
    let mut value = 0.0;
    for (i, s) in steps.iter().enumerate() {
        match s.clone() {
            Step::Trial(t) => h.trials.push(TrialFact {
                at_ms: i as i64,
                ..t
            }),
            Step::Judged(j) => h.judgments.push(JudgmentFact {
                at_ms: i as i64,
                ..j
            }),
        }
        let p = evaluate(modules, &h);
        let p = p
            .iter()
            .find(|p| p.criterion == criterion)
            .expect("criterion evaluated");
        value = p.value;
        match (first, p.met) {
            (None, true) => first = Some(i + 1),
            (Some(_), false) => panic!("{criterion} was met and then un-met at step {}", i + 1),
            _ => {}
        }
    }
    (first, value)
}

fn check(criterion: &str, steps: &[Step], expected_first_met: Option<usize>) {
    let (first, value) = replay(&seeded(), criterion, steps);
    assert_eq!(
        first, expected_first_met,
        "{criterion}: met at step {first:?}, expected {expected_first_met:?} (final value {value})"
    );
}

#[test]
fn clonus_needs_both_configurations_within_two_attempts_in_three_sessions() {
    let steps = vec![
        // Session 1: seated on the 2nd attempt, supine on the 1st — counts.
        clonus("s1", "seated", "unsustained"),
        clonus("s1", "seated", "sustained"),
        clonus("s1", "supine", "sustained"),
        // Session 2: supine only on the 3rd attempt — supine does not count here.
        clonus("s2", "seated", "sustained"),
        clonus("s2", "supine", "no_clonus"),
        clonus("s2", "supine", "unsustained"),
        clonus("s2", "supine", "sustained"),
        // Session 3 and 4: both configurations at once.
        clonus("s3", "supine", "sustained"),
        clonus("s3", "seated", "sustained"),
        clonus("s4", "seated", "sustained"),
        // Seated has its 3 sessions (s1, s2, s3, s4); supine only s1, s3 until this trial.
        clonus("s4", "supine", "sustained"),
    ];
    let n = steps.len();
    check("clonus-sustained", &steps, Some(n));
    // Without the last trial the criterion is not met.
    check("clonus-sustained", &steps[..n - 1], None);
}

#[test]
fn clonus_trials_outside_a_session_or_of_another_condition_do_not_count() {
    let mut steps = vec![];
    for s in ["a", "b", "c"] {
        steps.push(clonus(s, "seated", "sustained"));
        steps.push(Step::Trial(TrialFact {
            at_ms: 0,
            session: None,
            configuration: Some("supine".into()),
            condition: "clonus".into(),
            outcome: Some("sustained".into()),
        }));
        steps.push(Step::Trial(TrialFact {
            at_ms: 0,
            session: Some(s.into()),
            configuration: Some("supine".into()),
            condition: "dtr-2".into(),
            outcome: Some("sustained".into()),
        }));
    }
    check("clonus-sustained", &steps, None);
}

fn dtr_test(session: &str, wrong_at: &[usize]) -> Vec<Step> {
    let levels = ["dtr-2", "dtr-3", "dtr-4"];
    (0..9)
        .map(|i| {
            let truth = levels[i % 3];
            let answer = if wrong_at.contains(&i) {
                levels[(i + 1) % 3]
            } else {
                truth
            };
            judged(session, "dtr-blind", truth, answer)
        })
        .collect()
}

#[test]
fn the_blind_dtr_test_needs_eight_of_nine_and_counts_when_the_ninth_is_judged() {
    // 7 of 9, then 8 of 9.
    let mut steps = dtr_test("t1", &[0, 4]);
    steps.extend(dtr_test("t2", &[8]));
    check("dtr-blind", &steps, Some(18));
    check("dtr-blind", &steps[..17], None);
    // Nine of nine in a test of another protocol does not count.
    let other: Vec<Step> = (0..9)
        .map(|_| judged("x", "arm-classification", "dtr-2", "dtr-2"))
        .collect();
    check("dtr-blind", &other, None);
}

const ARM_15: [&str; 15] = [
    "healthy",
    "lr-1",
    "lr-2",
    "lr-3",
    "cr-1",
    "cr-2",
    "cr-3",
    "sp-biceps-1",
    "sp-biceps-2",
    "sp-biceps-3",
    "sp-biceps-4",
    "sp-triceps-1",
    "sp-triceps-2",
    "sp-triceps-3",
    "sp-triceps-4",
];

fn classification_test(session: &str, wrong_behaviour: usize) -> Vec<Step> {
    ARM_15
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            let answer = if i < wrong_behaviour {
                // Named another behaviour.
                if c == "healthy" { "lr-1" } else { "healthy" }
            } else if c.starts_with("lr-") {
                // The right behaviour at the wrong severity still counts.
                "lr-3"
            } else {
                c
            };
            judged(session, "arm-classification", c, answer)
        })
        .collect()
}

#[test]
fn classification_needs_87_percent_of_behaviours_named_right() {
    // 13/15 = 86.7 % is below 87 %; 14/15 = 93 % passes on the 15th judgment.
    check("arm-classification", &classification_test("c1", 2), None);
    let mut steps = classification_test("c1", 2);
    steps.extend(classification_test("c2", 1));
    check("arm-classification", &steps, Some(30));
}

fn sp(session: &str, truth: &str, answer: &str) -> Step {
    judged(session, "arm-classification", truth, answer)
}

#[test]
fn severity_needs_nine_of_ten_consecutive_spasticity_trials_separated() {
    let mut steps = vec![];
    // Two errors early (mild called severe, severe called mild), non-spasticity items between.
    steps.push(sp("a", "sp-biceps-1", "sp-biceps-3"));
    steps.push(sp("a", "sp-triceps-4", "sp-triceps-2"));
    steps.push(sp("a", "lr-2", "lr-2"));
    // Within-group confusions (MAS 1 vs 2) are fine.
    for i in 0..8 {
        let (t, a) = if i % 2 == 0 {
            ("sp-biceps-1", "sp-biceps-2")
        } else {
            ("sp-triceps-3", "sp-triceps-4")
        };
        steps.push(sp("a", t, a));
    }
    // Spasticity trials so far: 2 wrong + 8 right; the window ending here has 8 of 10.
    check("severity-separation", &steps, None);
    // One more right: the window of the last 10 has 9 of 10 = 90 %.
    steps.push(sp("b", "sp-biceps-4", "sp-biceps-3"));
    let n = steps.len();
    check("severity-separation", &steps, Some(n));
}

#[test]
fn severity_module_is_locked_until_rigidity_vs_spasticity_is_mastered() {
    let modules = seeded();
    let mut h = History::default();
    for i in 0..10 {
        h.judgments.push(JudgmentFact {
            at_ms: i,
            session: "s".into(),
            protocol: None,
            condition: "sp-biceps-4".into(),
            judgment: "sp-biceps-3".into(),
        });
    }
    let p = evaluate(&modules, &h);
    assert!(
        p.iter()
            .any(|p| p.criterion == "severity-separation" && p.met)
    );
    let st = statuses(&modules, &p);
    let sev = st
        .iter()
        .find(|m| m.module == "spasticity-severity")
        .unwrap();
    assert_eq!(sev.status, ModuleStatus::Locked);
    assert_eq!(sev.waiting_for, vec!["rigidity-vs-spasticity".to_string()]);
    for s in classification_test("c", 0) {
        if let Step::Judged(j) = s {
            h.judgments.push(j);
        }
    }
    let st = statuses(&modules, &evaluate(&modules, &h));
    for m in ["rigidity-vs-spasticity", "spasticity-severity"] {
        assert_eq!(
            st.iter().find(|x| x.module == m).unwrap().status,
            ModuleStatus::Mastered,
            "{m}"
        );
    }
    assert_eq!(st[0].status, ModuleStatus::InProgress);
}

#[test]
fn an_edited_rule_changes_when_mastery_is_reached() {
    let mut modules = seeded();
    modules[1].criteria[0].rule = Rule::BlindTest {
        items: 9,
        min_correct: 7,
    };
    let (first, _) = replay(&modules, "dtr-blind", &dtr_test("t1", &[0, 4]));
    assert_eq!(first, Some(9));
}

#[test]
fn rule_edits_are_validated_naming_the_field() {
    let cases: &[(&str, serde_json::Value, Option<&str>)] = &[
        (
            "blind_test",
            serde_json::json!({"items": 9, "min_correct": 7}),
            None,
        ),
        (
            "blind_test",
            serde_json::json!({"items": 9, "min_correct": 10}),
            Some("min_correct"),
        ),
        (
            "blind_test",
            serde_json::json!({"items": 0, "min_correct": 0}),
            Some("items"),
        ),
        (
            "blind_test",
            serde_json::json!({"items": 9}),
            Some("min_correct"),
        ),
        (
            "blind_test",
            serde_json::json!({"items": 9, "min_correct": 8, "extra": 1}),
            Some("extra"),
        ),
        (
            "sustained_clonus",
            serde_json::json!({"configurations": ["seated", "prone"], "max_attempts": 2, "sessions": 3}),
            Some("configurations[1]"),
        ),
        (
            "sustained_clonus",
            serde_json::json!({"configurations": [], "max_attempts": 2, "sessions": 3}),
            Some("configurations"),
        ),
        (
            "sustained_clonus",
            serde_json::json!({"configurations": ["supine"], "max_attempts": 1.5, "sessions": 3}),
            Some("max_attempts"),
        ),
        (
            "classification",
            serde_json::json!({"items": 15, "min_accuracy_pct": 120}),
            Some("min_accuracy_pct"),
        ),
        (
            "severity_separation",
            serde_json::json!({"window": 10, "min_pct": "90"}),
            Some("min_pct"),
        ),
        (
            "severity_separation",
            serde_json::json!([1, 2]),
            Some("body"),
        ),
    ];
    for (kind, body, field) in cases {
        let got = Rule::parse(kind, body);
        match field {
            None => {
                let rule = got.unwrap_or_else(|e| panic!("{kind} {body}: {e}"));
                assert_eq!(Rule::parse(kind, &rule.params()).as_ref(), Ok(&rule));
            }
            Some(f) => assert_eq!(
                got.map_err(|e| e.field).err().as_deref(),
                Some(*f),
                "{kind} {body}"
            ),
        }
    }
}
