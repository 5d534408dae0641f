//! An analysis → a behaviour parameter set in the gateway's format (`gateway/params/*.toml`,
//! `kind = "behavior"`, trainer `arm`): the base set's text (by default `arm-default.toml`,
//! compiled in) with a new header and the spasticity arrays `catch_angle_deg`,
//! `h_nm_per_rad_s` and `q` filled from the per-level means, every other line kept.
//!
//! The gateway's loader refuses keys it does not know (`deny_unknown_fields`), so the
//! provenance — dataset hash, n per level, mean ± SD, the SD as the jitter bound — is written
//! as comments and a short `description`, not as fields. The gateway's own range checks are
//! the validation: `pvrm/tests/round_trip.rs` loads every file this writes through
//! `gateway::params::parse`.

use crate::analysis::{LevelSummary, Stat};
use serde::Deserialize;

/// `gateway/params/arm-default.toml`, the base of a new set unless another is given.
pub const ARM_DEFAULT: &str = include_str!("../../gateway/params/arm-default.toml");

/// The part of an analysis (`pvrm analyze --format json`) a parameter set is made from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct LevelsInput {
    pub dataset_sha256: String,
    pub levels: Vec<LevelSummary>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamsError {
    #[error("name `{0}` must be 1–40 characters without `@` or quotes (the gateway's rule)")]
    Name(String),
    #[error("the base set has no `{0}` line where expected; is it an arm behaviour set?")]
    Base(String),
    #[error("the analysis has no MAS level with data")]
    NoLevels,
    #[error("`{0}` is not a SHA-256 in hex")]
    Hash(String),
}

fn array(v: [f64; 4], decimals: usize) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:.decimals$}")).collect();
    format!("[{}]", items.join(", "))
}

fn pm(s: &Stat, decimals: usize) -> String {
    match s.sd {
        Some(sd) => format!("{:.decimals$} ± {sd:.decimals$}", s.mean),
        None => format!("{:.decimals$} (n = 1, no SD)", s.mean),
    }
}

/// The jitter bound a level's SD gives, as a percentage of its mean.
fn jitter_pct(s: &Stat) -> String {
    match s.sd {
        Some(sd) if s.mean.abs() > 1e-12 => format!("±{:.0} %", 100.0 * sd / s.mean.abs()),
        _ => "n/a".into(),
    }
}

/// Reads the base set's current value of a `[spasticity]` array.
fn base_array(base: &str, key: &str) -> Result<[f64; 4], ParamsError> {
    let table: toml::Table = toml::from_str(base).map_err(|_| ParamsError::Base(key.into()))?;
    let arr = table
        .get("spasticity")
        .and_then(|s| s.get(key))
        .and_then(|a| a.as_array())
        .ok_or_else(|| ParamsError::Base(format!("spasticity.{key}")))?;
    let mut out = [0.0; 4];
    if arr.len() != 4 {
        return Err(ParamsError::Base(format!("spasticity.{key}")));
    }
    for (o, v) in out.iter_mut().zip(arr) {
        *o = v
            .as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .ok_or_else(|| ParamsError::Base(format!("spasticity.{key}")))?;
    }
    Ok(out)
}

/// The new set's text, version 1. `base` is a gateway arm behaviour set's text.
pub fn parameter_set(input: &LevelsInput, name: &str, base: &str) -> Result<String, ParamsError> {
    parameter_set_version(input, name, 1, base)
}

