//! One tick of the trace, as the loop hands it to the link and to `simulate`.

use protocol::Phase;

/// One tick of the trace (the contract's sample fields).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Sample {
    pub tick: u64,
    pub t_s: f64,
    pub angle_deg: f64,
    pub velocity_dps: f64,
    /// What the behaviour model asks the trainee to feel (limb on hand).
    pub torque_desired_nm: f64,
    /// What the trainee feels: the plant's truth in simulation, the estimate on hardware.
    pub torque_user_nm: f64,
    /// (4.18) from the spring deflection.
    pub torque_estimated_nm: f64,
    pub motor_current_a: f64,
    /// The current commanded this tick, after the safety limits.
    pub motor_command_a: f64,
    pub phase: Phase,
    /// Ankle: bit `i` set when plantar FSR `i` is above the clonus contact threshold.
    pub fsr_contact_mask: u8,
    /// Ankle: inversion/eversion angle, inversion negative.
    pub inversion_deg: f64,
    /// Ankle: the calibrated, unfiltered tendon load-cell force `F = 0.56·ADC − 0.011`.
    pub tap_force_n: f64,
    /// Ankle: where the hammer is relative to the sweet spot's centre (along, across), mm.
    pub tap_position_mm: [f64; 2],
}
