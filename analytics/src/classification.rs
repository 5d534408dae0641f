//! Scoring of many participants' blind and classification tests together (seed ch. 3 and 4):
//! condition × judgment confusion matrices, the matrix collapsed per behaviour, % classified
//! per behaviour, severity agreement, and agreement per level with mean ± SD over
//! participants. Pure functions over `(participant, truth, judgment)` items.

use super::stats::{Summary, percent};
use protocol::{Behavior, ConditionId, TrainerKind};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};

/// One judged (or unanswered) item of a finished test.
#[derive(Debug, Clone, PartialEq)]
pub struct JudgedItem {
    /// Whoever the reader may know the participant as (user id or study pseudonym).
    pub participant: String,
    pub truth: ConditionId,
    /// The answer as given (a condition id, or anything else the trainee typed).
    pub judgment: Option<String>,
    /// How many such items this one stands for: 1 for an item read one by one, more when a
    /// store has counted identical `(participant, truth, judgment)` items (central's pooled
    /// reads count millions of items in SQL rather than ship them).
    pub count: u64,
}

impl JudgedItem {
    fn answer(&self) -> Option<ConditionId> {
        self.judgment.as_deref().and_then(|j| j.parse().ok())
    }
}

/// Label of the last column of every matrix: no answer, or an answer that is not a condition
/// of this trainer.
pub const OTHER: &str = "none_or_other";

/// A square confusion matrix plus the `none_or_other` column.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Matrix {
    /// Row labels (the true condition or behaviour).
    pub rows: Vec<String>,
    /// Column labels: the rows' labels, then `none_or_other`.
    pub columns: Vec<String>,
    /// `counts[i][j]`: items of true `rows[i]` answered `columns[j]`.
    pub counts: Vec<Vec<u64>>,
}

/// The research's five arm behaviours, in the seed's order.
pub const ARM_BEHAVIORS: [Behavior; 5] = [
    Behavior::Healthy,
    Behavior::LeadPipe,
    Behavior::Cogwheel,
    Behavior::BicepsSpasticity,
    Behavior::TricepsSpasticity,
];

pub fn behavior_name(b: Behavior) -> &'static str {
    match b {
        Behavior::Healthy => "healthy",
        Behavior::LeadPipe => "lead_pipe",
        Behavior::Cogwheel => "cogwheel",
        Behavior::BicepsSpasticity => "biceps_spasticity",
        Behavior::TricepsSpasticity => "triceps_spasticity",
        Behavior::Clonus => "clonus",
        Behavior::TendonReflex => "tendon_reflex",
    }
}

/// Per behaviour of the classification test.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct BehaviorResult {
    pub behavior: String,
    pub items: u64,
    /// Items whose answer had the right behaviour, severity aside.
    pub classified: u64,
    /// `classified / items` in percent; null with no items.
    pub classified_pct: Option<f64>,
    /// Of the classified items, those with the exact severity too (healthy: always exact).
    pub severity_agreed: u64,
    /// `severity_agreed / classified` in percent; null when nothing was classified.
    pub severity_agreement_pct: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ClassificationReport {
    pub participants: u64,
    /// Participants left out on request (`exclude=`), as given.
    pub excluded: Vec<String>,
    pub items: u64,
    /// Items whose behaviour was classified right (the research's 87 % / 92 % figure).
    pub classified: u64,
    pub classified_pct: Option<f64>,
    /// Items with the exact condition (behaviour and severity).
    pub exact: u64,
    pub exact_pct: Option<f64>,
    /// 15 × 15 (+ none_or_other) for the arm.
    pub conditions: Matrix,
    /// 5 × 5 (+ none_or_other): the matrix collapsed per behaviour.
    pub behaviors: Matrix,
    pub per_behavior: Vec<BehaviorResult>,
    /// Per participant, % classified; mean ± SD over participants.
    pub classified_pct_over_participants: Summary,
}

