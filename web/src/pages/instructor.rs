//! `/instructor`: the device panel — condition, severity, parameter set and jitter for a
//! trainer, trials started and stopped by hand, a blind or classification test started for
//! a chosen trainee — with the e-stop always on screen.

use crate::api::{self, ApiError, encode_component};
use crate::components::errors_fallback;
use crate::pages::devices::{poll_devices, trainer_label};
use crate::pages::live::{EStop, send_command};
use leptos::prelude::*;
use leptos::task::spawn_local;
use leptos_router::NavigateOptions;
use leptos_router::components::A;
use leptos_router::hooks::use_navigate;
use protocol::api::{
    CreateSession, PARAMETER_SETS_PATH, ParameterSetView, SESSIONS_PATH, SessionView, USERS_PATH,
    UserView,
};
use protocol::{Command, ConditionId, DeviceInfo, Role, SessionMode, TestProtocol, TrainerKind};

/// The test protocols a trainer can run, with their labels.
pub fn protocols_for(trainer: TrainerKind) -> &'static [(TestProtocol, &'static str)] {
    match trainer {
        TrainerKind::Arm => &[(
            TestProtocol::ArmClassification,
            "Arm classification (15 conditions)",
        )],
        TrainerKind::Ankle => &[
            (TestProtocol::DtrBlind, "Achilles reflex, blind"),
            (TestProtocol::ClonusInduction, "Clonus induction"),
        ],
    }
}

#[component]
pub fn Instructor() -> impl IntoView {
    let (devices, devices_error) = poll_devices();
    let chosen = RwSignal::new(String::new());
    let device = Memo::new(move |_| {
        let key = chosen.get();
        devices.get().and_then(|list| {
            list.into_iter()
                .find(|d| format!("{}/{}", d.site, d.id) == key)
        })
    });
    // Choose the first device once the list arrives.
    Effect::new(move |_| {
        if chosen.get_untracked().is_empty()
            && let Some(first) = devices.get().and_then(|l| l.into_iter().next())
        {
            chosen.set(format!("{}/{}", first.site, first.id));
        }
    });
    view! {
        <section id="instructor-page">
            <h1>"Device panel"</h1>
            <ErrorBoundary fallback=errors_fallback>{move || devices_error.get().map(Err::<(), _>)}</ErrorBoundary>
            <label for="panel-device">"Trainer"</label>
            <select id="panel-device" prop:value=move || chosen.get() on:change=move |ev| chosen.set(event_target_value(&ev))>
                {move || devices.get().unwrap_or_default().into_iter().map(|d| {
                    let key = format!("{}/{}", d.site, d.id);
                    let state = if d.online { "online" } else { "offline" };
                    view! { <option value=key>{format!("{} · {} · site {} · {state}", d.id, trainer_label(d.trainer), d.site)}</option> }
                }).collect_view()}
            </select>
            {move || device.get().map(|d| view! { <DevicePanel device=d/> })}
        </section>
    }
}