/// [`parameter_set`] as `version` of `name` (the server numbers a name's versions; a trial
/// then records `name@version`).
pub fn parameter_set_version(
    input: &LevelsInput,
    name: &str,
    version: u32,
    base: &str,
) -> Result<String, ParamsError> {
    if name.is_empty()
        || name.len() > 40
        || name.contains('@')
        || name.contains('"')
        || name.contains('\\')
    {
        return Err(ParamsError::Name(name.to_string()));
    }
    if input.levels.is_empty() {
        return Err(ParamsError::NoLevels);
    }
    if !input.dataset_sha256.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(ParamsError::Hash(input.dataset_sha256.clone()));
    }
    let mut catch = base_array(base, "catch_angle_deg")?;
    let mut h = base_array(base, "h_nm_per_rad_s")?;
    let mut q = base_array(base, "q")?;
    let mut provenance = vec![
        format!("# Made by `pvrm params` from the analysis of dataset sha256 {}.", input.dataset_sha256),
        "# Per MAS level: n subjects (subject × muscle units) / n trials; mean ± SD over subjects.".into(),
        "# [choice] Each SD is the jitter bound of its parameter (SD / mean, in %), for per-trial".into(),
        "# variation; the gateway's jitter is one percentage for all (`--jitter`), so pick within them.".into(),
    ];
    let mut n_per_level = ["0".to_string(), "0".into(), "0".into(), "0".into()];
    for mas in 1..=4u8 {
        let i = usize::from(mas - 1);
        match input.levels.iter().find(|l| l.mas == mas) {
            Some(l) => {
                catch[i] = l.catch_angle_deg.mean;
                h[i] = l.h_nm_per_rad_s.mean;
                q[i] = l.q.mean;
                n_per_level[i] = l.n_subjects.to_string();
                provenance.push(format!(
                    "# MAS {mas}: n = {}/{}; catch angle {} deg (jitter {}); H {} Nm/(rad/s) (jitter {}); Q {} (jitter {})",
                    l.n_subjects,
                    l.n_trials,
                    pm(&l.catch_angle_deg, 1),
                    jitter_pct(&l.catch_angle_deg),
                    pm(&l.h_nm_per_rad_s, 2),
                    jitter_pct(&l.h_nm_per_rad_s),
                    pm(&l.q, 3),
                    jitter_pct(&l.q),
                ));
            }
            None => provenance.push(format!(
                "# MAS {mas}: no data in the analysis; the base set's values are kept."
            )),
        }
    }
    let short: String = input.dataset_sha256.chars().take(12).collect();
    let description = format!(
        "pvrm analysis of dataset {short}: catch angle, H, Q per MAS level (n = {}); rest from the base set",
        n_per_level.join("/")
    );
    let mut out = String::new();
    let mut section = String::new();
    let mut seen = [false; 6];
    for line in base.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with('[') {
            section = trimmed
                .trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_string();
        }
        let key = trimmed
            .split_once('=')
            .map(|(k, _)| k.trim())
            .filter(|_| !trimmed.starts_with('#'));
        let replaced = match (section.as_str(), key) {
            ("", Some("name")) => {
                seen[0] = true;
                Some(format!("name = \"{name}\""))
            }
            ("", Some("version")) => {
                seen[1] = true;
                Some(format!("version = {version}"))
            }
            ("", Some("description")) => {
                seen[2] = true;
                let mut s = format!("description = \"{description}\"\n");
                s.push_str(&provenance.join("\n"));
                Some(s)
            }
            ("spasticity", Some("catch_angle_deg")) => {
                seen[3] = true;
                Some(format!(
                    "catch_angle_deg = {}   # pvrm: per-level mean (see above)",
                    array(catch, 1)
                ))
            }
            ("spasticity", Some("h_nm_per_rad_s")) => {
                seen[4] = true;
                Some(format!(
                    "h_nm_per_rad_s = {}    # pvrm: per-level mean, per rad/s",
                    array(h, 3)
                ))
            }
            ("spasticity", Some("q")) => {
                seen[5] = true;
                Some(format!(
                    "q = {}                 # pvrm: per-level mean",
                    array(q, 3)
                ))
            }
            _ => None,
        };
        match replaced {
            Some(r) => out.push_str(&r),
            None if out.is_empty() && trimmed.starts_with('#') => {
                // The base set's own opening comment describes the base, not this set.
                continue;
            }
            None => out.push_str(line),
        }
        out.push('\n');
    }
    let keys = [
        "name",
        "version",
        "description",
        "spasticity.catch_angle_deg",
        "spasticity.h_nm_per_rad_s",
        "spasticity.q",
    ];
    if let Some(i) = seen.iter().position(|s| !s) {
        return Err(ParamsError::Base(keys[i].into()));
    }
    Ok(format!(
        "# Arm trainer behaviour set made by `pvrm params` from PVRM-rig recordings (seed ch. 5).\n# Non-spasticity sections and the other spasticity values are the base set's.\n{out}"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::{LevelSummary, Stat};

    fn level(mas: u8, catch: f64) -> LevelSummary {
        let st = |mean: f64, sd: f64| Stat { mean, sd: Some(sd) };
        LevelSummary {
            mas,
            n_subjects: 7,
            n_trials: 21,
            catch_angle_deg: st(catch, 5.0),
            h_nm_per_rad_s: st(2.0, 0.5),
            q: st(0.6, 0.1),
            q_literal: st(0.7, 0.1),
            research: None,
        }
    }

    fn input(levels: Vec<LevelSummary>) -> LevelsInput {
        LevelsInput {
            dataset_sha256: "ab".repeat(32),
            levels,
        }
    }

    #[test]
    fn fills_the_levels_it_has_and_keeps_the_base_elsewhere() {
        let text = parameter_set(&input(vec![level(2, 77.5)]), "pvrm-x", ARM_DEFAULT).unwrap();
        let t: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(t["name"].as_str(), Some("pvrm-x"));
        let catch = t["spasticity"]["catch_angle_deg"].as_array().unwrap();
        let c: Vec<f64> = catch.iter().map(|v| v.as_float().unwrap()).collect();
        assert_eq!(c, vec![110.0, 77.5, 80.0, 80.0]);
        assert!(text.contains("# MAS 2: n = 7/21; catch angle 77.5 ± 5.0 deg (jitter ±6 %)"));
        assert!(text.contains("# MAS 1: no data in the analysis; the base set's values are kept."));
        // The rest of the base is carried over verbatim.
        assert!(text.contains("edge_ms = [0.0, 0.0, 0.0, 0.0]"));
    }

    #[test]
    fn refuses_bad_names_hashes_and_bases() {
        let i = input(vec![level(1, 100.0)]);
        for bad in ["", "a@b", "x\"y", &"n".repeat(41)] {
            assert_eq!(
                parameter_set(&i, bad, ARM_DEFAULT),
                Err(ParamsError::Name(bad.into()))
            );
        }
        let mut j = i.clone();
        j.dataset_sha256 = "ü".into();
        assert!(matches!(
            parameter_set(&j, "ok", ARM_DEFAULT),
            Err(ParamsError::Hash(_))
        ));
        assert!(matches!(
            parameter_set(&i, "ok", "name = \"x\"\n"),
            Err(ParamsError::Base(_))
        ));
        assert_eq!(
            parameter_set(&input(vec![]), "ok", ARM_DEFAULT),
            Err(ParamsError::NoLevels)
        );
    }
}
