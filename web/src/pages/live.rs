//! `/devices/:id/live`: the trainer's traces as they happen, the torque–angle loop, events,
//! practice trials with their feedback, and the e-stop.
//!
//! Samples arrive on a WebSocket (`protocol::LiveMessage` as JSON text, 50 frames of 20
//! samples per second) into a [`TraceWindow`]; an animation-frame loop draws the window on
//! two canvases and measures each frame with `performance.now()`. Neither the socket nor the
//! loop goes through the reactive graph; only the event list, the connection state and the
//! frame statistics (four times a second) are signals.

use crate::api::bodies::{
    CommandAck, CreateSession, DEVICES_PATH, SESSIONS_PATH, SessionView, TRIALS_PATH, TrialView,
    device_commands_path, device_live_path,
};
use crate::api::{self, ApiError};
use crate::auth::Auth;
use crate::components::errors_fallback;
use crate::pages::devices::trainer_label;
use crate::plot::canvas::{Marker, Overlay, TracePlot, draw_loop};
use crate::plot::guides::{self, Guides, event_label};
use crate::plot::ring::{Channel, TraceWindow};
use crate::plot::stats::FrameStats;
use crate::time::{EventCallback, FrameCallback, MessageCallback, Slot};
use leptos::html;
use leptos::prelude::*;
use leptos::task::spawn_local;
use leptos_router::hooks::{use_params_map, use_query_map};
use protocol::{Command, DeviceInfo, Event, EventKind, LiveMessage, TrainerKind};
use std::cell::{Cell, RefCell};
use std::collections::VecDeque;
use std::rc::Rc;
use std::time::Duration;
use wasm_bindgen::JsCast;
use wasm_bindgen::closure::Closure;
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement, MessageEvent, WebSocket};

/// Events kept for the list beside the plot.
const EVENT_LIST_LEN: usize = 30;
/// How often the statistics element is refreshed.
const STATS_EVERY_MS: f64 = 250.0;
const RECONNECT_AFTER: Duration = Duration::from_secs(2);

/// What the socket writes and the animation loop reads.
struct LiveData {
    window: TraceWindow,
    markers: VecDeque<Marker>,
    guides: Option<Guides>,
    catch_angle_deg: Option<f32>,
    /// A catch whose tick the window has not received yet.
    pending_catch_tick: Option<u64>,
    frames: u64,
    lost_frames: u64,
    bad_messages: u64,
}

impl LiveData {
    fn new() -> Self {
        LiveData {
            window: TraceWindow::default(),
            markers: VecDeque::new(),
            guides: None,
            catch_angle_deg: None,
            pending_catch_tick: None,
            frames: 0,
            lost_frames: 0,
            bad_messages: 0,
        }
    }

    fn resolve_catch(&mut self) {
        if let Some(tick) = self.pending_catch_tick
            && let Some(angle) = self.window.value_at(Channel::AngleDeg, tick)
        {
            self.catch_angle_deg = Some(angle);
            self.pending_catch_tick = None;
        }
    }

    /// Drops markers that slid out of the window.
    fn forget_old_markers(&mut self) {
        if let Some(start) = self.window.start_tick() {
            while self.markers.front().is_some_and(|m| m.tick < start) {
                self.markers.pop_front();
            }
        }
    }
}

/// The numbers `#plot-stats` shows.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct StatsView {
    last_ms: f64,
    mean_ms: f64,
    max_ms: f64,
    fps: f64,
    frames_drawn: u64,
    points: usize,
    samples: u64,
    live_frames: u64,
    lost_frames: u64,
    missing_ticks: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Link {
    Connecting,
    Open,
    Closed,
    /// A blind test runs on the device: the server sends nothing until it ends.
    Withheld,
}

impl Link {
    fn as_str(self) -> &'static str {
        match self {
            Link::Connecting => "connecting",
            Link::Open => "open",
            Link::Closed => "closed",
            Link::Withheld => "withheld",
        }
    }
}

/// The socket, its callbacks and the animation loop of one open live view.
struct LiveRun {
    url: RefCell<String>,
    data: Rc<RefCell<LiveData>>,
    stopped: Cell<bool>,
    socket: RefCell<Option<WebSocket>>,
    on_message: Slot<MessageCallback>,
    on_open: Slot<EventCallback>,
    on_close: Slot<EventCallback>,
    animation: Slot<FrameCallback>,
    /// The pending `requestAnimationFrame`, cancelled on stop so the browser never calls a
    /// dropped callback.
    frame_request: Cell<Option<i32>>,
    link: RwSignal<Link>,
    events: RwSignal<Vec<Event>>,
    trial_ended: RwSignal<Option<String>>,
}

