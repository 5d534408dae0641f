//! Every statistic against SciPy's answers on the committed fixture
//! `tests/reference/stats_fixture.json` (made by `tests/reference/stats_reference.py`), to
//! 1e-9.

use super::likert::Sums;
use super::stats::{Alternative, InsufficientReason, Summary, WelchOutcome, welch_t_test};
use serde_json::Value;

const FIXTURE: &str = include_str!("../../tests/reference/stats_fixture.json");
const TOL: f64 = 1e-9;

fn fixture() -> Value {
    serde_json::from_str(FIXTURE).expect("the fixture is JSON")
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("an array")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

fn close(name: &str, what: &str, got: Option<f64>, want: &Value) {
    let want = want.as_f64().expect("a number");
    let got = got.unwrap_or_else(|| panic!("{name}: {what} is missing"));
    // Relative for large magnitudes (the 1e6-offset sample), absolute otherwise.
    let tol = TOL * want.abs().max(1.0);
    assert!(
        (got - want).abs() <= tol,
        "{name}: {what} = {got:e}, SciPy says {want:e} (diff {:e})",
        (got - want).abs()
    );
}

#[test]
fn summaries_match_scipy() {
    let f = fixture();
    let cases = f["summaries"].as_array().unwrap();
    assert!(cases.len() >= 5);
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let s = Summary::of(&floats(&c["values"]));
        assert_eq!(s.n, c["n"].as_u64().unwrap(), "{name}");
        close(name, "mean", s.mean, &c["mean"]);
        close(name, "sd", s.sd, &c["sd"]);
        close(name, "se", s.se, &c["se"]);
    }
}

#[test]
fn likert_summaries_match_scipy() {
    let f = fixture();
    for c in f["likert"].as_array().unwrap() {
        let name = c["name"].as_str().unwrap();
        let scores: Vec<i64> = floats(&c["scores"]).iter().map(|x| *x as i64).collect();
        let sums = Sums::of(&scores, 3);
        let stats = super::likert::ItemStats::new(Default::default(), &sums, 3);
        assert_eq!(stats.summary.n, c["n"].as_u64().unwrap(), "{name}");
        close(name, "mean", stats.summary.mean, &c["mean"]);
        close(name, "sd", stats.summary.sd, &c["sd"]);
        close(name, "se", stats.summary.se, &c["se"]);
        close(
            name,
            "mean − 3",
            stats.mean_minus_ideal,
            &c["mean_minus_ideal"],
        );
        close(
            name,
            "mean |x − 3|",
            stats.mean_abs_distance_from_ideal,
            &c["mean_abs_distance_from_ideal"],
        );
        let dist: Vec<i64> = floats(&c["distribution"])
            .iter()
            .map(|x| *x as i64)
            .collect();
        assert_eq!(stats.distribution.to_vec(), dist, "{name}");
    }
}

#[test]
fn welch_t_tests_match_scipy() {
    let f = fixture();
    let cases = f["ttests"].as_array().unwrap();
    assert!(cases.len() >= 15);
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let alt = Alternative::parse(c["alternative"].as_str().unwrap()).unwrap();
        match welch_t_test(&floats(&c["a"]), &floats(&c["b"]), alt, 0.05) {
            WelchOutcome::Computed(t) => {
                close(name, "t", Some(t.t), &c["t"]);
                close(name, "df", Some(t.df), &c["df"]);
                close(name, "p", Some(t.p), &c["p"]);
                assert_eq!(
                    t.reject_null,
                    c["reject_at_0_05"].as_bool().unwrap(),
                    "{name}: decision"
                );
            }
            other => panic!("{name}: expected a result, got {other:?}"),
        }
    }
}

#[test]
fn degenerate_t_tests_are_typed_not_nan() {
    let f = fixture();
    for c in f["degenerate"].as_array().unwrap() {
        let name = c["name"].as_str().unwrap();
        let want = match c["expect"].as_str().unwrap() {
            "empty_group" => InsufficientReason::EmptyGroup,
            "group_too_small" => InsufficientReason::GroupTooSmall,
            "zero_variance" => InsufficientReason::ZeroVariance,
            other => panic!("{name}: unknown expectation {other}"),
        };
        match welch_t_test(
            &floats(&c["a"]),
            &floats(&c["b"]),
            Alternative::TwoSided,
            0.05,
        ) {
            WelchOutcome::InsufficientData { reason, .. } => assert_eq!(reason, want, "{name}"),
            other => panic!("{name}: expected {want:?}, got {other:?}"),
        }
    }
}
