//! The SQL of researchers' reads at central: a study's counts per site, and the rows the pooled
//! analyses and exports are computed from. Every read is of one study, leaves out withdrawn
//! participants (whatever the study's `on_withdrawal`: a deleted participant has no rows, an
//! excluded one is filtered here), and takes the same filters: sites, parameter set and
//! participants to leave out. The statistics are the `analytics` crate's, in `http::analytics`.

use protocol::api::central::{CentralSiteCounts, CentralStudy};
use sqlx::{PgPool, Postgres, QueryBuilder};
use std::collections::BTreeSet;
use uuid::Uuid;

/// The filters of every pooled read.
#[derive(Debug, Clone, Default)]
pub struct Pool {
    pub study: Uuid,
    /// Only these sites (all of the study's when `None`).
    pub sites: Option<Vec<String>>,
    /// Only trials (and the items and responses) of this parameter set label.
    pub parameter_set: Option<String>,
    /// Pseudonyms left out.
    pub exclude: BTreeSet<String>,
}

impl Pool {
    /// `AND …` for a row whose site, pseudonym and (optionally) parameter set are these columns.
    fn push(
        &self,
        q: &mut QueryBuilder<'_, Postgres>,
        site: &str,
        pseudonym: &str,
        set: Option<&str>,
    ) {
        if let Some(sites) = &self.sites {
            q.push(format!(" AND {site} = ANY("))
                .push_bind(sites.clone())
                .push(")");
        }
        if let (Some(col), Some(ps)) = (set, &self.parameter_set) {
            q.push(format!(" AND {col} = ")).push_bind(ps.clone());
        }
        if !self.exclude.is_empty() {
            let ex: Vec<String> = self.exclude.iter().cloned().collect();
            q.push(format!(" AND NOT ({pseudonym} = ANY("))
                .push_bind(ex)
                .push("))");
        }
    }
}

/// The study with its counts per site, if it exists.
pub async fn study(pool: &PgPool, id: Uuid) -> Result<Option<CentralStudy>, sqlx::Error> {
    let head: Option<(String, String, String)> =
        sqlx::query_as("SELECT code, title, on_withdrawal FROM studies WHERE id = $1")
            .bind(id)
            .fetch_optional(pool)
            .await?;
    let Some((code, title, on_withdrawal)) = head else {
        return Ok(None);
    };
    type Counts = (
        String,
        i64,
        i64,
        i64,
        i64,
        i64,
        Option<time::OffsetDateTime>,
    );
    let rows: Vec<Counts> = sqlx::query_as(
        "SELECT ss.site, \
           (SELECT COUNT(*) FROM participants p WHERE p.study_id = ss.study_id AND p.site = ss.site AND p.withdrawn_at IS NULL), \
           (SELECT COUNT(*) FROM participants p WHERE p.study_id = ss.study_id AND p.site = ss.site AND p.withdrawn_at IS NOT NULL), \
           (SELECT COUNT(*) FROM trials t JOIN participants p USING (study_id, pseudonym) \
              WHERE t.study_id = ss.study_id AND t.site = ss.site AND p.withdrawn_at IS NULL), \
           (SELECT COUNT(*) FROM test_items t JOIN participants p USING (study_id, pseudonym) \
              WHERE t.study_id = ss.study_id AND t.site = ss.site AND p.withdrawn_at IS NULL), \
           (SELECT COUNT(*) FROM responses r JOIN participants p USING (study_id, pseudonym) \
              WHERE r.study_id = ss.study_id AND r.site = ss.site AND p.withdrawn_at IS NULL), \
           (SELECT MAX(received_at) FROM fed_records f WHERE f.study_id = ss.study_id AND f.site = ss.site) \
         FROM study_sites ss WHERE ss.study_id = $1 ORDER BY ss.site",
    )
    .bind(id)
    .fetch_all(pool)
    .await?;
    Ok(Some(CentralStudy {
        id,
        code,
        title,
        on_withdrawal,
        sites: rows
            .into_iter()
            .map(
                |(site, participants, withdrawn, trials, judgments, responses, last)| {
                    CentralSiteCounts {
                        site,
                        participants,
                        withdrawn,
                        trials,
                        judgments,
                        responses,
                        last_received_at: last.and_then(|t| {
                            t.format(&time::format_description::well_known::Rfc3339)
                                .ok()
                        }),
                    }
                },
            )
            .collect(),
    }))
}