impl LiveRun {
    fn connect(self: &Rc<Self>) {
        if self.stopped.get() {
            return;
        }
        self.link.set(Link::Connecting);
        let Ok(ws) = WebSocket::new(&self.url.borrow()) else {
            self.schedule_reconnect();
            return;
        };
        let run = Rc::clone(self);
        let on_message = Closure::<dyn FnMut(MessageEvent)>::new(move |e: MessageEvent| {
            if let Some(text) = e.data().as_string() {
                run.handle(&text);
            }
        });
        let run = Rc::clone(self);
        let on_open = Closure::<dyn FnMut()>::new(move || run.link.set(Link::Open));
        let run = Rc::clone(self);
        let on_close = Closure::<dyn FnMut()>::new(move || {
            run.link.set(Link::Closed);
            run.schedule_reconnect();
        });
        ws.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
        ws.set_onopen(Some(on_open.as_ref().unchecked_ref()));
        ws.set_onclose(Some(on_close.as_ref().unchecked_ref()));
        *self.on_message.borrow_mut() = Some(on_message);
        *self.on_open.borrow_mut() = Some(on_open);
        *self.on_close.borrow_mut() = Some(on_close);
        *self.socket.borrow_mut() = Some(ws);
    }

    fn schedule_reconnect(self: &Rc<Self>) {
        if self.stopped.get() {
            return;
        }
        let run = Rc::clone(self);
        set_timeout(move || run.connect(), RECONNECT_AFTER);
    }

    fn handle(&self, text: &str) {
        let mut d = self.data.borrow_mut();
        match serde_json::from_str::<LiveMessage>(text) {
            Ok(LiveMessage::Frame(f)) => {
                d.window.push(
                    f.first_tick,
                    &f.angle_deg,
                    &f.velocity_dps,
                    &f.torque_user_nm,
                );
                d.frames += 1;
                d.resolve_catch();
                d.forget_old_markers();
            }
            Ok(LiveMessage::Event(e)) => {
                if e.kind == EventKind::Catch {
                    d.pending_catch_tick = Some(e.tick);
                    d.resolve_catch();
                }
                if e.kind == EventKind::TrialStarted {
                    d.catch_angle_deg = None;
                }
                if e.kind == EventKind::TrialEnded
                    && let Some(id) = e.trial_id
                {
                    self.trial_ended.set(Some(id.to_string()));
                }
                d.markers.push_back(Marker {
                    tick: e.tick,
                    kind: e.kind.clone(),
                });
                drop(d);
                self.events.update(|list| {
                    list.insert(0, e);
                    list.truncate(EVENT_LIST_LEN);
                });
            }
            Ok(LiveMessage::Lost { count }) => d.lost_frames += count,
            Ok(LiveMessage::Withheld { .. }) => self.link.set(Link::Withheld),
            Ok(LiveMessage::Resumed) => self.link.set(Link::Open),
            Err(_) => d.bad_messages += 1,
        }
    }

    fn stop(&self) {
        self.stopped.set(true);
        if let Some(ws) = self.socket.borrow_mut().take() {
            ws.set_onmessage(None);
            ws.set_onopen(None);
            ws.set_onclose(None);
            let _ = ws.close();
        }
        if let Some(id) = self.frame_request.take() {
            let _ = window().cancel_animation_frame(id);
        }
        // Dropping the callbacks breaks their reference cycles with `self`.
        self.on_message.borrow_mut().take();
        self.on_open.borrow_mut().take();
        self.on_close.borrow_mut().take();
        self.animation.borrow_mut().take();
    }
}

fn live_url(site: &str, device: &str) -> String {
    let location = window().location();
    let scheme = match location.protocol().as_deref() {
        Ok("https:") => "wss",
        _ => "ws",
    };
    let host = location.host().unwrap_or_default();
    format!("{scheme}://{host}{}", device_live_path(site, device))
}

