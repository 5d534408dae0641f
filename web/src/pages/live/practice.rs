//! Practice trials on the device: the maneuver of a simulated trainer's virtual trainee,
//! start and end of a trial (opening a practice session first), and the stored result.

use super::estop::send_command;
use super::trial_result::TrialResult;
use crate::api::{self, ApiError};
use crate::components::errors_fallback;
use leptos::prelude::*;
use leptos::task::spawn_local;
use protocol::api::{CreateSession, SESSIONS_PATH, SessionView, TRIALS_PATH, TrialView};
use protocol::{Command, Maneuver, SessionMode, TrainerKind};
use std::time::Duration;

/// How a maneuver of the virtual trainee reads in the list.
pub(crate) fn maneuver_label(m: Maneuver) -> &'static str {
    match m {
        Maneuver::PassiveStretch => "Passive stretch (1 s through the range and back)",
        Maneuver::SlowStretch => "Slow stretch (< 30 °/s)",
        Maneuver::FastDorsiflexHold => "Fast dorsiflexion and hold (clonus)",
        Maneuver::FastDorsiflexRelease => "Fast dorsiflexion, then let go",
        Maneuver::SlowDorsiflex => "Slow dorsiflexion",
        Maneuver::FastDorsiflexNoContact => "Fast dorsiflexion, hand off the forefoot sensors",
        Maneuver::FastDorsiflexInverted => "Fast dorsiflexion, foot inverted 5°",
        Maneuver::Tap => "Tendon tap (valid)",
        Maneuver::TapWeak => "Tendon tap, too weak (9 N)",
        Maneuver::TapOffAngle => "Tendon tap, foot at +5° plantarflexion",
        Maneuver::TapOffSpot => "Tendon tap, 15 mm off the sweet spot",
        Maneuver::Rest => "Hand resting on the limb",
    }
}

/// Start and end a practice trial on this device, then show its result and technique
/// feedback once the server has stored it.
#[component]
pub(super) fn PracticeControls(
    site: Signal<Option<String>>,
    device: String,
    trainer: Signal<Option<TrainerKind>>,
    trial_ended: RwSignal<Option<String>>,
) -> impl IntoView {
    let device = StoredValue::new(device);
    // Empty: the trainee's own hands (on a simulated trainer the virtual trainee rests).
    let maneuver = RwSignal::new(String::new());
    let session = RwSignal::new(None::<SessionView>);
    let running = RwSignal::new(None::<String>);
    let busy = RwSignal::new(false);
    let error = RwSignal::new(None::<ApiError>);
    let result = RwSignal::new(None::<TrialView>);

    let start = move |_| {
        if busy.get_untracked() {
            return;
        }
        busy.set(true);
        error.set(None);
        spawn_local(async move {
            let device = device.get_value();
            let outcome = async {
                let site = site.get_untracked().ok_or_else(|| {
                    ApiError::local(
                        "not_ready",
                        "The device is still being looked up; try again in a moment.",
                        None,
                    )
                })?;
                let s = match session.get_untracked().filter(SessionView::is_open) {
                    Some(s) => s,
                    None => {
                        let s: SessionView = api::post(
                            SESSIONS_PATH,
                            &CreateSession {
                                trainee_id: None,
                                device: device.clone(),
                                mode: SessionMode::Practice,
                                configuration: None,
                                protocol: None,
                                study_id: None,
                                parameter_set: None,
                            },
                        )
                        .await?;
                        session.try_set(Some(s.clone()));
                        s
                    }
                };
                debug_assert!(s.is_open());
                let trial_id = uuid::Uuid::now_v7();
                let reply = send_command(
                    &site,
                    &device,
                    &Command::StartTrial {
                        trial_id: Some(trial_id),
                        maneuver: Some(maneuver.get_untracked()).filter(|m| !m.is_empty()),
                    },
                )
                .await?;
                Ok::<_, ApiError>(reply.trial_id.unwrap_or_else(|| trial_id.to_string()))
            }
            .await;
            busy.try_set(false);
            match outcome {
                Ok(id) => {
                    result.try_set(None);
                    running.try_set(Some(id));
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };

    let stop = move |_| {
        busy.set(true);
        error.set(None);
        let Some(site) = site.get_untracked() else {
            return;
        };
        spawn_local(async move {
            let r = send_command(&site, &device.get_value(), &Command::StopTrial).await;
            busy.try_set(false);
            if let Err(e) = r {
                error.try_set(Some(e));
            }
        });
    };

    let end_session = move |_| {
        let Some(s) = session.get_untracked() else {
            return;
        };
        spawn_local(async move {
            match api::post_empty::<SessionView>(&format!("{SESSIONS_PATH}/{}/end", s.session.id))
                .await
            {
                Ok(s) => {
                    session.try_set(Some(s));
                    running.try_set(None);
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };

    // When our trial ends, fetch its stored record (the gateway delivers it right after).
    Effect::new(move |_| {
        let Some(ended) = trial_ended.get() else {
            return;
        };
        if running.get_untracked().as_deref() != Some(ended.as_str()) {
            return;
        }
        running.set(None);
        spawn_local(async move {
            for attempt in 0..10u32 {
                match api::get::<TrialView>(&format!("{TRIALS_PATH}/{ended}")).await {
                    Ok(t) => {
                        result.try_set(Some(t));
                        return;
                    }
                    Err(e) if e.status == 404 && attempt < 9 => {
                        crate::time::sleep(Duration::from_millis(500)).await
                    }
                    Err(e) => {
                        error.try_set(Some(e));
                        return;
                    }
                }
            }
        });
    });

    view! {
        <div class="practice card" id="practice">
            <h2>"Practice trial"</h2>
            <label for="trial-maneuver">"Maneuver (simulated trainer's virtual trainee)"</label>
            <select id="trial-maneuver" prop:value=move || maneuver.get()
                on:change=move |ev| maneuver.set(event_target_value(&ev))>
                <option value="">"None: I move the limb myself"</option>
                {move || trainer.get().map(|t| Maneuver::for_trainer(t).map(|m| view! {
                    <option value=m.as_str()>{maneuver_label(m)}</option>
                }).collect_view())}
            </select>
            <div class="row">
                <button
                    id="trial-start"
                    type="button"
                    disabled=move || busy.get() || running.get().is_some()
                    on:click=start
                >
                    "Start trial"
                </button>
                <button
                    id="trial-stop"
                    type="button"
                    class="secondary"
                    disabled=move || busy.get() || running.get().is_none()
                    on:click=stop
                >
                    "End trial"
                </button>
                <Show when=move || session.get().is_some_and(|s| s.is_open())>
                    <button id="session-end" type="button" class="secondary" on:click=end_session>
                        "End session"
                    </button>
                </Show>
            </div>
            <p id="trial-state" data-trial=move || running.get().unwrap_or_default() role="status">
                {move || match running.get() {
                    Some(id) => format!("Trial {id} running"),
                    None => "No trial running".into(),
                }}
            </p>
            <ErrorBoundary fallback=errors_fallback>{move || error.get().map(Err::<(), _>)}</ErrorBoundary>
            {move || result.get().map(|t| view! { <TrialResult trial=t/> })}
        </div>
    }
}
