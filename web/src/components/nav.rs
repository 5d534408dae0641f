//! The header: where you are, what your role lets you open, your name (a link to your
//! account) and the logout button. The menu wraps within its own space, so the name and
//! "Log out" stay on the first row at laptop width.

use crate::auth::Auth;
use leptos::prelude::*;
use leptos::task::spawn_local;
use leptos_router::NavigateOptions;
use leptos_router::components::A;
use leptos_router::hooks::use_navigate;
use protocol::Role;

/// The menu entries a role sees, in order.
pub fn nav_links(role: Role) -> Vec<(&'static str, &'static str)> {
    let mut links = vec![("/devices", "Devices"), ("/history", "History")];
    if role == Role::Student {
        links.push(("/tests", "Blind tests"));
    }
    links.push(("/questionnaires", "Questionnaires"));
    links.push(("/progress", "Progress"));
    if role.teaches() {
        links.push(("/tests", "Tests"));
        links.push(("/instructor", "Device panel"));
        links.push(("/cohort", "Cohort dashboard"));
    }
    if role.teaches() {
        links.push(("/cohorts", "Cohorts"));
    }
    links.push(("/studies", "Studies"));
    if role.researches() {
        links.push(("/research", "Exports"));
    }
    if role == Role::Admin {
        links.push(("/users", "Users"));
        links.push(("/audit", "Audit"));
    }
    links
}

#[component]
pub fn Header() -> impl IntoView {
    let auth = Auth::expect();
    let navigate = use_navigate();
    let logout = move |_| {
        let navigate = navigate.clone();
        spawn_local(async move {
            // The local session ends even if the server could not be told.
            let _ = auth.logout().await;
            navigate("/login", NavigateOptions::default());
        });
    };
    view! {
        <header class="top">
            <a class="skip" href="#main">"Skip to content"</a>
            <span class="brand">"Neuro exam trainers"</span>
            {move || {
                auth.user()
                    .map(|me| {
                        let links = nav_links(me.role)
                            .into_iter()
                            .map(|(href, label)| view! { <li><A href=href>{label}</A></li> })
                            .collect_view();
                        view! {
                            <nav aria-label="Main" id="nav" data-role=me.role.as_str()>
                                <ul>{links}</ul>
                            </nav>
                            <div class="who" id="who">
                                <A href="/account" attr:id="account-link" attr:title="My account: password">
                                    {me.name.clone()}
                                </A>
                                <span class="who-role">{me.role.as_str()} " · " {me.site.clone()}</span>
                            </div>
                        }
                    })
            }}
            <Show when=move || auth.user().is_some()>
                <button id="logout" type="button" on:click=logout.clone()>"Log out"</button>
            </Show>
        </header>
    }
}
