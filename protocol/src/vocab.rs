//! The closed vocabularies of the wire and the REST API: each a Rust enum whose serde form is
//! the contract's string, so that a value outside the list is refused where it is decoded
//! instead of travelling on as a free string.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A string that is not one of an enum's names.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{found}` (expected one of: {expected})")]
pub struct UnknownValue {
    /// What the value names (`maneuver`, `mode`, …).
    pub what: &'static str,
    pub found: String,
    /// The accepted names, comma-separated.
    pub expected: String,
}

/// Defines an enum of contract names with `ALL`, `as_str`, `Display`, `FromStr` and serde.
macro_rules! wire_enum {
    ($(#[$meta:meta])* $name:ident ($what:literal) { $($(#[$vmeta:meta])* $variant:ident => $s:tt),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        #[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
        pub enum $name {
            $($(#[$vmeta])* #[serde(rename = $s)] $variant),+
        }
        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];
            /// The contract's name of the value.
            pub fn as_str(self) -> &'static str {
                match self { $($name::$variant => $s),+ }
            }
        }
        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }
        impl FromStr for $name {
            type Err = UnknownValue;
            fn from_str(raw: &str) -> Result<Self, UnknownValue> {
                match raw {
                    $($s => Ok($name::$variant),)+
                    other => Err(UnknownValue {
                        what: $what,
                        found: other.to_string(),
                        expected: [$($s),+].join(", "),
                    }),
                }
            }
        }
    };
}

wire_enum!(
    /// What a user may do; the server derives every authorization from it in one place.
    Role("role") { Student => "student", Instructor => "instructor", Researcher => "researcher", Admin => "admin" }
);
impl Role {
    /// Instructors and admins run devices and see cohorts.
    pub fn teaches(self) -> bool {
        matches!(self, Role::Instructor | Role::Admin)
    }

    /// Researchers and admins see studies and exports.
    pub fn researches(self) -> bool {
        matches!(self, Role::Researcher | Role::Admin)
    }
}

wire_enum!(
    /// Job title, as the research breaks results down by it.
    JobTitle("job title") {
        Student => "student", Resident => "resident", Physician => "physician",
        PhysicalTherapist => "physical_therapist", Nurse => "nurse", Other => "other"
    }
);
wire_enum!(
    /// Highest degree, as the research breaks results down by it.
    Degree("degree") { None => "none", Bachelor => "bachelor", Master => "master", Doctorate => "doctorate", Other => "other" }
);
wire_enum!(
    /// How a practice session runs: free practice, or one of the research's tests.
    SessionMode("mode") { Practice => "practice", Blind => "blind", Disclosed => "disclosed", Classification => "classification" }
);
wire_enum!(
    /// The trainee's position for the ankle trainer.
    Configuration("configuration") { Seated => "seated", Supine => "supine" }
);
wire_enum!(
    /// The test protocols of shared/models.md §5.
    TestProtocol("protocol") {
        ArmClassification => "arm-classification",
        DtrBlind => "dtr-blind",
        ClonusInduction => "clonus-induction"
    }
);
impl TestProtocol {
    /// The trainer the protocol runs on.
    pub fn trainer(self) -> crate::TrainerKind {
        match self {
            TestProtocol::ArmClassification => crate::TrainerKind::Arm,
            TestProtocol::DtrBlind | TestProtocol::ClonusInduction => crate::TrainerKind::Ankle,
        }
    }

    /// Whether the trainee must not learn the condition before the end.
    pub fn is_blind(self) -> bool {
        !matches!(self, TestProtocol::ClonusInduction)
    }
}

