//! Where the technique is judged, drawn over the traces so the trainee sees how close a
//! manoeuvre came: the seed's thresholds for clonus induction, tendon taps and stretches.
//!
//! Angles follow the gateway's convention: dorsiflexion (DF) negative, 0 = neutral; a
//! positive torque is plantarflexion / flexion. Velocity and torque thresholds are drawn on
//! both sides of zero because they are judged on magnitude.

use protocol::{EventKind, TrainerKind};

/// A horizontal line at `value` on one channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    pub value: f32,
    pub label: &'static str,
}

/// A shaded band between `lo` and `hi` on one channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    pub lo: f32,
    pub hi: f32,
    pub label: &'static str,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Guides {
    pub angle_bands: &'static [Band],
    pub velocity_lines: &'static [Line],
    pub torque_lines: &'static [Line],
    /// The catch angle of the last stretch is drawn when one was reported.
    pub shows_catch_angle: bool,
    /// Thresholds on quantities the live trace does not carry (the tap force).
    pub notes: &'static [&'static str],
}

/// Clonus is induced by a dorsiflexion faster than 200 °/s, then held with more than 3 Nm.
const CLONUS_VELOCITY_DPS: f32 = 200.0;
const CLONUS_HOLD_NM: f32 = 3.0;
/// A tap counts with the foot between neutral and 10° of dorsiflexion, and at least 13 N.
const TAP_WINDOW_DEG: (f32, f32) = (-10.0, 0.0);
/// A stretch is judged fast above 60 °/s.
const STRETCH_VELOCITY_DPS: f32 = 60.0;

const ANKLE: Guides = Guides {
    angle_bands: &[Band {
        lo: TAP_WINDOW_DEG.0,
        hi: TAP_WINDOW_DEG.1,
        label: "tap window 0–10° DF",
    }],
    velocity_lines: &[
        Line {
            value: CLONUS_VELOCITY_DPS,
            label: "200 °/s",
        },
        Line {
            value: -CLONUS_VELOCITY_DPS,
            label: "−200 °/s clonus",
        },
    ],
    torque_lines: &[
        Line {
            value: CLONUS_HOLD_NM,
            label: "3 Nm",
        },
        Line {
            value: -CLONUS_HOLD_NM,
            label: "−3 Nm hold",
        },
    ],
    shows_catch_angle: false,
    notes: &["Tap force threshold 13 N: valid and invalid taps are marked on the trace."],
};

const ARM: Guides = Guides {
    angle_bands: &[],
    velocity_lines: &[
        Line {
            value: STRETCH_VELOCITY_DPS,
            label: "60 °/s stretch",
        },
        Line {
            value: -STRETCH_VELOCITY_DPS,
            label: "−60 °/s",
        },
    ],
    torque_lines: &[],
    shows_catch_angle: true,
    notes: &[],
};

pub fn for_trainer(trainer: TrainerKind) -> Guides {
    match trainer {
        TrainerKind::Ankle => ANKLE,
        TrainerKind::Arm => ARM,
    }
}

/// Colour and short label of an event marker.
pub fn marker_style(kind: &EventKind) -> (&'static str, &'static str) {
    match kind {
        EventKind::TrialStarted => ("#1f5fbf", "start"),
        EventKind::TrialEnded => ("#1f5fbf", "end"),
        EventKind::ClonusTriggered => ("#a05a00", "clonus"),
        EventKind::ClonusBeat => ("#c98a2b", "beat"),
        EventKind::ClonusSustained => ("#7a3f00", "sustained"),
        EventKind::ValidTap => ("#1e7a3c", "tap ✓"),
        EventKind::InvalidTap => ("#b3261e", "tap ✗"),
        EventKind::Catch => ("#6b2fa0", "catch"),
        EventKind::Fault => ("#b3261e", "fault"),
        EventKind::FaultCleared => ("#1e7a3c", "cleared"),
        EventKind::EStop => ("#b3261e", "E-STOP"),
    }
}

/// People's name for an event in the event list.
pub fn event_label(kind: &EventKind) -> &'static str {
    match kind {
        EventKind::TrialStarted => "Trial started",
        EventKind::TrialEnded => "Trial ended",
        EventKind::ClonusTriggered => "Clonus triggered",
        EventKind::ClonusBeat => "Clonus beat",
        EventKind::ClonusSustained => "Clonus sustained",
        EventKind::ValidTap => "Valid tap",
        EventKind::InvalidTap => "Invalid tap",
        EventKind::Catch => "Catch",
        EventKind::Fault => "Fault",
        EventKind::FaultCleared => "Fault cleared",
        EventKind::EStop => "Emergency stop",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_trainer_gets_its_own_thresholds() {
        let ankle = for_trainer(TrainerKind::Ankle);
        assert!(ankle.velocity_lines.iter().any(|l| l.value == -200.0));
        assert!(ankle.torque_lines.iter().any(|l| l.value.abs() == 3.0));
        assert_eq!(
            (ankle.angle_bands[0].lo, ankle.angle_bands[0].hi),
            (-10.0, 0.0)
        );
        let arm = for_trainer(TrainerKind::Arm);
        assert!(arm.velocity_lines.iter().all(|l| l.value.abs() == 60.0));
        assert!(arm.shows_catch_angle && !ankle.shows_catch_angle);
    }
}
