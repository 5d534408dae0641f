//! What the async side (or the autopilot) asks of the loop, and why the loop may refuse.

use crate::control::ControllerKind;
use crate::hw::SimFault;
use crate::params::{BehaviorParams, SetId};
use protocol::{ConditionId, Maneuver};
use uuid::Uuid;

/// A command from the async side (or the autopilot), applied between two ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum RtCommand {
    SelectCondition {
        condition: ConditionId,
        set: SetId,
        params: BehaviorParams,
    },
    StartTrial {
        trial_id: Uuid,
        maneuver: Option<Maneuver>,
    },
    StopTrial,
    SetJitter {
        jitter_pct: f64,
    },
    SetController(ControllerKind),
    EStop,
    ResetEStop,
    /// Forwarded to the trainer (simulated trainers only).
    Inject(SimFault),
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Refusal {
    WrongTrainer,
    TrialRunning,
    NoTrial,
    Faulted,
    BadJitter,
    ManeuverForOtherTrainer,
}

impl Refusal {
    pub fn as_str(self) -> &'static str {
        match self {
            Refusal::WrongTrainer => "the parameter set or condition is for the other trainer",
            Refusal::TrialRunning => "a trial is running",
            Refusal::NoTrial => "no trial is running",
            Refusal::Faulted => "a fault is active",
            Refusal::BadJitter => "jitter must be within 0..=50 %",
            Refusal::ManeuverForOtherTrainer => "the maneuver is for the other trainer",
        }
    }
}
