//! `/cohorts` (instructors and administrators): create a cohort and choose its members. An
//! instructor's cohorts are their own; an administrator names the instructor. The dashboard
//! of what the members did is `/cohort`.

use crate::api::{self, ApiError};
use crate::auth::Auth;
use crate::components::{ErrorMessage, FieldError, FormError, errors_fallback, names_field};
use leptos::ev::SubmitEvent;
use leptos::prelude::*;
use leptos::task::spawn_local;
use protocol::Role;
use protocol::api::{
    AddMemberRequest, COHORTS_PATH, Cohort, CohortView, CreateCohortRequest, USERS_PATH, UserView,
    cohort_member_path,
};

#[derive(Debug, Clone, PartialEq)]
struct CohortsData {
    cohorts: Vec<CohortView>,
    students: Vec<UserView>,
    /// Whom an administrator may name as a cohort's instructor (empty for an instructor).
    instructors: Vec<UserView>,
}

async fn load(admin: bool) -> Result<CohortsData, ApiError> {
    let list: Vec<Cohort> = api::get(format!("{COHORTS_PATH}?limit=500")).await?;
    let mut cohorts = Vec::with_capacity(list.len());
    for c in list {
        cohorts.push(api::get::<CohortView>(format!("{COHORTS_PATH}/{}", c.id)).await?);
    }
    let students = api::get(format!("{USERS_PATH}?role=student&limit=500")).await?;
    let instructors = if admin {
        api::get(format!("{USERS_PATH}?role=instructor&limit=500")).await?
    } else {
        Vec::new()
    };
    Ok(CohortsData {
        cohorts,
        students,
        instructors,
    })
}

