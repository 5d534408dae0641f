//! The read half of authorization: an actor's [`Scope`] as SQL conditions that every scoped
//! read pushes into its query, so a row the actor may not see is never fetched and an id
//! outside the scope is simply "not found". The rules are those of `auth::policy`.

use crate::auth::Actor;
use crate::domain::Role;
use sqlx::{QueryBuilder, Sqlite};

impl Actor {
    /// The read scope this actor's queries run under.
    pub fn scope(&self) -> Scope {
        Scope {
            user_id: self.user_id,
            role: self.role,
            site_id: self.site_id,
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct Scope {
    pub user_id: i64,
    pub role: Role,
    pub site_id: i64,
}

/// Users whose records an instructor may see (members of cohorts they instruct).
const COHORT_MEMBERS_OF: &str = "SELECT cm.user_id FROM cohort_members cm \
     JOIN cohorts c ON c.id = cm.cohort_id WHERE c.instructor_id = ";

/// Users whose de-identified records a researcher may see.
const PARTICIPANTS_OF: &str = "SELECT sp.user_id FROM study_participants sp \
     JOIN study_researchers sr ON sr.study_id = sp.study_id \
     WHERE sp.withdrawn_at_ms IS NULL AND sr.user_id = ";

/// The one definition of what a test hides while it runs: the sessions of blind and
/// classification tests that have not ended. Every value derived from trials or test items
/// that a trainee can read (curriculum progress, analytics, learning curves, exports, xAPI)
/// is computed without these sessions' rows ([`push_not_open_test`]); the record views that
/// list a trainee's own hidden trials (`GET /trials`, the trials export) blank their condition
/// with [`open_test_expr`]. Both end with the session: its items count from then on.
pub const OPEN_TEST_SESSIONS: &str = "SELECT id FROM practice_sessions \
     WHERE mode IN ('blind', 'classification') AND status = 'open'";

/// `session_col` is not a running test (a row with no session passes).
pub fn push_not_open_test(q: &mut QueryBuilder<'_, Sqlite>, session_col: &str) {
    q.push("(")
        .push(session_col)
        .push(" IS NULL OR ")
        .push(session_col)
        .push(" NOT IN (")
        .push(OPEN_TEST_SESSIONS)
        .push("))");
}

/// An SQL expression, true when `session_col` is a running test.
pub fn open_test_expr(session_col: &str) -> String {
    format!("(COALESCE({session_col} IN ({OPEN_TEST_SESSIONS}), 0) = 1)")
}

impl Scope {
    pub fn is_admin(&self) -> bool {
        self.role == Role::Admin
    }

    /// The same actor reading only their own records (a respondent reading back what they
    /// just submitted, whatever their role's wider scope).
    pub fn own_records_only(&self) -> Scope {
        Scope {
            role: Role::Student,
            ..*self
        }
    }

    /// Whether reads should name trainees (false for researchers: pseudonyms only).
    pub fn identifies_trainees(&self) -> bool {
        self.role != Role::Researcher
    }

    /// Sites the actor may see: their own; admins all.
    pub fn push_site_filter(&self, q: &mut QueryBuilder<'_, Sqlite>, site_col: &str) {
        if self.is_admin() {
            q.push("1 = 1");
        } else {
            q.push(site_col).push(" = ").push_bind(self.site_id);
        }
    }

    /// Users (as people, with names and e-mails) the actor may see.
    pub fn push_user_filter(
        &self,
        q: &mut QueryBuilder<'_, Sqlite>,
        user_col: &str,
        site_col: &str,
    ) {
        match self.role {
            Role::Admin => {
                q.push("1 = 1");
            }
            Role::Instructor => {
                q.push(site_col).push(" = ").push_bind(self.site_id);
            }
            Role::Student | Role::Researcher => {
                q.push(user_col).push(" = ").push_bind(self.user_id);
            }
        }
    }

    /// Records that belong to a trainee (sessions, trials, responses, progress).
    /// `site_col` is the record's site, used for records with no trainee.
    pub fn push_trainee_filter(
        &self,
        q: &mut QueryBuilder<'_, Sqlite>,
        trainee_col: &str,
        site_col: &str,
    ) {
        if self.is_admin() {
            q.push("1 = 1");
            return;
        }
        q.push("((")
            .push(trainee_col)
            .push(" IS NULL AND ")
            .push(site_col)
            .push(" = ");
        q.push_bind(self.site_id).push(") OR ");
        match self.role {
            Role::Student => {
                q.push(trainee_col).push(" = ").push_bind(self.user_id);
            }
            Role::Instructor => {
                q.push(trainee_col).push(" = ").push_bind(self.user_id);
                q.push(" OR ")
                    .push(trainee_col)
                    .push(" IN (")
                    .push(COHORT_MEMBERS_OF);
                q.push_bind(self.user_id).push(")");
            }
            Role::Researcher => {
                q.push(trainee_col).push(" IN (").push(PARTICIPANTS_OF);
                q.push_bind(self.user_id).push(")");
            }
            Role::Admin => unreachable_admin(q),
        }
        q.push(")");
    }

    /// Records that belong to a trainee and must have one (no site-level fallback).
    pub fn push_own_records_filter(&self, q: &mut QueryBuilder<'_, Sqlite>, trainee_col: &str) {
        match self.role {
            Role::Admin => {
                q.push("1 = 1");
            }
            Role::Student => {
                q.push(trainee_col).push(" = ").push_bind(self.user_id);
            }
            Role::Instructor => {
                q.push("(")
                    .push(trainee_col)
                    .push(" = ")
                    .push_bind(self.user_id);
                q.push(" OR ")
                    .push(trainee_col)
                    .push(" IN (")
                    .push(COHORT_MEMBERS_OF);
                q.push_bind(self.user_id).push("))");
            }
            Role::Researcher => {
                q.push(trainee_col).push(" IN (").push(PARTICIPANTS_OF);
                q.push_bind(self.user_id).push(")");
            }
        }
    }

    /// The researcher's pseudonym for a trainee, as an SQL expression (NULL for others).
    pub fn push_pseudonym_expr(&self, q: &mut QueryBuilder<'_, Sqlite>, trainee_col: &str) {
        if self.role == Role::Researcher {
            q.push(
                "(SELECT sp.pseudonym FROM study_participants sp JOIN study_researchers sr \
                    ON sr.study_id = sp.study_id WHERE sp.user_id = ",
            )
            .push(trainee_col)
            .push(" AND sr.user_id = ")
            .push_bind(self.user_id)
            .push(" ORDER BY sp.study_id LIMIT 1)");
        } else {
            q.push("NULL");
        }
    }

    /// Cohorts the actor may see: instructors those they instruct, students those they are
    /// members of, admins all; researchers none.
    pub fn push_cohort_filter(&self, q: &mut QueryBuilder<'_, Sqlite>, cohort_alias: &str) {
        match self.role {
            Role::Admin => {
                q.push("1 = 1");
            }
            Role::Instructor => {
                q.push(cohort_alias)
                    .push(".instructor_id = ")
                    .push_bind(self.user_id);
            }
            Role::Student => {
                q.push(cohort_alias)
                    .push(".id IN (SELECT cohort_id FROM cohort_members WHERE user_id = ")
                    .push_bind(self.user_id)
                    .push(")");
            }
            Role::Researcher => {
                q.push("1 = 0");
            }
        }
    }

    /// Studies the actor may see: admins all, researchers theirs, others those they take part
    /// in.
    pub fn push_study_filter(&self, q: &mut QueryBuilder<'_, Sqlite>, study_alias: &str) {
        match self.role {
            Role::Admin => {
                q.push("1 = 1");
            }
            Role::Researcher => {
                q.push(study_alias)
                    .push(".id IN (SELECT study_id FROM study_researchers WHERE user_id = ")
                    .push_bind(self.user_id)
                    .push(")");
            }
            Role::Student | Role::Instructor => {
                q.push(study_alias)
                    .push(".id IN (SELECT study_id FROM study_participants WHERE user_id = ")
                    .push_bind(self.user_id)
                    .push(") OR ")
                    .push(study_alias)
                    .push(".id IN (SELECT study_id FROM study_sites WHERE site_id = ")
                    .push_bind(self.site_id)
                    .push(")");
            }
        }
    }
}

fn unreachable_admin(q: &mut QueryBuilder<'_, Sqlite>) {
    // Admins returned early; keep the SQL well-formed all the same.
    q.push("1 = 1");
}
