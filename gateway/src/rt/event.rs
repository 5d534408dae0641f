//! What the loop reports: [`RtEvent`]s (with the tick they happened on) into an
//! [`EventSink`], among them a finished trial's [`TrialEnd`].

use super::command::Refusal;
use crate::behavior::TapReject;
use crate::control::ControllerKind;
use crate::params::SetId;
use crate::safety::FaultKind;
use protocol::{ConditionId, Maneuver};
use uuid::Uuid;

/// What happened, with the tick it happened on.
#[derive(Debug, Clone, PartialEq)]
pub struct RtEvent {
    pub tick: u64,
    pub trial_id: Option<Uuid>,
    pub kind: RtEventKind,
}

#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum RtEventKind {
    ConditionSelected {
        condition: ConditionId,
        set: SetId,
    },
    TrialStarted {
        condition: ConditionId,
        maneuver: Option<Maneuver>,
    },
    TrialEnded(TrialEnd),
    ClonusTriggered,
    ClonusBeat {
        beats: u32,
    },
    ClonusSustained {
        beats: u32,
    },
    ClonusStopped,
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
    },
    Fault(FaultKind),
    FaultCleared,
    EStop,
    EStopReset,
    Refused(Refusal),
}

impl RtEventKind {
    /// The wire event kind (`None` for local bookkeeping the wire does not carry).
    pub fn protocol_kind(&self) -> Option<protocol::EventKind> {
        use protocol::EventKind as K;
        Some(match self {
            RtEventKind::TrialStarted { .. } => K::TrialStarted,
            RtEventKind::TrialEnded(_) => K::TrialEnded,
            RtEventKind::ClonusTriggered => K::ClonusTriggered,
            RtEventKind::ClonusBeat { .. } => K::ClonusBeat,
            RtEventKind::ClonusSustained { .. } => K::ClonusSustained,
            RtEventKind::ValidTap { .. } => K::ValidTap,
            RtEventKind::InvalidTap { .. } => K::InvalidTap,
            RtEventKind::Catch { .. } => K::Catch,
            RtEventKind::Fault(_) => K::Fault,
            RtEventKind::FaultCleared => K::FaultCleared,
            RtEventKind::EStop => K::EStop,
            RtEventKind::ConditionSelected { .. }
            | RtEventKind::ClonusStopped
            | RtEventKind::EStopReset
            | RtEventKind::Refused(_) => return None,
        })
    }

    /// A short snake_case name (the `kind` of the contract's summary `events`).
    pub fn name(&self) -> &'static str {
        match self {
            RtEventKind::ConditionSelected { .. } => "condition_selected",
            RtEventKind::TrialStarted { .. } => "trial_started",
            RtEventKind::TrialEnded(_) => "trial_ended",
            RtEventKind::ClonusTriggered => "clonus_triggered",
            RtEventKind::ClonusBeat { .. } => "clonus_beat",
            RtEventKind::ClonusSustained { .. } => "clonus_sustained",
            RtEventKind::ClonusStopped => "clonus_stopped",
            RtEventKind::ValidTap { .. } => "valid_tap",
            RtEventKind::InvalidTap { .. } => "invalid_tap",
            RtEventKind::Catch { .. } => "catch",
            RtEventKind::Fault(_) => "fault",
            RtEventKind::FaultCleared => "fault_cleared",
            RtEventKind::EStop => "e_stop",
            RtEventKind::EStopReset => "e_stop_reset",
            RtEventKind::Refused(_) => "refused",
        }
    }

    /// Human-readable detail (allocates: call it on the async side).
    pub fn detail(&self) -> Option<String> {
        match self {
            RtEventKind::ConditionSelected { condition, set } => {
                Some(format!("{condition} with {set}"))
            }
            RtEventKind::TrialStarted {
                condition,
                maneuver,
            } => Some(match maneuver {
                Some(m) => format!("{condition}, {m}"),
                None => condition.to_string(),
            }),
            RtEventKind::ClonusBeat { beats } | RtEventKind::ClonusSustained { beats } => {
                Some(format!("{beats} beats"))
            }
            RtEventKind::ValidTap {
                peak_force_n,
                angle_deg,
            } => Some(format!("{peak_force_n:.1} N at {angle_deg:.1}°")),
            RtEventKind::InvalidTap {
                reason,
                peak_force_n,
                angle_deg,
            } => Some(format!(
                "{}: {peak_force_n:.1} N at {angle_deg:.1}°",
                reason.as_str()
            )),
            RtEventKind::Catch { angle_deg } => Some(format!("at {angle_deg:.1}°")),
            RtEventKind::Fault(f) => Some(f.as_str().to_string()),
            RtEventKind::Refused(r) => Some(r.as_str().to_string()),
            RtEventKind::TrialEnded(end) => Some(format!(
                "{} samples, rmse {:.3} Nm",
                end.samples,
                end.summary.rmse_nm.unwrap_or(f64::NAN)
            )),
            _ => None,
        }
    }
}

/// Where the engine's events go: a ring in the rt loop, a Vec in `simulate`.
pub trait EventSink {
    fn emit(&mut self, e: RtEvent);
}

impl EventSink for Vec<RtEvent> {
    fn emit(&mut self, e: RtEvent) {
        self.push(e);
    }
}

/// A finished trial as the loop knows it: what the trial record needs beside the trace, and
/// the contract's summary. It crosses the event ring inline; the summary's technique list is
/// left empty here (an empty `Vec` does not allocate) and is computed from the recorded trace
/// on the async side.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialEnd {
    pub trial_id: Uuid,
    pub condition: ConditionId,
    pub parameter_set: SetId,
    pub maneuver: Option<Maneuver>,
    pub controller: ControllerKind,
    pub jitter_pct: f64,
    /// The factors drawn for this trial, named by [`crate::behavior::jitter::keys`].
    pub jitter_factors: [f64; 4],
    /// What the trial's technique is graded against: its own set's thresholds, jitter
    /// applied ([`crate::params::BehaviorParams::technique_thresholds`]).
    pub thresholds: technique::Thresholds,
    pub start_tick: u64,
    pub end_tick: u64,
    pub samples: u64,
    pub tap_angle_deg: Option<f64>,
    pub tap_force_n: Option<f64>,
    pub faults: u32,
    pub summary: protocol::TrialSummary,
}