fn matrix<K: Ord + Copy>(
    labels: &[K],
    name: impl Fn(K) -> String,
    cells: impl Iterator<Item = (K, Option<K>, u64)>,
) -> Matrix {
    let index: BTreeMap<K, usize> = labels.iter().enumerate().map(|(i, k)| (*k, i)).collect();
    let mut counts = vec![vec![0_u64; labels.len() + 1]; labels.len()];
    for (truth, answer, count) in cells {
        let Some(&row) = index.get(&truth) else {
            continue;
        };
        let col = answer
            .and_then(|a| index.get(&a).copied())
            .unwrap_or(labels.len());
        counts[row][col] = counts[row][col].saturating_add(count);
    }
    let rows: Vec<String> = labels.iter().map(|k| name(*k)).collect();
    let mut columns = rows.clone();
    columns.push(OTHER.to_owned());
    Matrix {
        rows,
        columns,
        counts,
    }
}

/// The number of items that counted items stand for (saturating: a count is never wrapped).
fn weight(counts: impl Iterator<Item = u64>) -> u64 {
    counts.fold(0, u64::saturating_add)
}

/// An item with its answer parsed once (`None`: no answer, or not an arm condition).
struct Scoring<'a> {
    participant: &'a str,
    truth: ConditionId,
    answer: Option<ConditionId>,
    count: u64,
}

impl Scoring<'_> {
    fn classified(&self) -> bool {
        self.answer.map(|a| a.behavior()) == Some(self.truth.behavior())
    }
    fn exact(&self) -> bool {
        self.answer == Some(self.truth)
    }
}

/// Scores the arm classification tests of many participants, leaving out `exclude`.
pub fn classification(items: &[JudgedItem], exclude: &BTreeSet<String>) -> ClassificationReport {
    let kept: Vec<Scoring> = items
        .iter()
        .filter(|i| !exclude.contains(&i.participant) && i.truth.trainer() == TrainerKind::Arm)
        .map(|i| Scoring {
            participant: &i.participant,
            truth: i.truth,
            answer: i.answer().filter(|a| a.trainer() == TrainerKind::Arm),
            count: i.count,
        })
        .collect();
    let conditions = TrainerKind::Arm.conditions();
    let cond_matrix = matrix(
        &conditions,
        |c| c.to_string(),
        kept.iter().map(|i| (i.truth, i.answer, i.count)),
    );
    let beh_matrix = matrix(
        &ARM_BEHAVIORS,
        |b| behavior_name(b).to_owned(),
        kept.iter()
            .map(|i| (i.truth.behavior(), i.answer.map(|a| a.behavior()), i.count)),
    );
    let mut per_behavior = Vec::new();
    for b in ARM_BEHAVIORS {
        let mine: Vec<&Scoring> = kept.iter().filter(|i| i.truth.behavior() == b).collect();
        let items = weight(mine.iter().map(|i| i.count));
        let classified = weight(mine.iter().filter(|i| i.classified()).map(|i| i.count));
        let agreed = weight(mine.iter().filter(|i| i.exact()).map(|i| i.count));
        per_behavior.push(BehaviorResult {
            behavior: behavior_name(b).to_owned(),
            items,
            classified,
            classified_pct: percent(classified, items),
            severity_agreed: agreed,
            severity_agreement_pct: percent(agreed, classified),
        });
    }
    let classified = weight(kept.iter().filter(|i| i.classified()).map(|i| i.count));
    let exact = weight(kept.iter().filter(|i| i.exact()).map(|i| i.count));
    let mut by_participant: BTreeMap<&str, (u64, u64)> = BTreeMap::new();
    for i in &kept {
        let e = by_participant.entry(i.participant).or_default();
        e.1 = e.1.saturating_add(i.count);
        if i.classified() {
            e.0 = e.0.saturating_add(i.count);
        }
    }
    let per_participant: Vec<f64> = by_participant
        .values()
        .filter_map(|(ok, n)| percent(*ok, *n))
        .collect();
    let total = weight(kept.iter().map(|i| i.count));
    ClassificationReport {
        participants: by_participant.len() as u64,
        excluded: exclude.iter().cloned().collect(),
        items: total,
        classified,
        classified_pct: percent(classified, total),
        exact,
        exact_pct: percent(exact, total),
        conditions: cond_matrix,
        behaviors: beh_matrix,
        per_behavior,
        classified_pct_over_participants: Summary::of(&per_participant),
    }
}

