//! `/questionnaires`: the instruments the user may answer; `/questionnaires/:id`: one of them
//! as a Likert matrix. Nothing is sent until every required item has an answer.

use crate::api::{self, ApiError};
use crate::components::errors_fallback;
use crate::components::likert::{
    Answers, LikertMatrix, answers_in_order, missing_message, missing_required,
};
use leptos::ev::SubmitEvent;
use leptos::prelude::*;
use leptos::task::spawn_local;
use leptos_router::components::A;
use leptos_router::hooks::{use_params_map, use_query_map};
use protocol::api::{
    INSTRUMENTS_PATH, Instrument, InstrumentRow, RESPONSES_PATH, ResponseView, SubmitResponse,
};
use wasm_bindgen::JsCast;

#[component]
pub fn Questionnaires() -> impl IntoView {
    let list = LocalResource::new(|| api::get::<Vec<InstrumentRow>>(INSTRUMENTS_PATH));
    view! {
        <section id="questionnaires-page">
            <h1>"Questionnaires"</h1>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading questionnaires…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || list.get().map(|r| r.map(|rows| view! {
                        <ul id="instruments">
                            {rows.into_iter().map(|i| view! {
                                <li class="instrument" data-instrument=i.id data-code=i.code.clone()>
                                    <A href=format!("/questionnaires/{}", i.id)>{i.title.clone()}</A>
                                    <span class="muted">" · " {i.code.clone()} " v" {i.version}</span>
                                    {i.description.clone().map(|d| view! { <p>{d}</p> })}
                                </li>
                            }).collect_view()}
                        </ul>
                    }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

#[component]
pub fn QuestionnaireForm() -> impl IntoView {
    let params = use_params_map();
    move || {
        let id = params.read().get("id").and_then(|s| s.parse::<i64>().ok());
        match id {
            Some(id) => view! { <QuestionnaireLoader id/> }.into_any(),
            None => view! {
                <ErrorBoundary fallback=errors_fallback>
                    {Err::<(), _>(ApiError::local("invalid_field", "This questionnaire address is not valid.", Some("id")))}
                </ErrorBoundary>
            }
            .into_any(),
        }
    }
}

#[component]
fn QuestionnaireLoader(id: i64) -> impl IntoView {
    let instrument =
        LocalResource::new(move || api::get::<Instrument>(format!("{INSTRUMENTS_PATH}/{id}")));
    view! {
        <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading the questionnaire…"</p> }>
            <ErrorBoundary fallback=errors_fallback>
                {move || instrument.get().map(|r| r.map(|instrument| view! { <Questionnaire instrument/> }))}
            </ErrorBoundary>
        </Suspense>
    }
}

#[component]
fn Questionnaire(instrument: Instrument) -> impl IntoView {
    let query = use_query_map();
    let answers = RwSignal::new(Answers::new());
    let missing = RwSignal::new(Vec::<String>::new());
    let error = RwSignal::new(None::<ApiError>);
    let saved = RwSignal::new(None::<ResponseView>);
    let pending = RwSignal::new(false);
    // One id per filled-in form: a retry after a lost answer is recognised as the same one.
    let submission_id = StoredValue::new(uuid::Uuid::now_v7().to_string());
    let items = StoredValue::new(instrument.items.clone());
    let instrument_id = instrument.instrument.id;

    let submit = move |ev: SubmitEvent| {
        ev.prevent_default();
        if pending.get_untracked() || saved.get_untracked().is_some() {
            return;
        }
        let chosen = answers.get_untracked();
        let blocked = items.with_value(|items| {
            let m = missing_required(items, &chosen);
            let codes: Vec<String> = m.iter().map(|i| i.code.clone()).collect();
            missing_message(&m).map(|msg| (codes, msg))
        });
        if let Some((codes, msg)) = blocked {
            let first = codes[0].clone();
            missing.set(codes);
            error.set(Some(ApiError::local("missing_answer", msg, Some(&first))));
            focus_first_radio(&first);
            return;
        }
        missing.set(Vec::new());
        error.set(None);
        pending.set(true);
        let q = query.get_untracked();
        let body = SubmitResponse {
            submission_id: submission_id.get_value(),
            instrument_id,
            session_id: q.get("session"),
            configuration: q.get("configuration"),
            parameter_set: q.get("parameter_set"),
            answers: items.with_value(|items| answers_in_order(items, &chosen)),
        };
        spawn_local(async move {
            let r = api::post::<_, ResponseView>(RESPONSES_PATH, &body).await;
            pending.try_set(false);
            match r {
                Ok(v) => {
                    saved.try_set(Some(v));
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };

    let title = instrument.instrument.title.clone();
    let description = instrument.instrument.description.clone();
    view! {
        <section id="questionnaire-page" data-instrument=instrument_id>
            <h1>{title}</h1>
            {description.map(|d| view! { <p>{d}</p> })}
            <form id="questionnaire" on:submit=submit novalidate>
                <LikertMatrix instrument answers missing/>
                <div id="questionnaire-error" aria-live="assertive">
                    <ErrorBoundary fallback=errors_fallback>{move || error.get().map(Err::<(), _>)}</ErrorBoundary>
                </div>
                <Show
                    when=move || saved.get().is_none()
                    fallback=move || view! {
                        <p id="questionnaire-done" class="notice" role="status"
                            data-response=move || saved.get().map(|s| s.id).unwrap_or_default()>
                            "Thank you — your answers were saved."
                        </p>
                    }
                >
                    <button id="questionnaire-submit" type="submit" disabled=move || pending.get()>
                        {move || if pending.get() { "Submitting…" } else { "Submit answers" }}
                    </button>
                </Show>
            </form>
        </section>
    }
}

/// Moves the keyboard focus to the first radio button of an item, so that the respondent
/// lands where the answer is missing.
fn focus_first_radio(code: &str) {
    let selector = format!("tr[data-item=\"{code}\"] input[type=radio]");
    if let Ok(Some(el)) = document().query_selector(&selector)
        && let Ok(el) = el.dyn_into::<web_sys::HtmlElement>()
    {
        let _ = el.focus();
    }
}
