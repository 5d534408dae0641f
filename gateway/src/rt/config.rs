//! How to start the loop: [`RtConfig`] and the [`WaitStrategy`] for each deadline.

use crate::control::ControllerKind;
use crate::params::{HwParams, ParamError, ParamSet};
use protocol::{ConditionId, TrainerKind};

/// How to start the loop.
#[derive(Debug, Clone)]
pub struct RtConfig {
    pub trainer: TrainerKind,
    pub condition: ConditionId,
    pub params: ParamSet,
    pub hw: HwParams,
    pub controller: ControllerKind,
    pub autopilot: bool,
    pub jitter_pct: f64,
    /// Seeds the plant noise, the jitter draws and the trial ids.
    pub seed: u64,
    /// Try SCHED_FIFO and mlockall.
    pub realtime: bool,
    /// Plant friction, backlash, quantisation and noise.
    pub imperfect: bool,
    pub sample_capacity: usize,
    pub event_capacity: usize,
    pub command_capacity: usize,
    /// How the loop waits for each deadline.
    pub wait: WaitStrategy,
}

/// How the rt loop waits for the next tick's deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitStrategy {
    /// `clock_nanosleep` to the deadline: no CPU spent waiting, at the mercy of the scheduler.
    Sleep,
    /// `clock_nanosleep` to an adaptive margin before the deadline, then spin.
    #[default]
    Hybrid,
    /// Spin on the clock for the whole period: a core given to the loop. Never sleeping keeps
    /// a virtual CPU from halting, whose wake-up (not the scheduler) is what makes a sleeping
    /// loop miss on a VM; it costs the whole core, and a busier machine preempts it.
    Spin,
}

impl WaitStrategy {
    pub fn as_str(self) -> &'static str {
        match self {
            WaitStrategy::Sleep => "sleep",
            WaitStrategy::Hybrid => "hybrid",
            WaitStrategy::Spin => "spin",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown wait strategy `{0}` (expected sleep, hybrid or spin)")]
pub struct UnknownWait(pub String);

impl std::str::FromStr for WaitStrategy {
    type Err = UnknownWait;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "sleep" => Ok(WaitStrategy::Sleep),
            "hybrid" => Ok(WaitStrategy::Hybrid),
            "spin" => Ok(WaitStrategy::Spin),
            _ => Err(UnknownWait(s.to_string())),
        }
    }
}

impl RtConfig {
    /// A simulated trainer with the built-in default behaviour set and hardware.
    pub fn simulated(trainer: TrainerKind, condition: ConditionId) -> Result<Self, ParamError> {
        Ok(Self {
            trainer,
            condition,
            params: crate::params::default_behavior(trainer)?,
            hw: crate::params::sim_hardware(trainer)?.hw,
            controller: ControllerKind::research(trainer),
            autopilot: false,
            jitter_pct: 0.0,
            seed: 1,
            realtime: true,
            imperfect: true,
            sample_capacity: 4096,
            event_capacity: 1024,
            command_capacity: 64,
            wait: WaitStrategy::default(),
        })
    }

    pub fn with_autopilot(mut self, on: bool) -> Self {
        self.autopilot = on;
        self
    }
}
