//! The coordinating centre of multi-site studies: site servers send their studies'
//! de-identified records over zenoh (`nmt/fed/v1/{site}/record`), central checks each one's
//! seal against the site's registered key and stores it exactly once in PostgreSQL.
//!
//! - `store`: every SQL statement; the exactly-once ledger, participants, withdrawals, audit;
//! - `ingest`: the queryables, the seal and content checks, the sealed acks, the counters;
//! - `link`: the zenoh session (bus settings with central's access policy);
//! - `people`: central's own accounts (researchers, admins), their studies and sessions;
//! - `reads`: the SQL of the pooled reads (analytics rows, study counts, exports);
//! - `http`: researchers' HTTP (login, pooled analytics with the `analytics` crate, exports).

pub mod http;
pub mod ingest;
pub mod link;
pub mod people;
pub mod reads;
pub mod store;

pub use ingest::{Counters, SiteKeys, Trust};
pub use store::{OnWithdrawal, Stored};