/// The canvas's drawing surface matched to its CSS box and the screen's pixel ratio.
fn fit(canvas: &HtmlCanvasElement, dpr: f64) -> (f64, f64) {
    let w = (f64::from(canvas.client_width()) * dpr).round().max(1.0);
    let h = (f64::from(canvas.client_height()) * dpr).round().max(1.0);
    if f64::from(canvas.width()) != w || f64::from(canvas.height()) != h {
        canvas.set_width(w as u32);
        canvas.set_height(h as u32);
    }
    (w, h)
}

fn context_2d(canvas: &HtmlCanvasElement) -> Option<CanvasRenderingContext2d> {
    canvas
        .get_context("2d")
        .ok()
        .flatten()
        .and_then(|c| c.dyn_into::<CanvasRenderingContext2d>().ok())
}

/// Starts the animation loop: draws every frame while there are samples and publishes the
/// frame statistics.
fn start_animation(
    run: &Rc<LiveRun>,
    trace: NodeRef<html::Canvas>,
    loop_canvas: NodeRef<html::Canvas>,
    stats_out: RwSignal<StatsView>,
) {
    let performance = window().performance();
    let mut plot = TracePlot::new();
    let mut stats = FrameStats::default();
    let mut contexts: Option<(CanvasRenderingContext2d, CanvasRenderingContext2d)> = None;
    let mut last_published = 0.0;
    let weak = Rc::downgrade(run);
    let body = move |_timestamp: f64| {
        let Some(run) = weak.upgrade() else { return };
        if run.stopped.get() {
            return;
        }
        if let (Some(tc), Some(lc)) = (trace.get_untracked(), loop_canvas.get_untracked()) {
            if contexts.is_none() {
                contexts = context_2d(&tc).zip(context_2d(&lc));
            }
            let now = || performance.as_ref().map(|p| p.now()).unwrap_or(0.0);
            let d = run.data.borrow();
            if let (Some((tctx, lctx)), true) = (&contexts, d.window.end_tick().is_some()) {
                let start = now();
                let dpr = window().device_pixel_ratio().max(1.0);
                let guides = d
                    .guides
                    .unwrap_or_else(|| guides::for_trainer(TrainerKind::Arm));
                let markers: Vec<Marker> = d.markers.iter().cloned().collect();
                let overlay = Overlay {
                    guides: &guides,
                    markers: &markers,
                    catch_angle_deg: d.catch_angle_deg.filter(|_| guides.shows_catch_angle),
                };
                let (w, h) = fit(&tc, dpr);
                plot.draw(tctx, w, h, dpr, &d.window, &overlay);
                let (lw, lh) = fit(&lc, dpr);
                draw_loop(
                    lctx,
                    lw,
                    lh,
                    dpr,
                    &d.window,
                    plot.angle_torque_ranges(),
                    &guides,
                );
                let end = now();
                stats.record(start, end - start);
                if end - last_published >= STATS_EVERY_MS {
                    last_published = end;
                    stats_out.set(StatsView {
                        last_ms: stats.last_ms(),
                        mean_ms: stats.mean_ms(),
                        max_ms: stats.max_ms,
                        fps: stats.fps(end),
                        frames_drawn: stats.frames,
                        points: plot.points,
                        samples: d.window.samples,
                        live_frames: d.frames,
                        lost_frames: d.lost_frames,
                        missing_ticks: d.window.missing_ticks,
                    });
                }
            }
        }
        if let Some(cb) = run.animation.borrow().as_ref() {
            run.frame_request.set(
                window()
                    .request_animation_frame(cb.as_ref().unchecked_ref())
                    .ok(),
            );
        }
    };
    let cb = Closure::<dyn FnMut(f64)>::new(body);
    run.frame_request.set(
        window()
            .request_animation_frame(cb.as_ref().unchecked_ref())
            .ok(),
    );
    *run.animation.borrow_mut() = Some(cb);
}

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

    let data = Rc::new(RefCell::new(LiveData::new()));
    let run = Rc::new(LiveRun {
        url: RefCell::new(String::new()),
        data: Rc::clone(&data),
        stopped: Cell::new(false),
        socket: RefCell::new(None),
        on_message: RefCell::new(None),
        on_open: RefCell::new(None),
        on_close: RefCell::new(None),
        animation: RefCell::new(None),
        frame_request: Cell::new(None),
        link,
        events,
        trial_ended,
    });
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