/// The study's sites.
pub async fn study_sites(pool: &PgPool, study: Uuid) -> Result<Vec<String>, sqlx::Error> {
    let rows: Vec<(String,)> =
        sqlx::query_as("SELECT site FROM study_sites WHERE study_id = $1 ORDER BY site")
            .bind(study)
            .fetch_all(pool)
            .await?;
    Ok(rows.into_iter().map(|(s,)| s).collect())
}

/// Identical judged (or unanswered) test items of one participant at one site, counted.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct ItemRow {
    pub site: String,
    pub participant: String,
    pub condition: String,
    pub judgment: Option<String>,
    pub items: i64,
}

/// The items of the study's tests of `protocol` (tests reach central only once ended),
/// counted per `(site, participant, condition, judgment)`: the scores need nothing else. They
/// come from `item_counts`, which triggers keep beside `test_items`, tens of thousands of rows
/// where the items are millions; a parameter-set filter needs each item's trial, so it counts
/// the items themselves.
pub async fn test_items(
    pool: &PgPool,
    f: &Pool,
    protocol: &str,
) -> Result<Vec<ItemRow>, sqlx::Error> {
    let mut q = if f.parameter_set.is_none() {
        QueryBuilder::<Postgres>::new(
            "SELECT c.site, c.pseudonym AS participant, c.condition, NULLIF(c.judgment, '') AS judgment, \
             c.n AS items FROM item_counts c \
             JOIN participants p ON p.study_id = c.study_id AND p.pseudonym = c.pseudonym \
             WHERE p.withdrawn_at IS NULL AND c.n > 0 AND c.study_id = ",
        )
    } else {
        QueryBuilder::<Postgres>::new(
            "SELECT ti.site, ti.pseudonym AS participant, ti.condition, ti.judgment, COUNT(*) AS items \
             FROM test_items ti \
             JOIN participants p ON p.study_id = ti.study_id AND p.pseudonym = ti.pseudonym \
             LEFT JOIN trials t ON t.trial_id = ti.trial_id \
             WHERE p.withdrawn_at IS NULL AND ti.study_id = ",
        )
    };
    let t = if f.parameter_set.is_none() { "c" } else { "ti" };
    q.push_bind(f.study)
        .push(format!(" AND {t}.protocol = "))
        .push_bind(protocol.to_owned());
    f.push(
        &mut q,
        &format!("{t}.site"),
        &format!("{t}.pseudonym"),
        Some("t.parameter_set"),
    );
    if f.parameter_set.is_some() {
        q.push(" GROUP BY ti.site, ti.pseudonym, ti.condition, ti.judgment");
    }
    q.build_query_as().fetch_all(pool).await
}

/// Clonus induction: per participant and configuration, their first session's attempts and
/// the attempt of the first sustained clonus, with the participant's profile.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct ClonusRow {
    pub site: String,
    pub participant: String,
    pub configuration: String,
    pub attempts: i64,
    pub attempts_to_first_sustained: Option<i64>,
    pub job_title: Option<String>,
    pub degree: Option<String>,
    pub experience_years: Option<f64>,
    pub assessments_per_month: Option<f64>,
}

