//! One module per page, grouped by who uses them.

pub mod account;
pub mod audit;
pub mod blind;
pub mod cohort;
pub mod cohorts;
pub mod datasets;
pub mod devices;
pub mod history;
pub mod home;
pub mod instructor;
pub mod live;
pub mod login;
pub mod progress;
pub mod questionnaire;
pub mod research;
pub mod results;
pub mod studies;
pub mod trial;
pub mod users;

pub use account::{Account, SetPassword};
pub use audit::Audit;
pub use blind::{TestRun, Tests};
pub use cohort::CohortDashboard;
pub use cohorts::Cohorts;
pub use devices::Devices;
pub use history::History;
pub use home::{Home, NotFound};
pub use instructor::Instructor;
pub use live::LiveView;
pub use login::Login;
pub use progress::ProgressPage;
pub use questionnaire::{QuestionnaireForm, Questionnaires};
pub use research::Research;
pub use results::StudyResults;
pub use studies::{Studies, StudyPage};
pub use trial::TrialPage;
pub use users::Users;

/// The research the trainers come from, cited by name wherever the app refers to it.
pub const RESEARCH_TITLE: &str = "Development and Validation of Lower- and Upper-Extremity Robotic Medical Education Task Trainers for Neurologic Exams";
