//! Blind and classification tests: `/tests` lists mine (or my trainees'), `/tests/:id` runs
//! one — the trainee enters a judgment per presented trial; whoever runs the test presents
//! the next item and ends it; at the end the truth is revealed with the confusion matrix.

use crate::api::{self, ApiError, encode_component};
use crate::components::confusion::{ConfusionMatrix, confusion};
use crate::components::errors_fallback;
use crate::pages::history::short_time;
use crate::pages::live::{maneuver_label, send_command};
use leptos::prelude::*;
use leptos::task::spawn_local;
use leptos_router::components::A;
use leptos_router::hooks::use_params_map;
use protocol::api::{
    JudgmentRequest, NextRequest, Presented, SESSIONS_PATH, Session, SessionView, TRIALS_PATH,
    TrialView,
};
use protocol::{Command, ConditionId, Maneuver, TestProtocol, TrainerKind};
use std::time::Duration;

/// The answers a test protocol accepts, in the order the form offers them.
pub fn answers_for(protocol: Option<TestProtocol>) -> Vec<ConditionId> {
    match protocol {
        Some(TestProtocol::DtrBlind) => (2..=4).map(ConditionId::Dtr).collect(),
        Some(TestProtocol::ClonusInduction) => Vec::new(),
        Some(TestProtocol::ArmClassification) | None => TrainerKind::Arm.conditions(),
    }
}

pub fn protocol_label(p: Option<TestProtocol>) -> &'static str {
    match p {
        Some(TestProtocol::ArmClassification) => "Arm classification",
        Some(TestProtocol::DtrBlind) => "Achilles reflex (blind)",
        Some(TestProtocol::ClonusInduction) => "Clonus induction",
        None => "Practice",
    }
}