#[component]
pub fn Cohorts() -> impl IntoView {
    let auth = Auth::expect();
    let admin = auth.user().is_some_and(|m| m.role == Role::Admin);
    let reload = RwSignal::new(0u32);
    let data = LocalResource::new(move || {
        reload.track();
        load(admin)
    });
    let outcome = RwSignal::new(None::<Result<String, ApiError>>);
    view! {
        <section id="cohorts-page" aria-labelledby="cohorts-title">
            <h1 id="cohorts-title">"Cohorts"</h1>
            <div id="cohort-action-result" aria-live="polite">
                {move || outcome.get().map(|r| match r {
                    Ok(msg) => view! { <p class="notice" role="status">{msg}</p> }.into_any(),
                    Err(error) => view! { <ErrorMessage error/> }.into_any(),
                })}
            </div>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading cohorts…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || data.get().map(|r| r.map(|d| {
                        let instructors = d.instructors.clone();
                        let cards = d.cohorts.iter().cloned().map(|c| view! {
                            <CohortCard cohort=c students=d.students.clone() reload outcome/>
                        }).collect_view();
                        view! {
                            <CreateForm admin instructors reload outcome/>
                            {d.cohorts.is_empty().then(|| view! { <p id="no-cohorts">"No cohort yet."</p> })}
                            <div class="cohort-cards">{cards}</div>
                        }
                    }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

#[component]
fn CreateForm(
    admin: bool,
    instructors: Vec<UserView>,
    reload: RwSignal<u32>,
    outcome: RwSignal<Option<Result<String, ApiError>>>,
) -> impl IntoView {
    let name = RwSignal::new(String::new());
    let instructor = RwSignal::new(
        instructors
            .first()
            .map(|u| u.id.to_string())
            .unwrap_or_default(),
    );
    let error = RwSignal::new(None::<ApiError>);
    let pending = RwSignal::new(false);
    let submit = move |ev: SubmitEvent| {
        ev.prevent_default();
        if pending.get_untracked() {
            return;
        }
        let body = CreateCohortRequest {
            name: name.get_untracked().trim().to_string(),
            instructor_id: if admin {
                instructor.get_untracked().parse().ok()
            } else {
                None
            },
        };
        if admin && body.instructor_id.is_none() {
            error.set(Some(ApiError::local(
                "invalid_field",
                "Choose the cohort's instructor.",
                Some("instructor_id"),
            )));
            return;
        }
        pending.set(true);
        error.set(None);
        spawn_local(async move {
            let r = api::post::<_, Cohort>(COHORTS_PATH, &body).await;
            pending.try_set(false);
            match r {
                Ok(c) => {
                    name.try_set(String::new());
                    outcome.try_set(Some(Ok(format!("Cohort “{}” created.", c.name))));
                    reload.try_update(|n| *n += 1);
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    let options = instructors
        .into_iter()
        .map(|u| view! { <option value=u.id.to_string()>{format!("{} ({})", u.name, u.email)}</option> })
        .collect_view();
    view! {
        <form class="card" id="create-cohort" on:submit=submit novalidate>
            <h2>"New cohort"</h2>
            <div class="form-row">
                <div>
                    <label for="cohort-name">"Name"</label>
                    <input id="cohort-name" type="text" autocomplete="off" bind:value=name
                        aria-invalid=move || names_field(&error.get(), "name").to_string()
                        aria-describedby="name-error"/>
                    <FieldError error field="name"/>
                </div>
                {admin.then(|| view! {
                    <div>
                        <label for="cohort-instructor">"Instructor"</label>
                        <select id="cohort-instructor" bind:value=instructor>{options}</select>
                        <FieldError error field="instructor_id"/>
                    </div>
                })}
            </div>
            <button id="create-cohort-button" type="submit" disabled=move || pending.get()>"Create cohort"</button>
            <FormError error fields=&["name", "instructor_id"]/>
        </form>
    }
}

#[component]
fn CohortCard(
    cohort: CohortView,
    students: Vec<UserView>,
    reload: RwSignal<u32>,
    outcome: RwSignal<Option<Result<String, ApiError>>>,
) -> impl IntoView {
    let id = cohort.cohort.id;
    let cohort_name = StoredValue::new(cohort.cohort.name.clone());
    let (members, others): (Vec<UserView>, Vec<UserView>) = students
        .into_iter()
        .partition(|s| cohort.member_ids.contains(&s.id));
    let to_add = RwSignal::new(others.first().map(|u| u.id.to_string()).unwrap_or_default());
    let removing = RwSignal::new(None::<(i64, String)>);
    let busy = RwSignal::new(false);
    let add = move |_| {
        let Ok(user_id) = to_add.get_untracked().parse::<i64>() else {
            return;
        };
        busy.set(true);
        spawn_local(async move {
            let r = api::post::<_, ()>(
                format!("{COHORTS_PATH}/{id}/members"),
                &AddMemberRequest { user_id },
            )
            .await;
            busy.try_set(false);
            let ok = r.is_ok();
            outcome.try_set(Some(
                r.map(|()| format!("Added to “{}”.", cohort_name.get_value())),
            ));
            if ok {
                reload.try_update(|n| *n += 1);
            }
        });
    };
    let remove = move |_| {
        let Some((user_id, who)) = removing.get_untracked() else {
            return;
        };
        busy.set(true);
        spawn_local(async move {
            let r = api::delete::<()>(cohort_member_path(id, user_id)).await;
            busy.try_set(false);
            removing.try_set(None);
            let ok = r.is_ok();
            outcome.try_set(Some(
                r.map(|()| format!("{who} removed from “{}”.", cohort_name.get_value())),
            ));
            if ok {
                reload.try_update(|n| *n += 1);
            }
        });
    };
    let member_rows = members
        .into_iter()
        .map(|m| {
            let who = (m.id, m.name.clone());
            view! {
                <li class="member" data-user=m.id data-email=m.email.clone()>
                    <span>{m.name.clone()} " · " <span class="muted">{m.email.clone()}</span></span>
                    <button type="button" class="secondary remove-member"
                        on:click=move |_| removing.set(Some(who.clone()))>"Remove"</button>
                </li>
            }
        })
        .collect_view();
    let none_left = others.is_empty();
    let options = others
        .into_iter()
        .map(|u| view! { <option value=u.id.to_string()>{format!("{} ({})", u.name, u.email)}</option> })
        .collect_view();
    let select_id = format!("add-member-{id}");
    view! {
        <article class="card cohort-card" data-cohort=id data-name=cohort.cohort.name.clone()
            data-members=cohort.member_ids.len()>
            <h2>{cohort.cohort.name.clone()}</h2>
            <p class="muted">{format!("{} member(s)", cohort.member_ids.len())}</p>
            <ul class="members">{member_rows}</ul>
            {move || removing.get().map(|(_, who)| view! {
                <div class="confirm" role="alertdialog" aria-label="Confirm">
                    <p>{format!("Remove {who} from “{}”? Their records stay; they leave the cohort's dashboard.", cohort_name.get_value())}</p>
                    <button type="button" class="danger confirm-yes" disabled=move || busy.get() on:click=remove>"Remove"</button>
                    <button type="button" class="secondary confirm-no" on:click=move |_| removing.set(None)>"Cancel"</button>
                </div>
            })}
            {if none_left {
                view! { <p class="muted">"Every student of the site is a member."</p> }.into_any()
            } else {
                view! {
                    <div class="inline">
                        <label for=select_id.clone()>"Add a student"</label>
                        <select id=select_id class="add-member-select" bind:value=to_add>{options}</select>
                        <button type="button" class="add-member" disabled=move || busy.get() on:click=add>"Add"</button>
                    </div>
                }.into_any()
            }}
        </article>
    }
}
