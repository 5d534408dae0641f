//! `/studies`: studies in the browser (issue 21). A researcher (or an administrator) creates a
//! study — its protocol code, title, sites and other researchers —; everyone sees the studies
//! they may see, and a participant their own consent with a button to withdraw it.
//! `/studies/:id`: the study's sites with enrolment and consent per site, its participants
//! (by pseudonym for researchers), adding sites and researchers, and — for an administrator or
//! an instructor — enrolling a participant with their consent recorded. The results page is
//! `results.rs`.

use crate::api::{self, ApiError};
use crate::auth::Auth;
use crate::components::{ErrorMessage, FieldError, FormError, errors_fallback, names_field};
use leptos::ev::SubmitEvent;
use leptos::prelude::*;
use leptos::task::spawn_local;
use leptos_router::NavigateOptions;
use leptos_router::components::A;
use leptos_router::hooks::{use_navigate, use_params_map};
use protocol::Role;
use protocol::api::{
    AddResearcherRequest, AddSiteRequest, CreateStudyRequest, EnrolRequest, EnrolmentView,
    SITES_PATH, STUDIES_PATH, SiteView, StudyParticipantView, StudySiteView, StudyView, USERS_PATH,
    UserView, study_participants_path, study_researchers_path, study_sites_path,
    study_withdraw_path,
};

type Outcome = RwSignal<Option<Result<String, ApiError>>>;

/// The caller's own enrolment in a study, if any (what `GET …/participants` gives them).
async fn own_enrolment(study_id: i64, me: i64) -> Result<Option<StudyParticipantView>, ApiError> {
    let rows: Vec<StudyParticipantView> =
        api::get(format!("{}?limit=500", study_participants_path(study_id))).await?;
    Ok(rows.into_iter().find(|p| p.user_id == Some(me)))
}

async fn load_list(me: i64) -> Result<Vec<(StudyView, Option<StudyParticipantView>)>, ApiError> {
    let studies: Vec<StudyView> = api::get(format!("{STUDIES_PATH}?limit=500")).await?;
    let mut out = Vec::with_capacity(studies.len());
    for s in studies {
        let own = own_enrolment(s.id, me).await?;
        out.push((s, own));
    }
    Ok(out)
}

