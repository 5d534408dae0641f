//! The web's read side of `GET /api/v1/analytics/…` (the server's `analytics` module writes
//! them; `server/tests/api/studies.rs` reads the server's answers through these very types, so
//! a renamed field fails there). Every endpoint takes the same filters, [`AnalyticsQuery`].

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub const ANALYTICS_CLONUS_PATH: &str = "/api/v1/analytics/clonus";
pub const ANALYTICS_LIKERT_PATH: &str = "/api/v1/analytics/likert";
pub const ANALYTICS_TTEST_PATH: &str = "/api/v1/analytics/ttest";
pub const ANALYTICS_CLASSIFICATION_PATH: &str = "/api/v1/analytics/classification";
pub const ANALYTICS_REFLEX_PATH: &str = "/api/v1/analytics/reflex";
pub const ANALYTICS_LEARNING_CURVES_PATH: &str = "/api/v1/analytics/learning-curves";

/// The filters the analytics endpoints share, as the query string carries them (every value
/// text, as the server parses it). Empty values are left out of the query.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct AnalyticsQuery {
    pub study: Option<i64>,
    /// Site code.
    pub site: String,
    /// Cohort id, as typed.
    pub cohort: String,
    /// Parameter set label (`name@version`).
    pub parameter_set: String,
    /// RFC 3339.
    pub from: String,
    /// RFC 3339.
    pub to: String,
    /// Comma-separated pseudonyms.
    pub exclude: String,
}

impl AnalyticsQuery {
    /// The names of the shared filters, in the order they are written.
    pub const KEYS: [&'static str; 7] = [
        "study",
        "site",
        "cohort",
        "parameter_set",
        "from",
        "to",
        "exclude",
    ];

    /// The filters as `(key, value)` pairs, empty ones left out.
    pub fn pairs(&self) -> Vec<(&'static str, String)> {
        let study = self.study.map(|s| s.to_string()).unwrap_or_default();
        let values = [
            study,
            self.site.trim().to_owned(),
            self.cohort.trim().to_owned(),
            self.parameter_set.trim().to_owned(),
            self.from.trim().to_owned(),
            self.to.trim().to_owned(),
            self.exclude.trim().to_owned(),
        ];
        Self::KEYS
            .into_iter()
            .zip(values)
            .filter(|(_, v)| !v.is_empty())
            .collect()
    }

    /// Sets one filter by its key; false for a key that is not one of [`Self::KEYS`].
    pub fn set(&mut self, key: &str, value: &str) -> bool {
        match key {
            "study" => self.study = value.trim().parse().ok(),
            "site" => self.site = value.to_owned(),
            "cohort" => self.cohort = value.to_owned(),
            "parameter_set" => self.parameter_set = value.to_owned(),
            "from" => self.from = value.to_owned(),
            "to" => self.to = value.to_owned(),
            "exclude" => self.exclude = value.to_owned(),
            _ => return false,
        }
        true
    }

    /// `key=value&…`, percent-encoded, with `extra` pairs after the filters.
    pub fn to_query(&self, extra: &[(&str, String)]) -> String {
        let mut pairs: Vec<(&str, String)> = self.pairs();
        pairs.extend(extra.iter().map(|(k, v)| (*k, v.clone())));
        pairs
            .iter()
            .map(|(k, v)| format!("{k}={}", super::encode_component(v)))
            .collect::<Vec<_>>()
            .join("&")
    }
}

/// n, mean, sample SD (ddof = 1) and standard error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SummaryView {
    pub n: u64,
    pub mean: Option<f64>,
    pub sd: Option<f64>,
    pub se: Option<f64>,
}

/// One group of one breakdown dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupSummaryView {
    pub group: String,
    pub participants: u64,
    pub summary: SummaryView,
}

/// The dimensions clonus results are broken down by (the server's `Dimension`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BreakdownDimension {
    JobTitle,
    ExperienceYears,
    AssessmentsPerMonth,
    Degree,
}

