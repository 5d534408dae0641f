//! Hardware parameters: the simulated plant, the virtual trainee, controller gains and safety
//! limits of one trainer.

use super::ParamError;
use super::check::Check;
use protocol::TrainerKind;
use serde::Deserialize;

checked_params! {
    /// The two-mass SEA plant, joint-side coordinates (`q`, positive = the direction positive
    /// torque turns the joint: plantarflexion for the ankle, flexion for the arm).
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct PlantParams {
        pub spring_stiffness_nm_per_rad: f64 = range(1.0, 1e5),
        pub motor_inertia_kgm2: f64 = range(1e-6, 10.0),
        pub motor_damping_nm_s_per_rad: f64 = range(0.0, 100.0),
        pub efficiency: f64 = range(0.1, 1.0),
        pub torque_constant_nm_per_a: f64 = range(1e-3, 100.0),
        pub current_limit_a: f64 = range(0.01, 200.0),
        pub current_bandwidth_hz: f64 = range(1.0, 5000.0),
        pub coulomb_friction_nm: f64 = range(0.0, 20.0),
        pub stiction_nm: f64 = range(0.0, 20.0),
        pub stiction_velocity_dps: f64 = range(1e-3, 100.0),
        pub backlash_deg: f64 = range(0.0, 5.0),
        pub link_inertia_kgm2: f64 = range(1e-4, 10.0),
        pub link_mass_kg: f64 = range(0.0, 20.0),
        pub link_com_m: f64 = range(0.0, 1.0),
        pub link_damping_nm_s_per_rad: f64 = range(0.0, 10.0),
        /// +1 when gravity pulls the link toward +q, −1 toward −q.
        pub gravity_sign: f64 = range(-1.0, 1.0),
        /// Clinical angle = offset + sign · q (deg).
        pub angle_offset_deg: f64 = range(-360.0, 360.0),
        pub angle_sign: f64 = sign(),
        /// Mechanical stops, clinical angle.
        pub hard_stop_min_deg: f64 = range(-180.0, 180.0),
        pub hard_stop_max_deg: f64 = range(hard_stop_min_deg, 180.0),
        pub hard_stop_stiffness_nm_per_deg: f64 = range(0.0, 1e3),
        pub angle_bits: u32 = count(8, 24),
        pub motor_angle_resolution_rad: f64 = range(0.0, 0.1),
        pub deflection_resolution_rad: f64 = range(0.0, 0.1),
        pub angle_noise_deg: f64 = range(0.0, 5.0),
        pub deflection_noise_rad: f64 = range(0.0, 0.1),
        pub current_noise_a: f64 = range(0.0, 10.0),
        /// Load-cell sensitivity (ADC counts per newton of tap force).
        pub load_cell_counts_per_n: f64 = range(0.0, 1e4),
        /// Integration sub-steps per 1 ms tick.
        pub substeps: u32 = count(1, 100),
    }
}

checked_params! {
    /// The virtual trainee's hand.
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct TraineeParams {
        pub hand_stiffness_nm_per_deg: f64 = range(0.0, 50.0),
        pub hand_damping_nm_per_dps: f64 = range(0.0, 5.0),
        /// Holding stiffness for tap maneuvers (the foot is held still).
        pub hold_stiffness_nm_per_deg: f64 = range(0.0, 50.0),
        /// The most torque the trainee's hand can apply (it saturates there).
        pub push_limit_nm: f64 = range(0.0, 100.0),
        /// The examiner's effort on a stretch: the hand never leads the limb by more than this
        /// torque's worth of hand stiffness (the stretch waits for the limb instead of winding up).
        pub stretch_effort_nm: f64 = range(0.0, push_limit_nm),
        /// A stretch held up this long at the effort is an end-feel: the examiner turns back there.
        pub end_feel_ms: f64 = range(1.0, 5000.0),
        pub tap_force_n: f64 = range(0.0, 500.0),
        pub weak_tap_force_n: f64 = range(0.0, 500.0),
        pub tap_duration_ms: f64 = range(1.0, 100.0),
        pub contact_force_n: f64 = range(0.0, 100.0),
    }
}