#[component]
fn PlotStats(stats: RwSignal<StatsView>) -> impl IntoView {
    let s = move || stats.get();
    view! {
        <p
            id="plot-stats"
            data-frame-ms=move || format!("{:.3}", s().last_ms)
            data-avg-ms=move || format!("{:.3}", s().mean_ms)
            data-max-ms=move || format!("{:.3}", s().max_ms)
            data-fps=move || format!("{:.0}", s().fps)
            data-frames=move || s().frames_drawn
            data-points=move || s().points
            data-samples=move || s().samples
            data-live-frames=move || s().live_frames
            data-lost=move || s().lost_frames
            data-missing-ticks=move || s().missing_ticks
        >
            {move || {
                let s = s();
                format!(
                    "frame {:.2} ms (mean {:.2}, max {:.2}) · {:.0} fps · {} points per channel · {} frames received, {} lost, {} ticks missing",
                    s.last_ms, s.mean_ms, s.max_ms, s.fps, s.points, s.live_frames, s.lost_frames, s.missing_ticks
                )
            }}
        </p>
    }
}

/// Sends one command to the device; the reply's refusal reads as an error.
pub async fn send_command(
    site: &str,
    device: &str,
    command: &Command,
) -> Result<CommandAck, ApiError> {
    let reply: CommandAck = api::post(&device_commands_path(site, device), command).await?;
    if reply.ok {
        Ok(reply)
    } else {
        Err(ApiError {
            status: 200,
            code: "device_refused".into(),
            message: reply
                .reason
                .unwrap_or_else(|| "The device refused the command.".into()),
            field: Some("cmd".into()),
        })
    }
}

/// The always-visible emergency stop (and, for instructors, its reset).
#[component]
pub fn EStop(
    /// `None` until the device's site is known; the button then says so instead of sending.
    site: Signal<Option<String>>,
    device: String,
    can_reset: Signal<bool>,
) -> impl IntoView {
    let outcome = RwSignal::new(None::<Result<(), ApiError>>);
    let device = StoredValue::new(device);
    let send = move |command: Command| {
        let device = device.get_value();
        let Some(site) = site.get_untracked() else {
            outcome.set(Some(Err(ApiError::local(
                "not_ready",
                "The device is still being looked up; try again in a moment.",
                None,
            ))));
            return;
        };
        spawn_local(async move {
            let r = send_command(&site, &device, &command).await.map(|_| ());
            outcome.try_set(Some(r));
        });
    };
    view! {
        <div class="estop-box">
            <ErrorBoundary fallback=errors_fallback>{move || outcome.get()}</ErrorBoundary>
            <Show when=move || can_reset.get()>
                <button id="estop-reset" type="button" class="secondary" on:click=move |_| send(Command::ResetEStop)>
                    "Reset e-stop"
                </button>
            </Show>
            <button
                id="estop"
                type="button"
                class="estop"
                aria-label="Emergency stop: torque off now"
                on:click=move |_| send(Command::EStop)
            >
                "E-STOP"
            </button>
        </div>
    }
}

/// The maneuvers a simulated trainer's virtual trainee can perform (the gateway's names, the
/// `maneuver` of `protocol::Command::StartTrial`).
pub fn maneuvers_for(trainer: TrainerKind) -> &'static [(&'static str, &'static str)] {
    match trainer {
        TrainerKind::Arm => &[
            (
                "passive-stretch",
                "Passive stretch (1 s through the range and back)",
            ),
            ("slow-stretch", "Slow stretch (< 30 °/s)"),
            ("rest", "Hand resting on the limb"),
        ],
        TrainerKind::Ankle => &[
            ("fast-dorsiflex-hold", "Fast dorsiflexion and hold (clonus)"),
            ("fast-dorsiflex-release", "Fast dorsiflexion, then let go"),
            ("slow-dorsiflex", "Slow dorsiflexion"),
            (
                "fast-dorsiflex-no-contact",
                "Fast dorsiflexion, hand off the forefoot sensors",
            ),
            ("tap", "Tendon tap (valid)"),
            ("tap-weak", "Tendon tap, too weak (9 N)"),
            ("tap-off-angle", "Tendon tap, foot at +5° plantarflexion"),
            ("rest", "Hand resting on the limb"),
        ],
    }
}