wire_enum!(
    /// A trial's clonus outcome as the research reports it.
    ClonusState("clonus state") { NoClonus => "no_clonus", Unsustained => "unsustained", Sustained => "sustained" }
);
wire_enum!(
    /// The virtual trainee's scripted maneuvers (the contract's names).
    Maneuver("maneuver") {
        /// Arm: through the ROM (45° → 150°) in 1 s and back in 1 s, paced by the limb.
        PassiveStretch => "passive-stretch",
        /// Arm: the same stretch slower than 30 °/s.
        SlowStretch => "slow-stretch",
        /// Ankle: dorsiflex faster than 200 °/s, then hold more than 3 Nm for 3 s.
        FastDorsiflexHold => "fast-dorsiflex-hold",
        /// Ankle: dorsiflex faster than 200 °/s, then let go.
        FastDorsiflexRelease => "fast-dorsiflex-release",
        /// Ankle: dorsiflex slowly (≈16 °/s peak) and hold.
        SlowDorsiflex => "slow-dorsiflex",
        /// Ankle: the fast stroke and hold with the hand off the forefoot FSRs.
        FastDorsiflexNoContact => "fast-dorsiflex-no-contact",
        /// Ankle: the fast stroke and hold with the foot inverted 5°.
        FastDorsiflexInverted => "fast-dorsiflex-inverted",
        /// Ankle: a valid tap at t = 0.5 s with the foot held at −5°.
        Tap => "tap",
        /// Ankle: a 9 N tap with the foot at −5°.
        TapWeak => "tap-weak",
        /// Ankle: a valid-force tap with the foot at +5° (plantarflexed).
        TapOffAngle => "tap-off-angle",
        /// Ankle: a valid-force tap 15 mm off the sweet spot.
        TapOffSpot => "tap-off-spot",
        /// Hand resting on the limb, holding it where it is.
        Rest => "rest",
    }
);

impl Maneuver {
    /// Whether the maneuver is meant for this trainer.
    pub fn is_for(self, trainer: crate::TrainerKind) -> bool {
        use crate::TrainerKind::*;
        match self {
            Maneuver::PassiveStretch | Maneuver::SlowStretch => trainer == Arm,
            Maneuver::Rest => true,
            _ => trainer == Ankle,
        }
    }

    /// The maneuvers meant for a trainer, in declaration order.
    pub fn for_trainer(trainer: crate::TrainerKind) -> impl Iterator<Item = Maneuver> {
        Maneuver::ALL
            .iter()
            .copied()
            .filter(move |m| m.is_for(trainer))
    }
}

wire_enum!(
    /// The behaviour model's phase, reported with every sample. In a stored trace
    /// (`TraceColumns::phase`) each sample carries [`Phase::code`].
    Phase("phase") {
        Idle => "idle",
        NonClonus => "non_clonus",
        Clonus => "clonus",
        PreTap => "pre_tap",
        Reflex => "reflex",
        Passive => "passive",
        Rigid => "rigid",
        PreCatch => "pre_catch",
        Catch => "catch",
        PostCatch => "post_catch",
        Reset => "reset",
        Fault => "fault",
        // Appended, so that stored codes keep their meaning: the spasticity catch's torque on
        // its way up (arm-default v4's onset over the stretch); `catch` from where it arrived.
        CatchOnset => "catch_onset",
    }
);

#[allow(clippy::derivable_impls)] // the enum is declared by `wire_enum!`, which takes no `#[default]`
impl Default for Phase {
    fn default() -> Self {
        Phase::Idle
    }
}

impl Phase {
    /// The small integer a stored trace carries for this phase (its declaration index).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The phase a stored trace's code names; `None` for a code no model writes.
    pub fn from_code(code: u8) -> Option<Phase> {
        Phase::ALL.get(usize::from(code)).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_serde_and_from_str() {
        for m in Maneuver::ALL {
            let json = serde_json::to_string(m).unwrap();
            assert_eq!(json, format!("\"{}\"", m.as_str()));
            assert_eq!(serde_json::from_str::<Maneuver>(&json).unwrap(), *m);
            assert_eq!(m.as_str().parse::<Maneuver>().unwrap(), *m);
        }
        for p in Phase::ALL {
            assert_eq!(Phase::from_code(p.code()), Some(*p));
        }
        assert_eq!(Phase::from_code(200), None);
    }

    #[test]
    fn an_unknown_name_is_refused_with_the_list() {
        let e = "walk".parse::<Maneuver>().unwrap_err();
        assert_eq!(e.what, "maneuver");
        assert!(e.to_string().contains("tap-off-spot"), "{e}");
        assert!(serde_json::from_str::<SessionMode>("\"party\"").is_err());
    }

    #[test]
    fn each_trainer_has_its_maneuvers() {
        use crate::TrainerKind;
        let arm: Vec<_> = Maneuver::for_trainer(TrainerKind::Arm).collect();
        assert_eq!(
            arm,
            [
                Maneuver::PassiveStretch,
                Maneuver::SlowStretch,
                Maneuver::Rest
            ]
        );
        assert_eq!(Maneuver::for_trainer(TrainerKind::Ankle).count(), 10);
    }
}
