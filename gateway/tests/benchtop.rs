//! `gateway benchtop`: the seed's bench results on the simulated trainers. Each figure we meet
//! is held at or below the seed's; the ones we do not meet (DTR 4, the no-tap test, the
//! spasticity percent errors with (4.5)'s step catch) are reported by
//! the command and listed here so that meeting them later shows up as a change.

use gateway::benchtop::{BenchRow, benchtop};

const MET: [&str; 12] = [
    "chirp",
    "estimation-ankle",
    "estimation-arm",
    "dtr-2",
    "dtr-3",
    "actuation-lag",
    "percent-lr-1",
    "percent-lr-2",
    "percent-lr-3",
    "percent-cr-1",
    "percent-cr-2",
    "percent-cr-3",
];

const NOT_MET: [&str; 6] = [
    "dtr-4",
    "no-tap",
    "percent-sp-biceps-1",
    "percent-sp-biceps-2",
    "percent-sp-biceps-3",
    "percent-sp-biceps-4",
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
}
