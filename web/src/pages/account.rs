//! `/account` (everyone: who you are, change your password) and `/set-password` (the page an
//! invitation or a password-reset link opens; the one-time token rides in the link's
//! fragment, which the browser never sends to a server or in a `Referer`).

use crate::api::{self, ApiError};
use crate::auth::Auth;
use crate::components::{FieldError, FormError, names_field};
use leptos::ev::SubmitEvent;
use leptos::prelude::*;
use leptos::task::spawn_local;
use leptos_router::components::A;
use protocol::api::{
    ACCEPT_INVITE_PATH, AcceptInviteRequest, ChangePassword, PASSWORD_PATH, UserView,
};

/// The link an administrator hands on: this app's `/set-password` page with the token.
pub fn set_password_link(origin: &str, token: &str) -> String {
    format!("{origin}/set-password#{token}")
}

/// The token of a `/set-password#TOKEN` address (`hash` as `Location.hash` gives it).
pub fn token_from_hash(hash: &str) -> Option<String> {
    let t = hash.strip_prefix('#').unwrap_or(hash).trim();
    (!t.is_empty()).then(|| t.to_string())
}

/// The refusal when the two new-password fields differ, before anything is sent.
fn mismatch(field: &str) -> ApiError {
    ApiError::local(
        "invalid_field",
        "The two passwords differ; type the new one twice.",
        Some(field),
    )
}

