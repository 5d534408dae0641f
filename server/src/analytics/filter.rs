//! The filters every analytics endpoint and export takes, parsed once from the query string.
//! A bad value is a [`BadParam`] naming the parameter (the API answers 400); a cohort, site or
//! study the actor may not see is a 404 naming it (its existence is not confirmed).

use crate::clock::rfc3339_to_ms;
use serde::Deserialize;
use std::collections::BTreeSet;
use utoipa::IntoParams;

/// The raw query string of analytics and exports. Every field is text so that a wrong type is
/// reported by us, as a 400 naming the parameter.
#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct AnalyticsParams {
    /// Cohort id: only its members.
    pub cohort: Option<String>,
    /// Site code: only records made at that site.
    pub site: Option<String>,
    /// Study id: only its consenting participants, at its sites.
    pub study: Option<String>,
    /// RFC 3339: records from this time on (sessions by start, responses by submission).
    pub from: Option<String>,
    /// RFC 3339: records before this time.
    pub to: Option<String>,
    /// Parameter set label (`name@version`) of the trials or responses.
    pub parameter_set: Option<String>,
    /// Instrument id (one version of a questionnaire). Questionnaire analytics read only its
    /// responses; trial analytics only participants who answered it.
    pub instrument: Option<String>,
    /// Comma-separated participants to leave out: user ids, or study pseudonyms for
    /// researchers (the research's "without two outliers").
    pub exclude: Option<String>,
    /// Likert and t-test: comma-separated dimensions to group by (`parameter_set`,
    /// `configuration`, `site`, `job_title`, `degree`, `experience_years`,
    /// `assessments_per_month`).
    pub group_by: Option<String>,
    /// t-test: the item code compared.
    pub item: Option<String>,
    /// t-test: the value of the (single) `group_by` dimension for group a.
    pub a: Option<String>,
    /// t-test: the value for group b.
    pub b: Option<String>,
    /// t-test: `two-sided` (default), `greater` (mean a > mean b) or `less`.
    pub alternative: Option<String>,
    /// t-test: significance level, 0 < α < 1 (default 0.05).
    pub alpha: Option<String>,
    /// Learning curves: one trainee (user id; pseudonym for researchers).
    pub trainee: Option<String>,
    /// Learning curves: include every trainee's curve (default true).
    pub per_trainee: Option<String>,
    /// Exports: answer with the row count only (`{"rows": n}`), for progress bars.
    pub count_only: Option<String>,
}

/// A query parameter that cannot be used, and why.
#[derive(Debug, thiserror::Error)]
#[error("{field}: {message}")]
pub struct BadParam {
    pub field: String,
    pub message: String,
}

pub fn bad_param(field: &str, message: impl Into<String>) -> BadParam {
    BadParam {
        field: field.to_owned(),
        message: message.into(),
    }
}

/// Parses a query string into [`AnalyticsParams`], naming the parameter at fault.
pub fn parse_query(raw: Option<&str>) -> Result<AnalyticsParams, BadParam> {
    let raw = raw.unwrap_or("");
    let de = serde_urlencoded::Deserializer::new(form_urlencoded::parse(raw.as_bytes()));
    serde_path_to_error::deserialize::<_, AnalyticsParams>(de).map_err(|e| {
        let msg = e.inner().to_string();
        let field = msg
            .strip_prefix("unknown field `")
            .and_then(|r| r.split('`').next())
            .map(str::to_owned)
            .unwrap_or_else(|| e.path().to_string());
        bad_param(&field, msg)
    })
}

/// The filters, parsed; ids still to be checked against the actor's scope.
#[derive(Debug, Clone, Default)]
pub struct Filter {
    pub cohort_id: Option<i64>,
    pub site_code: Option<String>,
    /// Filled in by the scope check from `site_code`.
    pub site_id: Option<i64>,
    pub study_id: Option<i64>,
    pub from_ms: Option<i64>,
    pub to_ms: Option<i64>,
    pub parameter_set: Option<String>,
    pub instrument_id: Option<i64>,
    /// As given: user ids, or pseudonyms for researchers.
    pub exclude: BTreeSet<String>,
}

