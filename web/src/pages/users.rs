//! `/users` (administrators): every user with role and status; invite one (the one-time link
//! shown once); disable / re-enable, change a role, end all sessions, issue a password-reset
//! link. An action that ends someone's sessions or password asks to be confirmed first.

use crate::api::{self, ApiError};
use crate::auth::Auth;
use crate::components::{ErrorMessage, FieldError, FormError, errors_fallback, names_field};
use crate::pages::account::set_password_link;
use leptos::ev::SubmitEvent;
use leptos::prelude::*;
use leptos::task::spawn_local;
use protocol::Role;
use protocol::api::{
    AccountChange, AccountState, InvitationView, InviteRequest, USERS_PATH, UserView,
    user_account_path, user_password_reset_path, user_sessions_path,
};

/// How a person reads a user's state.
pub fn status_label(u: &UserView) -> &'static str {
    match (u.disabled, u.pending_invitation) {
        (true, _) => "Disabled",
        (false, true) => "Link not used yet",
        (false, false) => "Active",
    }
}

/// The status as a stable word for tests and styles.
fn status_word(u: &UserView) -> &'static str {
    match (u.disabled, u.pending_invitation) {
        (true, _) => "disabled",
        (false, true) => "pending",
        (false, false) => "active",
    }
}

fn sessions_ended(n: u64) -> String {
    match n {
        0 => "no session was open".into(),
        1 => "1 session ended".into(),
        n => format!("{n} sessions ended"),
    }
}

/// An action waiting for its confirmation, and what it will do in words.
#[derive(Debug, Clone, PartialEq)]
enum Pending {
    Disable,
    Enable,
    Role(Role),
    Revoke,
    Reset,
}

impl Pending {
    fn question(&self, name: &str) -> String {
        match self {
            Pending::Disable => format!(
                "Disable {name}? They are logged out everywhere and cannot log in until re-enabled."
            ),
            Pending::Enable => {
                format!("Re-enable {name}? They can log in again with their password.")
            }
            Pending::Role(r) => format!(
                "Make {name} {}? Their sessions end; they log in again with the new role.",
                r.as_str()
            ),
            Pending::Revoke => format!("End every session of {name}? They must log in again."),
            Pending::Reset => format!(
                "Reset the password of {name}? Their password stops working now and their sessions end; you get a one-time link for them."
            ),
        }
    }

    fn word(&self) -> &'static str {
        match self {
            Pending::Disable => "disable",
            Pending::Enable => "enable",
            Pending::Role(_) => "role",
            Pending::Revoke => "revoke",
            Pending::Reset => "reset",
        }
    }
}

/// A one-time link just issued: shown until the page is left, never again.
#[derive(Debug, Clone, PartialEq)]
struct IssuedLink {
    what: &'static str,
    email: String,
    link: String,
    expires_at: String,
}

