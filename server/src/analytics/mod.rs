//! Cohort analytics: the research's analyses over many participants, scoped like
//! every other read. `stats` (descriptive statistics, Welch's t-test), `breakdown`
//! (participant subgroups), `classification` (confusion matrices and agreement) and
//! `likert` / `curves` are pure functions; `filter` parses the query string. The handlers of
//! `/api/v1/analytics/…` are `api::analytics`; they fetch through `db::analytics`.

pub mod breakdown;
pub mod classification;
pub mod clonus;
pub mod curves;
pub mod filter;
pub mod likert;
pub mod stats;

#[cfg(test)]
mod reference;
