//! The demo's sample study (issue 21): a cohort of simulated trainees that uses a site through
//! its public HTTP API only, exactly as people do. An administrator invites them, an
//! instructor puts them in a cohort and enrols them in a study marked `sample`, and each
//! trainee, day after day, makes clonus-induction attempts on the site's simulated ankle
//! (its virtual trainee performs the maneuver the simulated person chose, and the trial's
//! stored outcome says whether clonus was sustained), rates each parameter set on the
//! research's post-test questionnaire, and takes the DTR blind test and the arm
//! classification test, judging each item as a rater of their skill would.
//!
//! Nothing is written into the database directly, and no figure is typed in: every chart of
//! the sample study's results page comes out of real trials and the real test protocols. The
//! judgments and questionnaire answers come from the simulated people of [`plan`], drawn from
//! a seeded random source, so one seed gives one cohort.
//!
//! Surface: [`Options`] and [`run`] (what `cargo xtask demo` and the `sample` binary call), the
//! pure [`plan`] (trainees, their rater and technique), and [`SAMPLE_STUDY_CODE`].

mod client;
pub mod plan;
mod run;

pub use run::{Options, Outcome, SAMPLE_STUDY_CODE, run};
