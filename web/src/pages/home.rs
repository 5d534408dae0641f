//! `/`: sends the user where they belong; and the page for unknown addresses.

use crate::auth::{Auth, AuthState};
use leptos::prelude::*;
use leptos_router::components::{A, Redirect};

#[component]
pub fn Home() -> impl IntoView {
    let auth = Auth::expect();
    move || match auth.state.get() {
        AuthState::Checking => {
            view! { <p class="loading" aria-busy="true">"Loading…"</p> }.into_any()
        }
        AuthState::LoggedOut => view! { <Redirect path="/login"/> }.into_any(),
        AuthState::LoggedIn(_) => view! { <Redirect path="/devices"/> }.into_any(),
    }
}

#[component]
pub fn NotFound() -> impl IntoView {
    view! {
        <section id="not-found">
            <h1>"Page not found"</h1>
            <p>"There is nothing at this address. " <A href="/">"Go to the start page"</A> "."</p>
        </section>
    }
}
