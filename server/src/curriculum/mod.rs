//! The curriculum model, pure: modules with prerequisites, mastery rules over a trainee's
//! history, and their evaluation. No SQL and no I/O here; `db::curriculum` loads the history
//! and stores what [`evaluate`] returns.
//!
//! Every rule is monotone — once met, later trials cannot un-meet it — so a module is mastered
//! from the first trial (or judgment) that satisfies its rules onwards.

use protocol::{Behavior, ConditionId};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use utoipa::ToSchema;

/// A mastery rule and its parameters (the instructor-editable part of a criterion).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Rule {
    /// Seed ch. 2: sustained clonus within `max_attempts` attempts, in every one of
    /// `configurations`, in `sessions` separate sessions.
    SustainedClonus {
        configurations: Vec<String>,
        max_attempts: u32,
        sessions: u32,
    },
    /// Seed ch. 3: a blind test of `items` trials with at least `min_correct` graded right.
    BlindTest { items: u32, min_correct: u32 },
    /// Seed ch. 4: a classification test of `items` conditions with at least
    /// `min_accuracy_pct` of the behaviours (healthy, lead-pipe, cogwheel, biceps or triceps
    /// spasticity) named right.
    Classification { items: u32, min_accuracy_pct: f64 },
    /// Mild (MAS 1–2) and severe (MAS 3–4) spasticity told apart in at least `min_pct` of
    /// `window` consecutive judged spasticity trials.
    SeveritySeparation { window: u32, min_pct: f64 },
}

pub const CONFIGURATIONS: [&str; 2] = ["seated", "supine"];

/// A rule edit that cannot be accepted, naming the field at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct RuleError {
    pub field: String,
    pub message: String,
}

fn bad(field: &str, message: impl Into<String>) -> RuleError {
    RuleError {
        field: field.to_owned(),
        message: message.into(),
    }
}

impl Rule {
    /// The number the progress value is compared against.
    pub fn threshold(&self) -> f64 {
        match self {
            Rule::SustainedClonus { sessions, .. } => f64::from(*sessions),
            Rule::BlindTest { min_correct, .. } => f64::from(*min_correct),
            Rule::Classification {
                min_accuracy_pct, ..
            } => *min_accuracy_pct,
            Rule::SeveritySeparation { min_pct, .. } => *min_pct,
        }
    }

    /// Parses an instructor's edit: the parameters of a rule of kind `kind` (a JSON object
    /// without `kind`), every field required, unknown fields refused.
    pub fn parse(kind: &str, params: &serde_json::Value) -> Result<Rule, RuleError> {
        let obj = params
            .as_object()
            .ok_or_else(|| bad("body", "expected a JSON object of the rule's parameters"))?;
        let allowed: &[&str] = match kind {
            "sustained_clonus" => &["configurations", "max_attempts", "sessions"],
            "blind_test" => &["items", "min_correct"],
            "classification" => &["items", "min_accuracy_pct"],
            "severity_separation" => &["window", "min_pct"],
            other => return Err(bad("kind", format!("unknown rule kind `{other}`"))),
        };
        if let Some(k) = obj.keys().find(|k| !allowed.contains(&k.as_str())) {
            return Err(bad(k, format!("not a parameter of a {kind} rule")));
        }
        let uint = |f: &str, lo: u32, hi: u32| -> Result<u32, RuleError> {
            let v = obj.get(f).ok_or_else(|| bad(f, "required"))?;
            v.as_u64()
                .and_then(|n| u32::try_from(n).ok())
                .filter(|n| (lo..=hi).contains(n))
                .ok_or_else(|| bad(f, format!("must be a whole number from {lo} to {hi}")))
        };
        let pct = |f: &str| -> Result<f64, RuleError> {
            let v = obj.get(f).ok_or_else(|| bad(f, "required"))?;
            v.as_f64()
                .filter(|x| x.is_finite() && *x > 0.0 && *x <= 100.0)
                .ok_or_else(|| bad(f, "must be a percentage above 0 and at most 100"))
        };
        let rule = match kind {
            "sustained_clonus" => {
                let list = obj
                    .get("configurations")
                    .ok_or_else(|| bad("configurations", "required"))?
                    .as_array()
                    .ok_or_else(|| bad("configurations", "must be a list"))?;
                let mut configurations = Vec::with_capacity(list.len());
                for (i, c) in list.iter().enumerate() {
                    let field = format!("configurations[{i}]");
                    let c = c
                        .as_str()
                        .filter(|c| CONFIGURATIONS.contains(c))
                        .ok_or_else(|| bad(&field, "must be `seated` or `supine`"))?;
                    if configurations.iter().any(|x: &String| x == c) {
                        return Err(bad(&field, "listed twice"));
                    }
                    configurations.push(c.to_owned());
                }
                if configurations.is_empty() {
                    return Err(bad("configurations", "name at least one configuration"));
                }
                Rule::SustainedClonus {
                    configurations,
                    max_attempts: uint("max_attempts", 1, 20)?,
                    sessions: uint("sessions", 1, 50)?,
                }
            }
            "blind_test" => {
                let items = uint("items", 1, 100)?;
                let min_correct = uint("min_correct", 1, 100)?;
                if min_correct > items {
                    return Err(bad("min_correct", "cannot exceed `items`"));
                }
                Rule::BlindTest { items, min_correct }
            }
            "classification" => Rule::Classification {
                items: uint("items", 1, 100)?,
                min_accuracy_pct: pct("min_accuracy_pct")?,
            },
            _ => Rule::SeveritySeparation {
                window: uint("window", 1, 1000)?,
                min_pct: pct("min_pct")?,
            },
        };
        Ok(rule)
    }

