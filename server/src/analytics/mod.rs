//! Cohort analytics: the research's analyses over many participants, scoped like every other
//! read. The statistics are the `analytics` crate's pure functions (shared with central);
//! `filter` parses the query string. The handlers of `/api/v1/analytics/…` are
//! `api::analytics`; they fetch through `db::analytics`.

pub use ::analytics::{breakdown, classification, clonus, curves, likert, stats};

pub mod filter;
