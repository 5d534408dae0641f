//! The live socket of one open view: connects to the device's `…/live`, reconnects after a
//! close, and writes each `LiveMessage` into the shared [`LiveData`] the animation loop reads.

use crate::plot::canvas::Marker;
use crate::plot::guides::Guides;
use crate::plot::ring::{Channel, TraceWindow};
use crate::time::{EventCallback, FrameCallback, MessageCallback, Slot};
use leptos::prelude::*;
use protocol::api::device_live_path;
use protocol::{Event, EventKind, LiveMessage};
use std::cell::{Cell, RefCell};
use std::collections::VecDeque;
use std::rc::Rc;
use std::time::Duration;
use wasm_bindgen::JsCast;
use wasm_bindgen::closure::Closure;
use web_sys::{MessageEvent, WebSocket};

/// Events kept for the list beside the plot.
const EVENT_LIST_LEN: usize = 30;
const RECONNECT_AFTER: Duration = Duration::from_secs(2);

/// What the socket writes and the animation loop reads.
pub(super) struct LiveData {
    pub(super) window: TraceWindow,
    pub(super) markers: VecDeque<Marker>,
    pub(super) guides: Option<Guides>,
    pub(super) catch_angle_deg: Option<f32>,
    /// A catch whose tick the window has not received yet.
    pub(super) pending_catch_tick: Option<u64>,
    pub(super) frames: u64,
    pub(super) lost_frames: u64,
    pub(super) bad_messages: u64,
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

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Link {
    Connecting,
    Open,
    Closed,
    /// A blind test runs on the device: the server sends nothing until it ends.
    Withheld,
}

impl Link {
    pub(super) fn as_str(self) -> &'static str {
        match self {
            Link::Connecting => "connecting",
            Link::Open => "open",
            Link::Closed => "closed",
            Link::Withheld => "withheld",
        }
    }
}

/// The socket, its callbacks and the animation loop of one open live view.
pub(super) struct LiveRun {
    pub(super) url: RefCell<String>,
    pub(super) data: Rc<RefCell<LiveData>>,
    pub(super) stopped: Cell<bool>,
    socket: RefCell<Option<WebSocket>>,
    on_message: Slot<MessageCallback>,
    on_open: Slot<EventCallback>,
    on_close: Slot<EventCallback>,
    pub(super) animation: Slot<FrameCallback>,
    /// The pending `requestAnimationFrame`, cancelled on stop so the browser never calls a
    /// dropped callback.
    pub(super) frame_request: Cell<Option<i32>>,
    link: RwSignal<Link>,
    events: RwSignal<Vec<Event>>,
    trial_ended: RwSignal<Option<String>>,
}

impl LiveRun {
    pub(super) fn new(
        link: RwSignal<Link>,
        events: RwSignal<Vec<Event>>,
        trial_ended: RwSignal<Option<String>>,
    ) -> Rc<Self> {
        Rc::new(LiveRun {
            url: RefCell::new(String::new()),
            data: Rc::new(RefCell::new(LiveData::new())),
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
        })
    }

    pub(super) fn connect(self: &Rc<Self>) {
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

    pub(super) fn stop(&self) {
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

pub(super) fn live_url(site: &str, device: &str) -> String {
    let location = window().location();
    let scheme = match location.protocol().as_deref() {
        Ok("https:") => "wss",
        _ => "ws",
    };
    let host = location.host().unwrap_or_default();
    format!("{scheme}://{host}{}", device_live_path(site, device))
}
