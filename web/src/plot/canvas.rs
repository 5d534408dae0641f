//! Drawing the live view on two canvases: three stacked lanes (angle, velocity, torque)
//! against time over the window, and the torque–angle loop. Sizes are in device pixels;
//! the caller has already sized the canvas to its CSS box times `devicePixelRatio`.

use super::decimate::{Span, min_max_columns};
use super::guides::{Guides, marker_style};
use super::ring::{Channel, TraceWindow};
use super::scale::{AutoRange, Range, nice_step};
use super::{TICKS_PER_S, WINDOW_TICKS};
use protocol::EventKind;
use wasm_bindgen::JsValue;
use web_sys::CanvasRenderingContext2d as Ctx;

/// An event to mark on the time axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    pub tick: u64,
    pub kind: EventKind,
}

const TRACE_COLORS: [&str; 3] = ["#1f5fbf", "#1e7a3c", "#b3261e"];
const LANE_TITLES: [&str; 3] = ["Angle (°, DF −)", "Velocity (°/s)", "Torque (Nm)"];
const GRID: &str = "#e4e7ec";
const AXIS_TEXT: &str = "#5a6472";
const GUIDE: &str = "#d98c00";
const BAND: &str = "rgba(30, 122, 60, 0.12)";
const CATCH: &str = "#6b2fa0";

/// What one frame shows besides the samples.
pub struct Overlay<'a> {
    pub guides: &'a Guides,
    pub markers: &'a [Marker],
    pub catch_angle_deg: Option<f32>,
}

/// The traces' drawing state that lives across frames: the decimation buffer and the axis
/// ranges, so that frames reuse memory and the axes do not jump.
pub struct TracePlot {
    spans: Vec<Option<Span>>,
    ranges: [AutoRange; 3],
    last: [Range; 3],
    dash: JsValue,
    solid: JsValue,
    /// Points per channel inside the window on the last frame.
    pub points: usize,
}

impl Default for TracePlot {
    fn default() -> Self {
        Self::new()
    }
}

impl TracePlot {
    pub fn new() -> Self {
        let unit = Range { lo: -1.0, hi: 1.0 };
        TracePlot {
            spans: Vec::with_capacity(4096),
            // Minimum spans keep a still limb from drawing its sensor noise as a wild line.
            ranges: [
                AutoRange::new(10.0, 4),
                AutoRange::new(20.0, 4),
                AutoRange::new(1.0, 4),
            ],
            last: [unit; 3],
            dash: dash_pattern(&[6.0, 4.0]),
            solid: dash_pattern(&[]),
            points: 0,
        }
    }

    /// The angle and torque ranges of the last frame, for the loop plot.
    pub fn angle_torque_ranges(&self) -> (Range, Range) {
        (self.last[0], self.last[2])
    }

