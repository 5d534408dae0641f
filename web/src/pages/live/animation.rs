//! The animation-frame loop of one open view: draws the trace window and the torque–angle
//! loop on their canvases, and publishes the frame statistics `#plot-stats` shows.

use super::socket::LiveRun;
use crate::plot::canvas::{Marker, Overlay, TracePlot, draw_loop};
use crate::plot::guides;
use crate::plot::stats::FrameStats;
use leptos::html;
use leptos::prelude::*;
use protocol::TrainerKind;
use std::rc::Rc;
use wasm_bindgen::JsCast;
use wasm_bindgen::closure::Closure;
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement};

/// How often the statistics element is refreshed.
const STATS_EVERY_MS: f64 = 250.0;

/// The numbers `#plot-stats` shows.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct StatsView {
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
pub(super) fn start_animation(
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
pub(super) fn PlotStats(stats: RwSignal<StatsView>) -> impl IntoView {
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
