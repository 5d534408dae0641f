//! The formats of exports, shared by the site server and central so that a pooled export at
//! central is written by the same code as a site's: `csv` (tidy CSV cells and records) and
//! `xapi` (xAPI 1.0.3 statements of trials and questionnaire answers). Pure: callers fetch the
//! rows and stream the bytes.

pub mod csv;
pub mod xapi;
