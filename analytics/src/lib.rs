//! The research's analyses over many participants, as pure functions over rows that the caller
//! has already read and scoped: nothing here does I/O or knows who is asking. The site server
//! (`server::api::analytics`) and central (`central::http`) both compute their reports here, so
//! a pooled report at central is the same computation as a site's over the same rows.
//!
//! - `stats`: descriptive statistics and Welch's t-test;
//! - `breakdown`: participant subgroups (job title, degree, experience, assessments, site);
//! - `classification`: confusion matrices and agreement (classification and reflex tests);
//! - `clonus`: attempts to the first sustained clonus per configuration;
//! - `likert`: questionnaire items per group;
//! - `curves`: learning curves.

pub mod breakdown;
pub mod classification;
pub mod clonus;
pub mod curves;
pub mod likert;
pub mod stats;

#[cfg(test)]
mod reference;
