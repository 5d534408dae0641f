//! Exports, streamed in constant memory (`stream`): tidy CSV per entity, a trial's
//! trace as CSV, xAPI statements (`xapi`), and the de-identified study export with keyed
//! pseudonyms (`pseudonym`). Handlers in `api::exports`; SQL in `db::export`.
//!
//! Progress: a streamed export has no `Content-Length`; instead every response carries
//! `X-Total-Rows` (the rows, or statements, it will contain, counted by the same query before
//! streaming starts), and `HEAD` or `?count_only=true` answer with that count only, so the web
//! app can show a progress bar while it reads the body.

pub mod pseudonym;
pub mod stream;
pub mod trace;
pub use export_format::xapi;