    /// The rule's parameters without `kind` (what an edit sends).
    pub fn params(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.remove("kind");
        }
        v
    }
}

/// A criterion: a rule attached to a module, applied to one test protocol where it has one.
#[derive(Debug, Clone, PartialEq)]
pub struct Criterion {
    pub id: i64,
    pub code: String,
    /// The test protocol whose sessions the rule reads (`dtr-blind`, `arm-classification`).
    pub protocol: Option<String>,
    pub rule: Rule,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Module {
    pub id: i64,
    pub code: String,
    /// Codes of the modules that must be mastered first.
    pub prerequisites: Vec<String>,
    pub criteria: Vec<Criterion>,
}

/// A trial of a trainee, as the rules need it.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialFact {
    pub at_ms: i64,
    pub session: Option<String>,
    /// The trial's configuration, or its session's.
    pub configuration: Option<String>,
    pub condition: String,
    /// `no_clonus|unsustained|sustained`, `reflex_triggered`, ...
    pub outcome: Option<String>,
}

/// One judged item of a test session.
#[derive(Debug, Clone, PartialEq)]
pub struct JudgmentFact {
    pub at_ms: i64,
    pub session: String,
    pub protocol: Option<String>,
    pub condition: String,
    pub judgment: String,
}

/// Everything the rules read about one trainee, each list in time order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct History {
    pub trials: Vec<TrialFact>,
    pub judgments: Vec<JudgmentFact>,
}

/// Progress on one criterion.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct CriterionProgress {
    pub criterion_id: i64,
    pub module: String,
    pub criterion: String,
    pub value: f64,
    pub threshold: f64,
    pub met: bool,
    /// Plain-language account of the value.
    pub detail: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ModuleStatus {
    /// A prerequisite is not mastered yet.
    Locked,
    InProgress,
    Mastered,
}

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ModuleProgress {
    pub module: String,
    pub status: ModuleStatus,
    /// Prerequisites not mastered yet.
    pub waiting_for: Vec<String>,
}

/// Evaluates every criterion of every module over `history`.
pub fn evaluate(modules: &[Module], history: &History) -> Vec<CriterionProgress> {
    let mut out = Vec::new();
    for m in modules {
        for c in &m.criteria {
            let (value, met, detail) = match &c.rule {
                Rule::SustainedClonus {
                    configurations,
                    max_attempts,
                    sessions,
                } => sustained_clonus(history, configurations, *max_attempts, *sessions),
                Rule::BlindTest { items, min_correct } => {
                    blind_test(history, c.protocol.as_deref(), *items, *min_correct)
                }
                Rule::Classification {
                    items,
                    min_accuracy_pct,
                } => classification(history, c.protocol.as_deref(), *items, *min_accuracy_pct),
                Rule::SeveritySeparation { window, min_pct } => {
                    severity_separation(history, *window, *min_pct)
                }
            };
            out.push(CriterionProgress {
                criterion_id: c.id,
                module: m.code.clone(),
                criterion: c.code.clone(),
                value,
                threshold: c.rule.threshold(),
                met,
                detail,
            });
        }
    }
    out
}

