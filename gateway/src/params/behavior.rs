//! Behaviour parameters: the seed's models (ch. 2–4; see ../shared/models.md).

use super::ParamError;
use super::SetId;
use super::check::Check;
use protocol::{ConditionId, TrainerKind};
use serde::Deserialize;

checked_params! {
    /// Ankle clonus (seed ch. 2, table 2.1, (2.2), (2.3)).
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct ClonusParams {
        /// Dorsiflexion speed that must be exceeded to trigger.
        pub trigger_velocity_dps: f64 = range(10.0, 2000.0),
        /// Dorsiflexion torque from the trainee that must be exceeded to trigger.
        pub trigger_torque_nm: f64 = range(0.1, 17.0),
        /// Dorsiflexion torque that sustains the oscillation once triggered.
        pub sustain_torque_nm: f64 = range(0.1, 17.0),
        /// A forefoot FSR above this force counts as hand contact.
        pub contact_threshold_n: f64 = range(0.01, 50.0),
        /// Inversion beyond this (negative I/E angle) blocks the trigger.
        pub inversion_tolerance_deg: f64 = range(0.0, 10.0),
        /// How long a fast-dorsiflexion event stays valid while the other criteria come true.
        pub trigger_window_ms: f64 = range(0.0, 1000.0),
        pub kp_clonus_nm_per_deg: f64 = range(0.0, 5.0),
        pub kd_clonus_nm_per_dps: f64 = range(0.0, 0.5),
        pub kp_nonclonus_nm_per_deg: f64 = range(0.0, 5.0),
        pub kd_nonclonus_nm_per_dps: f64 = range(0.0, 0.5),
        pub amplitude_deg: f64 = range(0.0, 15.0),
        pub mean_deg: f64 = range(-30.0, 30.0),
        pub frequency_hz: f64 = range(0.5, 20.0),
        /// Consecutive beats that make a clonus `sustained` (the seed's clinical definition: 5).
        pub sustained_beats: u32 = count(1, 100),
        /// Angle excursion that separates one beat from noise.
        pub beat_hysteresis_deg: f64 = range(0.01, 10.0),
        /// Low-pass applied to the trainee torque before the sustain check (averages a beat).
        pub sustain_filter_hz: f64 = range(0.1, 50.0),
        /// Cross-fade between the two impedance modes, so switching is not a torque step.
        pub mode_blend_ms: f64 = range(0.0, 500.0),
    }
}