checked_params! {
    /// Gains of the SEA torque controllers (seed 2.2C, 4.2C).
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct ControlParams {
        /// Outer torque loop: change of motor velocity per Nm of torque error.
        pub torque_kp_rad_s_per_nm: f64 = range(0.0, 100.0),
        pub torque_ki_rad_s2_per_nm: f64 = range(0.0, 1e4),
        /// The torque-loop P gain of the high-gain setting (seed table 4.4, column 4).
        pub hg_torque_kp_rad_s_per_nm: f64 = range(0.0, 100.0),
        pub hg_torque_ki_rad_s2_per_nm: f64 = range(0.0, 1e4),
        /// Middle velocity loop, motor current per rad/s of velocity error.
        pub velocity_kp_a_s_per_rad: f64 = range(0.0, 1e3),
        pub velocity_ki_a_per_rad: f64 = range(0.0, 1e5),
        pub link_velocity_filter_hz: f64 = range(1.0, 400.0),
        pub link_accel_filter_hz: f64 = range(1.0, 400.0),
        pub motor_velocity_filter_hz: f64 = range(1.0, 400.0),
        /// Low-pass on the wanted spring-torque rate fed forward as motor velocity.
        pub ff_rate_filter_hz: f64 = range(1.0, 400.0),
        /// Fraction of the ideal `τ̇d / ks` fed forward as motor velocity.
        #[serde(default = "default_one")]
        pub ff_rate_gain: f64 = range(0.0, 2.0),
        /// How far ahead the model's time-driven torque rate is taken for that feedforward, to
        /// make up for the lags on its way to the spring (the rate filter, the velocity and
        /// current loops, the computation delay); 0: the rate now.
        #[serde(default)]
        pub ff_lead_ms: f64 = range(0.0, 50.0),
        /// Fraction of the ideal `τ̇d / ks` fed forward for the rate the model foresees of its
        /// stretch-driven edges (`Rendered::stretch_rate_nm_s`); 0: none.
        #[serde(default)]
        pub ff_stretch_gain: f64 = range(0.0, 2.0),
        /// How far ahead that stretch-driven rate is taken, and how much further per Nm of the
        /// edge.
        #[serde(default)]
        pub ff_stretch_lead_ms: f64 = range(0.0, 50.0),
        #[serde(default)]
        pub ff_stretch_lead_ms_per_nm: f64 = range(0.0, 10.0),
        /// Low-pass on the motor reference acceleration of (4.13)'s `Im θ̈m_ref`; absent: the
        /// link acceleration filter's.
        #[serde(default)]
        pub motor_accel_filter_hz: Option<f64> = optional(1.0, 400.0),
        /// Nominal model used by (4.13) and (4.18).
        pub nominal_motor_inertia_kgm2: f64 = range(0.0, 10.0),
        pub nominal_torque_constant_nm_per_a: f64 = range(1e-3, 100.0),
        pub nominal_link_inertia_kgm2: f64 = range(0.0, 10.0),
        pub nominal_link_mass_kg: f64 = range(0.0, 20.0),
        pub nominal_link_com_m: f64 = range(0.0, 1.0),
        /// (4.15): Pn = n0 / (s² + d1 s + d0).
        pub dob_nominal: [f64; 3] = each(1e-3, 1e6),
        /// (4.16): Q = n0 / (s² + d1 s + d0).
        pub dob_filter: [f64; 3] = each(1e-3, 1e6),
        /// Largest disturbance compensation the DOB may add.
        pub dob_limit_nm: f64 = range(0.0, 100.0),
        /// Differentiate the drive-side link angle (motor angle − spring deflection, seed 4.2C:
        /// "θF was approximated by the … encoder reading on the actuator side") instead of the
        /// joint encoder: ~40× finer, so the velocity filter can be fast (less phase lag).
        #[serde(default)]
        pub drive_side_link_velocity: bool = unchecked(),
        /// Also feed the rate of the muscle torque forward as motor velocity (not in (4.13); the
        /// velocity-sourced form of the same feedforward).
        #[serde(default = "default_true")]
        pub feedforward_velocity: bool = unchecked(),
        /// A steady-state Kalman filter on the link (`LinkObserver`) in place of the
        /// double-differenced `IT θ̈F` of (4.18): the random-walk intensity of the hand's
        /// torque, Nm/√s. Absent: the filters above.
        #[serde(default)]
        pub link_observer_nm_per_sqrt_s: Option<f64> = optional(1e-3, 1e6),
        /// The joint encoder's noise for that filter (quantisation and noise), rad.
        #[serde(default = "default_angle_noise")]
        pub link_observer_angle_noise_rad: f64 = range(1e-7, 1e-1),
        /// With it, that filter also carries the hand torque's rate, a random walk of this
        /// intensity (Nm/s/√s). Absent: the hand's torque alone walks.
        #[serde(default)]
        pub link_observer_rate_nm_per_s_sqrt_s: Option<f64> = optional(1e-3, 1e8),
        /// With it, the link is also measured from the drive side (motor angle − spring
        /// deflection, the gear's backlash taken out: `DriveSideAngle`) while the spring is
        /// loaded, by that filter or, without it, by the velocity filter: that angle's noise,
        /// rad. Absent: the joint encoder alone (or, with `drive_side_link_velocity`, the drive
        /// side with its backlash).
        #[serde(default)]
        pub drive_side_angle_noise_rad: Option<f64> = optional(1e-8, 1e-2),
    }
}