/// Module statuses from criterion progress and prerequisites (in module order; a
/// prerequisite that names no known module never unlocks).
pub fn statuses(modules: &[Module], progress: &[CriterionProgress]) -> Vec<ModuleProgress> {
    let own_met: BTreeMap<&str, bool> = modules
        .iter()
        .map(|m| {
            let met = m
                .criteria
                .iter()
                .all(|c| progress.iter().any(|p| p.criterion_id == c.id && p.met));
            (m.code.as_str(), met)
        })
        .collect();
    // Mastered = own criteria met and every prerequisite mastered, resolved to a fixed point
    // (prerequisite chains are short; a cycle simply never masters).
    let mut mastered: BTreeMap<&str, bool> =
        modules.iter().map(|m| (m.code.as_str(), false)).collect();
    for _ in 0..=modules.len() {
        let mut changed = false;
        for m in modules {
            let now = own_met[m.code.as_str()]
                && m.prerequisites
                    .iter()
                    .all(|p| mastered.get(p.as_str()).copied().unwrap_or(false));
            if now != mastered[m.code.as_str()] {
                mastered.insert(m.code.as_str(), now);
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    modules
        .iter()
        .map(|m| {
            let waiting_for: Vec<String> = m
                .prerequisites
                .iter()
                .filter(|p| !mastered.get(p.as_str()).copied().unwrap_or(false))
                .cloned()
                .collect();
            let status = if mastered[m.code.as_str()] {
                ModuleStatus::Mastered
            } else if !waiting_for.is_empty() {
                ModuleStatus::Locked
            } else {
                ModuleStatus::InProgress
            };
            ModuleProgress {
                module: m.code.clone(),
                status,
                waiting_for,
            }
        })
        .collect()
}

fn sustained_clonus(
    h: &History,
    configurations: &[String],
    max_attempts: u32,
    sessions: u32,
) -> (f64, bool, String) {
    // (session, configuration) → (attempts so far, sustained within the allowed attempts).
    let mut seen: BTreeMap<(&str, &str), (u32, bool)> = BTreeMap::new();
    for t in &h.trials {
        let (Some(s), Some(c)) = (t.session.as_deref(), t.configuration.as_deref()) else {
            continue;
        };
        if t.condition != "clonus" || !configurations.iter().any(|x| x == c) {
            continue;
        }
        let e = seen.entry((s, c)).or_insert((0, false));
        e.0 += 1;
        if e.0 <= max_attempts && t.outcome.as_deref() == Some("sustained") {
            e.1 = true;
        }
    }
    let counts: Vec<(&str, u32)> = configurations
        .iter()
        .map(|c| {
            let n = seen
                .iter()
                .filter(|((_, cc), (_, ok))| *cc == c.as_str() && *ok)
                .count();
            (c.as_str(), u32::try_from(n).unwrap_or(u32::MAX))
        })
        .collect();
    let value = counts.iter().map(|(_, n)| *n).min().unwrap_or(0);
    let detail = counts
        .iter()
        .map(|(c, n)| format!("{c}: {n} of {sessions} sessions"))
        .collect::<Vec<_>>()
        .join(", ");
    (
        f64::from(value),
        value >= sessions,
        format!("sustained clonus within {max_attempts} attempts — {detail}"),
    )
}

/// Judged items per test session of `protocol`, in the order they were judged.
fn tests_of<'a>(
    h: &'a History,
    protocol: Option<&str>,
) -> BTreeMap<&'a str, Vec<&'a JudgmentFact>> {
    let mut by: BTreeMap<&str, Vec<&JudgmentFact>> = BTreeMap::new();
    for j in &h.judgments {
        if protocol.is_none() || j.protocol.as_deref() == protocol {
            by.entry(j.session.as_str()).or_default().push(j);
        }
    }
    by
}

fn blind_test(
    h: &History,
    protocol: Option<&str>,
    items: u32,
    min_correct: u32,
) -> (f64, bool, String) {
    let mut best = None::<u32>;
    for judged in tests_of(h, protocol).values() {
        // A test counts once its first `items` trials are judged.
        if judged.len() < items as usize {
            continue;
        }
        let correct = judged[..items as usize]
            .iter()
            .filter(|j| j.judgment == j.condition)
            .count();
        let correct = u32::try_from(correct).unwrap_or(u32::MAX);
        best = Some(best.map_or(correct, |b: u32| b.max(correct)));
    }
    match best {
        Some(b) => (
            f64::from(b),
            b >= min_correct,
            format!("best complete {items}-trial test: {b} graded right, {min_correct} needed"),
        ),
        None => (0.0, false, format!("no complete {items}-trial test yet")),
    }
}

fn behavior_of(id: &str) -> Option<Behavior> {
    id.parse::<ConditionId>().ok().map(ConditionId::behavior)
}

fn classification(
    h: &History,
    protocol: Option<&str>,
    items: u32,
    min_accuracy_pct: f64,
) -> (f64, bool, String) {
    let mut best = None::<f64>;
    for judged in tests_of(h, protocol).values() {
        if judged.len() < items as usize {
            continue;
        }
        let right = judged[..items as usize]
            .iter()
            .filter(|j| {
                let truth = behavior_of(&j.condition);
                truth.is_some() && truth == behavior_of(&j.judgment)
            })
            .count();
        let pct = 100.0 * right as f64 / f64::from(items);
        best = Some(best.map_or(pct, |b: f64| b.max(pct)));
    }
    match best {
        Some(b) => (
            b,
            b >= min_accuracy_pct,
            format!(
                "best complete {items}-condition test: {b:.0} % of behaviours named right, {min_accuracy_pct:.0} % needed"
            ),
        ),
        None => (
            0.0,
            false,
            format!("no complete {items}-condition test yet"),
        ),
    }
}

/// Mild (MAS 1–2) or severe (MAS 3–4); `None` for anything that is not spasticity.
fn spasticity_group(id: &str) -> Option<bool> {
    match id.parse::<ConditionId>().ok()? {
        ConditionId::SpBiceps(s) | ConditionId::SpTriceps(s) => Some(s >= 3),
        _ => None,
    }
}

fn severity_separation(h: &History, window: u32, min_pct: f64) -> (f64, bool, String) {
    let hits: Vec<bool> = h
        .judgments
        .iter()
        .filter_map(|j| {
            let truth = spasticity_group(&j.condition)?;
            Some(spasticity_group(&j.judgment) == Some(truth))
        })
        .collect();
    let w = window as usize;
    let needed = (min_pct / 100.0 * window as f64 - 1e-9).ceil() as usize;
    if hits.len() < w {
        let right = hits.iter().filter(|x| **x).count();
        return (
            if hits.is_empty() {
                0.0
            } else {
                100.0 * right as f64 / hits.len() as f64
            },
            false,
            format!(
                "{} of {window} judged spasticity trials so far ({right} separated right)",
                hits.len()
            ),
        );
    }
    // The best run of `window` consecutive judged trials (sliding count).
    let mut right = hits[..w].iter().filter(|x| **x).count();
    let mut best = right;
    for i in w..hits.len() {
        right = right + usize::from(hits[i]) - usize::from(hits[i - w]);
        best = best.max(right);
    }
    let pct = 100.0 * best as f64 / w as f64;
    (
        pct,
        best >= needed,
        format!(
            "best {window} consecutive spasticity trials: mild and severe told apart in {best} ({pct:.0} %), {min_pct:.0} % needed"
        ),
    )
}

/// The seeded modules and their default criteria (the same as the migration seeds), for the
/// unit tests that replay criteria without a database.
#[cfg(test)]
pub fn seeded() -> Vec<Module> {
    let c = |id, code: &str, protocol: Option<&str>, rule| Criterion {
        id,
        code: code.to_owned(),
        protocol: protocol.map(str::to_owned),
        rule,
    };
    vec![
        Module {
            id: 1,
            code: "clonus".into(),
            prerequisites: vec![],
            criteria: vec![c(
                1,
                "clonus-sustained",
                None,
                Rule::SustainedClonus {
                    configurations: vec!["seated".into(), "supine".into()],
                    max_attempts: 2,
                    sessions: 3,
                },
            )],
        },
        Module {
            id: 2,
            code: "achilles-reflex".into(),
            prerequisites: vec![],
            criteria: vec![c(
                2,
                "dtr-blind",
                Some("dtr-blind"),
                Rule::BlindTest {
                    items: 9,
                    min_correct: 8,
                },
            )],
        },
        Module {
            id: 3,
            code: "rigidity-vs-spasticity".into(),
            prerequisites: vec![],
            criteria: vec![c(
                3,
                "arm-classification",
                Some("arm-classification"),
                Rule::Classification {
                    items: 15,
                    min_accuracy_pct: 87.0,
                },
            )],
        },
        Module {
            id: 4,
            code: "spasticity-severity".into(),
            prerequisites: vec!["rigidity-vs-spasticity".into()],
            criteria: vec![c(
                4,
                "severity-separation",
                None,
                Rule::SeveritySeparation {
                    window: 10,
                    min_pct: 90.0,
                },
            )],
        },
    ]
}

#[cfg(test)]
mod tests;