/// The site's query (`server::db::analytics::clonus`) over the pooled items, in two steps so
/// that only the first sessions' trials are read: first each participant's sessions per
/// configuration with their attempts, the first of each kept; then, for those alone, the
/// attempt (by position) of the first sustained clonus. The site reads every attempt's trial
/// outcome before choosing, which at 20 sites × 100 000 trials is 200 000 lookups for 200 rows.
pub async fn clonus(pool: &PgPool, f: &Pool) -> Result<Vec<ClonusRow>, sqlx::Error> {
    const ITEMS: &str = "FROM test_items ti JOIN participants p ON p.study_id = ti.study_id AND p.pseudonym = ti.pseudonym \
         LEFT JOIN trials t ON t.trial_id = ti.trial_id LEFT JOIN sessions s ON s.session_id = ti.session_id \
         WHERE p.withdrawn_at IS NULL AND ti.protocol = 'clonus-induction' AND ti.configuration IS NOT NULL \
           AND ti.trial_id IS NOT NULL AND ti.study_id = ";
    let mut q = QueryBuilder::<Postgres>::new(format!(
        "WITH per_session AS (SELECT ti.site, ti.pseudonym, ti.session_id AS sid, \
           COALESCE(s.started_at, ti.presented_at) AS started, ti.configuration AS cfg, COUNT(*) AS attempts {ITEMS}"
    ));
    q.push_bind(f.study);
    f.push(&mut q, "ti.site", "ti.pseudonym", Some("t.parameter_set"));
    q.push(format!(
        " GROUP BY 1, 2, 3, 4, 5), \
         firsts AS (SELECT *, ROW_NUMBER() OVER (PARTITION BY pseudonym, cfg ORDER BY started, sid) AS k FROM per_session) \
         SELECT f.site, f.pseudonym AS participant, f.cfg AS configuration, f.attempts, \
           (SELECT MIN(n.attempt) FROM (SELECT t.outcome, COALESCE(s.started_at, ti.presented_at) AS started, \
              ROW_NUMBER() OVER (ORDER BY ti.position) AS attempt {ITEMS}"
    ));
    q.push_bind(f.study);
    f.push(&mut q, "ti.site", "ti.pseudonym", Some("t.parameter_set"));
    q.push(
        " AND ti.session_id = f.sid AND ti.configuration = f.cfg) n \
              WHERE n.outcome = 'sustained' AND n.started IS NOT DISTINCT FROM f.started) AS attempts_to_first_sustained, \
           p.job_title, p.degree, \
           p.experience_years::float8 AS experience_years, p.assessments_per_month::float8 AS assessments_per_month \
         FROM firsts f JOIN participants p ON p.study_id = ",
    );
    q.push_bind(f.study);
    q.push(" AND p.pseudonym = f.pseudonym WHERE f.k = 1 ORDER BY f.pseudonym, f.cfg");
    q.build_query_as().fetch_all(pool).await
}

/// The group dimensions of questionnaire analytics, and the SQL of each (as a site's
/// `server::db::analytics::dimension_sql`, with `unknown` for a missing value).
pub const DIMENSIONS: [(&str, &str); 7] = [
    ("parameter_set", "COALESCE(r.parameter_set, 'unknown')"),
    ("configuration", "COALESCE(r.configuration, 'unknown')"),
    ("site", "r.site"),
    ("job_title", "COALESCE(p.job_title, 'unknown')"),
    ("degree", "COALESCE(p.degree, 'unknown')"),
    (
        "experience_years",
        "COALESCE(p.experience_years::text, 'unknown')",
    ),
    (
        "assessments_per_month",
        "COALESCE(p.assessments_per_month::text, 'unknown')",
    ),
];

/// Likert sums per item and group key (the dimensions' values joined by `\u{1f}`).
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct LikertSums {
    pub item: String,
    pub item_group: Option<String>,
    pub group_key: String,
    pub n: i64,
    pub sum: i64,
    pub sum_sq: i64,
    pub abs_dev_sum: i64,
    pub c1: i64,
    pub c2: i64,
    pub c3: i64,
    pub c4: i64,
    pub c5: i64,
}

/// An instrument's scale in this study, and the version read: `version` or, without it, the
/// newest version answered.
pub async fn instrument(
    pool: &PgPool,
    study: Uuid,
    code: &str,
    version: Option<i32>,
) -> Result<Option<(i32, i16, i16)>, sqlx::Error> {
    sqlx::query_as(
        "SELECT instrument_version, MIN(scale_min), MAX(scale_max) FROM responses \
         WHERE study_id = $1 AND instrument = $2 AND ($3::int IS NULL OR instrument_version = $3) \
         GROUP BY instrument_version ORDER BY instrument_version DESC LIMIT 1",
    )
    .bind(study)
    .bind(code)
    .bind(version)
    .fetch_optional(pool)
    .await
}

