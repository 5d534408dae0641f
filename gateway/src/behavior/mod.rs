//! The seed's behaviour models: one module per model, each a plain struct with a `step` that
//! turns the limb's measured kinematics (and, where the model needs them, the trainee's torque,
//! hand contact and tap force) into the torque the trainee should feel.
//!
//! Sign convention of every torque here: the torque the simulated limb exerts on the
//! trainee's hand, positive toward plantarflexion (ankle) or flexion (arm). Angles are the
//! clinical ones: ankle DF negative; elbow 45° flexed … 150° extended. Where the seed writes a
//! term in the opposite (trainee-applied) convention, the code says so beside the equation.
//!
//! [`Model`] dispatches on the condition; [`jitter`] applies the per-trial random variation.

mod arm;
pub mod clonus;
mod cogwheel;
mod forearm;
mod lead_pipe;
mod spasticity;
mod tendon_reflex;

use crate::params::{AnkleParams, ArmParams, BehaviorParams};
use protocol::{ConditionId, Phase};

/// What a model renders this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rendered {
    /// Desired interaction torque (limb on hand).
    pub torque_nm: f64,
    /// The muscle part of it (the feedforward (4.13) uses it); equals `torque_nm` on the ankle.
    pub muscle_torque_nm: f64,
    /// Rate of the time-driven part of the muscle torque (cogwheel modulation, catch and
    /// release edges, reset decay), taken `ModelInput::rate_lead_s` ahead where the model
    /// knows it: fed forward as a spring deflection rate. `None` (the
    /// ankle models): the controller differentiates the whole muscle torque instead.
    pub time_rate_nm_s: Option<f64>,
    /// Rate of the part of the muscle torque driven by the stretch that the model foresees at
    /// the present stretch speed (the spasticity catch's onset and release), taken
    /// `ModelInput::stretch_lead_s` (+ `stretch_lead_s_per_nm` per Nm of the edge) ahead: fed
    /// forward with its own gain. Zero where there is none.
    pub stretch_rate_nm_s: f64,
    pub phase: Phase,
}

/// Why a tap was not accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TapReject {
    TooWeak,
    OffAngle,
    OffSpot,
    Refractory,
}

impl TapReject {
    pub fn as_str(self) -> &'static str {
        match self {
            TapReject::TooWeak => "too_weak",
            TapReject::OffAngle => "off_angle",
            TapReject::OffSpot => "off_spot",
            TapReject::Refractory => "refractory",
        }
    }
}

/// Something a model noticed this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ModelEvent {
    ClonusTriggered,
    ClonusBeat {
        beats: u32,
    },
    ClonusSustained {
        beats: u32,
    },
    ClonusStopped,
    /// A valid tap crossed its threshold this tick: the reflex's mock input starts now. The
    /// [`ModelEvent::ValidTap`] with the tap's peak force follows once the force has peaked.
    TapAccepted {
        angle_deg: f64,
    },
    /// A valid tap's filtered peak force, reported on the tick the force turns down; the
    /// angle is the ankle's at the threshold crossing.
    ValidTap {
        peak_force_n: f64,
        angle_deg: f64,
    },
    InvalidTap {
        reason: TapReject,
        peak_force_n: f64,
        angle_deg: f64,
    },
    Catch {
        angle_deg: f64,
        velocity_dps: f64,
    },
}

/// Everything any model may read in one tick (clinical angles, estimated torques).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ModelInput {
    pub t_s: f64,
    pub angle_deg: f64,
    pub velocity_dps: f64,
    pub accel_dps2: f64,
    /// Estimated interaction torque, limb on hand (positive PF / flexion).
    pub interaction_torque_nm: f64,
    pub max_fsr_n: f64,
    pub inversion_deg: f64,
    pub tap_adc: f64,
    /// Where the hammer landed relative to the sweet spot's centre (along, across), mm.
    pub tap_position_mm: [f64; 2],
    /// How far ahead the controller wants the time-driven rate (`Rendered::time_rate_nm_s`):
    /// where a model knows its own future (a clock, an edge under way, a scheduled release, a
    /// decay), it reports the rate that far ahead.
    pub rate_lead_s: f64,
    /// How far ahead the foreseen stretch-driven rate (`Rendered::stretch_rate_nm_s`) is
    /// wanted, and how much further per Nm of the edge under way (a bigger edge takes the
    /// drive longer to build).
    pub stretch_lead_s: f64,
    pub stretch_lead_s_per_nm: f64,
}

/// The active behaviour model of a trainer.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Model {
    Clonus(clonus::Clonus),
    Reflex(tendon_reflex::TendonReflex),
    Arm(arm::ArmModel),
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("condition {condition} is not rendered by the {trainer} parameter set")]
    WrongTrainer {
        condition: ConditionId,
        trainer: protocol::TrainerKind,
    },
}

