//! Reading parameter files: the header (`name`, `version`, `trainer`, `kind`), the body
//! checked by its structs, and the built-in files compiled into the binary.

use super::ParamError;
use super::behavior::{AnkleParams, ArmParams, BehaviorParams, ParamSet};
use super::check::Check;
use super::hardware::{HwParams, HwSet};
use protocol::TrainerKind;
use serde::Deserialize;
use std::path::Path;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    name: String,
    version: u32,
    trainer: String,
    kind: String,
    #[serde(default)]
    description: String,
}

/// What a file holds.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // Read once when a set is loaded, never moved in the loop.
pub enum Loaded {
    Behavior(ParamSet),
    Hardware(HwSet),
}

const BUILTIN: &[(&str, &str)] = &[
    (
        "ankle-day1.toml",
        include_str!("../../params/ankle-day1.toml"),
    ),
    (
        "ankle-day2.toml",
        include_str!("../../params/ankle-day2.toml"),
    ),
    (
        "ankle-kp18.toml",
        include_str!("../../params/ankle-kp18.toml"),
    ),
    (
        "arm-default.toml",
        include_str!("../../params/arm-default.toml"),
    ),
    (
        "sim-ankle.toml",
        include_str!("../../params/sim-ankle.toml"),
    ),
    ("sim-arm.toml", include_str!("../../params/sim-arm.toml")),
];

/// Parses and validates one parameter file's text; `file` names it in errors.
pub fn parse(file: &str, text: &str) -> Result<Loaded, ParamError> {
    let syntax = |e: toml::de::Error| ParamError::Syntax {
        file: file.to_string(),
        message: e.to_string().trim().replace('\n', " "),
    };
    let table: toml::Table = toml::from_str(text).map_err(syntax)?;
    let mut head_table = toml::Table::new();
    for key in ["name", "version", "trainer", "kind", "description"] {
        if let Some(v) = table.get(key) {
            head_table.insert(key.to_string(), v.clone());
        }
    }
    let head: Header = toml::Value::Table(head_table).try_into().map_err(syntax)?;
    let mut body = table;
    for key in ["name", "version", "trainer", "kind", "description"] {
        body.remove(key);
    }
    let invalid = |key: &str, reason: String| ParamError::Invalid {
        file: file.to_string(),
        key: key.to_string(),
        reason,
    };
    if head.name.is_empty() || head.name.len() > 40 || head.name.contains('@') {
        return Err(invalid(
            "name",
            "must be 1–40 characters without `@`".into(),
        ));
    }
    let trainer: TrainerKind = head
        .trainer
        .parse()
        .map_err(|e: protocol::ParseConditionError| invalid("trainer", e.0))?;
    let v = Check { file };
    match head.kind.as_str() {
        "behavior" => {
            let behavior = match trainer {
                TrainerKind::Ankle => {
                    let p: AnkleParams = toml::Value::Table(body).try_into().map_err(syntax)?;
                    p.check(&v)?;
                    BehaviorParams::Ankle(p)
                }
                TrainerKind::Arm => {
                    let p: ArmParams = toml::Value::Table(body).try_into().map_err(syntax)?;
                    p.check(&v)?;
                    BehaviorParams::Arm(p)
                }
            };
            Ok(Loaded::Behavior(ParamSet {
                name: head.name,
                version: head.version,
                description: head.description,
                behavior,
            }))
        }
        "hardware" => {
            let hw: HwParams = toml::Value::Table(body).try_into().map_err(syntax)?;
            hw.check(&v)?;
            Ok(Loaded::Hardware(HwSet {
                name: head.name,
                version: head.version,
                trainer,
                hw,
            }))
        }
        other => Err(invalid(
            "kind",
            format!("must be `behavior` or `hardware`, got `{other}`"),
        )),
    }
}