impl BreakdownDimension {
    pub const ALL: [BreakdownDimension; 4] = [
        BreakdownDimension::JobTitle,
        BreakdownDimension::ExperienceYears,
        BreakdownDimension::AssessmentsPerMonth,
        BreakdownDimension::Degree,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            BreakdownDimension::JobTitle => "job_title",
            BreakdownDimension::ExperienceYears => "experience_years",
            BreakdownDimension::AssessmentsPerMonth => "assessments_per_month",
            BreakdownDimension::Degree => "degree",
        }
    }

    pub fn parse(s: &str) -> Option<BreakdownDimension> {
        Self::ALL.into_iter().find(|d| d.as_str() == s)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DimensionBreakdownView {
    pub dimension: BreakdownDimension,
    pub groups: Vec<GroupSummaryView>,
}

/// One configuration (`seated` or `supine`) of the clonus report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClonusConfigurationView {
    pub configuration: String,
    /// Participants tested in this configuration.
    pub participants: u64,
    /// Of them, those who never sustained clonus (left out of the summary).
    pub never_sustained: u64,
    /// Attempts to the first sustained clonus, over participants.
    pub attempts_to_first_sustained: SummaryView,
    pub breakdown: Vec<DimensionBreakdownView>,
}

/// `GET /api/v1/analytics/clonus`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClonusReportView {
    pub participants: u64,
    pub configurations: Vec<ClonusConfigurationView>,
}

/// One Likert item in one group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LikertGroupView {
    /// The group's value per `group_by` dimension.
    pub group: BTreeMap<String, String>,
    #[serde(flatten)]
    pub summary: SummaryView,
    /// Answers per score, 1 to 5.
    pub distribution: [i64; 5],
    pub mean_minus_ideal: Option<f64>,
    pub mean_abs_distance_from_ideal: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LikertItemView {
    pub item: String,
    pub item_group: Option<String>,
    pub groups: Vec<LikertGroupView>,
}

/// `GET /api/v1/analytics/likert`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LikertReportView {
    pub instrument: i64,
    /// The "about right" score.
    pub ideal: i64,
    pub group_by: Vec<String>,
    pub items: Vec<LikertItemView>,
}

/// A computed Welch test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WelchView {
    pub a: SummaryView,
    pub b: SummaryView,
    pub mean_difference: f64,
    pub t: f64,
    /// Welch–Satterthwaite degrees of freedom.
    pub df: f64,
    pub p: f64,
    /// `two-sided`, `greater` or `less`.
    pub alternative: String,
    pub alpha: f64,
    pub reject_null: bool,
}

/// A t-test's answer: computed, or why not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum WelchOutcomeView {
    Computed(WelchView),
    InsufficientData {
        reason: String,
        a: SummaryView,
        b: SummaryView,
    },
}

/// `GET /api/v1/analytics/ttest`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TTestReportView {
    pub instrument: i64,
    pub item: String,
    pub group_by: String,
    pub a: String,
    pub b: String,
    pub result: WelchOutcomeView,
}

/// A confusion matrix: true label by row, judged label by column, the last column
/// `none_or_other` (no answer, or an answer outside the trainer's conditions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MatrixView {
    /// The true condition (or behaviour) of each row.
    pub rows: Vec<String>,
    /// The judged condition (or behaviour) of each column: the rows' labels, then
    /// `none_or_other`.
    pub columns: Vec<String>,
    /// `counts[i][j]`: items of true `rows[i]` judged `columns[j]`.
    pub counts: Vec<Vec<u64>>,
}

/// One behaviour of the arm classification tests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BehaviorResultView {
    pub behavior: String,
    pub items: u64,
    /// Items judged with the right behaviour, severity aside.
    pub classified: u64,
    pub classified_pct: Option<f64>,
    /// Of the classified items, those with the exact severity too.
    pub severity_agreed: u64,
    pub severity_agreement_pct: Option<f64>,
}

