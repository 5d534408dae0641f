//! The arm trainer's conditions: healthy, lead-pipe, cogwheel, biceps and triceps spasticity,
//! each on top of the rendered human forearm: `τuser_d = τmuscle + τdyn` (4.8).

use super::cogwheel::Cogwheel;
use super::forearm::Forearm;
use super::lead_pipe::LeadPipe;
use super::spasticity::{Muscle, SpPhase, Spasticity};
use super::{ModelEvent, ModelInput, Rendered};
use crate::params::ArmParams;
use protocol::ConditionId;
use protocol::Phase;

#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)] // Inline on purpose: the rt thread never allocates.
enum Tone {
    Healthy,
    LeadPipe(LeadPipe),
    Cogwheel(Cogwheel),
    Spasticity(Spasticity),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmModel {
    forearm: Forearm,
    tone: Tone,
}

impl ArmModel {
    /// `condition` must be an arm condition; ankle ones render as healthy.
    pub fn new(condition: ConditionId, p: &ArmParams, dt_s: f64) -> Self {
        let tone = match condition {
            ConditionId::LeadPipe(s) => Tone::LeadPipe(LeadPipe::new(p.lead_pipe, s)),
            ConditionId::Cogwheel(s) => Tone::Cogwheel(Cogwheel::new(p.cogwheel, p.lead_pipe, s)),
            ConditionId::SpBiceps(s) => {
                Tone::Spasticity(Spasticity::new(p.spasticity, Muscle::Biceps, s, dt_s))
            }
            ConditionId::SpTriceps(s) => {
                Tone::Spasticity(Spasticity::new(p.spasticity, Muscle::Triceps, s, dt_s))
            }
            _ => Tone::Healthy,
        };
        Self {
            forearm: Forearm::new(p.forearm),
            tone,
        }
    }

    pub fn step(&mut self, i: &ModelInput) -> (Rendered, Option<ModelEvent>) {
        let mut event = None;
        let mut time_rate = 0.0;
        let mut stretch_rate = 0.0;
        let (muscle, phase) = match &mut self.tone {
            Tone::Healthy => (0.0, Phase::Passive),
            Tone::LeadPipe(m) => (m.torque_nm(i.velocity_dps), Phase::Rigid),
            Tone::Cogwheel(m) => {
                let tau = m.step(i.t_s, i.velocity_dps, i.rate_lead_s);
                time_rate = m.time_rate_nm_s();
                (tau, Phase::Rigid)
            }
            Tone::Spasticity(m) => {
                let (tau, onset) = m.step(i.t_s, i.angle_deg, i.velocity_dps);
                if let Some(o) = onset {
                    event = Some(ModelEvent::Catch {
                        angle_deg: o.angle_deg,
                        velocity_dps: o.stretch_velocity_dps,
                    });
                }
                time_rate = m.time_rate_at_nm_s(i.t_s + i.rate_lead_s);
                stretch_rate = m.stretch_rate_at_nm_s(
                    i.t_s,
                    i.angle_deg,
                    i.velocity_dps,
                    i.stretch_lead_s,
                    i.stretch_lead_s_per_nm,
                );
                let phase = match m.phase() {
                    SpPhase::PreCatch => Phase::PreCatch,
                    SpPhase::CatchOnset => Phase::CatchOnset,
                    SpPhase::Catch => Phase::Catch,
                    SpPhase::PostCatch => Phase::PostCatch,
                    SpPhase::Reset => Phase::Reset,
                };
                (tau, phase)
            }
        };
        let dyn_nm = self.forearm.torque_nm(i.angle_deg, i.accel_dps2);
        (
            Rendered {
                torque_nm: muscle + dyn_nm, // (4.8)
                muscle_torque_nm: muscle,
                time_rate_nm_s: Some(time_rate),
                stretch_rate_nm_s: stretch_rate,
                phase,
            },
            event,
        )
    }
}
