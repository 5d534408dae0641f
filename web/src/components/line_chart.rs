//! An SVG line chart: one polyline of points per series over a numeric x axis (e.g. the n-th
//! session), labelled axes with their units, a legend; a point may carry a ±SD whisker. Its
//! numbers are also a table and a CSV file. The layout is pure (`x_px`, `y_px`, `layout`), so
//! its arithmetic is tested without a browser.

use super::chart::{axes_frame, csv_cell, csv_href, fmt, num as px, ticks};
use leptos::prelude::*;

/// One point: x, y and, when it summarises several values, their SD and count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub sd: Option<f64>,
    pub n: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LineSeries {
    /// The value put in each point's `data-series`.
    pub key: String,
    pub label: String,
    /// In x order.
    pub points: Vec<Point>,
    /// Drawn thick (the cohort's mean) rather than thin (one trainee).
    pub emphasised: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LineData {
    /// The element id of the figure; the table is `{id}-table`, the CSV link `{id}-csv`.
    pub id: String,
    pub title: String,
    /// With its unit, e.g. "Session (n-th of the trainee)".
    pub x_label: String,
    /// With its unit, e.g. "Accuracy (% of judged items)".
    pub y_label: String,
    pub y_range: (f64, f64),
    pub series: Vec<LineSeries>,
}

pub const WIDTH_PX: f64 = 760.0;
pub const HEIGHT_PX: f64 = 340.0;
const LEFT_PX: f64 = 70.0;
const RIGHT_PX: f64 = 16.0;
const TOP_PX: f64 = 20.0;
const BOTTOM_PX: f64 = 90.0;
/// Room between the axes and the first and last points, px.
const X_PAD_PX: f64 = 24.0;
const COLOURS: [&str; 6] = [
    "#1f5f99", "#c8551b", "#2e7d4f", "#7b3f98", "#8a6d00", "#555555",
];

/// The x range drawn: from 1 (or the least x) to the greatest x, at least one unit wide.
pub fn x_range(data: &LineData) -> (f64, f64) {
    let xs = data
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.x));
    let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
        (lo.min(x), hi.max(x))
    });
    if !lo.is_finite() {
        return (1.0, 2.0);
    }
    let lo = lo.min(1.0);
    (lo, hi.max(lo + 1.0))
}

/// Where `x` goes across the plot, px.
pub fn x_px(x: f64, (lo, hi): (f64, f64)) -> f64 {
    let f = ((x - lo) / (hi - lo)).clamp(0.0, 1.0);
    LEFT_PX + X_PAD_PX + (WIDTH_PX - LEFT_PX - RIGHT_PX - 2.0 * X_PAD_PX) * f
}

/// Where `y` goes down the plot, px (up is more).
pub fn y_px(y: f64, (lo, hi): (f64, f64)) -> f64 {
    let f = ((y - lo) / (hi - lo)).clamp(0.0, 1.0);
    TOP_PX + (HEIGHT_PX - TOP_PX - BOTTOM_PX) * (1.0 - f)
}

/// Each series' points in px, in the series' order.
pub fn layout(data: &LineData) -> Vec<Vec<(f64, f64)>> {
    let xr = x_range(data);
    data.series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .map(|p| (x_px(p.x, xr), y_px(p.y, data.y_range)))
                .collect()
        })
        .collect()
}

/// The x ticks: every whole number in the range when there are few, else round steps.
pub fn x_ticks((lo, hi): (f64, f64)) -> Vec<f64> {
    if hi - lo <= 12.0 {
        let mut out = Vec::new();
        let mut v = lo.ceil();
        while v <= hi + 1e-9 {
            out.push(v);
            v += 1.0;
        }
        out
    } else {
        ticks(lo, hi)
            .into_iter()
            .filter(|t| *t >= lo - 1e-9 && *t <= hi + 1e-9)
            .collect()
    }
}

/// The chart's numbers as CSV rows: series, x, y, sd, n.
pub fn csv(data: &LineData) -> String {
    let mut out = format!(
        "{},{},{},sd,n\n",
        csv_cell("series"),
        csv_cell(&data.x_label),
        csv_cell(&data.y_label)
    );
    for s in &data.series {
        for p in &s.points {
            out.push_str(&format!(
                "{},{},{},{},{}\n",
                csv_cell(&s.label),
                fmt(p.x),
                fmt(p.y),
                p.sd.map(fmt).unwrap_or_default(),
                p.n
            ));
        }
    }
    out
}