fn default_angle_noise() -> f64 {
    1.4e-4
}

fn default_one() -> f64 {
    1.0
}

fn default_true() -> bool {
    true
}

checked_params! {
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct SafetyParams {
        /// The motor torque command's limit (joint side).
        pub torque_limit_nm: f64 = range(0.0, 100.0),
        /// The desired (rendered) torque's limit, what the trainee may be asked to feel;
        /// absent: the motor's. Lower than the motor's where the drive needs its headroom to
        /// move the spring (the motor's torque reaches the hand only through it).
        #[serde(default)]
        pub rendered_limit_nm: Option<f64> = optional(0.0, 100.0),
        pub slew_limit_nm_per_s: f64 = range(1.0, 1e6),
        pub stale_ticks: u32 = count(1, 1000),
        pub max_angle_step_deg: f64 = range(0.01, 90.0),
        pub rom_min_deg: f64 = range(-180.0, 180.0),
        pub rom_max_deg: f64 = range(rom_min_deg, 180.0),
        /// A soft bumper pushes back inside this margin of the ROM ends; beyond the ROM is a fault.
        pub bumper_margin_deg: f64 = range(0.0, 30.0),
        pub bumper_stiffness_nm_per_deg: f64 = range(0.0, 50.0),
        pub rom_fault_margin_deg: f64 = range(0.0, 60.0),
        pub clear_after_ticks: u32 = count(1, 100_000),
        pub overrun_us: f64 = range(10.0, 1e6),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HwParams {
    pub plant: PlantParams,
    pub trainee: TraineeParams,
    pub control: ControlParams,
    pub safety: SafetyParams,
}

impl HwParams {
    /// Checks every section's ranges.
    pub(crate) fn check(&self, c: &Check<'_>) -> Result<(), ParamError> {
        self.plant.check_ranges(c, "plant")?;
        self.trainee.check_ranges(c, "trainee")?;
        self.control.check_ranges(c, "control")?;
        self.safety.check_ranges(c, "safety")
    }
}

/// A named, versioned hardware set.
#[derive(Debug, Clone, PartialEq)]
pub struct HwSet {
    pub name: String,
    pub version: u32,
    pub trainer: TrainerKind,
    pub hw: HwParams,
}