/// Likert sums of one instrument version's answers, grouped by `dims` (names of
/// [`DIMENSIONS`]); only `item` when given. Items in code order.
pub async fn likert(
    pool: &PgPool,
    f: &Pool,
    instrument: (&str, i32),
    ideal: i64,
    dims: &[&str],
    item: Option<&str>,
) -> Result<Vec<LikertSums>, sqlx::Error> {
    let mut key = String::from("''");
    for d in dims {
        if let Some((_, expr)) = DIMENSIONS.iter().find(|(n, _)| n == d) {
            key = format!("{key} || {expr} || chr(31)");
        }
    }
    let mut q = QueryBuilder::<Postgres>::new(format!(
        "SELECT a.item, a.item_group, {key} AS group_key, COUNT(*)::int8 AS n, SUM(a.score)::int8 AS sum, \
         SUM(a.score * a.score)::int8 AS sum_sq, SUM(ABS(a.score - "
    ));
    q.push_bind(ideal);
    q.push(
        "))::int8 AS abs_dev_sum, (COUNT(*) FILTER (WHERE a.score = 1))::int8 AS c1, \
         (COUNT(*) FILTER (WHERE a.score = 2))::int8 AS c2, (COUNT(*) FILTER (WHERE a.score = 3))::int8 AS c3, \
         (COUNT(*) FILTER (WHERE a.score = 4))::int8 AS c4, (COUNT(*) FILTER (WHERE a.score = 5))::int8 AS c5 \
         FROM response_answers a JOIN responses r ON r.site = a.site AND r.submission_id = a.submission_id \
         JOIN participants p ON p.study_id = r.study_id AND p.pseudonym = r.pseudonym \
         WHERE p.withdrawn_at IS NULL AND r.study_id = ",
    );
    q.push_bind(f.study);
    q.push(" AND r.instrument = ")
        .push_bind(instrument.0.to_owned());
    q.push(" AND r.instrument_version = ")
        .push_bind(instrument.1);
    if let Some(item) = item {
        q.push(" AND a.item = ").push_bind(item.to_owned());
    }
    f.push(&mut q, "r.site", "r.pseudonym", Some("r.parameter_set"));
    q.push(" GROUP BY a.item, a.item_group, group_key ORDER BY a.item, group_key");
    q.build_query_as().fetch_all(pool).await
}

/// A pooled export: the site's study export's columns (`site` added where a site's file has
/// none, since a site's is all one site), every value as text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Export {
    Participants,
    Trials,
    Judgments,
    Responses,
}

impl Export {
    pub fn parse(file: &str) -> Option<Export> {
        Some(match file {
            "participants.csv" => Export::Participants,
            "trials.csv" => Export::Trials,
            "judgments.csv" => Export::Judgments,
            "responses.csv" => Export::Responses,
            _ => return None,
        })
    }