#[component]
pub fn LineChart(data: LineData, #[prop(optional)] csv_name: Option<String>) -> impl IntoView {
    let xr = x_range(&data);
    let yr = data.y_range;
    let placed = layout(&data);
    let id = data.id.clone();
    let csv_name = csv_name.unwrap_or_else(|| format!("{id}.csv"));
    let csv_text = csv(&data);
    let plot_bottom = HEIGHT_PX - BOTTOM_PX;
    let y_ticks = ticks(yr.0, yr.1)
        .into_iter()
        .filter(|t| *t >= yr.0 - 1e-9 && *t <= yr.1 + 1e-9)
        .map(|t| {
            let y = y_px(t, yr);
            view! {
                <g class="tick">
                    <line x1=px(LEFT_PX - 4.0) x2=px(WIDTH_PX - RIGHT_PX) y1=px(y) y2=px(y) stroke="#e2e2e2"/>
                    <text x=px(LEFT_PX - 8.0) y=px(y + 4.0) font-size="12" text-anchor="end">{fmt(t)}</text>
                </g>
            }
        })
        .collect_view();
    let x_ticks = x_ticks(xr)
        .into_iter()
        .map(|t| {
            let x = x_px(t, xr);
            view! {
                <g class="tick">
                    <line x1=px(x) x2=px(x) y1=px(plot_bottom) y2=px(plot_bottom + 4.0) stroke="#333"/>
                    <text x=px(x) y=px(plot_bottom + 18.0) font-size="12" text-anchor="middle">{fmt(t)}</text>
                </g>
            }
        })
        .collect_view();
    let lines = data
        .series
        .iter()
        .zip(&placed)
        .enumerate()
        .map(|(k, (s, pts))| {
            let colour = COLOURS[k % COLOURS.len()];
            let path = pts
                .iter()
                .map(|(x, y)| format!("{x:.1},{y:.1}"))
                .collect::<Vec<_>>()
                .join(" ");
            let (width, dashes) = if s.emphasised { ("3", "none") } else { ("1.5", "6 4") };
            let dots = s
                .points
                .iter()
                .zip(pts)
                .map(|(p, (x, y))| {
                    let whisker = p.sd.map(|sd| {
                        let (lo, hi) = (y_px(p.y - sd, yr), y_px(p.y + sd, yr));
                        view! { <line class="whisker" x1=px(*x) x2=px(*x) y1=px(lo) y2=px(hi) stroke=colour stroke-width="1.5"/> }
                    });
                    let title = format!(
                        "{}: {} {} at {} {}{}",
                        s.label,
                        data.y_label,
                        fmt(p.y),
                        data.x_label,
                        fmt(p.x),
                        p.sd.map(|sd| format!(" (± {}, n = {})", fmt(sd), p.n)).unwrap_or_default()
                    );
                    view! {
                        {whisker}
                        <circle class="point" data-series=s.key.clone() data-x=fmt(p.x) data-y=fmt(p.y)
                            data-sd=p.sd.map(fmt).unwrap_or_default() data-n=p.n.to_string()
                            cx=px(*x) cy=px(*y) r=if s.emphasised { "5" } else { "3.5" } fill=colour>
                            <title>{title}</title>
                        </circle>
                    }
                })
                .collect_view();
            view! {
                <g class="line" data-series=s.key.clone() data-points=s.points.len().to_string()>
                    <polyline points=path fill="none" stroke=colour stroke-width=width stroke-dasharray=dashes/>
                    {dots}
                </g>
            }
        })
        .collect_view();
    let legend = data
        .series
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let x = LEFT_PX + 170.0 * (i % 4) as f64;
            let y = HEIGHT_PX - 30.0 + 16.0 * (i / 4) as f64;
            view! {
                <g class="legend-item">
                    <rect x=px(x) y=px(y - 10.0) width="12" height="12" fill=COLOURS[i % COLOURS.len()]/>
                    <text x=px(x + 16.0) y=px(y) font-size="12">{s.label.clone()}</text>
                </g>
            }
        })
        .collect_view();
    let rows = data
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(move |p| (s, *p)))
        .map(|(s, p)| {
            view! {
                <tr data-series=s.key.clone() data-x=fmt(p.x)>
                    <th scope="row">{s.label.clone()}</th>
                    <td class="num">{fmt(p.x)}</td>
                    <td class="num">{fmt(p.y)}</td>
                    <td class="num">{p.sd.map(fmt).unwrap_or_else(|| "—".into())}</td>
                    <td class="num">{p.n}</td>
                </tr>
            }
        })
        .collect_view();
    view! {
        <figure class="chart" id=id.clone() aria-labelledby=format!("{id}-title")>
            <figcaption id=format!("{id}-title")>{data.title.clone()}</figcaption>
            <svg viewBox=format!("0 0 {WIDTH_PX} {HEIGHT_PX}") width="100%" role="img"
                aria-label=format!("{}: line chart; the numbers are in the table below", data.title)>
                {y_ticks}
                {x_ticks}
                {lines}
                {axes_frame((LEFT_PX, WIDTH_PX - RIGHT_PX, TOP_PX, plot_bottom), data.x_label.clone(), data.y_label.clone())}
                {legend}
            </svg>
            <table class="chart-table" id=format!("{id}-table")>
                <caption>{data.title.clone()}</caption>
                <thead><tr>
                    <th scope="col">"Series"</th>
                    <th scope="col">{data.x_label.clone()}</th>
                    <th scope="col">{data.y_label.clone()}</th>
                    <th scope="col">"SD"</th>
                    <th scope="col">"n"</th>
                </tr></thead>
                <tbody>{rows}</tbody>
            </table>
            <a class="csv-link" id=format!("{id}-csv") href=csv_href(&csv_text) download=csv_name>"Download CSV"</a>
        </figure>
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(x: f64, y: f64) -> Point {
        Point {
            x,
            y,
            sd: None,
            n: 1,
        }
    }

    fn data(points: Vec<Point>) -> LineData {
        LineData {
            id: "l".into(),
            title: "T".into(),
            x_label: "Session (n-th)".into(),
            y_label: "Accuracy (%)".into(),
            y_range: (0.0, 100.0),
            series: vec![LineSeries {
                key: "cohort".into(),
                label: "Cohort".into(),
                points,
                emphasised: true,
            }],
        }
    }

    #[test]
    fn points_span_the_plot_from_the_first_session_to_the_last() {
        let d = data(vec![point(1.0, 0.0), point(2.0, 50.0), point(3.0, 100.0)]);
        assert_eq!(x_range(&d), (1.0, 3.0));
        let p = &layout(&d)[0];
        assert_eq!(
            p[0],
            (LEFT_PX + X_PAD_PX, HEIGHT_PX - BOTTOM_PX),
            "1st session, 0 %: bottom left"
        );
        assert_eq!(
            p[2],
            (WIDTH_PX - RIGHT_PX - X_PAD_PX, TOP_PX),
            "last session, 100 %: top right"
        );
        assert!((p[1].0 - (LEFT_PX + WIDTH_PX - RIGHT_PX) / 2.0).abs() < 1e-9);
        assert!((p[1].1 - (TOP_PX + HEIGHT_PX - BOTTOM_PX) / 2.0).abs() < 1e-9);
        assert_eq!(x_ticks((1.0, 3.0)), vec![1.0, 2.0, 3.0], "whole sessions");
    }

    #[test]
    fn one_session_or_none_still_has_an_axis_and_the_csv_has_each_point() {
        assert_eq!(x_range(&data(vec![point(1.0, 40.0)])), (1.0, 2.0));
        assert_eq!(x_range(&data(vec![])), (1.0, 2.0));
        let many = x_ticks((1.0, 40.0));
        assert!(
            many.len() <= 8 && many.iter().all(|t| (1.0..=40.0).contains(t)),
            "{many:?}"
        );
        let mut d = data(vec![point(1.0, 40.0)]);
        d.series[0].points[0].sd = Some(5.0);
        assert_eq!(
            csv(&d),
            "\"series\",\"Session (n-th)\",\"Accuracy (%)\",sd,n\n\"Cohort\",1,40,5,1\n"
        );
    }
}
