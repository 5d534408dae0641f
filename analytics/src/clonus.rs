//! Clonus induction over participants (seed ch. 2, table 2.4): attempts to the first
//! sustained clonus per configuration, mean ± SD, overall and broken down by job title,
//! years of experience, assessments per month and degree.

use super::breakdown::{Demographics, Dimension, GroupSummary, by_group};
use super::stats::Summary;
use serde::Serialize;

/// One participant's first clonus-induction test.
#[derive(Debug, Clone, PartialEq)]
pub struct ParticipantClonus {
    pub participant: String,
    pub demographics: Demographics,
    /// Per configuration: attempts made, and the attempt of the first sustained clonus.
    pub seated: Option<ConfigurationAttempts>,
    pub supine: Option<ConfigurationAttempts>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfigurationAttempts {
    pub attempts: u64,
    pub first_sustained: Option<u64>,
}

/// One participant's first test in one configuration, as a store reads it (one row per
/// participant and configuration, a participant's rows together).
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigurationRow {
    pub participant: String,
    pub demographics: Demographics,
    /// `seated` or `supine` (anything else is left out).
    pub configuration: String,
    pub attempts: i64,
    pub attempts_to_first_sustained: Option<i64>,
}

/// The participants of `rows`, both configurations each: what [`report`] takes. The site
/// server and central read their rows differently and gather them here alike.
pub fn participants(rows: impl IntoIterator<Item = ConfigurationRow>) -> Vec<ParticipantClonus> {
    let mut people: Vec<ParticipantClonus> = Vec::new();
    for r in rows {
        if people.last().is_none_or(|p| p.participant != r.participant) {
            people.push(ParticipantClonus {
                participant: r.participant.clone(),
                demographics: r.demographics.clone(),
                seated: None,
                supine: None,
            });
        }
        let Some(p) = people.last_mut() else { continue };
        let attempts = ConfigurationAttempts {
            attempts: u64::try_from(r.attempts).unwrap_or(0),
            first_sustained: r
                .attempts_to_first_sustained
                .and_then(|v| u64::try_from(v).ok()),
        };
        match r.configuration.as_str() {
            "seated" => p.seated = Some(attempts),
            "supine" => p.supine = Some(attempts),
            _ => {}
        }
    }
    people
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DimensionBreakdown {
    pub dimension: Dimension,
    pub groups: Vec<GroupSummary>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ConfigurationReport {
    /// `seated` or `supine`.
    pub configuration: String,
    /// Participants tested in this configuration.
    pub participants: u64,
    /// Of them, those who never sustained clonus (left out of the summary).
    pub never_sustained: u64,
    /// Attempts to first sustained clonus: mean ± SD over participants.
    pub attempts_to_first_sustained: Summary,
    pub breakdown: Vec<DimensionBreakdown>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ClonusReport {
    pub participants: u64,
    pub configurations: Vec<ConfigurationReport>,
}

pub fn report(rows: &[ParticipantClonus]) -> ClonusReport {
    let configurations = [("seated", true), ("supine", false)]
        .into_iter()
        .map(|(name, seated)| {
            let pick = |p: &ParticipantClonus| if seated { p.seated } else { p.supine };
            let tested: Vec<&ParticipantClonus> =
                rows.iter().filter(|p| pick(p).is_some()).collect();
            let value =
                |p: &&ParticipantClonus| pick(p).and_then(|c| c.first_sustained).map(|v| v as f64);
            let values: Vec<f64> = tested.iter().filter_map(value).collect();
            ConfigurationReport {
                configuration: name.to_owned(),
                participants: tested.len() as u64,
                never_sustained: (tested.len() - values.len()) as u64,
                attempts_to_first_sustained: Summary::of(&values),
                breakdown: Dimension::ALL
                    .into_iter()
                    .map(|dim| DimensionBreakdown {
                        dimension: dim,
                        groups: by_group(&tested, dim, |p| &p.demographics, value),
                    })
                    .collect(),
            }
        })
        .collect();
    ClonusReport {
        participants: rows.len() as u64,
        configurations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(
        name: &str,
        job: &str,
        years: f64,
        seated: Option<u64>,
        supine: Option<u64>,
    ) -> ParticipantClonus {
        ParticipantClonus {
            participant: name.into(),
            demographics: Demographics {
                job_title: Some(job.into()),
                degree: None,
                experience_years: Some(years),
                assessments_per_month: None,
            },
            seated: Some(ConfigurationAttempts {
                attempts: 5,
                first_sustained: seated,
            }),
            supine: supine.map(|s| ConfigurationAttempts {
                attempts: 3,
                first_sustained: Some(s),
            }),
        }
    }

    #[test]
    fn per_configuration_and_breakdown() {
        let rows = vec![
            p("a", "physician", 13.0, Some(1), Some(1)),
            p("b", "physician", 3.0, Some(5), Some(2)),
            p("c", "physical_therapist", 5.0, Some(9), None),
            p("d", "physical_therapist", 7.0, None, Some(4)),
        ];
        let r = report(&rows);
        let seated = &r.configurations[0];
        assert_eq!((seated.participants, seated.never_sustained), (4, 1));
        assert_eq!(seated.attempts_to_first_sustained.mean, Some(5.0));
        assert_eq!(seated.attempts_to_first_sustained.sd, Some(4.0));
        let jobs = &seated.breakdown[0];
        assert_eq!(jobs.dimension, Dimension::JobTitle);
        assert_eq!(jobs.groups[0].group, "physical_therapist");
        assert_eq!(jobs.groups[0].participants, 2);
        assert_eq!(jobs.groups[0].summary.n, 1);
        assert_eq!(jobs.groups[1].summary.mean, Some(3.0));
        let supine = &r.configurations[1];
        assert_eq!(supine.participants, 3);
        assert_eq!(supine.breakdown[3].groups[0].group, "unknown");
    }
}
