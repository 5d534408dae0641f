//! `/trials/:id`: one stored trial — its record, result and technique feedback — and a
//! replay of its trace through the live view's plot: the whole trial at once, or played
//! back in real time through the 10 s window.

use crate::api::{self, ApiError, encode_component};
use crate::components::errors_fallback;
use crate::pages::history::short_time;
use crate::pages::live::TrialResult;
use crate::plot::WINDOW_TICKS;
use crate::plot::canvas::{Overlay, TracePlot};
use crate::plot::guides::{self, Guides};
use crate::plot::ring::TraceWindow;
use crate::time::{FrameCallback, Slot};
use leptos::html;
use leptos::prelude::*;
use leptos_router::hooks::use_params_map;
use protocol::api::{TRIALS_PATH, TrialView};
use protocol::{ConditionId, TraceColumns};
use std::cell::{Cell, RefCell};
use std::rc::Rc;
use wasm_bindgen::JsCast;
use wasm_bindgen::closure::Closure;
use web_sys::CanvasRenderingContext2d;

/// The samples of `trace` with tick in `[from, to)`, pushed into `window` in runs of
/// consecutive ticks (a stored gap stays a gap).
pub fn replay_into(window: &mut TraceWindow, trace: &TraceColumns, from: u64, to: u64) {
    let start = trace.tick.partition_point(|t| *t < from);
    let end = trace.tick.partition_point(|t| *t < to);
    let mut i = start;
    while i < end {
        let mut j = i + 1;
        while j < end && trace.tick[j] == trace.tick[j - 1] + 1 {
            j += 1;
        }
        window.push(
            trace.tick[i],
            &trace.angle_deg[i..j.min(trace.angle_deg.len())],
            &trace.velocity_dps[i..j.min(trace.velocity_dps.len())],
            &trace.torque_user_nm[i..j.min(trace.torque_user_nm.len())],
        );
        i = j;
    }
}

#[component]
pub fn TrialPage() -> impl IntoView {
    let params = use_params_map();
    move || {
        let id = params.read().get("id").unwrap_or_default();
        view! { <TrialLoader id/> }
    }
}