/// Reads, parses and validates a parameter file.
pub fn load_file(path: &Path) -> Result<Loaded, ParamError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ParamError::Io {
        file: file.clone(),
        message: e.to_string(),
    })?;
    parse(&file, &text)
}

/// All built-in files, parsed (they are checked by the tests, so this cannot fail at run time
/// unless the binary was built from broken files, which is reported, not panicked on).
pub fn builtin() -> Result<Vec<Loaded>, ParamError> {
    BUILTIN.iter().map(|(f, t)| parse(f, t)).collect()
}

/// A built-in behaviour set by `name` or `name@version`.
pub fn behavior_set(id: &str) -> Result<ParamSet, ParamError> {
    for l in builtin()? {
        if let Loaded::Behavior(p) = l
            && (p.name == id || p.id().as_str() == id)
        {
            return Ok(p);
        }
    }
    Err(ParamError::Unknown(id.to_string()))
}

/// The default behaviour set of a trainer (`ankle-day2`: the clinicians' revision, and
/// `arm-default`).
pub fn default_behavior(trainer: TrainerKind) -> Result<ParamSet, ParamError> {
    behavior_set(match trainer {
        TrainerKind::Ankle => "ankle-day2",
        TrainerKind::Arm => "arm-default",
    })
}

/// The behaviour set a `SelectCondition` asks the `trainer` for: `text` (the set's own file,
/// sent by the server for a set made there, issue 20) parsed and range-checked like any file
/// and refused unless it is a behaviour set named `id`; else the built-in set `id`; else the
/// trainer's default. A set for another trainer is refused either way.
pub fn selected_set(
    trainer: TrainerKind,
    id: Option<&str>,
    text: Option<&str>,
) -> Result<ParamSet, ParamError> {
    let set = match (text, id) {
        (Some(text), _) => {
            let file = id.unwrap_or("parameter_set_toml");
            let set = match parse(file, text)? {
                Loaded::Behavior(p) => p,
                Loaded::Hardware(_) => {
                    return Err(ParamError::Invalid {
                        file: file.to_string(),
                        key: "kind".into(),
                        reason: "must be `behavior` for a selected set".into(),
                    });
                }
            };
            if let Some(id) = id
                && set.name != id
                && set.id().as_str() != id
            {
                return Err(ParamError::Invalid {
                    file: file.to_string(),
                    key: "name".into(),
                    reason: format!("is `{}`, not the `{id}` asked for", set.id().as_str()),
                });
            }
            set
        }
        (None, Some(id)) => behavior_set(id)?,
        (None, None) => default_behavior(trainer)?,
    };
    if set.trainer() != trainer {
        return Err(ParamError::WrongTrainer {
            set: set.id().as_str().to_owned(),
            found: set.trainer(),
            wanted: trainer,
        });
    }
    Ok(set)
}

