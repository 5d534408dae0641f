//! Pages that need a login (or a role) are wrapped in these. The server refuses on its own
//! whatever the menu shows; the guards only keep the screen honest.

use crate::auth::{Auth, AuthState};
use leptos::prelude::*;
use leptos_router::components::Redirect;
use protocol::Role;

/// Shows its children to a logged-in user, a loading line while we ask the server, and
/// sends everyone else to `/login`.
#[component]
pub fn RequireAuth(children: ChildrenFn) -> impl IntoView {
    let auth = Auth::expect();
    let children = StoredValue::new(children);
    let logged_in = Memo::new(move |_| match auth.state.get() {
        AuthState::Checking => None,
        AuthState::LoggedOut => Some(false),
        AuthState::LoggedIn(_) => Some(true),
    });
    move || match logged_in.get() {
        None => view! { <p class="loading" aria-busy="true">"Loading…"</p> }.into_any(),
        Some(false) => view! { <Redirect path="/login"/> }.into_any(),
        Some(true) => children.read_value()().into_any(),
    }
}

/// Shows its children only when the user's role passes `allowed`; others read why not.
#[component]
pub fn RequireRole(allowed: fn(Role) -> bool, children: ChildrenFn) -> impl IntoView {
    let auth = Auth::expect();
    let children = StoredValue::new(children);
    let permitted = Memo::new(move |_| auth.user().map(|u| allowed(u.role)));
    view! {
        <RequireAuth>
            {move || match permitted.get() {
                Some(true) => children.read_value()().into_any(),
                _ => view! {
                    <div class="error" role="alert" id="forbidden">
                        <p class="error-message">"This page is not available for your role."</p>
                    </div>
                }.into_any(),
            }}
        </RequireAuth>
    }
}
