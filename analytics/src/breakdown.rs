//! Participant subgroups as the research breaks results down (seed ch. 2, table 2.4): job
//! title, years of experience, assessments per month, degree. Pure functions.
//!
//! Bin edges **[choice]** (the seed prints `0 < x ≤ 5`, `5 < x ≤ 10`, `10 < x ≤ 20` for years
//! and `0 < x < 5`, `5 < x < 10`, `10 < x` for monthly assessments, which leaves 0, 5 and 10
//! assessments nowhere): years `0–5` = [0, 5], `5–10` = (5, 10], `10–20` = (10, 20],
//! `over-20` = (20, ∞); assessments `under-5` = [0, 5), `5-10` = [5, 10], `over-10` = (10, ∞).
//! A missing profile value is the group `unknown`.

use super::stats::Summary;
use serde::Serialize;
use std::collections::BTreeMap;

/// What the breakdown needs of a participant's research profile.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Demographics {
    pub job_title: Option<String>,
    pub degree: Option<String>,
    pub experience_years: Option<f64>,
    pub assessments_per_month: Option<f64>,
}

/// The dimensions results are broken down by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Dimension {
    JobTitle,
    ExperienceYears,
    AssessmentsPerMonth,
    Degree,
}

impl Dimension {
    pub const ALL: [Dimension; 4] = [
        Dimension::JobTitle,
        Dimension::ExperienceYears,
        Dimension::AssessmentsPerMonth,
        Dimension::Degree,
    ];

    /// The group a participant falls in along this dimension.
    pub fn group_of(self, d: &Demographics) -> String {
        let unknown = || "unknown".to_owned();
        match self {
            Dimension::JobTitle => d.job_title.clone().unwrap_or_else(unknown),
            Dimension::Degree => d.degree.clone().unwrap_or_else(unknown),
            Dimension::ExperienceYears => d
                .experience_years
                .map(experience_bin)
                .map_or_else(unknown, str::to_owned),
            Dimension::AssessmentsPerMonth => d
                .assessments_per_month
                .map(assessments_bin)
                .map_or_else(unknown, str::to_owned),
        }
    }
}

pub fn experience_bin(years: f64) -> &'static str {
    if years <= 5.0 {
        "0-5"
    } else if years <= 10.0 {
        "5-10"
    } else if years <= 20.0 {
        "10-20"
    } else {
        "over-20"
    }
}

pub fn assessments_bin(per_month: f64) -> &'static str {
    if per_month < 5.0 {
        "under-5"
    } else if per_month <= 10.0 {
        "5-10"
    } else {
        "over-10"
    }
}

/// One group of one dimension with the summary of a value over its participants.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct GroupSummary {
    pub group: String,
    /// Participants in the group (also those with no value to summarise).
    pub participants: u64,
    pub summary: Summary,
}

/// Summarises `value` per group of `dim`; participants with `None` count in `participants`
/// but not in the summary. Groups are sorted by name.
pub fn by_group<T>(
    rows: &[T],
    dim: Dimension,
    demographics: impl Fn(&T) -> &Demographics,
    value: impl Fn(&T) -> Option<f64>,
) -> Vec<GroupSummary> {
    let mut groups: BTreeMap<String, (u64, Vec<f64>)> = BTreeMap::new();
    for r in rows {
        let g = groups.entry(dim.group_of(demographics(r))).or_default();
        g.0 += 1;
        if let Some(v) = value(r) {
            g.1.push(v);
        }
    }
    groups
        .into_iter()
        .map(|(group, (participants, values))| GroupSummary {
            group,
            participants,
            summary: Summary::of(&values),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Table 2.3 of the seed: the 17 clinicians of the clonus study (degree, job title,
    /// years of experience, monthly clonus assessments).
    pub const TABLE_2_3: [(u32, &str, &str, f64, f64); 17] = [
        (1, "master", "physician", 13.0, 50.0),
        (2, "master", "physician", 5.0, 30.0),
        (3, "master", "physician", 15.0, 30.0),
        (4, "master", "physical_therapist", 5.0, 20.0),
        (6, "bachelor", "physical_therapist", 5.0, 66.0),
        (7, "bachelor", "physical_therapist", 7.0, 14.0),
        (8, "bachelor", "physician", 20.0, 8.0),
        (9, "bachelor", "physical_therapist", 7.0, 18.0),
        (10, "master", "physical_therapist", 3.0, 3.0),
        (11, "bachelor", "physical_therapist", 5.0, 7.0),
        (13, "bachelor", "physical_therapist", 5.0, 8.0),
        (14, "bachelor", "physical_therapist", 4.0, 7.0),
        (15, "bachelor", "physical_therapist", 8.0, 8.0),
        (16, "bachelor", "physical_therapist", 6.0, 0.0),
        (17, "master", "physician", 3.0, 20.0),
        (18, "bachelor", "physician", 10.0, 4.0),
        (20, "bachelor", "physical_therapist", 6.5, 7.0),
    ];

    fn sizes(dim: Dimension) -> Vec<(String, u64)> {
        let rows: Vec<Demographics> = TABLE_2_3
            .iter()
            .map(|(_, degree, job, years, monthly)| Demographics {
                job_title: Some((*job).into()),
                degree: Some((*degree).into()),
                experience_years: Some(*years),
                assessments_per_month: Some(*monthly),
            })
            .collect();
        by_group(&rows, dim, |d| d, |_| Some(1.0))
            .into_iter()
            .map(|g| (g.group, g.participants))
            .collect()
    }

    fn check(dim: Dimension, expected: &[(&str, u64)]) {
        let want: Vec<(String, u64)> = expected.iter().map(|(g, n)| ((*g).into(), *n)).collect();
        assert_eq!(sizes(dim), want, "{dim:?}");
    }

    #[test]
    fn table_2_3_subgroups() {
        // Counted by hand from the seed's table 2.3.
        check(
            Dimension::JobTitle,
            &[("physical_therapist", 11), ("physician", 6)],
        );
        check(
            Dimension::ExperienceYears,
            &[("0-5", 8), ("10-20", 3), ("5-10", 6)],
        );
        check(
            Dimension::AssessmentsPerMonth,
            &[("5-10", 6), ("over-10", 8), ("under-5", 3)],
        );
        check(Dimension::Degree, &[("bachelor", 11), ("master", 6)]);
    }

    #[test]
    fn bin_edges() {
        assert_eq!(experience_bin(0.0), "0-5");
        assert_eq!(experience_bin(5.0), "0-5");
        assert_eq!(experience_bin(5.5), "5-10");
        assert_eq!(experience_bin(10.0), "5-10");
        assert_eq!(experience_bin(20.0), "10-20");
        assert_eq!(experience_bin(21.0), "over-20");
        assert_eq!(assessments_bin(0.0), "under-5");
        assert_eq!(assessments_bin(5.0), "5-10");
        assert_eq!(assessments_bin(10.0), "5-10");
        assert_eq!(assessments_bin(10.5), "over-10");
        assert_eq!(
            Dimension::Degree.group_of(&Demographics::default()),
            "unknown"
        );
    }
}
