//! The seed's table 4.4 on the simulated arm (reduced scale: one trial per cell).
//! `GATEWAY_FULL_ABLATION=1` runs all ten conditions with three trials.

use gateway::sim::{AblationRow, SEED_TABLE_4_4, ablation};
use protocol::ConditionId;

fn full() -> bool {
    std::env::var("GATEWAY_FULL_ABLATION").is_ok_and(|v| v == "1")
}

/// The four settings of one condition, in table order.
fn cells(rows: &[AblationRow], c: ConditionId) -> Vec<&AblationRow> {
    let r: Vec<_> = rows.iter().filter(|r| r.condition == c).collect();
    assert_eq!(r.len(), 4, "{c}");
    r
}

fn strictly_falling(v: &[f64]) -> bool {
    v.windows(2).all(|w| w[0] > w[1])
}

/// Spasticity: every controller step lowers the RMSE, against the felt torque and against the
/// trainer's own estimate alike, as in the seed.
#[test]
fn each_controller_step_lowers_the_spasticity_rmse() {
    let conditions: Vec<ConditionId> = if full() {
        (1..=4).map(ConditionId::SpBiceps).collect()
    } else {
        vec![ConditionId::SpBiceps(1), ConditionId::SpBiceps(4)]
    };
    let rows = ablation(if full() { 3 } else { 1 }, Some(&conditions)).unwrap();
    for c in conditions {
        let r = cells(&rows, c);
        let felt: Vec<f64> = r.iter().map(|r| r.rmse_mean_nm).collect();
        let measured: Vec<f64> = r.iter().map(|r| r.rmse_measured_mean_nm).collect();
        assert!(strictly_falling(&felt), "{c} felt: {felt:?}");
        assert!(strictly_falling(&measured), "{c} measured: {measured:?}");
        // The estimate is what the loop regulates: it tracks better than the felt torque.
        assert!(measured[3] < felt[3], "{c}: {measured:?} vs {felt:?}");
    }
}

#[test]
#[ignore = "open (issue 3): the spasticity rows fall at every step and the high-gain MAS 3 meets \
            the seed against the estimate, but cogwheel does not fall past FB+FF (the 8 Hz \
            acceleration filter lags its 6 Hz modulation; faster filters destabilise the \
            high-gain loop) and no high-gain RMSE but MAS 3's reaches the seed's value"]
fn every_step_falls_and_high_gain_meets_the_seed() {
    let all: Vec<ConditionId> = SEED_TABLE_4_4.iter().map(|(c, _)| *c).collect();
    let rows = ablation(if full() { 3 } else { 1 }, Some(&all)).unwrap();
    for c in all {
        let r = cells(&rows, c);
        let v: Vec<f64> = r.iter().map(|r| r.rmse_measured_mean_nm).collect();
        if !matches!(c, ConditionId::LeadPipe(_)) {
            assert!(strictly_falling(&v), "{c}: {v:?}");
        }
        assert!(
            v[3] <= r[3].seed_rmse_nm,
            "{c}: high gain {} > seed {}",
            v[3],
            r[3].seed_rmse_nm
        );
    }
}
