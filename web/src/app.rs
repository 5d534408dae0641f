//! The app: auth state, header, and the route table.

use crate::auth::Auth;
use crate::components::{Header, RequireAuth, RequireRole};
use crate::pages::{
    Account, Audit, CohortDashboard, Cohorts, Devices, History, Home, Instructor, LiveView, Login,
    NotFound, ProgressPage, QuestionnaireForm, Questionnaires, Research, SetPassword, Studies,
    StudyPage, StudyResults, TestRun, Tests, TrialPage, Users,
};
use leptos::prelude::*;
use leptos_router::components::{Route, Router, Routes};
use leptos_router::path;
use protocol::Role;

#[component]
pub fn App() -> impl IntoView {
    Auth::provide();
    view! {
        <Router>
            <Header/>
            <main id="main" tabindex="-1">
                <Routes fallback=|| view! { <NotFound/> }>
                    <Route path=path!("/") view=Home/>
                    <Route path=path!("/login") view=Login/>
                    <Route path=path!("/set-password") view=SetPassword/>
                    <Route path=path!("/account") view=|| view! { <RequireAuth><Account/></RequireAuth> }/>
                    <Route
                        path=path!("/devices")
                        view=|| view! { <RequireAuth><Devices/></RequireAuth> }
                    />
                    <Route
                        path=path!("/devices/:id/live")
                        view=|| view! { <RequireAuth><LiveView/></RequireAuth> }
                    />
                    <Route
                        path=path!("/questionnaires")
                        view=|| view! { <RequireAuth><Questionnaires/></RequireAuth> }
                    />
                    <Route
                        path=path!("/questionnaires/:id")
                        view=|| view! { <RequireAuth><QuestionnaireForm/></RequireAuth> }
                    />
                    <Route path=path!("/history") view=|| view! { <RequireAuth><History/></RequireAuth> }/>
                    <Route path=path!("/trials/:id") view=|| view! { <RequireAuth><TrialPage/></RequireAuth> }/>
                    <Route path=path!("/progress") view=|| view! { <RequireAuth><ProgressPage/></RequireAuth> }/>
                    <Route path=path!("/tests") view=|| view! { <RequireAuth><Tests/></RequireAuth> }/>
                    <Route path=path!("/tests/:id") view=|| view! { <RequireAuth><TestRun/></RequireAuth> }/>
                    <Route
                        path=path!("/instructor")
                        view=|| view! { <RequireRole allowed=Role::teaches><Instructor/></RequireRole> }
                    />
                    <Route
                        path=path!("/cohort")
                        view=|| view! { <RequireRole allowed=Role::teaches><CohortDashboard/></RequireRole> }
                    />
                    <Route
                        path=path!("/cohorts")
                        view=|| view! { <RequireRole allowed=Role::teaches><Cohorts/></RequireRole> }
                    />
                    <Route
                        path=path!("/users")
                        view=|| view! { <RequireRole allowed=is_admin><Users/></RequireRole> }
                    />
                    <Route
                        path=path!("/audit")
                        view=|| view! { <RequireRole allowed=is_admin><Audit/></RequireRole> }
                    />
                    <Route path=path!("/studies") view=|| view! { <RequireAuth><Studies/></RequireAuth> }/>
                    <Route path=path!("/studies/:id") view=|| view! { <RequireAuth><StudyPage/></RequireAuth> }/>
                    <Route
                        path=path!("/studies/:id/results")
                        view=|| view! { <RequireAuth><StudyResults/></RequireAuth> }
                    />
                    <Route
                        path=path!("/research")
                        view=|| view! { <RequireRole allowed=Role::researches><Research/></RequireRole> }
                    />
                </Routes>
            </main>
        </Router>
    }
}

fn is_admin(role: Role) -> bool {
    role == Role::Admin
}
