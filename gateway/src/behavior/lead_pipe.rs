//! Lead-pipe rigidity (4.1): `τmuscle = −τavg tanh(θ̇E/ωthresh)`, τavg by UPDRS score and
//! direction (higher in extension to offset gravity).
//!
//! (4.1) is the trainee-applied torque with θ̇E the elbow extension velocity; the limb resists
//! motion, so the limb-on-hand torque is `+τavg tanh(θ̇E/ωthresh)`: toward flexion while the
//! elbow extends.

use crate::params::LeadPipeParams;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct LeadPipe {
    p: LeadPipeParams,
    /// Index 0..=2 for UPDRS 1..=3.
    level: usize,
}

impl LeadPipe {
    pub(super) fn new(p: LeadPipeParams, updrs: u8) -> Self {
        Self {
            p,
            level: usize::from(updrs.clamp(1, 3) - 1),
        }
    }

    /// Muscle torque (limb on hand, positive toward flexion) at elbow velocity
    /// `velocity_dps` (positive = extending).
    pub(super) fn torque_nm(&self, velocity_dps: f64) -> f64 {
        let tau_avg = if velocity_dps >= 0.0 {
            self.p.extension_nm[self.level]
        } else {
            self.p.flexion_nm[self.level]
        };
        tau_avg * (velocity_dps / self.p.velocity_threshold_dps).tanh() // (4.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resistance_saturates_at_tau_avg_and_depends_on_direction() {
        let p = LeadPipeParams {
            velocity_threshold_dps: 66.0,
            flexion_nm: [1.2, 2.0, 2.6],
            extension_nm: [2.0, 2.5, 3.2],
        };
        for (updrs, flex, ext) in [(1, 1.2, 2.0), (2, 2.0, 2.5), (3, 2.6, 3.2)] {
            let m = LeadPipe::new(p, updrs);
            assert!((m.torque_nm(500.0) - ext).abs() < 1e-3 * ext);
            assert!((m.torque_nm(-500.0) + flex).abs() < 1e-3 * flex);
            // At ωthresh the tone is tanh(1) = 76 % of τavg.
            assert!((m.torque_nm(66.0) / ext - 1f64.tanh()).abs() < 1e-12);
            assert_eq!(m.torque_nm(0.0), 0.0);
        }
    }
}