    pub fn draw(
        &mut self,
        ctx: &Ctx,
        w: f64,
        h: f64,
        dpr: f64,
        win: &TraceWindow,
        overlay: &Overlay,
    ) {
        ctx.set_fill_style_str("#ffffff");
        ctx.fill_rect(0.0, 0.0, w, h);
        let left = 58.0 * dpr;
        let right = 84.0 * dpr;
        // Room above the lanes for the event labels' rows.
        let top = (2.0 + LABEL_ROWS as f64 * LABEL_ROW_PX) * dpr;
        let bottom = 22.0 * dpr;
        let gap = 12.0 * dpr;
        let pw = (w - left - right).max(1.0);
        let lane_h = ((h - top - bottom - 2.0 * gap) / 3.0).max(1.0);
        let cap = win.capacity();
        let columns = (pw.floor() as usize).clamp(1, cap);
        let col_w = pw / columns as f64;
        ctx.set_font(&format!("{}px system-ui, sans-serif", (11.0 * dpr).round()));
        ctx.set_line_width(dpr);

        let mut finite = 0usize;
        for (lane, ch) in Channel::ALL.into_iter().enumerate() {
            let y0 = top + lane as f64 * (lane_h + gap);
            let slices = win.slices(ch);
            finite = finite.max(
                slices
                    .iter()
                    .map(|s| s.iter().filter(|v| v.is_finite()).count())
                    .sum(),
            );
            let total = min_max_columns(slices, columns, &mut self.spans);
            let mut include: Vec<f32> = Vec::new();
            match ch {
                Channel::AngleDeg => {
                    for b in overlay.guides.angle_bands {
                        include.extend([b.lo, b.hi]);
                    }
                    include.extend(overlay.catch_angle_deg);
                }
                Channel::VelocityDps => {
                    include.extend(overlay.guides.velocity_lines.iter().map(|l| l.value))
                }
                Channel::TorqueNm => {
                    include.extend(overlay.guides.torque_lines.iter().map(|l| l.value))
                }
            }
            let range = self.ranges[lane].update(total, &include);
            self.last[lane] = range;

            // Grid and value labels.
            ctx.set_stroke_style_str(GRID);
            ctx.set_fill_style_str(AXIS_TEXT);
            ctx.set_text_align("right");
            ctx.set_text_baseline("middle");
            let step = nice_step(range.width(), 4);
            ctx.begin_path();
            for v in range.ticks(step) {
                let y = range.to_px(v, y0, lane_h).round() + 0.5;
                ctx.move_to(left, y);
                ctx.line_to(left + pw, y);
                let _ = ctx.fill_text(&fmt_value(v, step), left - 6.0 * dpr, y);
            }
            ctx.stroke();
            ctx.stroke_rect(left, y0, pw, lane_h);

            // Technique guides.
            if ch == Channel::AngleDeg {
                for b in overlay.guides.angle_bands {
                    let (ya, yb) = (range.to_px(b.hi, y0, lane_h), range.to_px(b.lo, y0, lane_h));
                    ctx.set_fill_style_str(BAND);
                    ctx.fill_rect(left, ya, pw, yb - ya);
                    guide_label(
                        ctx,
                        b.label,
                        left + pw + 4.0 * dpr,
                        (ya + yb) / 2.0,
                        AXIS_TEXT,
                    );
                }
                if let Some(angle) = overlay.catch_angle_deg {
                    let y = range.to_px(angle, y0, lane_h);
                    self.hline(ctx, left, pw, y, CATCH, true);
                    guide_label(
                        ctx,
                        &format!("catch {angle:.0}°"),
                        left + pw + 4.0 * dpr,
                        y,
                        CATCH,
                    );
                }
            }
            let lines = match ch {
                Channel::AngleDeg => &[][..],
                Channel::VelocityDps => overlay.guides.velocity_lines,
                Channel::TorqueNm => overlay.guides.torque_lines,
            };
            for l in lines {
                let y = range.to_px(l.value, y0, lane_h);
                self.hline(ctx, left, pw, y, GUIDE, true);
                guide_label(ctx, l.label, left + pw + 4.0 * dpr, y, GUIDE);
            }

            // The trace: per column a vertical stroke from max to min, joined to the next.
            ctx.save();
            ctx.begin_path();
            ctx.rect(left, y0, pw, lane_h);
            ctx.clip();
            ctx.set_stroke_style_str(TRACE_COLORS[lane]);
            ctx.set_line_width(1.25 * dpr);
            ctx.begin_path();
            let mut pen_down = false;
            for (c, span) in self.spans.iter().enumerate() {
                let Some(s) = span else {
                    pen_down = false;
                    continue;
                };
                let x = left + (c as f64 + 0.5) * col_w;
                let (y_max, y_min) = (
                    range.to_px(s.max, y0, lane_h),
                    range.to_px(s.min, y0, lane_h),
                );
                if pen_down {
                    ctx.line_to(x, y_max);
                } else {
                    ctx.move_to(x, y_max);
                    pen_down = true;
                }
                ctx.line_to(x, y_min);
            }
            ctx.stroke();
            ctx.restore();

            ctx.set_fill_style_str(AXIS_TEXT);
            ctx.set_text_align("left");
            ctx.set_text_baseline("top");
            let _ = ctx.fill_text(LANE_TITLES[lane], left + 4.0 * dpr, y0 + 3.0 * dpr);
        }
        self.points = finite;

        // Time axis: one label per second, newest at the right.
        let seconds = (cap as f64 / TICKS_PER_S).floor() as i64;
        ctx.set_fill_style_str(AXIS_TEXT);
        ctx.set_text_align("center");
        ctx.set_text_baseline("top");
        let axis_y = top + 3.0 * lane_h + 2.0 * gap + 4.0 * dpr;
        for k in 0..=seconds {
            let x = left + pw * (1.0 - k as f64 * TICKS_PER_S / cap as f64);
            let label = if k == 0 {
                "0 s".to_string()
            } else {
                format!("−{k} s")
            };
            let _ = ctx.fill_text(&label, x, axis_y);
        }

        // Event markers across all lanes.
        if let Some(start) = win.start_tick() {
            let bottom_y = top + 3.0 * lane_h + 2.0 * gap;
            ctx.set_text_align("center");
            ctx.set_text_baseline("bottom");
            let shown: Vec<_> = overlay
                .markers
                .iter()
                .filter(|m| m.tick >= start)
                .filter_map(|m| {
                    let f = (m.tick - start) as f64 / cap as f64;
                    let (color, label) = marker_style(&m.kind);
                    // An upper bound on the 11 px font's advance per character, which
                    // saves asking the canvas to measure each label every frame.
                    let width = label.chars().count() as f64 * 6.5 * dpr;
                    (f <= 1.0).then(|| ((left + f * pw).round() + 0.5, width, color, label))
                })
                .collect();
            let rows = label_rows(
                shown.iter().map(|&(x, width, ..)| (x, width)),
                LABEL_ROWS,
                4.0 * dpr,
            );
            for (&(x, _, color, label), row) in shown.iter().zip(rows) {
                ctx.set_stroke_style_str(color);
                ctx.set_line_width(dpr);
                ctx.begin_path();
                ctx.move_to(x, top);
                ctx.line_to(x, bottom_y);
                ctx.stroke();
                // A label with no free row keeps its line and goes unwritten: labels never
                // overprint one another (a clonus's beats come faster than their words fit).
                if let Some(row) = row {
                    ctx.set_fill_style_str(color);
                    let y = top - 1.0 * dpr - row as f64 * LABEL_ROW_PX * dpr;
                    let _ = ctx.fill_text(label, x, y);
                }
            }
        }
    }

