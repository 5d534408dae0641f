//! The rendered human forearm (4.12): `τdyn = IH θ̈F + mH g l cos θF`.
//!
//! The seed writes (4.12) as the torque the trainee applies; the limb-on-hand torque is its
//! negative. The forearm segment angle is measured from the table with the patient supine and
//! the upper arm resting on it: θF = 180° − elbow angle, so its weight pulls toward extension.

use crate::params::ForearmParams;

const G: f64 = 9.81;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Forearm {
    p: ForearmParams,
}

impl Forearm {
    pub(super) fn new(p: ForearmParams) -> Self {
        Self { p }
    }

    /// Limb-on-hand torque (positive toward flexion) of the rendered forearm at elbow angle
    /// `elbow_deg` with elbow acceleration `elbow_accel_dps2` (positive toward extension).
    pub(super) fn torque_nm(&self, elbow_deg: f64, elbow_accel_dps2: f64) -> f64 {
        let theta_f = (180.0 - elbow_deg).to_radians();
        let theta_f_dd = -elbow_accel_dps2.to_radians();
        -(self.p.inertia_kgm2 * theta_f_dd + self.p.mass_kg * G * self.p.com_m * theta_f.cos()) // (4.12)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_pulls_toward_extension_and_inertia_resists_acceleration() {
        let f = Forearm::new(ForearmParams {
            inertia_kgm2: 0.071,
            mass_kg: 1.63,
            com_m: 0.15,
        });
        // Forearm vertical (elbow 90°): no gravity torque.
        assert!(f.torque_nm(90.0, 0.0).abs() < 1e-12);
        // Extended (150°): the weight pushes the hand toward extension (negative).
        let w = f.torque_nm(150.0, 0.0);
        assert!((w + 1.63 * 9.81 * 0.15 * 30f64.to_radians().cos()).abs() < 1e-9);
        // Accelerating into extension, the limb pushes back toward flexion.
        assert!(f.torque_nm(90.0, 1000.0) > 0.0);
    }
}
