//! Trainer kinds and the 19 clinical conditions the trainers render (15 arm, 4 ankle).

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Which limb a trainer is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum TrainerKind {
    /// Lower leg with an actuated ankle (clonus, Achilles tendon reflex).
    Ankle,
    /// Forearm with an actuated elbow (rigidity, spasticity).
    Arm,
}

impl TrainerKind {
    pub fn as_str(self) -> &'static str {
        match self {
            TrainerKind::Ankle => "ankle",
            TrainerKind::Arm => "arm",
        }
    }

    /// The conditions this trainer can render, in the seed's order.
    pub fn conditions(self) -> Vec<ConditionId> {
        ConditionId::all()
            .into_iter()
            .filter(|c| c.trainer() == self)
            .collect()
    }
}

impl fmt::Display for TrainerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for TrainerKind {
    type Err = ParseConditionError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "ankle" => Ok(TrainerKind::Ankle),
            "arm" => Ok(TrainerKind::Arm),
            other => Err(ParseConditionError(format!(
                "unknown trainer `{other}` (expected `ankle` or `arm`)"
            ))),
        }
    }
}

/// The behaviour family of a condition, as the classification test collapses them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Behavior {
    Healthy,
    LeadPipe,
    Cogwheel,
    BicepsSpasticity,
    TricepsSpasticity,
    Clonus,
    TendonReflex,
}

/// A clinical condition with its severity. Serialised as the contract's ids
/// (`healthy`, `lr-1`, `cr-3`, `sp-biceps-2`, `sp-triceps-4`, `clonus`, `dtr-3`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ConditionId {
    Healthy,
    /// Lead-pipe rigidity, UPDRS 1–3.
    LeadPipe(u8),
    /// Cogwheel rigidity, UPDRS 1–3.
    Cogwheel(u8),
    /// Biceps spasticity, MAS 1–4 (felt on extension).
    SpBiceps(u8),
    /// Triceps spasticity, MAS 1–4 (felt on flexion).
    SpTriceps(u8),
    /// Ankle clonus.
    Clonus,
    /// Achilles deep tendon reflex, DTR 2–4.
    Dtr(u8),
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ParseConditionError(pub String);

impl ConditionId {
    /// All 19 conditions: the 15 arm conditions first, then the 4 ankle ones.
    pub fn all() -> Vec<ConditionId> {
        let mut v = vec![ConditionId::Healthy];
        v.extend((1..=3).map(ConditionId::LeadPipe));
        v.extend((1..=3).map(ConditionId::Cogwheel));
        v.extend((1..=4).map(ConditionId::SpBiceps));
        v.extend((1..=4).map(ConditionId::SpTriceps));
        v.push(ConditionId::Clonus);
        v.extend((2..=4).map(ConditionId::Dtr));
        v
    }

    pub fn trainer(self) -> TrainerKind {
        match self {
            ConditionId::Clonus | ConditionId::Dtr(_) => TrainerKind::Ankle,
            _ => TrainerKind::Arm,
        }
    }

    pub fn behavior(self) -> Behavior {
        match self {
            ConditionId::Healthy => Behavior::Healthy,
            ConditionId::LeadPipe(_) => Behavior::LeadPipe,
            ConditionId::Cogwheel(_) => Behavior::Cogwheel,
            ConditionId::SpBiceps(_) => Behavior::BicepsSpasticity,
            ConditionId::SpTriceps(_) => Behavior::TricepsSpasticity,
            ConditionId::Clonus => Behavior::Clonus,
            ConditionId::Dtr(_) => Behavior::TendonReflex,
        }
    }

    /// Severity on the condition's own clinical scale (UPDRS, MAS, DTR); `None` for healthy
    /// and clonus.
    pub fn severity(self) -> Option<u8> {
        match self {
            ConditionId::Healthy | ConditionId::Clonus => None,
            ConditionId::LeadPipe(s)
            | ConditionId::Cogwheel(s)
            | ConditionId::SpBiceps(s)
            | ConditionId::SpTriceps(s)
            | ConditionId::Dtr(s) => Some(s),
        }
    }