    fn hline(&self, ctx: &Ctx, left: f64, pw: f64, y: f64, color: &str, dashed: bool) {
        ctx.set_stroke_style_str(color);
        if dashed {
            let _ = ctx.set_line_dash(&self.dash);
        }
        ctx.begin_path();
        ctx.move_to(left, y.round() + 0.5);
        ctx.line_to(left + pw, y.round() + 0.5);
        ctx.stroke();
        let _ = ctx.set_line_dash(&self.solid);
    }
}

fn guide_label(ctx: &Ctx, text: &str, x: f64, y: f64, color: &str) {
    ctx.set_fill_style_str(color);
    ctx.set_text_align("left");
    ctx.set_text_baseline("middle");
    let _ = ctx.fill_text(text, x, y);
}

fn dash_pattern(segments: &[f64]) -> JsValue {
    let a = js_sys::Array::new();
    for s in segments {
        a.push(&JsValue::from_f64(*s));
    }
    a.into()
}

/// Rows of event labels above the lanes, and each row's height in CSS pixels.
const LABEL_ROWS: usize = 3;
const LABEL_ROW_PX: f64 = 12.0;

/// The row each label centred at `x` with `width` is written in, so that no two labels of a
/// row come closer than `pad`: the lowest row free at its left edge, or none when all `rows`
/// are taken there. Labels come in order of `x`.
fn label_rows(
    labels: impl IntoIterator<Item = (f64, f64)>,
    rows: usize,
    pad: f64,
) -> Vec<Option<usize>> {
    let mut right_edge = vec![f64::NEG_INFINITY; rows];
    labels
        .into_iter()
        .map(|(x, width)| {
            let (lo, hi) = (x - width / 2.0, x + width / 2.0);
            let row = right_edge.iter().position(|&r| r + pad <= lo)?;
            right_edge[row] = hi;
            Some(row)
        })
        .collect()
}

/// A grid label with as many decimals as the step needs.
fn fmt_value(v: f32, step: f32) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    let v = if v == 0.0 { 0.0 } else { v }; // no "-0"
    format!("{v:.decimals$}")
}

/// Span of the loop plot: the last 3 s, every second sample.
const LOOP_TICKS: usize = 3_000;
const LOOP_STRIDE: usize = 2;

