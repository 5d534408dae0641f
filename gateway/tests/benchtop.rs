//! `gateway benchtop`: the seed's bench results on the simulated trainers. Each figure we meet
//! is held at or below the seed's, against the trainer's own estimate (the seed's measure) and,
//! separately, against the simulation's truth (the felt torque); the ones we do not meet are
//! reported by the command and listed here, so that meeting them later shows up as a change.

use gateway::benchtop::{BenchRow, benchtop};

/// Met against the estimate.
const MET: [&str; 15] = [
    "chirp",
    "estimation-ankle",
    "estimation-arm",
    "dtr-2",
    "dtr-3",
    "dtr-4",
    "actuation-lag",
    "percent-sp-biceps-1",
    "percent-sp-biceps-2",
    "percent-lr-1",
    "percent-lr-2",
    "percent-lr-3",
    "percent-cr-1",
    "percent-cr-2",
    "percent-cr-3",
];

/// Not met against the estimate: the no-tap test (0.26 Nm against 0.18) and the percent
/// errors of the strongest catches (MAS 3's estimate 2.5 %, MAS 4 3.8 %, against 2.3 %).
const NOT_MET: [&str; 3] = ["no-tap", "percent-sp-biceps-3", "percent-sp-biceps-4"];

/// Met against the truth as well (MAS 3's felt percent error among them); the rest is not
/// (DTR 4 felt by the holding hand, 0.34 Nm; no-tap; MAS 4's felt percent error, 3.4 %).
const TRUTH_MET: [&str; 15] = [
    "chirp",
    "estimation-ankle",
    "estimation-arm",
    "dtr-2",
    "dtr-3",
    "actuation-lag",
    "percent-sp-biceps-1",
    "percent-sp-biceps-2",
    "percent-sp-biceps-3",
    "percent-lr-1",
    "percent-lr-2",
    "percent-lr-3",
    "percent-cr-1",
    "percent-cr-2",
    "percent-cr-3",
];

#[test]
fn the_benchtop_meets_the_seed_where_it_says_it_does() {
    let rows = benchtop().unwrap();
    let find = |name: &str| -> &BenchRow {
        rows.iter()
            .find(|r| r.test == name)
            .unwrap_or_else(|| panic!("no row {name}"))
    };
    assert_eq!(rows.len(), MET.len() + NOT_MET.len());
    for r in &rows {
        assert!(r.estimated.is_finite() && r.truth.is_finite(), "{r:?}");
    }
    for name in MET {
        let r = find(name);
        assert!(r.meets(), "{name}: {} > seed {}", r.estimated, r.seed);
    }
    for name in NOT_MET {
        let r = find(name);
        assert!(
            !r.meets(),
            "{name} now meets the seed: move it to MET ({r:?})"
        );
    }
    for r in &rows {
        assert_eq!(
            r.truth_meets(),
            TRUTH_MET.contains(&r.test.as_str()),
            "{}: truth {} against the seed's {}: TRUTH_MET needs updating",
            r.test,
            r.truth,
            r.seed
        );
    }
}