    /// Human-readable label, e.g. "Biceps spasticity, MAS 2".
    pub fn label(self) -> String {
        match self {
            ConditionId::Healthy => "Healthy".into(),
            ConditionId::LeadPipe(s) => format!("Lead-pipe rigidity, UPDRS {s}"),
            ConditionId::Cogwheel(s) => format!("Cogwheel rigidity, UPDRS {s}"),
            ConditionId::SpBiceps(s) => format!("Biceps spasticity, MAS {s}"),
            ConditionId::SpTriceps(s) => format!("Triceps spasticity, MAS {s}"),
            ConditionId::Clonus => "Ankle clonus".into(),
            ConditionId::Dtr(s) => format!("Achilles reflex, DTR {s}"),
        }
    }
}

impl fmt::Display for ConditionId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConditionId::Healthy => f.write_str("healthy"),
            ConditionId::LeadPipe(s) => write!(f, "lr-{s}"),
            ConditionId::Cogwheel(s) => write!(f, "cr-{s}"),
            ConditionId::SpBiceps(s) => write!(f, "sp-biceps-{s}"),
            ConditionId::SpTriceps(s) => write!(f, "sp-triceps-{s}"),
            ConditionId::Clonus => f.write_str("clonus"),
            ConditionId::Dtr(s) => write!(f, "dtr-{s}"),
        }
    }
}

impl FromStr for ConditionId {
    type Err = ParseConditionError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || {
            ParseConditionError(format!(
                "unknown condition `{s}` (expected healthy, lr-1..3, cr-1..3, sp-biceps-1..4, \
                 sp-triceps-1..4, clonus or dtr-2..4)"
            ))
        };
        let level = |rest: &str, lo: u8, hi: u8| -> Result<u8, ParseConditionError> {
            rest.parse::<u8>()
                .ok()
                .filter(|n| (lo..=hi).contains(n))
                .ok_or_else(bad)
        };
        match s {
            "healthy" => Ok(ConditionId::Healthy),
            "clonus" => Ok(ConditionId::Clonus),
            _ => {
                if let Some(r) = s.strip_prefix("lr-") {
                    Ok(ConditionId::LeadPipe(level(r, 1, 3)?))
                } else if let Some(r) = s.strip_prefix("cr-") {
                    Ok(ConditionId::Cogwheel(level(r, 1, 3)?))
                } else if let Some(r) = s.strip_prefix("sp-biceps-") {
                    Ok(ConditionId::SpBiceps(level(r, 1, 4)?))
                } else if let Some(r) = s.strip_prefix("sp-triceps-") {
                    Ok(ConditionId::SpTriceps(level(r, 1, 4)?))
                } else if let Some(r) = s.strip_prefix("dtr-") {
                    Ok(ConditionId::Dtr(level(r, 2, 4)?))
                } else {
                    Err(bad())
                }
            }
        }
    }
}

impl Serialize for ConditionId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for ConditionId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_condition_round_trips_through_its_id() {
        let all = ConditionId::all();
        assert_eq!(all.len(), 19);
        assert_eq!(TrainerKind::Arm.conditions().len(), 15);
        assert_eq!(TrainerKind::Ankle.conditions().len(), 4);
        for c in all {
            let id = c.to_string();
            assert_eq!(id.parse::<ConditionId>().unwrap(), c, "{id}");
            let json = serde_json::to_string(&c).unwrap();
            assert_eq!(json, format!("\"{id}\""));
        }
    }

    #[test]
    fn out_of_range_severities_are_rejected() {
        for bad in [
            "lr-0",
            "lr-4",
            "cr-",
            "sp-biceps-5",
            "dtr-1",
            "dtr-5",
            "x",
            "",
            "HEALTHY",
        ] {
            assert!(bad.parse::<ConditionId>().is_err(), "{bad}");
        }
    }
}
