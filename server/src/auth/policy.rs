//! Authorization of writes: [`authorize`] decides whether an actor may perform an
//! [`Action`]. Its other half, the read rules, is `db::Scope`: SQL conditions every scoped
//! read pushes into its query (so a row the actor may not see is never fetched, and an id
//! outside the scope is simply "not found"). Both follow the same rules.
//!
//! The rules: admins see and manage everything. Everyone else belongs to one site and sees
//! that site's devices. A student sees only their own records. An instructor sees their own
//! records and those of the members of the cohorts they instruct, and sees the users of their
//! site. A researcher sees the de-identified records of participants with current consent in
//! the studies they belong to. Trials recorded with no trainee (a device running on its own)
//! belong to the device's site and are visible to its members.

use crate::auth::Actor;
use crate::domain::Role;

/// A write the API can perform, with the facts about its target that decide it.
#[derive(Debug, Clone, Copy)]
pub enum Action {
    CreateSite,
    /// Read the federation outbox's state (`GET /api/v1/federation`).
    ReadFederation,
    /// Invite a user with `role` to `site_id`.
    InviteUser {
        role: Role,
        site_id: i64,
    },
    /// Create a cohort at `site_id`.
    CreateCohort {
        site_id: i64,
    },
    /// Change the membership of a cohort instructed by `instructor_id` at `site_id`.
    ManageCohort {
        instructor_id: i64,
        site_id: i64,
    },
    CreateParameterSet,
    CreateInstrument,
    /// Disable, re-enable or change the role of a user.
    ManageAccount,
    /// End every session of `user_id`.
    RevokeSessions {
        user_id: i64,
    },
    /// Run a session (practice or test) for `trainee_id`; `in_my_cohort` is whether the
    /// trainee is a member of a cohort the actor instructs.
    RunSession {
        trainee_id: i64,
        trainee_site_id: i64,
        in_my_cohort: bool,
    },
    /// Send a command to a device at `site_id`.
    CommandDevice {
        site_id: i64,
    },
    /// Keep watching a device's live trace while a blind or classification test runs on it
    /// (the trace would tell a trainee the hidden condition). The device is already in scope.
    WatchLiveDuringTest,
    CreateStudy,
    /// Change a study; `is_researcher` says whether the actor belongs to it.
    ManageStudy {
        is_researcher: bool,
    },
    /// Enrol `user_id` of `user_site_id` in a study; `site_in_study` says whether that site
    /// takes part.
    EnrolParticipant {
        user_id: i64,
        user_site_id: i64,
        site_in_study: bool,
    },
    ReadAudit,
    /// List the site's device enrolments (current and revoked).
    ReadEnrolments,
    /// Upload a recording dataset to a study, read its analysis, or make a parameter set
    /// from it; `is_researcher` says whether the actor belongs to the study. Only the study's
    /// researchers see its recordings, even de-identified.
    UseDataset {
        is_researcher: bool,
    },
    /// Download a study's de-identified export; `is_researcher` says whether the actor
    /// belongs to the study.
    ExportStudy {
        is_researcher: bool,
    },
}

/// An action the actor may not perform (the API answers 403 with this reason).
#[derive(Debug, thiserror::Error)]
#[error("a {0} may not do this")]
pub struct Forbidden(Role);

/// Whether `actor` may perform `action`.
pub fn authorize(actor: &Actor, action: Action) -> Result<(), Forbidden> {
    use Role::*;
    let role = actor.role;
    let allowed = match action {
        Action::CreateSite
        | Action::ReadAudit
        | Action::ReadEnrolments
        | Action::ReadFederation => role == Admin,
        Action::InviteUser {
            role: invited,
            site_id,
        } => match role {
            Admin => true,
            Instructor => invited == Student && site_id == actor.site_id,
            Student | Researcher => false,
        },
        Action::CreateCohort { site_id } => match role {
            Admin => true,
            Instructor => site_id == actor.site_id,
            Student | Researcher => false,
        },
        Action::ManageCohort {
            instructor_id,
            site_id,
        } => match role {
            Admin => true,
            Instructor => instructor_id == actor.user_id && site_id == actor.site_id,
            Student | Researcher => false,
        },
        Action::CreateParameterSet | Action::CreateInstrument => matches!(role, Admin | Instructor),
        Action::ManageAccount => role == Admin,
        // Administrators; and ending one's own sessions is anyone's right.
        Action::RevokeSessions { user_id } => role == Admin || user_id == actor.user_id,
        Action::RunSession {
            trainee_id,
            trainee_site_id,
            in_my_cohort,
        } => match role {
            Admin => true,
            Instructor => {
                trainee_site_id == actor.site_id && (in_my_cohort || trainee_id == actor.user_id)
            }
            Student => trainee_id == actor.user_id,
            Researcher => false,
        },
        Action::CommandDevice { site_id } => match role {
            Admin => true,
            Instructor | Student => site_id == actor.site_id,
            Researcher => false,
        },
        // Trainees are the ones a test hides the condition from; staff watch.
        Action::WatchLiveDuringTest => role != Student,
        Action::CreateStudy => matches!(role, Admin | Researcher),
        Action::ManageStudy { is_researcher }
        | Action::ExportStudy { is_researcher }
        | Action::UseDataset { is_researcher } => {
            role == Admin || (role == Researcher && is_researcher)
        }
        Action::EnrolParticipant {
            user_id,
            user_site_id,
            site_in_study,
        } => {
            site_in_study
                && match role {
                    Admin => true,
                    Instructor => user_site_id == actor.site_id,
                    Student => user_id == actor.user_id,
                    Researcher => false,
                }
        }
    };
    if allowed {
        Ok(())
    } else {
        Err(Forbidden(role))
    }
}
