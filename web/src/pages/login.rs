//! `/login`: email and password; the server sets the session cookie.

use crate::api::ApiError;
use crate::auth::Auth;
use crate::components::errors_fallback;
use leptos::ev::SubmitEvent;
use leptos::prelude::*;
use leptos::task::spawn_local;
use leptos_router::NavigateOptions;
use leptos_router::hooks::use_navigate;

/// A client-side refusal that reads like the server's: in words, naming the field.
fn missing(field: &str, message: &str) -> ApiError {
    ApiError::local("invalid_field", message, Some(field))
}

#[component]
pub fn Login() -> impl IntoView {
    let auth = Auth::expect();
    let navigate = use_navigate();
    let email = RwSignal::new(String::new());
    let password = RwSignal::new(String::new());
    let pending = RwSignal::new(false);
    let outcome: RwSignal<Option<Result<(), ApiError>>> = RwSignal::new(None);

    // Whoever is logged in (now, or already when the page opened) goes on to the devices.
    Effect::new(move |_| {
        if auth.user().is_some() {
            navigate("/devices", NavigateOptions::default());
        }
    });

    let submit = move |ev: SubmitEvent| {
        ev.prevent_default();
        if pending.get_untracked() {
            return;
        }
        let address = email.get_untracked().trim().to_string();
        let secret = password.get_untracked();
        if address.is_empty() {
            outcome.set(Some(Err(missing("email", "Enter your email address."))));
            return;
        }
        if secret.is_empty() {
            outcome.set(Some(Err(missing("password", "Enter your password."))));
            return;
        }
        pending.set(true);
        outcome.set(None);
        spawn_local(async move {
            let result = auth.login(address, secret).await;
            // The page may already be gone (a successful login navigates away).
            pending.try_set(false);
            if result.is_err() {
                password.try_set(String::new());
            }
            outcome.try_set(Some(result));
        });
    };

    view! {
        <section class="login card" aria-labelledby="login-title">
            <h1 id="login-title">"Log in"</h1>
            <form on:submit=submit novalidate>
                <label for="email">"Email"</label>
                <input
                    id="email"
                    name="email"
                    type="email"
                    autocomplete="username"
                    required
                    bind:value=email
                />
                <label for="password">"Password"</label>
                <input
                    id="password"
                    name="password"
                    type="password"
                    autocomplete="current-password"
                    required
                    bind:value=password
                />
                <button id="login" type="submit" disabled=move || pending.get()>
                    {move || if pending.get() { "Logging in…" } else { "Log in" }}
                </button>
            </form>
            <div id="login-error" aria-live="assertive">
                <ErrorBoundary fallback=errors_fallback>{move || outcome.get()}</ErrorBoundary>
            </div>
        </section>
    }
}