#[component]
pub fn Studies() -> impl IntoView {
    let auth = Auth::expect();
    let me = auth.user();
    let (me_id, role, site_id) =
        me.as_ref()
            .map(|m| (m.id, m.role, m.site_id))
            .unwrap_or((0, Role::Student, 0));
    let reload = RwSignal::new(0u32);
    let data = LocalResource::new(move || {
        reload.track();
        load_list(me_id)
    });
    let outcome: Outcome = RwSignal::new(None);
    view! {
        <section id="studies-page" aria-labelledby="studies-title">
            <h1 id="studies-title">"Studies"</h1>
            <div id="study-action-result" aria-live="polite">
                {move || outcome.get().map(|r| match r {
                    Ok(msg) => view! { <p class="notice" role="status">{msg}</p> }.into_any(),
                    Err(error) => view! { <ErrorMessage error/> }.into_any(),
                })}
            </div>
            {role.researches().then(|| view! { <CreateStudy site_id/> })}
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading studies…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || data.get().map(|r| r.map(|list| view! {
                        <StudyList list reload outcome/>
                    }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

#[component]
fn StudyList(
    list: Vec<(StudyView, Option<StudyParticipantView>)>,
    reload: RwSignal<u32>,
    outcome: Outcome,
) -> impl IntoView {
    if list.is_empty() {
        return view! { <p id="no-studies">"No study yet."</p> }.into_any();
    }
    let rows = list
        .into_iter()
        .map(|(s, own)| {
            let id = s.id;
            let consent = match &own {
                None => view! { <span class="muted">"not enrolled"</span> }.into_any(),
                Some(p) if p.consenting() => view! {
                    <span class="consent ok">{format!("consenting ({}) as {}", p.consent_version, p.pseudonym)}</span>
                }.into_any(),
                Some(p) => view! {
                    <span class="consent withdrawn">{format!("withdrawn {}", p.withdrawn_at.clone().unwrap_or_default())}</span>
                }.into_any(),
            };
            let can_withdraw = own.as_ref().is_some_and(StudyParticipantView::consenting);
            let link_text = s.code.clone();
            let withdraw_code = s.code.clone();
            view! {
                <tr class="study" data-study=id data-code=s.code.clone() data-sample=s.sample.to_string()
                    data-consent=own.as_ref().map(|p| if p.consenting() { "current" } else { "withdrawn" }).unwrap_or("none")>
                    <td><A href=format!("/studies/{id}")>{link_text}</A></td>
                    <td>{s.title.clone()}{s.sample.then(|| view! { " " <SampleBadge/> })}</td>
                    <td class="num">{s.sites}</td>
                    <td class="num">{s.participants}</td>
                    <td>{consent}</td>
                    <td>
                        <A href=format!("/studies/{id}/results") attr:class="button secondary">"Results"</A>
                        {can_withdraw.then(|| view! { <Withdraw study_id=id code=withdraw_code.clone() reload outcome/> })}
                    </td>
                </tr>
            }
        })
        .collect_view();
    view! {
        <table id="study-list">
            <caption>"Studies you can see"</caption>
            <thead><tr>
                <th scope="col">"Protocol"</th><th scope="col">"Title"</th>
                <th scope="col">"Sites"</th><th scope="col">"Consenting participants"</th>
                <th scope="col">"Your consent"</th><th scope="col">"Open"</th>
            </tr></thead>
            <tbody>{rows}</tbody>
        </table>
    }
    .into_any()
}

/// The mark of a sample study, wherever its name is shown.
#[component]
pub fn SampleBadge() -> impl IntoView {
    view! { <span class="badge sample" title="Made by simulated trainees on the simulated trainers; no real person took part">"Sample data"</span> }
}

/// The notice above a sample study's pages.
#[component]
pub fn SampleNotice() -> impl IntoView {
    view! {
        <p class="notice sample" id="sample-notice" role="note">
            <strong>"Sample data. "</strong>
            "This study was made when the demo first started: simulated trainees ran real trials on the simulated trainers, "
            "took the test protocols and answered the questionnaires. No real person took part. "
            "Delete the demo's data directory to start without it."
        </p>
    }
}

/// The participant's withdrawal, confirmed inline first.
#[component]
fn Withdraw(study_id: i64, code: String, reload: RwSignal<u32>, outcome: Outcome) -> impl IntoView {
    let asking = RwSignal::new(false);
    let busy = RwSignal::new(false);
    let code = StoredValue::new(code);
    let confirm = move |_| {
        busy.set(true);
        spawn_local(async move {
            let r = api::delete::<()>(study_withdraw_path(study_id)).await;
            busy.try_set(false);
            asking.try_set(false);
            let ok = r.is_ok();
            outcome.try_set(Some(r.map(|()| {
                format!(
                    "You withdrew from {}. Your records leave its results and exports.",
                    code.get_value()
                )
            })));
            if ok {
                reload.try_update(|n| *n += 1);
            }
        });
    };
    view! {
        <button type="button" class="secondary withdraw" id=format!("withdraw-{study_id}")
            on:click=move |_| asking.set(true)>"Withdraw"</button>
        {move || asking.get().then(|| view! {
            <div class="confirm" role="alertdialog" aria-label="Confirm withdrawal">
                <p>{format!("Withdraw your consent from {}? Researchers stop seeing your records.", code.get_value())}</p>
                <button type="button" class="danger confirm-yes" id=format!("withdraw-yes-{study_id}")
                    disabled=move || busy.get() on:click=confirm>"Withdraw"</button>
                <button type="button" class="secondary confirm-no" on:click=move |_| asking.set(false)>"Cancel"</button>
            </div>
        })}
    }
}

/// Comma- or space-separated user ids; the first word that is not one is the error.
fn parse_ids(text: &str) -> Result<Vec<i64>, String> {
    text.split([',', ' '])
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<i64>()
                .ok()
                .filter(|n| *n > 0)
                .ok_or_else(|| format!("“{s}” is not a user id."))
        })
        .collect()
}

#[component]
fn CreateStudy(site_id: i64) -> impl IntoView {
    let sites = LocalResource::new(|| api::get::<Vec<SiteView>>(format!("{SITES_PATH}?limit=500")));
    let code = RwSignal::new(String::new());
    let title = RwSignal::new(String::new());
    let researchers = RwSignal::new(String::new());
    let chosen = RwSignal::new(vec![site_id]);
    let error = RwSignal::new(None::<ApiError>);
    let pending = RwSignal::new(false);
    let navigate = use_navigate();
    let submit = move |ev: SubmitEvent| {
        ev.prevent_default();
        if pending.get_untracked() {
            return;
        }
        let others = match parse_ids(&researchers.get_untracked()) {
            Ok(ids) => ids,
            Err(msg) => {
                error.set(Some(ApiError::local("invalid_field", msg, Some("user_id"))));
                return;
            }
        };
        let body = CreateStudyRequest {
            code: code.get_untracked().trim().to_owned(),
            title: title.get_untracked().trim().to_owned(),
            sample: false,
            global_id: None,
            federated: None,
        };
        // The study's lead site is the creator's, which the server adds itself.
        let extra_sites: Vec<i64> = chosen
            .get_untracked()
            .into_iter()
            .filter(|s| *s != site_id)
            .collect();
        pending.set(true);
        error.set(None);
        let navigate = navigate.clone();
        spawn_local(async move {
            let r = async {
                let study: StudyView = api::post(STUDIES_PATH, &body).await?;
                for s in extra_sites {
                    api::post::<_, ()>(study_sites_path(study.id), &AddSiteRequest { site_id: s })
                        .await?;
                }
                for user_id in others {
                    api::post::<_, ()>(
                        study_researchers_path(study.id),
                        &AddResearcherRequest { user_id },
                    )
                    .await?;
                }
                Ok::<_, ApiError>(study.id)
            }
            .await;
            pending.try_set(false);
            match r {
                Ok(id) => navigate(&format!("/studies/{id}"), NavigateOptions::default()),
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    let site_boxes = move || {
        sites.get().map(|r| match r {
            Err(error) => view! { <ErrorMessage error/> }.into_any(),
            Ok(list) => list
                .into_iter()
                .map(|s| {
                    let id = s.id;
                    let lead = id == site_id;
                    view! {
                        <label class="check">
                            <input type="checkbox" class="study-site" value=s.code.clone()
                                prop:checked=move || chosen.get().contains(&id) disabled=lead
                                on:change=move |ev| {
                                    let on = event_target_checked(&ev);
                                    chosen.update(|c| {
                                        c.retain(|x| *x != id);
                                        if on { c.push(id); }
                                    });
                                }/>
                            {format!("{} ({}){}", s.name, s.code, if lead { " — lead site" } else { "" })}
                        </label>
                    }
                })
                .collect_view()
                .into_any(),
        })
    };
    view! {
        <form class="card" id="create-study" on:submit=submit novalidate>
            <h2>"New study"</h2>
            <div class="form-row">
                <div>
                    <label for="study-code">"Protocol code"</label>
                    <input id="study-code" type="text" autocomplete="off" bind:value=code
                        placeholder="clonus-2026" aria-describedby="code-error code-hint"
                        aria-invalid=move || names_field(&error.get(), "code").to_string()/>
                    <p class="hint" id="code-hint">"The protocol's identifier: letters, digits and dashes, unique on this server."</p>
                    <FieldError error field="code"/>
                </div>
                <div>
                    <label for="study-title">"Title"</label>
                    <input id="study-title" type="text" autocomplete="off" bind:value=title
                        aria-describedby="title-error"
                        aria-invalid=move || names_field(&error.get(), "title").to_string()/>
                    <FieldError error field="title"/>
                </div>
            </div>
            <fieldset id="study-sites-choice">
                <legend>"Sites"</legend>
                <Suspense fallback=|| view! { <p class="loading">"Loading sites…"</p> }>{site_boxes}</Suspense>
                <FieldError error field="site_id"/>
            </fieldset>
            <div>
                <label for="study-researchers">"Other researchers (user ids, comma-separated)"</label>
                <input id="study-researchers" type="text" inputmode="numeric" autocomplete="off" bind:value=researchers
                    aria-describedby="user_id-error"
                    aria-invalid=move || names_field(&error.get(), "user_id").to_string()/>
                <FieldError error field="user_id"/>
            </div>
            <button id="create-study-button" type="submit" disabled=move || pending.get()>"Create study"</button>
            <FormError error fields=&["code", "title", "site_id", "user_id"]/>
        </form>
    }
}

#[derive(Debug, Clone, PartialEq)]
struct StudyData {
    study: StudyView,
    sites: Vec<StudySiteView>,
    participants: Vec<StudyParticipantView>,
    /// Sites the caller can see that are not in the study yet.
    other_sites: Vec<SiteView>,
    /// Whom the caller may enrol (students they can see who are not enrolled).
    candidates: Vec<UserView>,
}

async fn load_study(id: i64, teaches: bool) -> Result<StudyData, ApiError> {
    let study: StudyView = api::get(format!("{STUDIES_PATH}/{id}")).await?;
    let sites: Vec<StudySiteView> = api::get(study_sites_path(id)).await?;
    let participants: Vec<StudyParticipantView> =
        api::get(format!("{}?limit=500", study_participants_path(id))).await?;
    let all_sites: Vec<SiteView> = api::get(format!("{SITES_PATH}?limit=500")).await?;
    let other_sites = all_sites
        .into_iter()
        .filter(|s| !sites.iter().any(|x| x.site_id == s.id))
        .collect();
    let candidates = if teaches {
        let users: Vec<UserView> = api::get(format!("{USERS_PATH}?role=student&limit=500")).await?;
        users
            .into_iter()
            .filter(|u| !participants.iter().any(|p| p.user_id == Some(u.id)))
            .filter(|u| sites.iter().any(|s| s.code == u.site))
            .collect()
    } else {
        Vec::new()
    };
    Ok(StudyData {
        study,
        sites,
        participants,
        other_sites,
        candidates,
    })
}

#[component]
pub fn StudyPage() -> impl IntoView {
    let params = use_params_map();
    let id = Memo::new(move |_| params.read().get("id").and_then(|s| s.parse::<i64>().ok()));
    let auth = Auth::expect();
    let role = auth.user().map(|m| m.role).unwrap_or(Role::Student);
    let reload = RwSignal::new(0u32);
    let data = LocalResource::new(move || {
        reload.track();
        let id = id.get();
        async move {
            match id {
                Some(id) => load_study(id, role.teaches()).await,
                None => Err(ApiError::local("not_found", "No such study.", None)),
            }
        }
    });
    let outcome: Outcome = RwSignal::new(None);
    view! {
        <section id="study-page" data-study=move || id.get().map(|i| i.to_string())>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading the study…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || data.get().map(|r| r.map(|d| {
                        let sid = d.study.id;
                        view! {
                            <h1 id="study-title">{format!("{} · {}", d.study.code, d.study.title)}</h1>
                            {d.study.sample.then(|| view! { <SampleNotice/> })}
                            <p>
                                <A href="/studies" attr:class="button secondary">"← All studies"</A>
                                " "
                                <A href=format!("/studies/{sid}/results") attr:id="study-results-link" attr:class="button">"Results"</A>
                            </p>
                            <div id="study-action-result" aria-live="polite">
                                {move || outcome.get().map(|r| match r {
                                    Ok(msg) => view! { <p class="notice" role="status">{msg}</p> }.into_any(),
                                    Err(error) => view! { <ErrorMessage error/> }.into_any(),
                                })}
                            </div>
                            <SiteTable sites=d.sites.clone()/>
                            {role.researches().then(|| view! {
                                <AddSite study_id=sid other_sites=d.other_sites.clone() reload outcome/>
                                <AddResearcher study_id=sid reload outcome/>
                            })}
                            {role.teaches().then(|| view! {
                                <EnrolForm study_id=sid candidates=d.candidates.clone() reload outcome/>
                            })}
                            <ParticipantTable participants=d.participants.clone() identified={role != Role::Researcher}/>
                        }
                    }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

#[component]
fn SiteTable(sites: Vec<StudySiteView>) -> impl IntoView {
    let rows = sites
        .into_iter()
        .map(|s| view! {
            <tr class="study-site-row" data-site=s.code.clone() data-enrolled=s.enrolled
                data-consenting=s.consenting data-withdrawn=s.withdrawn>
                <th scope="row">{format!("{} ({})", s.name, s.code)} {s.lead.then_some(" · lead")}</th>
                <td class="num">{s.enrolled}</td>
                <td class="num">{s.consenting}</td>
                <td class="num">{s.withdrawn}</td>
            </tr>
        })
        .collect_view();
    view! {
        <div class="card">
            <h2>"Sites"</h2>
            <table id="study-sites">
                <caption>"Enrolment and consent per site"</caption>
                <thead><tr>
                    <th scope="col">"Site"</th><th scope="col">"Enrolled"</th>
                    <th scope="col">"Consenting"</th><th scope="col">"Withdrawn"</th>
                </tr></thead>
                <tbody>{rows}</tbody>
            </table>
        </div>
    }
}

#[component]
fn AddSite(
    study_id: i64,
    other_sites: Vec<SiteView>,
    reload: RwSignal<u32>,
    outcome: Outcome,
) -> impl IntoView {
    let chosen = RwSignal::new(
        other_sites
            .first()
            .map(|s| s.id.to_string())
            .unwrap_or_default(),
    );
    let busy = RwSignal::new(false);
    let add = move |_| {
        let Ok(site_id) = chosen.get_untracked().parse::<i64>() else {
            return;
        };
        busy.set(true);
        spawn_local(async move {
            let r =
                api::post::<_, ()>(study_sites_path(study_id), &AddSiteRequest { site_id }).await;
            busy.try_set(false);
            let ok = r.is_ok();
            outcome.try_set(Some(r.map(|()| "Site added.".to_owned())));
            if ok {
                reload.try_update(|n| *n += 1);
            }
        });
    };
    if other_sites.is_empty() {
        return view! {
            <p class="muted" id="no-other-sites">"Every site you can see takes part in this study."</p>
        }
        .into_any();
    }
    let options = other_sites
        .into_iter()
        .map(|s| view! { <option value=s.id.to_string()>{format!("{} ({})", s.name, s.code)}</option> })
        .collect_view();
    view! {
        <div class="inline card" id="add-site">
            <label for="add-site-select">"Add a site"</label>
            <select id="add-site-select" bind:value=chosen>{options}</select>
            <button type="button" id="add-site-button" disabled=move || busy.get() on:click=add>"Add site"</button>
        </div>
    }
    .into_any()
}

#[component]
fn AddResearcher(study_id: i64, reload: RwSignal<u32>, outcome: Outcome) -> impl IntoView {
    let user = RwSignal::new(String::new());
    let busy = RwSignal::new(false);
    let error = RwSignal::new(None::<ApiError>);
    let add = move |ev: SubmitEvent| {
        ev.prevent_default();
        let Ok(user_id) = user.get_untracked().trim().parse::<i64>() else {
            error.set(Some(ApiError::local(
                "invalid_field",
                "Give the researcher's user id.",
                Some("user_id"),
            )));
            return;
        };
        busy.set(true);
        error.set(None);
        spawn_local(async move {
            let r = api::post::<_, ()>(
                study_researchers_path(study_id),
                &AddResearcherRequest { user_id },
            )
            .await;
            busy.try_set(false);
            match r {
                Ok(()) => {
                    user.try_set(String::new());
                    outcome.try_set(Some(Ok("Researcher added.".to_owned())));
                    reload.try_update(|n| *n += 1);
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    view! {
        <form class="inline card" id="add-researcher" on:submit=add novalidate>
            <label for="add-researcher-id">"Add a researcher (user id)"</label>
            <input id="add-researcher-id" type="text" inputmode="numeric" bind:value=user
                aria-describedby="user_id-error"
                aria-invalid=move || names_field(&error.get(), "user_id").to_string()/>
            <button type="submit" disabled=move || busy.get()>"Add researcher"</button>
            <FieldError error field="user_id"/>
            <FormError error fields=&["user_id"]/>
        </form>
    }
}

#[component]
fn EnrolForm(
    study_id: i64,
    candidates: Vec<UserView>,
    reload: RwSignal<u32>,
    outcome: Outcome,
) -> impl IntoView {
    let who = RwSignal::new(
        candidates
            .first()
            .map(|u| u.id.to_string())
            .unwrap_or_default(),
    );
    let version = RwSignal::new("v1".to_owned());
    let consented = RwSignal::new(false);
    let busy = RwSignal::new(false);
    let error = RwSignal::new(None::<ApiError>);
    let enrol = move |ev: SubmitEvent| {
        ev.prevent_default();
        let Ok(user_id) = who.get_untracked().parse::<i64>() else {
            error.set(Some(ApiError::local(
                "invalid_field",
                "Choose the participant.",
                Some("user_id"),
            )));
            return;
        };
        if !consented.get_untracked() {
            error.set(Some(ApiError::local(
                "invalid_field",
                "Record the participant's consent first: they must have agreed to this version of the form.",
                Some("consent"),
            )));
            return;
        }
        let body = EnrolRequest {
            user_id: Some(user_id),
            consent_version: version.get_untracked().trim().to_owned(),
        };
        busy.set(true);
        error.set(None);
        spawn_local(async move {
            let r = api::post::<_, EnrolmentView>(study_participants_path(study_id), &body).await;
            busy.try_set(false);
            match r {
                Ok(e) => {
                    consented.try_set(false);
                    outcome.try_set(Some(Ok(format!(
                        "Enrolled as {} with consent {}.",
                        e.pseudonym, e.consent_version
                    ))));
                    reload.try_update(|n| *n += 1);
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    if candidates.is_empty() {
        return view! {
            <p class="muted card" id="no-candidates">"Every student you can enrol at the study's sites is enrolled."</p>
        }
        .into_any();
    }
    let options = candidates
        .into_iter()
        .map(|u| view! { <option value=u.id.to_string()>{format!("{} ({}, {})", u.name, u.email, u.site)}</option> })
        .collect_view();
    view! {
        <form class="card" id="enrol-form" on:submit=enrol novalidate>
            <h2>"Enrol a participant"</h2>
            <div class="form-row">
                <div>
                    <label for="enrol-user">"Participant"</label>
                    <select id="enrol-user" bind:value=who>{options}</select>
                    <FieldError error field="user_id"/>
                </div>
                <div>
                    <label for="enrol-consent-version">"Consent form version"</label>
                    <input id="enrol-consent-version" type="text" bind:value=version
                        aria-describedby="consent_version-error"
                        aria-invalid=move || names_field(&error.get(), "consent_version").to_string()/>
                    <FieldError error field="consent_version"/>
                </div>
            </div>
            <label class="check">
                <input id="enrol-consent" type="checkbox" prop:checked=move || consented.get()
                    on:change=move |ev| consented.set(event_target_checked(&ev))
                    aria-describedby="consent-error"/>
                "The participant read this version of the consent form and agreed to take part."
            </label>
            <FieldError error field="consent"/>
            <button id="enrol-button" type="submit" disabled=move || busy.get()>"Enrol with consent"</button>
            <FormError error fields=&["user_id", "consent_version", "consent"]/>
        </form>
    }
    .into_any()
}

#[component]
fn ParticipantTable(participants: Vec<StudyParticipantView>, identified: bool) -> impl IntoView {
    let empty = participants.is_empty();
    let rows = participants
        .into_iter()
        .map(|p| {
            let state = if p.consenting() { "current" } else { "withdrawn" };
            view! {
                <tr class="participant" data-pseudonym=p.pseudonym.clone() data-site=p.site.clone() data-consent=state>
                    <th scope="row"><code>{p.pseudonym.clone()}</code></th>
                    {identified.then(|| view! { <td>{p.name.clone().unwrap_or_default()}</td> })}
                    <td>{p.site.clone()}</td>
                    <td>{p.consent_version.clone()}</td>
                    <td class="nowrap">{p.consent_given_at.clone()}</td>
                    <td>{p.withdrawn_at.clone().map(|w| format!("withdrawn {w}")).unwrap_or_else(|| "current".into())}</td>
                </tr>
            }
        })
        .collect_view();
    view! {
        <div class="card">
            <h2>"Participants"</h2>
            {(!identified).then(|| view! {
                <p class="muted">"Participants appear under the study's pseudonyms only."</p>
            })}
            {if empty {
                view! { <p id="no-participants">"Nobody is enrolled yet."</p> }.into_any()
            } else {
                view! {
                    <table id="study-participants">
                        <caption>"Enrolments and consent"</caption>
                        <thead><tr>
                            <th scope="col">"Pseudonym"</th>
                            {identified.then(|| view! { <th scope="col">"Name"</th> })}
                            <th scope="col">"Site"</th><th scope="col">"Consent version"</th>
                            <th scope="col">"Consent given"</th><th scope="col">"Consent"</th>
                        </tr></thead>
                        <tbody>{rows}</tbody>
                    </table>
                }.into_any()
            }}
        </div>
    }
}

#[cfg(test)]
mod tests {
    use super::parse_ids;

    #[test]
    fn researcher_ids_are_read_from_a_list() {
        assert_eq!(parse_ids("3, 4 5").unwrap(), vec![3, 4, 5]);
        assert_eq!(parse_ids("  ").unwrap(), Vec::<i64>::new());
        assert_eq!(parse_ids("3,x").unwrap_err(), "“x” is not a user id.");
        assert!(parse_ids("0").is_err());
    }
}