/// The torque–angle loop of the last seconds (hysteresis shows rigidity; a catch shows as
/// a step), drawn with the trace lanes' ranges so the two views agree.
pub fn draw_loop(
    ctx: &Ctx,
    w: f64,
    h: f64,
    dpr: f64,
    win: &TraceWindow,
    ranges: (Range, Range),
    guides: &Guides,
) {
    let (angle, torque) = ranges;
    ctx.set_fill_style_str("#ffffff");
    ctx.fill_rect(0.0, 0.0, w, h);
    let left = 46.0 * dpr;
    let bottom = 30.0 * dpr;
    let top = 10.0 * dpr;
    let right = 10.0 * dpr;
    let pw = (w - left - right).max(1.0);
    let ph = (h - top - bottom).max(1.0);
    let x_of = |a: f32| left + f64::from((a - angle.lo) / angle.width()) * pw;
    ctx.set_font(&format!("{}px system-ui, sans-serif", (11.0 * dpr).round()));
    ctx.set_line_width(dpr);

    for b in guides.angle_bands {
        let (xa, xb) = (x_of(b.lo), x_of(b.hi));
        ctx.set_fill_style_str(BAND);
        ctx.fill_rect(xa, top, xb - xa, ph);
    }
    ctx.set_stroke_style_str(GRID);
    ctx.set_fill_style_str(AXIS_TEXT);
    ctx.begin_path();
    let ystep = nice_step(torque.width(), 4);
    ctx.set_text_align("right");
    ctx.set_text_baseline("middle");
    for v in torque.ticks(ystep) {
        let y = torque.to_px(v, top, ph).round() + 0.5;
        ctx.move_to(left, y);
        ctx.line_to(left + pw, y);
        let _ = ctx.fill_text(&fmt_value(v, ystep), left - 4.0 * dpr, y);
    }
    let xstep = nice_step(angle.width(), 5);
    ctx.set_text_align("center");
    ctx.set_text_baseline("top");
    for v in angle.ticks(xstep) {
        let x = x_of(v).round() + 0.5;
        ctx.move_to(x, top);
        ctx.line_to(x, top + ph);
        let _ = ctx.fill_text(&fmt_value(v, xstep), x, top + ph + 3.0 * dpr);
    }
    ctx.stroke();
    ctx.stroke_rect(left, top, pw, ph);
    for l in guides.torque_lines {
        ctx.set_stroke_style_str(GUIDE);
        ctx.begin_path();
        let y = torque.to_px(l.value, top, ph).round() + 0.5;
        ctx.move_to(left, y);
        ctx.line_to(left + pw, y);
        ctx.stroke();
    }
    ctx.set_fill_style_str(AXIS_TEXT);
    let _ = ctx.fill_text("Angle (°)", left + pw / 2.0, top + ph + 15.0 * dpr);

    ctx.save();
    ctx.begin_path();
    ctx.rect(left, top, pw, ph);
    ctx.clip();
    ctx.set_stroke_style_str(TRACE_COLORS[2]);
    ctx.set_line_width(1.25 * dpr);
    ctx.begin_path();
    let mut first = true;
    let mut newest = None;
    win.for_each_pair(LOOP_TICKS.min(WINDOW_TICKS), LOOP_STRIDE, |a, m| {
        let (x, y) = (x_of(a), torque.to_px(m, top, ph));
        if first {
            ctx.move_to(x, y);
            first = false;
        } else {
            ctx.line_to(x, y);
        }
        newest = Some((x, y));
    });
    ctx.stroke();
    if let Some((x, y)) = newest {
        ctx.set_fill_style_str(TRACE_COLORS[2]);
        ctx.begin_path();
        let _ = ctx.arc(x, y, 3.5 * dpr, 0.0, std::f64::consts::TAU);
        ctx.fill();
    }
    ctx.restore();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_have_the_decimals_their_step_needs() {
        assert_eq!(fmt_value(50.0, 50.0), "50");
        assert_eq!(fmt_value(-0.0, 1.0), "0");
        assert_eq!(fmt_value(0.5, 0.5), "0.5");
        assert_eq!(fmt_value(0.25, 0.05), "0.25");
    }

    #[test]
    fn event_labels_never_overlap_in_a_row() {
        // Clonus beats 15 px apart, each label 22 px wide: they alternate between rows, and
        // when the beats come faster than three rows hold, the extra ones go unwritten.
        for spacing in [15.0, 8.0, 30.0] {
            let labels: Vec<(f64, f64)> = (0..40)
                .map(|i| (100.0 + spacing * i as f64, 22.0))
                .collect();
            let rows = label_rows(labels.iter().copied(), 3, 4.0);
            for r in 0..3 {
                let in_row: Vec<_> = labels
                    .iter()
                    .zip(&rows)
                    .filter(|(_, row)| **row == Some(r))
                    .map(|(l, _)| *l)
                    .collect();
                for w in in_row.windows(2) {
                    assert!(
                        w[1].0 - w[1].1 / 2.0 >= w[0].0 + w[0].1 / 2.0 + 4.0,
                        "{spacing}: {w:?} overlap in row {r}"
                    );
                }
            }
            let written = rows.iter().filter(|r| r.is_some()).count();
            if spacing >= 30.0 {
                assert_eq!(written, 40, "a single row holds them");
                assert!(rows.iter().all(|r| *r == Some(0)));
            } else {
                assert!(written >= 20, "{spacing}: only {written} written");
            }
        }
    }
}