impl Model {
    pub fn new(
        condition: ConditionId,
        params: &BehaviorParams,
        dt_s: f64,
    ) -> Result<Self, ModelError> {
        let wrong = || ModelError::WrongTrainer {
            condition,
            trainer: params.trainer(),
        };
        match (condition, params) {
            (ConditionId::Clonus, BehaviorParams::Ankle(a)) => {
                Ok(Model::Clonus(clonus::Clonus::new(a.clonus, dt_s)))
            }
            (ConditionId::Dtr(level), BehaviorParams::Ankle(a)) => Ok(Model::Reflex(
                tendon_reflex::TendonReflex::new(a.dtr, level, dt_s),
            )),
            (c, BehaviorParams::Arm(a)) if c.trainer() == protocol::TrainerKind::Arm => {
                Ok(Model::Arm(arm::ArmModel::new(c, a, dt_s)))
            }
            _ => Err(wrong()),
        }
    }

    pub fn step(&mut self, i: &ModelInput) -> (Rendered, Option<ModelEvent>) {
        match self {
            Model::Clonus(m) => m.step(&clonus::ClonusInput {
                t_s: i.t_s,
                angle_deg: i.angle_deg,
                velocity_dps: i.velocity_dps,
                df_torque_nm: i.interaction_torque_nm,
                max_fsr_n: i.max_fsr_n,
                inversion_deg: i.inversion_deg,
            }),
            Model::Reflex(m) => m.step(i),
            Model::Arm(m) => m.step(i),
        }
    }
}

/// Per-trial random variation (seed 2.4): up to four multiplicative factors, each drawn in
/// `[1 − pct/100, 1 + pct/100]`, applied to the parameters a clinician would notice.
pub(crate) mod jitter {
    use super::*;

    /// The names of the jittered parameters of a condition, in factor order.
    pub(crate) fn keys(condition: ConditionId) -> [&'static str; 4] {
        match condition {
            ConditionId::Clonus => [
                "clonus.amplitude_deg",
                "clonus.frequency_hz",
                "clonus.sustain_torque_nm",
                "clonus.trigger_velocity_dps",
            ],
            ConditionId::Dtr(_) => [
                "dtr.gain_nm_per_n",
                "dtr.delay_ms",
                "dtr.omega_n_rad_s",
                "dtr.dtr4_clonus_amplitude_nm",
            ],
            ConditionId::Healthy => ["forearm.inertia_kgm2", "forearm.mass_kg", "", ""],
            ConditionId::LeadPipe(_) => [
                "lead_pipe.flexion_nm",
                "lead_pipe.extension_nm",
                "lead_pipe.velocity_threshold_dps",
                "",
            ],
            ConditionId::Cogwheel(_) => [
                "lead_pipe.flexion_nm",
                "lead_pipe.extension_nm",
                "cogwheel.frequency_hz",
                "",
            ],
            ConditionId::SpBiceps(_) | ConditionId::SpTriceps(_) => [
                "spasticity.catch_angle_deg",
                "spasticity.h_nm_per_rad_s",
                "spasticity.q",
                "spasticity.d_deg",
            ],
        }
    }

    /// Returns `params` with the condition's jitter factors applied.
    pub(crate) fn apply(
        condition: ConditionId,
        params: BehaviorParams,
        f: [f64; 4],
    ) -> BehaviorParams {
        match params {
            BehaviorParams::Ankle(a) => BehaviorParams::Ankle(ankle(condition, a, f)),
            BehaviorParams::Arm(a) => BehaviorParams::Arm(arm(condition, a, f)),
        }
    }

    fn ankle(condition: ConditionId, mut a: AnkleParams, f: [f64; 4]) -> AnkleParams {
        match condition {
            ConditionId::Clonus => {
                a.clonus.amplitude_deg *= f[0];
                a.clonus.frequency_hz *= f[1];
                a.clonus.sustain_torque_nm *= f[2];
                a.clonus.trigger_velocity_dps *= f[3];
            }
            ConditionId::Dtr(_) => {
                for g in &mut a.dtr.gain_nm_per_n {
                    *g *= f[0];
                }
                a.dtr.delay_ms *= f[1];
                a.dtr.omega_n_rad_s *= f[2];
                a.dtr.dtr4_clonus_amplitude_nm *= f[3];
            }
            _ => {}
        }
        a
    }

    fn arm(condition: ConditionId, mut a: ArmParams, f: [f64; 4]) -> ArmParams {
        match condition {
            ConditionId::Healthy => {
                a.forearm.inertia_kgm2 *= f[0];
                a.forearm.mass_kg *= f[1];
            }
            ConditionId::LeadPipe(_) | ConditionId::Cogwheel(_) => {
                for t in &mut a.lead_pipe.flexion_nm {
                    *t *= f[0];
                }
                for t in &mut a.lead_pipe.extension_nm {
                    *t *= f[1];
                }
                if matches!(condition, ConditionId::LeadPipe(_)) {
                    a.lead_pipe.velocity_threshold_dps *= f[2];
                } else {
                    a.cogwheel.frequency_hz *= f[2];
                }
            }
            ConditionId::SpBiceps(_) | ConditionId::SpTriceps(_) => {
                let s = &mut a.spasticity;
                for i in 0..4 {
                    // The catch must stay inside the ROM whatever the draw.
                    s.catch_angle_deg[i] = (s.catch_angle_deg[i] * f[0]).min(s.rom_deg[i]);
                    s.h_nm_per_rad_s[i] *= f[1];
                    s.q[i] = (s.q[i] * f[2]).min(1.0);
                    s.d_deg[i] *= f[3];
                }
            }
            _ => {}
        }
        a
    }
}