#[component]
pub fn Tests() -> impl IntoView {
    let sessions =
        LocalResource::new(|| api::get::<Vec<Session>>(format!("{SESSIONS_PATH}?limit=100")));
    view! {
        <section id="tests-page">
            <h1>"Tests"</h1>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading tests…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || sessions.get().map(|r| r.map(|list| {
                        let tests: Vec<_> = list.into_iter().filter(|s| s.protocol.is_some()).collect();
                        if tests.is_empty() {
                            return view! { <p id="no-tests">"No test has been started for you yet."</p> }.into_any();
                        }
                        view! {
                            <ul id="tests">
                                {tests.into_iter().map(|s| {
                                    let state = if s.is_open() { "open" } else { "ended" };
                                    let href = format!("/tests/{}", encode_component(&s.id));
                                    let label = protocol_label(s.protocol);
                                    view! {
                                        <li class="test" data-session=s.id data-status=state>
                                            <A href=href>{label}</A>
                                            " · " {s.mode.as_str()} " · " {s.device.unwrap_or_default()} " · " {state}
                                        </li>
                                    }
                                }).collect_view()}
                            </ul>
                        }.into_any()
                    }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

#[component]
pub fn TestRun() -> impl IntoView {
    let params = use_params_map();
    move || {
        let id = params.read().get("id").unwrap_or_default();
        view! { <TestSession id/> }
    }
}

/// Loads a session and keeps it fresh while it is open (items get presented elsewhere).
pub fn poll_session(id: String) -> (RwSignal<Option<SessionView>>, RwSignal<Option<ApiError>>) {
    let session = RwSignal::new(None::<SessionView>);
    let error = RwSignal::new(None::<ApiError>);
    let path = format!("{SESSIONS_PATH}/{}", encode_component(&id));
    let load = move || {
        let path = path.clone();
        spawn_local(async move {
            match api::get::<SessionView>(&path).await {
                Ok(s) => {
                    // Unchanged sessions leave the page alone (no re-render under the cursor).
                    if session.try_get_untracked().flatten().as_ref() != Some(&s) {
                        session.try_set(Some(s));
                    }
                    if error.try_get_untracked().flatten().is_some() {
                        error.try_set(None);
                    }
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    load();
    if let Ok(h) = set_interval_with_handle(
        move || {
            if session
                .try_get_untracked()
                .flatten()
                .is_none_or(|s| s.is_open())
            {
                load();
            }
        },
        Duration::from_secs(1),
    ) {
        on_cleanup(move || h.clear());
    }
    (session, error)
}

#[component]
fn TestSession(id: String) -> impl IntoView {
    let (session, load_error) = poll_session(id.clone());
    let action_error = RwSignal::new(None::<ApiError>);
    let busy = RwSignal::new(false);
    let choice = RwSignal::new(String::new());
    // Clonus induction on a simulated ankle: what its virtual trainee does in the next
    // attempt (empty: a person performs it on hardware).
    let maneuver = RwSignal::new(String::new());
    let base = StoredValue::new(format!("{SESSIONS_PATH}/{}", encode_component(&id)));

    let refresh = move || {
        let path = base.get_value();
        spawn_local(async move {
            if let Ok(s) = api::get::<SessionView>(&path).await {
                session.try_set(Some(s));
            }
        });
    };
    let act = move |what: &'static str| {
        if busy.get_untracked() {
            return;
        }
        busy.set(true);
        action_error.set(None);
        let path = format!("{}/{what}", base.get_value());
        let next_maneuver = maneuver.get_untracked().parse::<Maneuver>().ok();
        let current = session.get_untracked();
        let device = current
            .as_ref()
            .and_then(|s| Some((s.session.site.clone(), s.session.device.clone()?)));
        // The trial of the last presented item, which may still be running.
        let last_trial = current.as_ref().and_then(|s| {
            s.items
                .iter()
                .filter(|i| i.presented)
                .max_by_key(|i| i.position)
                .and_then(|i| i.trial_id.clone())
        });
        spawn_local(async move {
            // `next` ends the previous item's trial itself; `end` does too, after the test
            // is closed, so the last trial is stopped here first for it to be stored.
            if what != "next"
                && let Some((site, device)) = &device
            {
                let _ = send_command(site, device, &Command::StopTrial).await;
            }
            let r = if what == "next" {
                let req = NextRequest {
                    maneuver: next_maneuver,
                    ..NextRequest::default()
                };
                api::post::<_, Presented>(&path, &req).await.map(|_| ())
            } else {
                // The server files a delivered trial under the device's open session, so the
                // last trial must be stored before the test ends (bounded: ~5 s).
                if let Some(id) = &last_trial {
                    for _ in 0..20 {
                        if api::get::<TrialView>(format!("{TRIALS_PATH}/{id}"))
                            .await
                            .is_ok()
                        {
                            break;
                        }
                        crate::time::sleep(Duration::from_millis(250)).await;
                    }
                }
                api::post_empty::<SessionView>(&path).await.map(|_| ())
            };
            busy.try_set(false);
            if let Err(e) = r {
                action_error.try_set(Some(e));
            }
            refresh();
        });
    };
    let judge = move |position: i64| {
        let picked = choice.get_untracked();
        let Ok(judgment) = picked.parse::<ConditionId>() else {
            action_error.set(Some(ApiError::local(
                "missing_answer",
                "Choose the condition you felt before submitting.",
                Some("judgment"),
            )));
            return;
        };
        busy.set(true);
        action_error.set(None);
        let path = format!("{}/judgments", base.get_value());
        spawn_local(async move {
            let r = api::post::<_, ()>(&path, &JudgmentRequest { position, judgment }).await;
            busy.try_set(false);
            match r {
                Ok(()) => {
                    choice.try_set(String::new());
                }
                Err(e) => {
                    action_error.try_set(Some(e));
                }
            }
            refresh();
        });
    };

    view! {
        <section id="test-page" data-session=id.clone()
            data-status=move || session.get().map(|s| if s.is_open() { "open" } else { "ended" }).unwrap_or_default()>
            <ErrorBoundary fallback=errors_fallback>{move || load_error.get().map(Err::<(), _>)}</ErrorBoundary>
            {move || session.get().map(|s| {
                let open = s.is_open();
                let answers = answers_for(s.session.protocol);
                let presented = s.items.iter().filter(|i| i.presented).count();
                let judged = s.items.iter().filter(|i| i.judgment.is_some()).count();
                let current = s.items.iter().find(|i| i.presented && i.judgment.is_none()).map(|i| i.position);
                let blind = !answers.is_empty();
                view! {
                    <h1>{protocol_label(s.session.protocol)} " test"</h1>
                    <p class="muted">
                        {s.session.mode.as_str()} " · device " {s.session.device.clone().unwrap_or_default()}
                        {format!(" · started {}", short_time(&s.started_at))}
                    </p>
                    <p id="test-progress" data-presented=presented data-judged=judged data-total=s.items.len()>
                        {format!("{presented} of {} presented, {judged} judged", s.items.len())}
                    </p>
                    {(open && blind).then(|| match current {
                        Some(position) => {
                            let options = answers.iter().map(|c| view! {
                                <option value=c.to_string()>{c.label()}</option>
                            }).collect_view();
                            view! {
                                <form id="judgment" class="card" data-position=position novalidate
                                    on:submit=move |ev| { ev.prevent_default(); judge(position); }>
                                    <label for="judgment-select">{format!("Trial {position}: what did you feel?")}</label>
                                    <select id="judgment-select" required
                                        prop:value=move || choice.get()
                                        on:change=move |ev| choice.set(event_target_value(&ev))>
                                        <option value="">"Choose a condition…"</option>
                                        {options}
                                    </select>
                                    <button id="judgment-submit" type="submit" disabled=move || busy.get()>"Submit judgment"</button>
                                </form>
                            }.into_any()
                        }
                        None => view! {
                            <p id="judgment-waiting" class="notice" role="status">
                                "Waiting for the next trial to be presented."
                            </p>
                        }.into_any(),
                    })}
                    {(open && s.session.protocol == Some(TestProtocol::ClonusInduction)).then(|| {
                        let options = Maneuver::for_trainer(TrainerKind::Ankle).map(|m| view! {
                            <option value=m.as_str()>{maneuver_label(m)}</option>
                        }).collect_view();
                        view! {
                            <div class="card">
                                <label for="test-maneuver">"On a simulated ankle, the virtual trainee's next attempt"</label>
                                <select id="test-maneuver" prop:value=move || maneuver.get()
                                    on:change=move |ev| maneuver.set(event_target_value(&ev))>
                                    <option value="">"None: a person performs it"</option>
                                    {options}
                                </select>
                            </div>
                        }
                    })}
                    {open.then(|| view! {
                        <div class="row" id="test-controls">
                            <button id="test-next" type="button" disabled=move || busy.get() on:click=move |_| act("next")>
                                "Present next trial"
                            </button>
                            <button id="test-end" type="button" class="secondary" disabled=move || busy.get()
                                on:click=move |_| act("end")>
                                "End test"
                            </button>
                        </div>
                    })}
                    <ErrorBoundary fallback=errors_fallback>{move || action_error.get().map(Err::<(), _>)}</ErrorBoundary>
                    <TestItems session=s.clone()/>
                    {(!open && blind).then(|| {
                        let matrix = confusion(
                            s.items.iter().filter_map(|i| Some((i.condition.as_deref()?, i.judgment.as_deref()))),
                            &answers,
                        );
                        view! {
                            <h2>"Your confusion matrix"</h2>
                            <ConfusionMatrix matrix/>
                        }
                    })}
                }
            })}
        </section>
    }
}

#[component]
fn TestItems(session: SessionView) -> impl IntoView {
    let revealed = !session.is_open();
    let rows = session
        .items
        .into_iter()
        .map(|i| {
            let truth = i.condition.as_deref().map(|c| {
                c.parse::<ConditionId>()
                    .map(|c| c.label())
                    .unwrap_or_else(|_| c.to_string())
            });
            let judged = i.judgment.as_deref().map(|c| {
                c.parse::<ConditionId>()
                    .map(|c| c.label())
                    .unwrap_or_else(|_| c.to_string())
            });
            view! {
                <tr class="item" data-position=i.position data-presented=i.presented.to_string()
                    data-correct=i.correct.map(|c| c.to_string()).unwrap_or_default()>
                    <td>{i.position}</td>
                    <td>{if i.presented { "yes" } else { "not yet" }}</td>
                    <td>{judged.unwrap_or_else(|| "—".into())}</td>
                    <td>{truth.unwrap_or_else(|| if revealed { "—".into() } else { "hidden until the end".into() })}</td>
                    <td>{i.correct.map(|c| if c { "✓ correct" } else { "✗ wrong" })}</td>
                </tr>
            }
        })
        .collect_view();
    view! {
        <div class="table-scroll">
            <table id="test-items">
                <thead><tr>
                    <th scope="col">"#"</th><th scope="col">"Presented"</th><th scope="col">"Judgment"</th>
                    <th scope="col">"Condition"</th><th scope="col">"Result"</th>
                </tr></thead>
                <tbody>{rows}</tbody>
            </table>
        </div>
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_protocol_offers_its_own_answers() {
        assert_eq!(answers_for(Some(TestProtocol::ArmClassification)).len(), 15);
        assert_eq!(
            answers_for(Some(TestProtocol::DtrBlind)),
            [
                ConditionId::Dtr(2),
                ConditionId::Dtr(3),
                ConditionId::Dtr(4)
            ]
        );
        assert!(answers_for(Some(TestProtocol::ClonusInduction)).is_empty());
    }
}