#[component]
pub fn Users() -> impl IntoView {
    let reload = RwSignal::new(0u32);
    let users = LocalResource::new(move || {
        reload.track();
        api::get::<Vec<UserView>>(format!("{USERS_PATH}?limit=500"))
    });
    let issued = RwSignal::new(None::<IssuedLink>);
    let outcome = RwSignal::new(None::<Result<String, ApiError>>);
    view! {
        <section id="users-page" aria-labelledby="users-title">
            <h1 id="users-title">"Users"</h1>
            <InviteForm reload issued/>
            {move || issued.get().map(|l| view! { <LinkBox link=l/> })}
            <div id="user-action-result" aria-live="polite">
                {move || outcome.get().map(|r| match r {
                    Ok(msg) => view! { <p class="notice" role="status">{msg}</p> }.into_any(),
                    Err(error) => view! { <ErrorMessage error/> }.into_any(),
                })}
            </div>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading users…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || users.get().map(|r| r.map(|list| view! {
                        <UserTable list reload issued outcome/>
                    }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

#[component]
fn InviteForm(reload: RwSignal<u32>, issued: RwSignal<Option<IssuedLink>>) -> impl IntoView {
    let email = RwSignal::new(String::new());
    let name = RwSignal::new(String::new());
    let role = RwSignal::new(Role::Student.as_str().to_string());
    let pending = RwSignal::new(false);
    let error = RwSignal::new(None::<ApiError>);
    let submit = move |ev: SubmitEvent| {
        ev.prevent_default();
        if pending.get_untracked() {
            return;
        }
        let Ok(role) = role.get_untracked().parse::<Role>() else {
            return;
        };
        let body = InviteRequest {
            email: email.get_untracked().trim().to_string(),
            name: name.get_untracked().trim().to_string(),
            role,
        };
        pending.set(true);
        error.set(None);
        spawn_local(async move {
            let result = api::post::<_, InvitationView>(USERS_PATH, &body).await;
            pending.try_set(false);
            match result {
                Ok(inv) => {
                    let origin = window().location().origin().unwrap_or_default();
                    issued.try_set(Some(IssuedLink {
                        what: "invitation",
                        email: inv.user.email.clone(),
                        link: set_password_link(&origin, &inv.invite_token),
                        expires_at: inv.expires_at,
                    }));
                    email.try_set(String::new());
                    name.try_set(String::new());
                    reload.try_update(|n| *n += 1);
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    let invalid = move |f: &'static str| move || names_field(&error.get(), f).to_string();
    let roles = Role::ALL
        .iter()
        .map(|r| view! { <option value=r.as_str()>{r.as_str()}</option> })
        .collect_view();
    view! {
        <form class="card" id="invite-form" on:submit=submit novalidate>
            <h2>"Invite a user"</h2>
            <div class="form-row">
                <div>
                    <label for="invite-email">"Email"</label>
                    <input id="invite-email" type="email" autocomplete="off" bind:value=email
                        aria-invalid=invalid("email") aria-describedby="email-error"/>
                    <FieldError error field="email"/>
                </div>
                <div>
                    <label for="invite-name">"Name"</label>
                    <input id="invite-name" type="text" autocomplete="off" bind:value=name
                        aria-invalid=invalid("name") aria-describedby="name-error"/>
                    <FieldError error field="name"/>
                </div>
                <div>
                    <label for="invite-role">"Role"</label>
                    <select id="invite-role" bind:value=role>{roles}</select>
                    <FieldError error field="role"/>
                </div>
            </div>
            <button id="invite" type="submit" disabled=move || pending.get()>
                {move || if pending.get() { "Inviting…" } else { "Invite" }}
            </button>
            <FormError error fields=&["email", "name", "role"]/>
        </form>
    }
}

/// The one-time link, once: a read-only field to select and a copy button.
#[component]
fn LinkBox(link: IssuedLink) -> impl IntoView {
    let copied = RwSignal::new(None::<bool>);
    let url = link.link.clone();
    let copy = move |_| {
        let url = url.clone();
        spawn_local(async move {
            let ok = copy_to_clipboard(&url).await;
            copied.try_set(Some(ok));
        });
    };
    let title = if link.what == "invitation" {
        "Invitation link"
    } else {
        "Password-reset link"
    };
    view! {
        <div class="card link-box" id="one-time-link" data-kind=link.what role="status">
            <h2>{title} " for " {link.email.clone()}</h2>
            <p>
                "Give this link to them yourself; it is shown only now, works once and expires at "
                {link.expires_at.clone()} "."
            </p>
            <div class="form-row">
                <input id="one-time-url" type="text" readonly aria-label="One-time link"
                    value=link.link.clone() on:focus=|ev| { event_target::<web_sys::HtmlInputElement>(&ev).select(); }
                />
                <button id="copy-link" type="button" class="secondary" on:click=copy>"Copy"</button>
            </div>
            {move || copied.get().map(|ok| if ok {
                view! { <p class="muted" id="copied">"Copied."</p> }.into_any()
            } else {
                view! { <p class="muted" id="copied">"This browser refused the clipboard; select the link and copy it."</p> }.into_any()
            })}
        </div>
    }
}

/// `navigator.clipboard.writeText`, through `Reflect` (no web-sys feature for it); false where
/// the browser refuses (no permission, not a secure context).
async fn copy_to_clipboard(text: &str) -> bool {
    use wasm_bindgen::JsCast;
    let Ok(nav) = js_sys::Reflect::get(&window(), &"navigator".into()) else {
        return false;
    };
    let Ok(clip) = js_sys::Reflect::get(&nav, &"clipboard".into()) else {
        return false;
    };
    let Ok(write) = js_sys::Reflect::get(&clip, &"writeText".into()) else {
        return false;
    };
    let Ok(write) = write.dyn_into::<js_sys::Function>() else {
        return false;
    };
    let Ok(promise) = write.call1(&clip, &text.into()) else {
        return false;
    };
    let Ok(promise) = promise.dyn_into::<js_sys::Promise>() else {
        return false;
    };
    wasm_bindgen_futures::JsFuture::from(promise).await.is_ok()
}

#[component]
fn UserTable(
    list: Vec<UserView>,
    reload: RwSignal<u32>,
    issued: RwSignal<Option<IssuedLink>>,
    outcome: RwSignal<Option<Result<String, ApiError>>>,
) -> impl IntoView {
    let me = Auth::expect().user().map(|m| m.id);
    let rows = list
        .into_iter()
        .map(|u| {
            let mine = Some(u.id) == me;
            view! { <UserRow user=u mine reload issued outcome/> }
        })
        .collect_view();
    view! {
        <div class="table-scroll">
            <table id="users" class="data">
                <caption>"Everyone you administer; actions ask before they take effect."</caption>
                <thead>
                    <tr>
                        <th scope="col">"Name"</th>
                        <th scope="col">"Email"</th>
                        <th scope="col">"Site"</th>
                        <th scope="col">"Role"</th>
                        <th scope="col">"Status"</th>
                        <th scope="col">"Actions"</th>
                    </tr>
                </thead>
                <tbody>{rows}</tbody>
            </table>
        </div>
    }
}

#[component]
fn UserRow(
    user: UserView,
    mine: bool,
    reload: RwSignal<u32>,
    issued: RwSignal<Option<IssuedLink>>,
    outcome: RwSignal<Option<Result<String, ApiError>>>,
) -> impl IntoView {
    let asked = RwSignal::new(None::<Pending>);
    let busy = RwSignal::new(false);
    let new_role = RwSignal::new(user.role.as_str().to_string());
    let id = user.id;
    let name = StoredValue::new(user.name.clone());
    let email = StoredValue::new(user.email.clone());
    let current_role = user.role;

    let confirm = move |_| {
        let Some(action) = asked.get_untracked() else {
            return;
        };
        busy.set(true);
        spawn_local(async move {
            let who = name.get_value();
            let result: Result<String, ApiError> = match &action {
                Pending::Disable | Pending::Enable => {
                    let change = AccountChange {
                        disabled: Some(action == Pending::Disable),
                        role: None,
                    };
                    api::patch::<_, AccountState>(user_account_path(id), &change)
                        .await
                        .map(|s| {
                            if s.disabled {
                                format!(
                                    "{who} is disabled; {}.",
                                    sessions_ended(s.sessions_revoked)
                                )
                            } else {
                                format!("{who} is enabled again.")
                            }
                        })
                }
                Pending::Role(r) => {
                    let change = AccountChange {
                        disabled: None,
                        role: Some(*r),
                    };
                    api::patch::<_, AccountState>(user_account_path(id), &change)
                        .await
                        .map(|s| {
                            format!(
                                "{who} is now {}; {}.",
                                s.role.as_str(),
                                sessions_ended(s.sessions_revoked)
                            )
                        })
                }
                Pending::Revoke => api::delete::<AccountState>(user_sessions_path(id))
                    .await
                    .map(|s| format!("{who}: {}.", sessions_ended(s.sessions_revoked))),
                Pending::Reset => api::post_empty::<InvitationView>(user_password_reset_path(id))
                    .await
                    .map(|inv| {
                        let origin = window().location().origin().unwrap_or_default();
                        issued.try_set(Some(IssuedLink {
                            what: "reset",
                            email: email.get_value(),
                            link: set_password_link(&origin, &inv.invite_token),
                            expires_at: inv.expires_at,
                        }));
                        format!("The password of {who} is reset; hand them the link above.")
                    }),
            };
            busy.try_set(false);
            asked.try_set(None);
            let ok = result.is_ok();
            outcome.try_set(Some(result));
            if ok {
                reload.try_update(|n| *n += 1);
            }
        });
    };
    let ask = move |p: Pending| move |_: leptos::ev::MouseEvent| asked.set(Some(p.clone()));
    let ask_role = move |_| {
        if let Ok(r) = new_role.get_untracked().parse::<Role>()
            && r != current_role
        {
            asked.set(Some(Pending::Role(r)));
        }
    };
    let roles = Role::ALL
        .iter()
        .map(|r| view! { <option value=r.as_str() selected=*r == current_role>{r.as_str()}</option> })
        .collect_view();
    let status = status_word(&user);
    let disabled = user.disabled;
    view! {
        <tr class="user" data-user=user.id data-email=user.email.clone() data-status=status
            data-role=user.role.as_str()>
            <td>{user.name.clone()} {mine.then(|| view! { <span class="muted">" (you)"</span> })}</td>
            <td>{user.email.clone()}</td>
            <td>{user.site.clone()}</td>
            <td>
                {if mine {
                    view! { <span>{user.role.as_str()}</span> }.into_any()
                } else {
                    view! {
                        <div class="inline">
                            <select class="role-select" aria-label=format!("Role of {}", user.name) bind:value=new_role>{roles}</select>
                            <button type="button" class="secondary change-role" on:click=ask_role>"Change"</button>
                        </div>
                    }.into_any()
                }}
            </td>
            <td><span class=format!("badge {status}")>{status_label(&user)}</span></td>
            <td class="actions">
                {(!mine).then(|| view! {
                    {if disabled {
                        view! { <button type="button" class="secondary enable" on:click=ask(Pending::Enable)>"Re-enable"</button> }.into_any()
                    } else {
                        view! { <button type="button" class="secondary disable" on:click=ask(Pending::Disable)>"Disable"</button> }.into_any()
                    }}
                    <button type="button" class="secondary revoke" on:click=ask(Pending::Revoke)>"End sessions"</button>
                    <button type="button" class="secondary reset" on:click=ask(Pending::Reset)>"Reset password"</button>
                })}
                {move || asked.get().map(|p| view! {
                    <div class="confirm" role="alertdialog" aria-label="Confirm" data-action=p.word()>
                        <p>{p.question(&name.get_value())}</p>
                        <button type="button" class="danger confirm-yes" disabled=move || busy.get() on:click=confirm>"Confirm"</button>
                        <button type="button" class="secondary confirm-no" on:click=move |_| asked.set(None)>"Cancel"</button>
                    </div>
                })}
            </td>
        </tr>
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn user(disabled: bool, pending_invitation: bool) -> UserView {
        UserView {
            id: 1,
            email: "a@b.c".into(),
            name: "A".into(),
            role: Role::Student,
            site: "demo".into(),
            pending_invitation,
            disabled,
        }
    }

    #[test]
    fn disabled_wins_over_an_unused_link() {
        assert_eq!(status_label(&user(false, false)), "Active");
        assert_eq!(status_label(&user(false, true)), "Link not used yet");
        assert_eq!(status_label(&user(true, true)), "Disabled");
        assert_eq!(sessions_ended(2), "2 sessions ended");
    }
}