checked_params! {
    /// Achilles tendon reflex, DTR 2–4 (seed ch. 3, (3.1)–(3.3), fig. 3.3).
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct DtrParams {
        pub foot_inertia_kgm2: f64 = range(0.0, 1.0),
        pub foot_mass_kg: f64 = range(0.0, 10.0),
        pub foot_com_m: f64 = range(0.0, 0.5),
        pub kp_nm_per_deg: f64 = range(0.0, 5.0),
        pub kd_nm_s_per_rad: f64 = range(0.0, 10.0),
        /// Equilibrium of the joint impedance, positive = plantarflexion.
        pub equilibrium_deg: f64 = range(-30.0, 30.0),
        /// Load-cell calibration `F = gain·ADC + offset`.
        pub adc_gain_n_per_count: f64 = range(1e-6, 100.0),
        pub adc_offset_n: f64 = range(-100.0, 100.0),
        pub tap_filter_hz: f64 = range(1.0, 400.0),
        /// Filtered tap force a valid tap must exceed, for DTR 2, 3, 4.
        pub tap_threshold_n: [f64; 3] = each(0.5, 200.0),
        /// Filtered force below which a tap is over (its peak is then judged).
        pub tap_release_n: f64 = range(0.0, 100.0),
        pub tap_angle_min_deg: f64 = range(-30.0, 30.0),
        pub tap_angle_max_deg: f64 = range(tap_angle_min_deg, 30.0),
        pub sweet_spot_length_mm: f64 = range(1.0, 100.0),
        pub sweet_spot_width_mm: f64 = range(1.0, 100.0),
        pub mock_force_n: f64 = range(0.0, 200.0),
        pub mock_duration_ms: f64 = range(1.0, 200.0),
        pub delay_ms: f64 = range(0.0, 500.0),
        /// Reflex gain G for DTR 2, 3, 4 (ratios 6 : 8 : 16.5, scaled for a 2 Nm DTR-2 peak).
        pub gain_nm_per_n: [f64; 3] = each(0.0, 1000.0),
        pub first_order_pole_rad_s: f64 = range(0.1, 1000.0),
        pub omega_n_rad_s: f64 = range(0.1, 1000.0),
        pub zeta: f64 = range(0.05, 5.0),
        pub dtr4_clonus_beats: u32 = count(0, 20),
        pub dtr4_clonus_frequency_hz: f64 = range(0.5, 20.0),
        pub dtr4_clonus_amplitude_nm: f64 = range(0.0, 10.0),
        /// When the DTR-4 clonus beats start, after the tap is accepted.
        pub dtr4_clonus_start_ms: f64 = range(0.0, 3000.0),
        /// No new tap is accepted for this long after a valid one.
        pub tap_refractory_ms: f64 = range(0.0, 10000.0),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnkleParams {
    pub clonus: ClonusParams,
    pub dtr: DtrParams,
}

checked_params! {
    /// The rendered human forearm (4.12).
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct ForearmParams {
        pub inertia_kgm2: f64 = range(0.0, 1.0),
        pub mass_kg: f64 = range(0.0, 10.0),
        pub com_m: f64 = range(0.0, 0.5),
    }
}

checked_params! {
    /// Lead-pipe rigidity (4.1).
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct LeadPipeParams {
        pub velocity_threshold_dps: f64 = range(1.0, 1000.0),
        /// τavg for UPDRS 1, 2, 3 while flexing.
        pub flexion_nm: [f64; 3] = each(0.0, 20.0),
        /// τavg for UPDRS 1, 2, 3 while extending.
        pub extension_nm: [f64; 3] = each(0.0, 20.0),
    }
}

checked_params! {
    /// Cogwheel rigidity (4.2).
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct CogwheelParams {
        /// Cogs per second: the rectified modulation `|sin(π f t)|` repeats at `f`.
        pub frequency_hz: f64 = range(0.5, 30.0),
        pub ema_forgetting: f64 = range(0.0, 0.999),
        /// τavg scale for UPDRS 1, 2, 3 relative to lead-pipe (clinicians: CR too strong at 1–2).
        pub scale: [f64; 3] = each(0.0, 3.0),
    }
}

checked_params! {
    /// Spasticity, Park et al. model with the seed's table 4.1 ((4.3)–(4.7)).
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct SpasticityParams {
        pub pre_damping_nm_per_dps: f64 = range(0.0, 1.0),
        pub velocity_gate_dps: f64 = range(0.0, 1000.0),
        pub catch_angle_deg: [f64; 4] = each(45.0, 150.0),
        /// H, applied to the stretch velocity in rad/s (see models.md).
        pub h_nm_per_rad_s: [f64; 4] = each(0.0, 20.0),
        pub q: [f64; 4] = each(0.0, 1.0),
        pub rom_deg: [f64; 4] = each(45.0, 150.0),
        pub d_deg: [f64; 4] = each(0.1, 200.0),
        pub k_post_nm_per_deg: [f64; 4] = each(0.0, 2.0),
        pub b_post_nm_per_dps: f64 = range(0.0, 1.0),
        pub k_rom_nm_per_deg: f64 = range(0.0, 5.0),
        pub b_rom_nm_per_dps: f64 = range(0.0, 1.0),
        pub beta_per_s: f64 = range(0.1, 10000.0),
        /// Stretch speed that starts a pre-catch phase.
        pub motion_start_dps: f64 = range(0.0, 200.0),
        /// Speed against the stretch that counts as reversing (reset phase).
        pub reversal_dps: f64 = range(0.0, 500.0),
        /// How far back from the furthest stretch the limb must have gone to count as reversing.
        pub reversal_deg: f64 = range(0.0, 45.0),
        /// Rise time (raised cosine) of the catch and release edges per MAS level: a muscle
        /// cannot step its torque (electromechanical delay + twitch rise, tens of ms).
        pub edge_ms: [f64; 4] = every(0.0, 200.0),
        /// The catch's onset and the release driven by the stretch: each edge is a raised
        /// cosine over this many degrees of stretch past where it starts (0: time-driven, by
        /// `edge_ms`). Absent in sets written before it: 0.
        #[serde(default)]
        pub onset_deg: [f64; 4] = every(0.0, 10.0),
        /// Triceps angles mirror the biceps ones: θ_triceps = mirror − θ_biceps.
        pub mirror_sum_deg: f64 = range(90.0, 300.0),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmParams {
    pub forearm: ForearmParams,
    pub lead_pipe: LeadPipeParams,
    pub cogwheel: CogwheelParams,
    pub spasticity: SpasticityParams,
}

impl AnkleParams {
    /// Checks every section's ranges.
    pub(crate) fn check(&self, c: &Check<'_>) -> Result<(), ParamError> {
        self.clonus.check_ranges(c, "clonus")?;
        self.dtr.check_ranges(c, "dtr")
    }
}

impl ArmParams {
    /// Checks every section's ranges, and that no catch lies beyond its range of motion.
    pub(crate) fn check(&self, c: &Check<'_>) -> Result<(), ParamError> {
        self.forearm.check_ranges(c, "forearm")?;
        self.lead_pipe.check_ranges(c, "lead_pipe")?;
        self.cogwheel.check_ranges(c, "cogwheel")?;
        let s = &self.spasticity;
        s.check_ranges(c, "spasticity")?;
        for i in 0..4 {
            if s.catch_angle_deg[i] > s.rom_deg[i] {
                return Err(c.invalid(
                    &format!("spasticity.catch_angle_deg[{i}]"),
                    format!("must not exceed spasticity.rom_deg[{i}]"),
                ));
            }
        }
        Ok(())
    }
}

/// The behaviour parameters of one trainer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BehaviorParams {
    Ankle(AnkleParams),
    Arm(ArmParams),
}

impl BehaviorParams {
    pub fn trainer(&self) -> TrainerKind {
        match self {
            BehaviorParams::Ankle(_) => TrainerKind::Ankle,
            BehaviorParams::Arm(_) => TrainerKind::Arm,
        }
    }
}

/// A named, versioned behaviour set.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSet {
    pub name: String,
    pub version: u32,
    pub description: String,
    pub behavior: BehaviorParams,
}

impl ParamSet {
    pub fn id(&self) -> SetId {
        SetId::new(&self.name, self.version)
    }
    pub fn trainer(&self) -> TrainerKind {
        self.behavior.trainer()
    }
}

impl BehaviorParams {
    /// The technique thresholds of a trial run with this set (jitter already applied):
    /// [`technique::Thresholds::for_trial`] reading the typed set, so a Day-2 trial is graded
    /// against Day 2's 2 Nm sustaining torque. The server reads the same names from the set's
    /// JSON and the record's jitter map. Allocation-free (it runs when the rt loop starts a
    /// trial).
    pub fn technique_thresholds(&self, condition: ConditionId) -> technique::Thresholds {
        let params = self;
        let param = |name: &str, level: Option<usize>| -> Option<f64> {
            match params {
                BehaviorParams::Ankle(a) => match (name, level) {
                    ("clonus.trigger_velocity_dps", None) => Some(a.clonus.trigger_velocity_dps),
                    ("clonus.sustain_torque_nm", None) => Some(a.clonus.sustain_torque_nm),
                    ("clonus.inversion_tolerance_deg", None) => {
                        Some(a.clonus.inversion_tolerance_deg)
                    }
                    ("dtr.tap_threshold_n", Some(i)) => a.dtr.tap_threshold_n.get(i).copied(),
                    _ => None,
                },
                BehaviorParams::Arm(a) => match name {
                    "spasticity.velocity_gate_dps" => Some(a.spasticity.velocity_gate_dps),
                    _ => None,
                },
            }
        };
        technique::Thresholds::for_trial(condition, param, |_| None)
    }
}