#[component]
fn TrialLoader(id: String) -> impl IntoView {
    let path = format!("{TRIALS_PATH}/{}", encode_component(&id));
    let trial = {
        let path = path.clone();
        LocalResource::new(move || {
            let path = path.clone();
            async move { api::get::<TrialView>(&path).await }
        })
    };
    let trace = LocalResource::new(move || {
        let path = format!("{path}/trace");
        async move { api::get::<TraceColumns>(&path).await }
    });
    view! {
        <section id="trial-page" data-trial=id.clone()>
            <h1>"Trial"</h1>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading the trial…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || trial.get().map(|r| r.map(|t| {
                        let guides = t
                            .condition
                            .as_deref()
                            .and_then(|c| c.parse::<ConditionId>().ok())
                            .map(|c| guides::for_trainer(c.trainer()));
                        view! {
                            <p class="muted">
                                {t.device.clone()} " · site " {t.site.clone()} " · started " {short_time(&t.started_at)}
                                {t.ended_at.clone().map(|e| format!(" · ended {}", short_time(&e)))}
                            </p>
                            <TrialResult trial=t/>
                            <h2>"Replay"</h2>
                            <ErrorBoundary fallback=errors_fallback>
                                {move || trace.get().map(|r| r.map(|trace| view! { <Replay trace guides/> }))}
                            </ErrorBoundary>
                        }
                    }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

struct Player {
    trace: TraceColumns,
    guides: Guides,
    plot: RefCell<TracePlot>,
    window: RefCell<TraceWindow>,
    /// Tick the playback has reached, and the wall-clock time (ms) it started at.
    cursor: RefCell<Option<(u64, f64)>>,
    animation: Slot<FrameCallback>,
    /// The pending `requestAnimationFrame`, cancelled before its callback is dropped.
    frame_request: Cell<Option<i32>>,
}

impl Player {
    fn stop(&self) {
        if let Some(id) = self.frame_request.take() {
            let _ = window().cancel_animation_frame(id);
        }
        self.animation.borrow_mut().take();
    }

    fn draw(&self, canvas: &web_sys::HtmlCanvasElement) {
        let Some(ctx) = canvas
            .get_context("2d")
            .ok()
            .flatten()
            .and_then(|c| c.dyn_into::<CanvasRenderingContext2d>().ok())
        else {
            return;
        };
        let dpr = window().device_pixel_ratio().max(1.0);
        let w = (f64::from(canvas.client_width()) * dpr).round().max(1.0);
        let h = (f64::from(canvas.client_height()) * dpr).round().max(1.0);
        canvas.set_width(w as u32);
        canvas.set_height(h as u32);
        let overlay = Overlay {
            guides: &self.guides,
            markers: &[],
            catch_angle_deg: None,
        };
        self.plot
            .borrow_mut()
            .draw(&ctx, w, h, dpr, &self.window.borrow(), &overlay);
    }

    fn show_whole(&self) {
        let (Some(first), Some(last)) = (self.trace.tick.first(), self.trace.tick.last()) else {
            return;
        };
        let mut w = TraceWindow::new((last - first + 1) as usize);
        replay_into(&mut w, &self.trace, *first, last + 1);
        *self.window.borrow_mut() = w;
        *self.cursor.borrow_mut() = None;
    }
}

#[component]
fn Replay(trace: TraceColumns, guides: Option<Guides>) -> impl IntoView {
    let canvas = NodeRef::<html::Canvas>::new();
    let playing = RwSignal::new(false);
    let samples = trace.len();
    let gaps = trace.tick_gaps();
    let player = Rc::new(Player {
        trace,
        guides: guides.unwrap_or_else(|| guides::for_trainer(protocol::TrainerKind::Arm)),
        plot: RefCell::new(TracePlot::new()),
        window: RefCell::new(TraceWindow::new(1)),
        cursor: RefCell::new(None),
        animation: RefCell::new(None),
        frame_request: Cell::new(None),
    });
    player.show_whole();
    let player = StoredValue::new_local(player);
    Effect::new(move |_| {
        if let Some(c) = canvas.get() {
            player.with_value(|p| p.draw(&c));
        }
    });

    let play = move |_| {
        let p = player.get_value();
        if p.trace.is_empty() {
            return;
        }
        *p.window.borrow_mut() = TraceWindow::new(WINDOW_TICKS);
        *p.cursor.borrow_mut() = None;
        playing.set(true);
        let weak = Rc::downgrade(&p);
        let body = move |now_ms: f64| {
            let Some(p) = weak.upgrade() else { return };
            let first = p.trace.tick[0];
            let last = *p.trace.tick.last().unwrap_or(&first);
            let (reached, started) = p.cursor.borrow().unwrap_or((first, now_ms));
            let target = first + ((now_ms - started).max(0.0) as u64);
            replay_into(
                &mut p.window.borrow_mut(),
                &p.trace,
                reached,
                target.min(last + 1),
            );
            *p.cursor.borrow_mut() = Some((target, started));
            if let Some(c) = canvas.get_untracked() {
                p.draw(&c);
            }
            // The callback stays alive (it is running); the next play replaces it.
            if target > last || !playing.get_untracked() {
                playing.try_set(false);
                p.frame_request.set(None);
                return;
            }
            if let Some(cb) = p.animation.borrow().as_ref() {
                p.frame_request.set(
                    window()
                        .request_animation_frame(cb.as_ref().unchecked_ref())
                        .ok(),
                );
            }
        };
        p.stop();
        let cb = Closure::<dyn FnMut(f64)>::new(body);
        p.frame_request.set(
            window()
                .request_animation_frame(cb.as_ref().unchecked_ref())
                .ok(),
        );
        *p.animation.borrow_mut() = Some(cb);
    };
    let whole = move |_| {
        playing.set(false);
        player.with_value(|p| {
            p.stop();
            p.show_whole();
            if let Some(c) = canvas.get_untracked() {
                p.draw(&c);
            }
        });
    };
    on_cleanup(move || {
        if let Some(p) = player.try_get_value() {
            p.stop();
        }
    });

    let empty = samples == 0;
    view! {
        <div class="replay plot-area">
            {empty.then(|| view! {
                <ErrorBoundary fallback=errors_fallback>
                    {Err::<(), _>(ApiError::local("empty_trace", "This trial has no stored samples.", None))}
                </ErrorBoundary>
            })}
            <div class="row">
                <button id="replay-play" type="button" disabled=move || playing.get() || empty on:click=play>
                    "Play in real time"
                </button>
                <button id="replay-whole" type="button" class="secondary" on:click=whole>"Whole trial"</button>
                <span id="replay-info" data-samples=samples data-gaps=gaps>
                    {samples} " samples, " {gaps} " missing ticks"
                </span>
            </div>
            <canvas id="replay-canvas" node_ref=canvas role="img" aria-label="The stored trace of this trial"></canvas>
        </div>
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::ring::Channel;

    #[test]
    fn a_stored_gap_stays_a_gap_in_the_replay() {
        let trace = TraceColumns {
            v: 1,
            tick: vec![100, 101, 104, 105],
            angle_deg: vec![1.0, 2.0, 5.0, 6.0],
            velocity_dps: vec![0.0; 4],
            torque_user_nm: vec![0.0; 4],
            ..Default::default()
        };
        let angles = |w: &TraceWindow| -> Vec<Option<f32>> {
            let [a, b] = w.slices(Channel::AngleDeg);
            a.iter()
                .chain(b)
                .map(|v| v.is_finite().then_some(*v))
                .collect()
        };
        let mut w = TraceWindow::new(6);
        replay_into(&mut w, &trace, 100, 106);
        assert_eq!(
            angles(&w),
            [Some(1.0), Some(2.0), None, None, Some(5.0), Some(6.0)]
        );
        // Played in two steps, the result is the same.
        let mut w2 = TraceWindow::new(6);
        replay_into(&mut w2, &trace, 100, 102);
        replay_into(&mut w2, &trace, 102, 106);
        assert_eq!(angles(&w2), angles(&w));
    }
}