#[component]
fn DevicePanel(device: DeviceInfo) -> impl IntoView {
    let trainer = device.trainer;
    let site = StoredValue::new(device.site.clone());
    let code = StoredValue::new(device.id.clone());
    let condition = RwSignal::new(trainer.conditions()[0].to_string());
    let parameter_set = RwSignal::new(String::new());
    let jitter = RwSignal::new("0".to_string());
    let outcome = RwSignal::new(None::<Result<String, ApiError>>);
    let busy = RwSignal::new(false);

    let run = move |commands: Vec<Command>, done: &'static str| {
        if busy.get_untracked() {
            return;
        }
        busy.set(true);
        spawn_local(async move {
            let (site, code) = (site.get_value(), code.get_value());
            let mut result = Ok(done.to_string());
            for c in &commands {
                if let Err(e) = send_command(&site, &code, c).await {
                    result = Err(e);
                    break;
                }
            }
            busy.try_set(false);
            outcome.try_set(Some(result));
        });
    };
    let apply = move |_| {
        let Ok(c) = condition.get_untracked().parse::<ConditionId>() else {
            return;
        };
        let jitter_pct = match jitter.get_untracked().trim().parse::<f32>() {
            Ok(j) if (0.0..=50.0).contains(&j) => j,
            _ => {
                outcome.set(Some(Err(ApiError::local(
                    "invalid_field",
                    "Jitter is a percentage between 0 and 50.",
                    Some("jitter_pct"),
                ))));
                return;
            }
        };
        let set = parameter_set.get_untracked();
        run(
            vec![
                Command::SelectCondition {
                    condition: c,
                    parameter_set: (!set.is_empty()).then_some(set),
                    // The server attaches a stored set's text itself.
                    parameter_set_toml: None,
                },
                Command::SetJitter { jitter_pct },
            ],
            "Condition and jitter applied.",
        );
    };
    let conditions = trainer
        .conditions()
        .into_iter()
        .map(|c| view! { <option value=c.to_string()>{c.label()}</option> })
        .collect_view();
    let live = format!(
        "/devices/{}/live?site={}",
        encode_component(&device.id),
        encode_component(&device.site)
    );

    view! {
        <div class="card" id="device-panel" data-device=device.id.clone() data-site=device.site.clone()>
            <p>
                <span class=if device.online { "badge online" } else { "badge offline" }>
                    {if device.online { "online" } else { "offline" }}
                </span>
                " " <A href=live>"Open the live view"</A>
            </p>
            <div class="row">
                <div>
                    <label for="panel-condition">"Condition and severity"</label>
                    <select id="panel-condition" prop:value=move || condition.get()
                        on:change=move |ev| condition.set(event_target_value(&ev))>
                        {conditions}
                    </select>
                </div>
                <ParameterSetSelect id="panel-parameter-set" trainer chosen=parameter_set/>
                <div>
                    <label for="panel-jitter">"Jitter (%)"</label>
                    <input id="panel-jitter" type="number" min="0" max="50" step="1" bind:value=jitter/>
                </div>
                <button id="panel-apply" type="button" disabled=move || busy.get() on:click=apply>"Apply"</button>
            </div>
            <div class="row">
                <button id="panel-start" type="button" disabled=move || busy.get()
                    on:click=move |_| run(vec![Command::StartTrial { trial_id: Some(uuid::Uuid::now_v7()), maneuver: None }], "Trial started.")>
                    "Start trial"
                </button>
                <button id="panel-stop" type="button" class="secondary" disabled=move || busy.get()
                    on:click=move |_| run(vec![Command::StopTrial], "Trial stopped.")>
                    "Stop trial"
                </button>
            </div>
            <div id="panel-outcome" aria-live="polite">
                <ErrorBoundary fallback=errors_fallback>
                    {move || outcome.get().map(|r| r.map(|msg| view! { <p class="notice" role="status">{msg}</p> }))}
                </ErrorBoundary>
            </div>
        </div>
        <StartTest device=device.clone()/>
        <EStop site=Signal::derive(move || Some(site.get_value())) device=device.id.clone() can_reset=Signal::derive(|| true)/>
    }
}

/// A choice among the site's parameter sets for `trainer`, or none (the device's default);
/// `chosen` holds the label, empty for none.
#[component]
fn ParameterSetSelect(
    id: &'static str,
    trainer: TrainerKind,
    chosen: RwSignal<String>,
) -> impl IntoView {
    let sets = LocalResource::new(|| api::get::<Vec<ParameterSetView>>(PARAMETER_SETS_PATH));
    view! {
        <div>
            <label for=id>"Parameter set"</label>
            <select id=id prop:value=move || chosen.get()
                on:change=move |ev| chosen.set(event_target_value(&ev))>
                <option value="">"The device's default"</option>
                {move || sets.get().and_then(|r| r.ok()).unwrap_or_default().into_iter()
                    .filter(|s| s.trainer == trainer)
                    .map(|s| view! { <option value=s.label.clone()>{s.label.clone()}</option> })
                    .collect_view()}
            </select>
        </div>
    }
}