/// Agreement at one DTR level, or overall.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LevelAgreement {
    /// `dtr-2`, `dtr-3`, `dtr-4`, or `overall`.
    pub level: String,
    pub items: u64,
    pub agreed: u64,
    /// Pooled over all items: `agreed / items` in percent.
    pub agreement_pct: Option<f64>,
    /// Per participant's agreement % at this level: mean ± SD over participants (the seed's
    /// "77 % ± 18 %").
    pub over_participants: Summary,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ReflexReport {
    pub participants: u64,
    pub excluded: Vec<String>,
    pub levels: Vec<LevelAgreement>,
    /// 3 × 3 (+ none_or_other): DTR level × judgment.
    pub matrix: Matrix,
}

/// Scores DTR blind tests: agreement per level and overall.
pub fn reflex(items: &[JudgedItem], exclude: &BTreeSet<String>) -> ReflexReport {
    let kept: Vec<&JudgedItem> = items
        .iter()
        .filter(|i| !exclude.contains(&i.participant) && matches!(i.truth, ConditionId::Dtr(_)))
        .collect();
    let levels: Vec<ConditionId> = (2..=4).map(ConditionId::Dtr).collect();
    let dtr_answer = |i: &JudgedItem| i.answer().filter(|a| matches!(a, ConditionId::Dtr(_)));
    let level = |name: String, filter: &dyn Fn(&JudgedItem) -> bool| {
        let mine: Vec<&&JudgedItem> = kept.iter().filter(|i| filter(i)).collect();
        let items = weight(mine.iter().map(|i| i.count));
        let agreed = weight(
            mine.iter()
                .filter(|i| i.answer() == Some(i.truth))
                .map(|i| i.count),
        );
        let mut per: BTreeMap<&str, (u64, u64)> = BTreeMap::new();
        for i in &mine {
            let e = per.entry(&i.participant).or_default();
            e.1 = e.1.saturating_add(i.count);
            if i.answer() == Some(i.truth) {
                e.0 = e.0.saturating_add(i.count);
            }
        }
        let pcts: Vec<f64> = per.values().filter_map(|(a, n)| percent(*a, *n)).collect();
        LevelAgreement {
            level: name,
            items,
            agreed,
            agreement_pct: percent(agreed, items),
            over_participants: Summary::of(&pcts),
        }
    };
    let mut out: Vec<LevelAgreement> = levels
        .iter()
        .map(|l| level(l.to_string(), &|i| i.truth == *l))
        .collect();
    out.push(level("overall".into(), &|_| true));
    let participants: BTreeSet<&str> = kept.iter().map(|i| i.participant.as_str()).collect();
    ReflexReport {
        participants: participants.len() as u64,
        excluded: exclude.iter().cloned().collect(),
        levels: out,
        matrix: matrix(
            &levels,
            |c| c.to_string(),
            kept.iter().map(|i| (i.truth, dtr_answer(i), i.count)),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(p: &str, truth: ConditionId, judgment: ConditionId) -> JudgedItem {
        JudgedItem {
            participant: p.into(),
            truth,
            judgment: Some(judgment.to_string()),
            count: 1,
        }
    }

    /// The seed's classification test (ch. 4): 7 subjects × 15 conditions; 16 trials with
    /// the wrong behaviour, 6 of them by subject 4, 4 by subject 7, the other 6 spread over
    /// the other five subjects. Without subjects 4 and 7: 69 of 75 = 92 %.
    fn seed_like() -> Vec<JudgedItem> {
        let arm = TrainerKind::Arm.conditions();
        let wrong_per_subject = [
            ("s1", 2),
            ("s2", 1),
            ("s3", 1),
            ("s4", 6),
            ("s5", 1),
            ("s6", 1),
            ("s7", 4),
        ];
        let mut items = Vec::new();
        for (p, wrong) in wrong_per_subject {
            for (k, c) in arm.iter().enumerate() {
                // The first `wrong` spasticity-or-rigidity items are answered as lead-pipe 3
                // (or cogwheel 1 when the truth is lead-pipe), the rest exactly right.
                let answer = if k >= 1 && k <= wrong {
                    if c.behavior() == Behavior::LeadPipe {
                        ConditionId::Cogwheel(1)
                    } else {
                        ConditionId::LeadPipe(3)
                    }
                } else {
                    *c
                };
                items.push(item(p, *c, answer));
            }
        }
        items
    }

    #[test]
    fn classified_percent_with_and_without_outliers() {
        let items = seed_like();
        let all = classification(&items, &BTreeSet::new());
        assert_eq!((all.items, all.classified, all.participants), (105, 89, 7));
        assert!((all.classified_pct.unwrap() - 100.0 * 89.0 / 105.0).abs() < 1e-9);
        let without: BTreeSet<String> = ["s4".to_owned(), "s7".to_owned()].into();
        let r = classification(&items, &without);
        assert_eq!((r.items, r.classified, r.participants), (75, 69, 5));
        assert!((r.classified_pct.unwrap() - 92.0).abs() < 1e-9);
        assert_eq!(r.excluded, vec!["s4", "s7"]);
    }

    #[test]
    fn matrices_and_per_behavior() {
        let r = classification(&seed_like(), &BTreeSet::new());
        assert_eq!(r.conditions.rows.len(), 15);
        assert_eq!(r.conditions.columns.len(), 16);
        assert_eq!(
            r.behaviors.rows,
            vec![
                "healthy",
                "lead_pipe",
                "cogwheel",
                "biceps_spasticity",
                "triceps_spasticity"
            ]
        );
        let total: u64 = r.conditions.counts.iter().flatten().sum();
        assert_eq!(total, 105);
        let collapsed: u64 = r.behaviors.counts.iter().flatten().sum();
        assert_eq!(collapsed, 105);
        // Every healthy item was answered right.
        assert_eq!(r.per_behavior[0].classified_pct, Some(100.0));
        // Lead-pipe items answered wrong went to cogwheel 1.
        let lp = &r.per_behavior[1];
        assert_eq!(lp.items, 21);
        let lp_to_cr = r.behaviors.counts[1][2];
        assert_eq!(lp.classified + lp_to_cr, 21);
        // Diagonal of the collapsed matrix = classified.
        let diag: u64 = (0..5).map(|i| r.behaviors.counts[i][i]).sum();
        assert_eq!(diag, r.classified);
    }

    #[test]
    fn severity_agreement_and_unanswered() {
        let items = vec![
            item("a", ConditionId::LeadPipe(1), ConditionId::LeadPipe(2)),
            item("a", ConditionId::LeadPipe(2), ConditionId::LeadPipe(2)),
            JudgedItem {
                participant: "a".into(),
                truth: ConditionId::Cogwheel(1),
                judgment: None,
                count: 1,
            },
            JudgedItem {
                participant: "a".into(),
                truth: ConditionId::Cogwheel(2),
                judgment: Some("banana".into()),
                count: 1,
            },
        ];
        let r = classification(&items, &BTreeSet::new());
        let lp = &r.per_behavior[1];
        assert_eq!((lp.classified, lp.severity_agreed), (2, 1));
        assert_eq!(lp.severity_agreement_pct, Some(50.0));
        let cr = &r.per_behavior[2];
        assert_eq!((cr.classified, cr.severity_agreement_pct), (0, None));
        assert_eq!(
            r.conditions.counts[4][15], 1,
            "unanswered cr-1 in none_or_other"
        );
        assert_eq!(r.conditions.counts[5][15], 1, "a non-condition answer too");
        assert_eq!(
            r.per_behavior[3].classified_pct, None,
            "no items: null, not NaN"
        );
    }

    #[test]
    fn reflex_agreement_per_level_and_over_participants() {
        let d = ConditionId::Dtr;
        let items = vec![
            // Participant a: 3/3 right; b: dtr-3 taken for dtr-2 once.
            item("a", d(2), d(2)),
            item("a", d(3), d(3)),
            item("a", d(4), d(4)),
            item("b", d(2), d(2)),
            item("b", d(3), d(2)),
            item("b", d(4), d(4)),
        ];
        let r = reflex(&items, &BTreeSet::new());
        assert_eq!(r.participants, 2);
        let l3 = &r.levels[1];
        assert_eq!((l3.level.as_str(), l3.items, l3.agreed), ("dtr-3", 2, 1));
        assert_eq!(l3.agreement_pct, Some(50.0));
        let overall = &r.levels[3];
        assert_eq!(overall.agreed, 5);
        // Per participant: 100 % and 66.67 %: mean 83.33, SD = |100 − 66.67| / √2.
        let s = overall.over_participants;
        assert!((s.mean.unwrap() - 250.0 / 3.0).abs() < 1e-9);
        assert!((s.sd.unwrap() - (100.0 / 3.0) / 2f64.sqrt()).abs() < 1e-9);
        assert_eq!(r.matrix.counts[1][0], 1);
        let only_a = reflex(&items, &["b".to_owned()].into());
        assert_eq!(only_a.levels[3].agreement_pct, Some(100.0));
        assert_eq!(only_a.levels[3].over_participants.sd, None, "n = 1: no SD");
    }

    /// Counts `(participant, truth, judgment)` the way central's SQL does.
    fn counted(items: &[JudgedItem]) -> Vec<JudgedItem> {
        let mut n: BTreeMap<(String, String, Option<String>), u64> = BTreeMap::new();
        for i in items {
            *n.entry((
                i.participant.clone(),
                i.truth.to_string(),
                i.judgment.clone(),
            ))
            .or_default() += i.count;
        }
        n.into_iter()
            .map(|((participant, truth, judgment), count)| JudgedItem {
                participant,
                truth: truth.parse().unwrap(),
                judgment,
                count,
            })
            .collect()
    }

    #[test]
    fn counted_items_score_as_the_items_one_by_one() {
        let mut items = seed_like();
        // Repeat every subject's test a few times, so that identical items exist to count.
        for round in 0..3 {
            items.extend(seed_like().into_iter().take(40 + round * 20));
        }
        let d = ConditionId::Dtr;
        for (p, t, j) in [
            ("a", 2, 2),
            ("a", 2, 2),
            ("a", 3, 2),
            ("b", 4, 4),
            ("b", 4, 3),
        ] {
            items.push(item(p, d(t), d(j)));
        }
        let c = counted(&items);
        assert!(c.len() < items.len(), "the fixture has repeats to count");
        let none = BTreeSet::new();
        assert_eq!(classification(&c, &none), classification(&items, &none));
        assert_eq!(reflex(&c, &none), reflex(&items, &none));
        let out: BTreeSet<String> = ["s4".to_owned()].into();
        assert_eq!(classification(&c, &out), classification(&items, &out));
    }

    #[test]
    fn the_webs_views_read_both_reports() {
        // The web reads these answers through `protocol`'s views: a renamed field fails here.
        let r = classification(&seed_like(), &BTreeSet::new());
        let v: protocol::api::ClassificationReportView =
            serde_json::from_value(serde_json::to_value(&r).unwrap()).unwrap();
        assert_eq!(v.conditions.counts, r.conditions.counts);
        assert_eq!(v.behaviors.columns.last().map(String::as_str), Some(OTHER));
        let d = ConditionId::Dtr;
        let r = reflex(&[item("a", d(2), d(3))], &BTreeSet::new());
        let v: protocol::api::ReflexReportView =
            serde_json::from_value(serde_json::to_value(&r).unwrap()).unwrap();
        assert_eq!(v.levels.len(), 4);
        assert_eq!(v.levels[0].agreement_pct, Some(0.0));
    }
}