#[component]
pub fn Account() -> impl IntoView {
    let auth = Auth::expect();
    let current = RwSignal::new(String::new());
    let new = RwSignal::new(String::new());
    let confirm = RwSignal::new(String::new());
    let pending = RwSignal::new(false);
    let error = RwSignal::new(None::<ApiError>);
    let done = RwSignal::new(false);

    let submit = move |ev: SubmitEvent| {
        ev.prevent_default();
        if pending.get_untracked() {
            return;
        }
        done.set(false);
        let body = ChangePassword {
            current_password: current.get_untracked(),
            new_password: new.get_untracked(),
        };
        if body.current_password.is_empty() {
            let e = ApiError::local(
                "invalid_field",
                "Enter your current password.",
                Some("current_password"),
            );
            error.set(Some(e));
            return;
        }
        if body.new_password != confirm.get_untracked() {
            error.set(Some(mismatch("confirm_password")));
            return;
        }
        pending.set(true);
        error.set(None);
        spawn_local(async move {
            let result = api::post::<_, ()>(PASSWORD_PATH, &body).await;
            pending.try_set(false);
            match result {
                Ok(()) => {
                    current.try_set(String::new());
                    new.try_set(String::new());
                    confirm.try_set(String::new());
                    done.try_set(true);
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    let invalid = move |f: &'static str| move || names_field(&error.get(), f).to_string();

    view! {
        <section id="account-page" aria-labelledby="account-title">
            <h1 id="account-title">"My account"</h1>
            {move || auth.user().map(|me| view! {
                <dl class="facts" id="account-facts">
                    <dt>"Name"</dt><dd>{me.name.clone()}</dd>
                    <dt>"Email"</dt><dd id="account-email">{me.email.clone()}</dd>
                    <dt>"Role"</dt><dd id="account-role">{me.role.as_str()}</dd>
                    <dt>"Site"</dt><dd>{me.site.clone()}</dd>
                </dl>
            })}
            <form class="card narrow" id="password-form" on:submit=submit novalidate>
                <h2>"Change password"</h2>
                <p class="muted">"At least 12 characters; common passwords are refused."</p>
                <label for="current_password">"Current password"</label>
                <input id="current_password" type="password" autocomplete="current-password"
                    aria-invalid=invalid("current_password") aria-describedby="current_password-error"
                    bind:value=current/>
                <FieldError error field="current_password"/>
                <label for="new_password">"New password"</label>
                <input id="new_password" type="password" autocomplete="new-password"
                    aria-invalid=invalid("new_password") aria-describedby="new_password-error"
                    bind:value=new/>
                <FieldError error field="new_password"/>
                <label for="confirm_password">"New password again"</label>
                <input id="confirm_password" type="password" autocomplete="new-password"
                    aria-invalid=invalid("confirm_password") aria-describedby="confirm_password-error"
                    bind:value=confirm/>
                <FieldError error field="confirm_password"/>
                <button id="change-password" type="submit" disabled=move || pending.get()>
                    {move || if pending.get() { "Changing…" } else { "Change password" }}
                </button>
                <FormError error fields=&["current_password", "new_password", "confirm_password"]/>
                <Show when=move || done.get()>
                    <p class="notice" id="password-changed" role="status">
                        "Your password is changed. Every other session of yours has been ended; "
                        "other browsers and devices must log in again with the new password."
                    </p>
                </Show>
            </form>
        </section>
    }
}

/// `/set-password#TOKEN`: the invitee (or a user whose password an administrator reset) sets
/// a password; the server's policy answers in its own words beside the field.
#[component]
pub fn SetPassword() -> impl IntoView {
    let token = token_from_hash(&window().location().hash().unwrap_or_default());
    if token.is_some() {
        forget_fragment();
    }
    let password = RwSignal::new(String::new());
    let confirm = RwSignal::new(String::new());
    let pending = RwSignal::new(false);
    let error = RwSignal::new(None::<ApiError>);
    let done = RwSignal::new(None::<UserView>);
    let token = StoredValue::new(token);

    let submit = move |ev: SubmitEvent| {
        ev.prevent_default();
        if pending.get_untracked() {
            return;
        }
        let Some(token) = token.get_value() else {
            return;
        };
        let body = AcceptInviteRequest {
            token,
            password: password.get_untracked(),
        };
        if body.password != confirm.get_untracked() {
            error.set(Some(mismatch("confirm_password")));
            return;
        }
        pending.set(true);
        error.set(None);
        spawn_local(async move {
            let result = api::post::<_, UserView>(ACCEPT_INVITE_PATH, &body).await;
            pending.try_set(false);
            match result {
                Ok(user) => {
                    password.try_set(String::new());
                    confirm.try_set(String::new());
                    done.try_set(Some(user));
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    let invalid = move |f: &'static str| move || names_field(&error.get(), f).to_string();

    view! {
        <section class="login card" id="set-password-page" aria-labelledby="set-password-title">
            <h1 id="set-password-title">"Set your password"</h1>
            {move || match (token.get_value(), done.get()) {
                (None, _) => view! {
                    <div class="error" role="alert" id="no-token">
                        <p class="error-message">
                            "This address holds no invitation. Open the whole link you were given, "
                            "or ask an administrator for a new one."
                        </p>
                    </div>
                }.into_any(),
                (Some(_), Some(user)) => view! {
                    <p class="notice" id="password-set" role="status">
                        "Your password is set. Log in as " <strong>{user.email.clone()}</strong> "."
                    </p>
                    <A href="/login" attr:class="button" attr:id="to-login">"Log in"</A>
                }.into_any(),
                (Some(_), None) => view! {
                    <form on:submit=submit novalidate>
                        <p class="muted">"At least 12 characters; common passwords are refused. The link works once."</p>
                        <label for="password">"New password"</label>
                        <input id="password" type="password" autocomplete="new-password"
                            aria-invalid=invalid("password") aria-describedby="password-error"
                            bind:value=password/>
                        <FieldError error field="password"/>
                        <label for="confirm_password">"New password again"</label>
                        <input id="confirm_password" type="password" autocomplete="new-password"
                            aria-invalid=invalid("confirm_password") aria-describedby="confirm_password-error"
                            bind:value=confirm/>
                        <FieldError error field="confirm_password"/>
                        <button id="set-password" type="submit" disabled=move || pending.get()>
                            {move || if pending.get() { "Saving…" } else { "Set password" }}
                        </button>
                        <FormError error fields=&["password", "confirm_password"]/>
                    </form>
                }.into_any(),
            }}
        </section>
    }
}

/// Takes the token out of the address bar and the history entry (`history.replaceState`,
/// through `Reflect`: no web-sys feature for it), so it is not left behind for the next person
/// at a shared computer. The page keeps it in memory until the password is set.
fn forget_fragment() {
    use wasm_bindgen::JsCast;
    let Ok(history) = js_sys::Reflect::get(&window(), &"history".into()) else {
        return;
    };
    let Ok(replace) = js_sys::Reflect::get(&history, &"replaceState".into()) else {
        return;
    };
    if let Ok(replace) = replace.dyn_into::<js_sys::Function>() {
        let _ = replace.call3(
            &history,
            &wasm_bindgen::JsValue::NULL,
            &"".into(),
            &"/set-password".into(),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_token_travels_in_the_fragment() {
        let link = set_password_link("http://127.0.0.1:8080", "ab12");
        assert_eq!(link, "http://127.0.0.1:8080/set-password#ab12");
        let hash = &link[link.find('#').unwrap()..];
        assert_eq!(token_from_hash(hash).as_deref(), Some("ab12"));
        assert_eq!(token_from_hash("#"), None);
        assert_eq!(token_from_hash(""), None);
    }
}
