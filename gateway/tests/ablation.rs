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

/// Spasticity and cogwheel: every controller step lowers the RMSE against the trainer's own
/// estimate (the seed's measure); for spasticity against the felt torque too, up to the high
/// gain. Lead-pipe is left out as in the seed, whose LR 3 FB+FF and FB+FF+DOB differ by
/// 0.003 Nm.
///
/// The high gain brings the spring torque onto the estimate (sp-biceps-1: 0.069 Nm), so the
/// felt RMSE it leaves is the estimate's own error, felt vs (4.18) (0.291 Nm, mostly the 8 Hz
/// filtered `IT θ̈F` while the limb rocks on the hand); it may only stay level there, within
/// 1 %, not rise.
#[test]
fn each_controller_step_lowers_the_rmse() {
    let conditions: Vec<ConditionId> = if full() {
        SEED_TABLE_4_4
            .iter()
            .map(|(c, _)| *c)
            .filter(|c| !matches!(c, ConditionId::LeadPipe(_)))
            .collect()
    } else {
        vec![
            ConditionId::SpBiceps(1),
            ConditionId::SpBiceps(4),
            ConditionId::Cogwheel(1),
            ConditionId::Cogwheel(3),
        ]
    };
    let rows = ablation(if full() { 3 } else { 1 }, Some(&conditions)).unwrap();
    for c in conditions {
        let r = cells(&rows, c);
        let felt: Vec<f64> = r.iter().map(|r| r.rmse_mean_nm).collect();
        let measured: Vec<f64> = r.iter().map(|r| r.rmse_measured_mean_nm).collect();
        assert!(strictly_falling(&measured), "{c} measured: {measured:?}");
        if matches!(c, ConditionId::SpBiceps(_)) {
            assert!(strictly_falling(&felt[..3]), "{c} felt: {felt:?}");
            assert!(felt[3] <= felt[2] * 1.01, "{c} felt: {felt:?}");
        }
        // The estimate is what the loop regulates: it tracks better than the felt torque.
        assert!(measured[3] < felt[3], "{c}: {measured:?} vs {felt:?}");
    }
}

/// Table 4.4's last column: with the plant's imperfections on, the high-gain RMSE (against
/// the estimate, as the seed measured) of all ten conditions is at or below the seed's
/// hardware value, and the spasticity and cogwheel rows fall at every step.
#[test]
fn high_gain_meets_the_seed() {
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