fn id(field: &str, v: &Option<String>) -> Result<Option<i64>, BadParam> {
    v.as_deref()
        .map(|s| {
            s.trim()
                .parse::<i64>()
                .ok()
                .filter(|n| *n >= 1)
                .ok_or_else(|| bad_param(field, format!("`{s}` is not an id (a positive integer)")))
        })
        .transpose()
}

fn time(field: &str, v: &Option<String>) -> Result<Option<i64>, BadParam> {
    v.as_deref()
        .map(|s| {
            rfc3339_to_ms(s)
                .ok_or_else(|| bad_param(field, format!("`{s}` is not an RFC 3339 time")))
        })
        .transpose()
}

fn text(field: &str, v: &Option<String>) -> Result<Option<String>, BadParam> {
    match v.as_deref() {
        None => Ok(None),
        Some(s) if s.is_empty() || s.len() > 200 || s.chars().any(char::is_control) => Err(
            bad_param(field, "must be 1–200 characters with no control characters"),
        ),
        Some(s) => Ok(Some(s.to_owned())),
    }
}

/// A boolean parameter: `true`/`false`/`1`/`0`.
pub fn flag(field: &str, v: &Option<String>, default: bool) -> Result<bool, BadParam> {
    match v.as_deref() {
        None => Ok(default),
        Some("true" | "1") => Ok(true),
        Some("false" | "0") => Ok(false),
        Some(other) => Err(bad_param(
            field,
            format!("`{other}` is not a boolean (true or false)"),
        )),
    }
}

impl Filter {
    pub fn parse(p: &AnalyticsParams) -> Result<Filter, BadParam> {
        let from_ms = time("from", &p.from)?;
        let to_ms = time("to", &p.to)?;
        if let (Some(f), Some(t)) = (from_ms, to_ms)
            && f > t
        {
            return Err(bad_param("to", "`to` is before `from`"));
        }
        let site_code = match text("site", &p.site)? {
            Some(s) => Some(
                crate::domain::SiteCode::parse(&s)
                    .map_err(|e| bad_param("site", e.0))?
                    .to_string(),
            ),
            None => None,
        };
        let mut exclude = BTreeSet::new();
        if let Some(raw) = &p.exclude {
            for part in raw.split(',').map(str::trim).filter(|s| !s.is_empty()) {
                if part.len() > 64 || part.chars().any(char::is_control) {
                    return Err(bad_param(
                        "exclude",
                        format!("`{part}` is not a participant"),
                    ));
                }
                exclude.insert(part.to_owned());
            }
            if exclude.len() > 500 {
                return Err(bad_param("exclude", "at most 500 participants"));
            }
        }
        Ok(Filter {
            cohort_id: id("cohort", &p.cohort)?,
            site_code,
            site_id: None,
            study_id: id("study", &p.study)?,
            from_ms,
            to_ms,
            parameter_set: text("parameter_set", &p.parameter_set)?,
            instrument_id: id("instrument", &p.instrument)?,
            exclude,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(query: &str) -> Option<String> {
        match parse_query(Some(query)).and_then(|p| Filter::parse(&p)) {
            Ok(_) => None,
            Err(e) => Some(e.field),
        }
    }

    #[test]
    fn bad_values_name_their_parameter() {
        assert_eq!(
            field_of("cohort=3&site=demo&from=2025-01-01T00:00:00Z"),
            None
        );
        assert_eq!(field_of("cohort=x").as_deref(), Some("cohort"));
        assert_eq!(field_of("cohort=0").as_deref(), Some("cohort"));
        assert_eq!(field_of("study=-1").as_deref(), Some("study"));
        assert_eq!(field_of("from=yesterday").as_deref(), Some("from"));
        assert_eq!(
            field_of("from=2025-02-01T00:00:00Z&to=2025-01-01T00:00:00Z").as_deref(),
            Some("to")
        );
        assert_eq!(field_of("site=Not%20A%20Code").as_deref(), Some("site"));
        assert_eq!(field_of("bogus=1").as_deref(), Some("bogus"));
        assert_eq!(field_of("instrument=1.5").as_deref(), Some("instrument"));
        assert_eq!(field_of("parameter_set=").as_deref(), Some("parameter_set"));
    }
}