/// `GET /api/v1/analytics/classification`: the ended arm classification tests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassificationReportView {
    pub participants: u64,
    pub excluded: Vec<String>,
    pub items: u64,
    pub classified: u64,
    pub classified_pct: Option<f64>,
    /// Items with the exact condition (behaviour and severity).
    pub exact: u64,
    pub exact_pct: Option<f64>,
    /// 15 × 15 (+ `none_or_other`): condition × judgment.
    pub conditions: MatrixView,
    /// 5 × 5 (+ `none_or_other`): behaviour × judged behaviour.
    pub behaviors: MatrixView,
    pub per_behavior: Vec<BehaviorResultView>,
    /// Per participant's % classified: mean ± SD over participants.
    pub classified_pct_over_participants: SummaryView,
}

/// Agreement at one DTR level (`dtr-2`, `dtr-3`, `dtr-4`) or `overall`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelAgreementView {
    pub level: String,
    pub items: u64,
    pub agreed: u64,
    /// Pooled over items: `agreed / items` in percent.
    pub agreement_pct: Option<f64>,
    /// Each participant's agreement % at this level: mean ± SD over participants.
    pub over_participants: SummaryView,
}

/// `GET /api/v1/analytics/reflex`: the ended DTR blind tests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReflexReportView {
    pub participants: u64,
    pub excluded: Vec<String>,
    pub levels: Vec<LevelAgreementView>,
    /// 3 × 3 (+ `none_or_other`): DTR level × judgment.
    pub matrix: MatrixView,
}

/// One session of one trainee's learning curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePointView {
    /// 1-based: the trainee's n-th session.
    pub session_index: u64,
    pub session_id: String,
    /// RFC 3339.
    pub started_at: String,
    pub mode: String,
    pub protocol: Option<String>,
    /// Trials in the session.
    pub attempts: u64,
    pub judged: u64,
    pub correct: u64,
    /// `correct / judged` in percent; null when nothing was judged.
    pub accuracy_pct: Option<f64>,
    /// Trials with sustained clonus.
    pub sustained: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraineeCurveView {
    /// User id or study pseudonym, as the reader may know them.
    pub participant: String,
    pub sessions: Vec<CurvePointView>,
}

/// The cohort at one session index: mean ± SD over the trainees who had that session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CohortPointView {
    pub session_index: u64,
    pub trainees: u64,
    pub attempts: SummaryView,
    pub accuracy_pct: SummaryView,
}

/// `GET /api/v1/analytics/learning-curves`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearningCurvesView {
    pub trainees: u64,
    pub per_trainee: Vec<TraineeCurveView>,
    pub cohort: Vec<CohortPointView>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_query_leaves_empty_filters_out_and_encodes_values() {
        let mut q = AnalyticsQuery {
            study: Some(3),
            ..Default::default()
        };
        assert!(q.set("exclude", "P-1,P-2"));
        assert!(q.set("site", " "));
        assert!(!q.set("nonsense", "1"));
        assert_eq!(
            q.to_query(&[("group_by", "parameter_set".into())]),
            "study=3&exclude=P-1%2CP-2&group_by=parameter_set"
        );
    }

    #[test]
    fn a_welch_outcome_reads_both_forms() {
        let computed: WelchOutcomeView = serde_json::from_str(
            r#"{"status":"computed","a":{"n":3,"mean":4.0,"sd":1.0,"se":0.5},"b":{"n":3,"mean":3.0,"sd":1.0,"se":0.5},
                "mean_difference":1.0,"t":1.2,"df":4.0,"p":0.14,"alternative":"greater","alpha":0.05,"reject_null":false}"#,
        )
        .unwrap();
        assert!(matches!(computed, WelchOutcomeView::Computed(w) if w.df == 4.0));
        let short: WelchOutcomeView = serde_json::from_str(
            r#"{"status":"insufficient_data","reason":"group_too_small","a":{"n":1,"mean":4.0,"sd":null,"se":null},"b":{"n":0,"mean":null,"sd":null,"se":null}}"#,
        )
        .unwrap();
        assert!(
            matches!(short, WelchOutcomeView::InsufficientData { ref reason, .. } if reason == "group_too_small")
        );
    }
}
