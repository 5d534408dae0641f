//! `/devices/:id/live`: the trainer's traces as they happen, the torque–angle loop, events,
//! practice trials with their feedback, and the e-stop.
//!
//! Samples arrive on a WebSocket (`protocol::LiveMessage` as JSON text, 50 frames of 20
//! samples per second) into a [`TraceWindow`](crate::plot::ring::TraceWindow) (`socket.rs`);
//! an animation-frame loop draws the window on two canvases and measures each frame with
//! `performance.now()` (`animation.rs`). Neither the socket nor the loop goes through the
//! reactive graph; only the event list, the connection state and the frame statistics (four
//! times a second) are signals. `estop.rs` holds the emergency stop and the one way pages
//! send a device a command, `practice.rs` the practice-trial controls, `trial_result.rs` a
//! stored trial's result and `sensor_map.rs` the ankle's hand-placement map.

mod animation;
mod estop;
mod practice;
mod sensor_map;
mod socket;
mod trial_result;

pub(crate) use estop::{EStop, send_command};
pub(crate) use practice::maneuver_label;
pub(crate) use trial_result::TrialResult;

use crate::api::{self, ApiError};
use crate::auth::Auth;
use crate::components::errors_fallback;
use crate::pages::devices::trainer_label;
use crate::plot::guides::{self, event_label};
use animation::{PlotStats, StatsView, start_animation};
use leptos::html;
use leptos::prelude::*;
use leptos::task::spawn_local;
use leptos_router::hooks::{use_params_map, use_query_map};
use practice::PracticeControls;
use protocol::api::DEVICES_PATH;
use protocol::{DeviceInfo, Event, TrainerKind};
use sensor_map::SensorMap;
use socket::{Link, LiveRun, live_url};
use std::rc::Rc;

#[component]
pub fn LiveView() -> impl IntoView {
    let params = use_params_map();
    let query = use_query_map();
    move || {
        let id = params.read().get("id").unwrap_or_default();
        // Device codes are unique per site; `?site=` picks one when the user sees several.
        let site = query.read().get("site");
        view! { <LiveDevice id site/> }
    }
}

#[component]
fn LiveDevice(id: String, site: Option<String>) -> impl IntoView {
    let auth = Auth::expect();
    let trace_ref = NodeRef::<html::Canvas>::new();
    let loop_ref = NodeRef::<html::Canvas>::new();
    let link = RwSignal::new(Link::Connecting);
    let events = RwSignal::new(Vec::<Event>::new());
    let stats = RwSignal::new(StatsView::default());
    let trial_ended = RwSignal::new(None::<String>);
    let device = RwSignal::new(None::<Result<DeviceInfo, ApiError>>);

    let run = LiveRun::new(link, events, trial_ended);
    // The loop starts once the canvases are in the document.
    {
        let run = StoredValue::new_local(Rc::clone(&run));
        Effect::new(move |started: Option<bool>| {
            if started == Some(true) {
                return true;
            }
            if trace_ref.get().is_some() && loop_ref.get().is_some() {
                start_animation(&run.get_value(), trace_ref, loop_ref, stats);
                return true;
            }
            false
        });
    }
    let stored_run = StoredValue::new_local(run);
    on_cleanup(move || {
        if let Some(run) = stored_run.try_get_value() {
            run.stop();
        }
    });

    // The device's site addresses its socket; its trainer kind decides the guides.
    {
        let id = id.clone();
        spawn_local(async move {
            let found = api::get::<Vec<DeviceInfo>>(DEVICES_PATH)
                .await
                .and_then(|list| {
                    list.into_iter()
                        .find(|d| d.id == id && site.as_ref().is_none_or(|s| *s == d.site))
                        .ok_or_else(|| ApiError {
                            status: 404,
                            code: "not_found".into(),
                            message: format!("There is no device `{id}` you may see."),
                            field: Some("id".into()),
                        })
                });
            if let (Ok(d), Some(run)) = (&found, stored_run.try_get_value()) {
                run.data.borrow_mut().guides = Some(guides::for_trainer(d.trainer));
                *run.url.borrow_mut() = live_url(&d.site, &d.id);
                run.connect();
            }
            device.try_set(Some(found));
        });
    }
    let site_of = Memo::new(move |_| device.get().and_then(|d| d.ok()).map(|d| d.site));

    let title = {
        let id = id.clone();
        move || match device.get() {
            Some(Ok(d)) => format!("{} · {} · site {}", d.id, trainer_label(d.trainer), d.site),
            _ => id.clone(),
        }
    };
    let trainer = Memo::new(move |_| device.get().and_then(|d| d.ok()).map(|d| d.trainer));
    let notes = move || {
        trainer.get().map(|t| {
            guides::for_trainer(t)
                .notes
                .iter()
                .map(|n| view! { <li>{*n}</li> })
                .collect_view()
        })
    };
    let teaches = move || auth.user().is_some_and(|u| u.role.teaches());

    view! {
        <section class="live" id="live" data-device=id.clone()>
            <div class="live-head">
                <h1>"Live: " {title}</h1>
                <span id="live-status" data-state=move || link.get().as_str() role="status">
                    {move || match link.get() {
                        Link::Connecting => "connecting…",
                        Link::Open => "receiving",
                        Link::Closed => "disconnected, retrying",
                        Link::Withheld => "paused: a blind test runs on this trainer, the trace would give the answer away",
                    }}
                </span>
            </div>
            <ErrorBoundary fallback=errors_fallback>
                {move || device.get().map(|d| d.map(|_| ()))}
            </ErrorBoundary>
            <div class="live-grid">
                <div class="plot-area">
                    <canvas
                        id="trace-canvas"
                        node_ref=trace_ref
                        role="img"
                        aria-label="Angle, velocity and torque over the last 10 seconds"
                    ></canvas>
                    <ul class="legend">
                        <li><span class="swatch" style="background:#1f5fbf"></span>"angle"</li>
                        <li><span class="swatch" style="background:#1e7a3c"></span>"velocity"</li>
                        <li><span class="swatch" style="background:#b3261e"></span>"torque (trainee)"</li>
                        <li><span class="swatch" style="background:#d98c00"></span>"technique thresholds"</li>
                        {notes}
                    </ul>
                    <PlotStats stats/>
                </div>
                <aside>
                    <h2>"Torque–angle loop (last 3 s)"</h2>
                    <canvas
                        id="loop-canvas"
                        node_ref=loop_ref
                        role="img"
                        aria-label="Torque against angle over the last 3 seconds"
                    ></canvas>
                    <PracticeControls site=site_of.into() device=id.clone() trainer=trainer.into() trial_ended/>
                    {move || (trainer.get() == Some(TrainerKind::Ankle)).then(|| view! { <SensorMap events/> })}
                    <h2>"Events"</h2>
                    <ol id="events" aria-live="polite">
                        {move || {
                            events
                                .get()
                                .into_iter()
                                .map(|e| {
                                    view! {
                                        <li class="event" data-kind=format!("{:?}", e.kind) data-tick=e.tick>
                                            {event_label(&e.kind)}
                                            " · tick "
                                            {e.tick}
                                            {e.detail.map(|d| format!(" · {d}"))}
                                        </li>
                                    }
                                })
                                .collect_view()
                        }}
                    </ol>
                </aside>
            </div>
            <EStop site=site_of.into() device=id.clone() can_reset=Signal::derive(teaches)/>
        </section>
    }
}