/// The built-in simulated hardware of a trainer.
pub fn sim_hardware(trainer: TrainerKind) -> Result<HwSet, ParamError> {
    let want = match trainer {
        TrainerKind::Ankle => "sim-ankle",
        TrainerKind::Arm => "sim-arm",
    };
    for l in builtin()? {
        if let Loaded::Hardware(h) = l
            && h.name == want
        {
            return Ok(h);
        }
    }
    Err(ParamError::Unknown(want.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_file_loads() {
        let all = builtin().unwrap();
        assert_eq!(all.len(), BUILTIN.len());
        let d1 = behavior_set("ankle-day1@1").unwrap();
        let d2 = behavior_set("ankle-day2").unwrap();
        let (BehaviorParams::Ankle(a1), BehaviorParams::Ankle(a2)) = (d1.behavior, d2.behavior)
        else {
            panic!("ankle sets must hold ankle parameters");
        };
        // Day 2 lowered both the sustaining torque and the amplitude (seed 2.4).
        assert!(a2.clonus.sustain_torque_nm < a1.clonus.sustain_torque_nm);
        assert!(a2.clonus.amplitude_deg < a1.clonus.amplitude_deg);
        assert!(sim_hardware(TrainerKind::Arm).is_ok());
        assert!(sim_hardware(TrainerKind::Ankle).is_ok());
    }

    fn check_error(edit: (&str, &str), expected_key: &str) {
        check_error_in(BUILTIN[0].0, edit, expected_key);
    }

    /// Edits the built-in file `name` and expects the parse to fail naming `expected_key`.
    fn check_error_in(name: &str, edit: (&str, &str), expected_key: &str) {
        let file = BUILTIN.iter().find(|(n, _)| *n == name).unwrap().1;
        let text = file.replace(edit.0, edit.1);
        assert_ne!(text, file, "the edit must change the file");
        let err = parse("test.toml", &text).unwrap_err();
        assert!(
            err.to_string().contains(expected_key),
            "`{err}` should name `{expected_key}`"
        );
    }

    #[test]
    fn bad_files_name_the_key_at_fault() {
        check_error(
            ("frequency_hz = 6.0", "frequency_hz = 40.0"),
            "clonus.frequency_hz",
        );
        check_error(
            ("frequency_hz = 6.0", "frequency_hz = nan"),
            "clonus.frequency_hz",
        );
        check_error(("mean_deg =", "mean_degrees ="), "mean_degrees");
        check_error(("trainer = \"ankle\"", "trainer = \"knee\""), "trainer");
        check_error(("zeta = 0.75", "zeta = \"x\""), "zeta");
        check_error(
            ("gain_nm_per_n = [3.0392", "gain_nm_per_n = [-1.0"),
            "dtr.gain_nm_per_n[0]",
        );
        check_error_in(
            "sim-arm.toml",
            ("ff_lead_ms = 10.0", "ff_lead_ms = 80.0"),
            "control.ff_lead_ms",
        );
        check_error_in(
            "sim-arm.toml",
            (
                "motor_accel_filter_hz = 20.0",
                "motor_accel_filter_hz = 0.0",
            ),
            "control.motor_accel_filter_hz",
        );
    }

    #[test]
    fn a_sent_set_is_checked_like_a_file_and_must_be_the_one_asked_for() {
        let arm = include_str!("../../params/arm-default.toml");
        let pvrm = arm
            .replace("name = \"arm-default\"", "name = \"pvrm-x\"")
            .replace("version = 4", "version = 3");
        let set = selected_set(TrainerKind::Arm, Some("pvrm-x@3"), Some(&pvrm)).unwrap();
        assert_eq!(set.id().as_str(), "pvrm-x@3");
        assert_eq!(
            selected_set(TrainerKind::Arm, Some("pvrm-x"), Some(&pvrm))
                .unwrap()
                .id()
                .as_str(),
            "pvrm-x@3"
        );
        let wrong = selected_set(TrainerKind::Arm, Some("pvrm-y@1"), Some(&pvrm)).unwrap_err();
        assert!(
            matches!(&wrong, ParamError::Invalid { key, .. } if key == "name"),
            "{wrong}"
        );
        let ankle = selected_set(TrainerKind::Ankle, Some("pvrm-x@3"), Some(&pvrm)).unwrap_err();
        assert!(matches!(ankle, ParamError::WrongTrainer { .. }), "{ankle}");
        // The gateway's own range checks apply to a sent set.
        let bad = pvrm.replace("[spasticity]", "[spasticity]\nbogus_key = 1");
        assert!(selected_set(TrainerKind::Arm, Some("pvrm-x@3"), Some(&bad)).is_err());
        // Without text: the built-in sets, as before.
        assert_eq!(
            selected_set(TrainerKind::Arm, None, None)
                .unwrap()
                .id()
                .as_str(),
            "arm-default@4"
        );
        assert!(matches!(
            selected_set(TrainerKind::Arm, Some("pvrm-x@3"), None),
            Err(ParamError::Unknown(_))
        ));
    }
}