/// Start and end a practice trial on this device, then show its result and technique
/// feedback once the server has stored it.
#[component]
fn PracticeControls(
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
                                mode: "practice".into(),
                                configuration: None,
                                protocol: None,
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
            match api::post_empty::<SessionView>(&format!("{SESSIONS_PATH}/{}/end", s.id)).await {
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
                {move || trainer.get().map(|t| maneuvers_for(t).iter().map(|(v, l)| view! {
                    <option value=*v>{*l}</option>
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

/// A trial's outcome and technique feedback.
#[component]
pub fn TrialResult(trial: TrialView) -> impl IntoView {
    let summary = trial.summary();
    let technique = summary
        .as_ref()
        .map(|s| s.technique.clone())
        .unwrap_or_default();
    view! {
        <div class="trial-result" id="trial-result" data-trial=trial.id.clone()>
            <h3>"Result"</h3>
            <dl>
                <dt>"Condition"</dt>
                <dd>{trial.condition_label()}</dd>
                <dt>"Outcome"</dt>
                <dd>{trial.outcome.clone().unwrap_or_else(|| "—".into())}</dd>
                <dt>"Samples"</dt>
                <dd>{trial.sample_count} " (" {trial.tick_gaps} " missing ticks)"</dd>
            </dl>
            {(!technique.is_empty()).then(|| view! {
                <table class="technique">
                    <caption>"Technique feedback"</caption>
                    <thead><tr><th scope="col">"Measure"</th><th scope="col">"Value"</th><th scope="col">"Threshold"</th><th scope="col">"OK"</th><th scope="col">"Hint"</th></tr></thead>
                    <tbody>
                        {technique.into_iter().map(|m| view! {
                            <tr data-ok=m.ok.to_string()>
                                <th scope="row">{m.metric.clone()}</th>
                                <td>{format!("{:.1} {}", m.value, m.unit)}</td>
                                <td>{format!("{:.1} {}", m.threshold, m.unit)}</td>
                                <td>{if m.ok { "yes" } else { "no" }}</td>
                                <td>{m.hint.clone()}</td>
                            </tr>
                        }).collect_view()}
                    </tbody>
                </table>
            })}
        </div>
    }
}

/// What the live stream tells about the hand on the forefoot: clonus is only triggered with
/// the hand on the sensors, so a trigger or beat since the last trial start means contact.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Contact {
    Unknown,
    Inferred,
}

pub fn contact_from(events: &[Event]) -> Contact {
    // Newest first: stop at the start of the current trial.
    for e in events {
        match e.kind {
            EventKind::ClonusTriggered | EventKind::ClonusBeat | EventKind::ClonusSustained => {
                return Contact::Inferred;
            }
            EventKind::TrialStarted => return Contact::Unknown,
            _ => {}
        }
    }
    Contact::Unknown
}

/// The foot's eight hand-placement sensors (forefoot FSRs) as a small map. The trace does
/// not carry per-sensor forces, so the map shows only what the events imply, and says so.
#[component]
fn SensorMap(events: RwSignal<Vec<Event>>) -> impl IntoView {
    let contact = Memo::new(move |_| events.with(|e| contact_from(e)));
    // Two rows of four under the forefoot, toes up.
    let sensors = (0..8)
        .map(|i| {
            let (col, row) = (i % 4, i / 4);
            let cx = 22.0 + 18.0 * col as f64;
            let cy = 26.0 + 18.0 * row as f64;
            view! {
                <circle class="fsr" data-sensor=i cx=cx cy=cy r="7"
                    fill=move || if contact.get() == Contact::Inferred { "#1e7a3c" } else { "#c9c9c9" }>
                    <title>{format!("sensor {}", i + 1)}</title>
                </circle>
            }
        })
        .collect_view();
    view! {
        <div class="card" id="sensor-map" data-contact=move || match contact.get() {
            Contact::Unknown => "unknown",
            Contact::Inferred => "inferred",
        }>
            <h2>"Hand placement"</h2>
            <svg viewBox="0 0 100 70" width="120" role="img" aria-label="The eight forefoot sensors">
                <path d="M10 60 Q8 10 50 6 Q92 10 90 60 Z" fill="none" stroke="#888"/>
                {sensors}
            </svg>
            <p class="muted">
                {move || match contact.get() {
                    Contact::Inferred => "Hand on the forefoot (inferred: clonus was triggered, which needs contact).",
                    Contact::Unknown => "Per-sensor forces are not in the live trace; contact is shown once clonus is triggered.",
                }}
            </p>
        </div>
    }
}