#[component]
fn StartTest(device: DeviceInfo) -> impl IntoView {
    let navigate = use_navigate();
    let trainees = LocalResource::new(|| {
        api::get::<Vec<UserView>>(format!("{USERS_PATH}?role=student&limit=500"))
    });
    let trainee = RwSignal::new(String::new());
    let protocols = protocols_for(device.trainer);
    let protocol = RwSignal::new(protocols[0].0);
    let mode = RwSignal::new(SessionMode::Classification);
    let parameter_set = RwSignal::new(String::new());
    let trainer = device.trainer;
    let error = RwSignal::new(None::<ApiError>);
    let code = StoredValue::new(device.id.clone());

    let start = move |_| {
        let Ok(trainee_id) = trainee.get_untracked().parse::<i64>() else {
            error.set(Some(ApiError::local(
                "invalid_field",
                "Choose the trainee who takes the test.",
                Some("trainee_id"),
            )));
            return;
        };
        let protocol = protocol.get_untracked();
        let mode = if protocol == TestProtocol::ClonusInduction {
            SessionMode::Practice
        } else {
            mode.get_untracked()
        };
        let body = CreateSession {
            trainee_id: Some(trainee_id),
            device: code.get_value(),
            mode,
            configuration: None,
            protocol: Some(protocol),
            study_id: None,
            parameter_set: Some(parameter_set.get_untracked()).filter(|s| !s.is_empty()),
        };
        let navigate = navigate.clone();
        spawn_local(async move {
            match api::post::<_, SessionView>(SESSIONS_PATH, &body).await {
                Ok(s) => navigate(
                    &format!("/tests/{}", encode_component(&s.session.id)),
                    NavigateOptions::default(),
                ),
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    view! {
        <div class="card" id="start-test">
            <h2>"Start a test"</h2>
            <div class="row">
                <div>
                    <label for="test-trainee">"Trainee"</label>
                    <select id="test-trainee" prop:value=move || trainee.get() on:change=move |ev| trainee.set(event_target_value(&ev))>
                        <option value="">"Choose a trainee…"</option>
                        {move || trainees.get().map(|r| match r {
                            Ok(list) => list.into_iter().filter(|u| u.role == Role::Student).map(|u| view! {
                                <option value=u.id.to_string()>{format!("{} ({})", u.name, u.email)}</option>
                            }).collect_view().into_any(),
                            Err(_) => ().into_any(),
                        })}
                    </select>
                </div>
                <div>
                    <label for="test-protocol">"Protocol"</label>
                    <select id="test-protocol" prop:value=move || protocol.get().as_str()
                        on:change=move |ev| if let Ok(p) = event_target_value(&ev).parse() { protocol.set(p) }>
                        {protocols.iter().map(|(v, l)| view! { <option value=v.as_str()>{*l}</option> }).collect_view()}
                    </select>
                </div>
                <div>
                    <label for="test-mode">"Mode"</label>
                    <select id="test-mode" prop:value=move || mode.get().as_str()
                        on:change=move |ev| if let Ok(m) = event_target_value(&ev).parse() { mode.set(m) }>
                        <option value=SessionMode::Classification.as_str()>"Classification"</option>
                        <option value=SessionMode::Blind.as_str()>"Blind"</option>
                    </select>
                </div>
                // The research compares parameter sets this way (Day 1 against Day 2).
                <ParameterSetSelect id="test-parameter-set" trainer chosen=parameter_set/>
                <button id="test-start" type="button" on:click=start>"Start test"</button>
            </div>
            <ErrorBoundary fallback=errors_fallback>
                {move || trainees.get().and_then(|r| r.err()).map(Err::<(), _>)}
            </ErrorBoundary>
            <ErrorBoundary fallback=errors_fallback>{move || error.get().map(Err::<(), _>)}</ErrorBoundary>
        </div>
    }
}