    pub fn columns(self) -> &'static [&'static str] {
        match self {
            Export::Participants => &[
                "participant",
                "site",
                "consent_version",
                "consent_given_at",
                "job_title",
                "degree",
                "experience_years",
                "assessments_per_month",
            ],
            Export::Trials => &[
                "participant",
                "trial_id",
                "site",
                "device",
                "session_id",
                "mode",
                "condition",
                "parameter_set",
                "jitter_pct",
                "attempt",
                "configuration",
                "maneuver",
                "outcome",
                "started_at",
                "ended_at",
                "sample_count",
                "tick_gaps",
                "rmse_nm",
            ],
            Export::Judgments => &[
                "participant",
                "site",
                "session_id",
                "protocol",
                "position",
                "condition",
                "judgment",
                "configuration",
                "trial_id",
                "parameter_set",
                "outcome",
                "presented_at",
                "judged_at",
            ],
            Export::Responses => &[
                "participant",
                "site",
                "submission_id",
                "instrument",
                "instrument_version",
                "item",
                "item_group",
                "score",
                "session_id",
                "configuration",
                "parameter_set",
                "submitted_at",
            ],
        }
    }

    fn select(self) -> &'static str {
        match self {
            Export::Participants => {
                "SELECT p.pseudonym, p.site, p.consent_version, to_char(p.consent_given_at AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"'), \
                 p.job_title, p.degree, p.experience_years::text, p.assessments_per_month::text \
                 FROM participants p WHERE p.withdrawn_at IS NULL AND p.study_id = "
            }
            Export::Trials => {
                "SELECT t.pseudonym, t.trial_id::text, t.site, t.device, t.session_id::text, t.mode, t.condition, t.parameter_set, \
                 t.jitter_pct::text, t.attempt::text, t.configuration, t.maneuver, t.outcome, \
                 to_char(t.started_at AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"'), \
                 to_char(t.ended_at AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"'), \
                 t.sample_count::text, t.tick_gaps::text, t.summary->>'rmse_nm' \
                 FROM trials t JOIN participants p USING (study_id, pseudonym) WHERE p.withdrawn_at IS NULL AND t.study_id = "
            }
            Export::Judgments => {
                "SELECT ti.pseudonym, ti.site, ti.session_id::text, ti.protocol, ti.position::text, ti.condition, ti.judgment, \
                 ti.configuration, ti.trial_id::text, t.parameter_set, t.outcome, \
                 to_char(ti.presented_at AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"'), \
                 to_char(ti.judged_at AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"') \
                 FROM test_items ti JOIN participants p ON p.study_id = ti.study_id AND p.pseudonym = ti.pseudonym \
                 LEFT JOIN trials t ON t.trial_id = ti.trial_id WHERE p.withdrawn_at IS NULL AND ti.study_id = "
            }
            Export::Responses => {
                "SELECT r.pseudonym, r.site, r.submission_id, r.instrument, r.instrument_version::text, a.item, a.item_group, \
                 a.score::text, r.session_id::text, r.configuration, r.parameter_set, \
                 to_char(r.submitted_at AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"') \
                 FROM responses r JOIN response_answers a ON a.site = r.site AND a.submission_id = r.submission_id \
                 JOIN participants p ON p.study_id = r.study_id AND p.pseudonym = r.pseudonym \
                 WHERE p.withdrawn_at IS NULL AND r.study_id = "
            }
        }
    }

    fn columns_of_filter(
        self,
    ) -> (
        &'static str,
        &'static str,
        Option<&'static str>,
        &'static str,
    ) {
        match self {
            Export::Participants => (
                "p.site",
                "p.pseudonym",
                None,
                " ORDER BY p.site, p.pseudonym",
            ),
            Export::Trials => (
                "t.site",
                "t.pseudonym",
                Some("t.parameter_set"),
                " ORDER BY t.site, t.started_at, t.trial_id",
            ),
            Export::Judgments => (
                "ti.site",
                "ti.pseudonym",
                Some("t.parameter_set"),
                " ORDER BY ti.site, ti.session_id, ti.position",
            ),
            Export::Responses => (
                "r.site",
                "r.pseudonym",
                Some("r.parameter_set"),
                " ORDER BY r.site, r.submitted_at, r.submission_id, a.item",
            ),
        }
    }
}

/// Every row of a pooled export, each a vector of the export's columns.
pub async fn export(
    pool: &PgPool,
    f: &Pool,
    what: Export,
) -> Result<Vec<Vec<Option<String>>>, sqlx::Error> {
    use sqlx::Row;
    let mut q = QueryBuilder::<Postgres>::new(what.select());
    q.push_bind(f.study);
    let (site, pseudonym, set, order) = what.columns_of_filter();
    f.push(&mut q, site, pseudonym, set);
    q.push(order);
    let n = what.columns().len();
    let rows = q.build().fetch_all(pool).await?;
    rows.iter()
        .map(|r| (0..n).map(|i| r.try_get::<Option<String>, _>(i)).collect())
        .collect()
}

/// Each response's scale, by (site, submission id).
pub async fn scales(
    pool: &PgPool,
    study: Uuid,
) -> Result<std::collections::HashMap<(String, String), (i64, i64)>, sqlx::Error> {
    let rows: Vec<(String, String, i16, i16)> = sqlx::query_as(
        "SELECT site, submission_id, scale_min, scale_max FROM responses WHERE study_id = $1",
    )
    .bind(study)
    .fetch_all(pool)
    .await?;
    Ok(rows
        .into_iter()
        .map(|(s, id, lo, hi)| ((s, id), (i64::from(lo), i64::from(hi))))
        .collect())
}
