//! An SVG bar chart of means with ±SD whiskers, grouped by category, with labelled axes, an
//! optional reference line (the Likert scale's "about right") and a mark over a category (a
//! test that rejects). Its numbers are also a table (for screen readers and for copying) and a
//! CSV file. The layout is pure (`layout`), so its arithmetic is tested without a browser.

use leptos::prelude::*;

/// One bar: a mean, its SD, and how many values it summarises.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bar {
    pub mean: f64,
    pub sd: Option<f64>,
    pub n: u64,
}

/// A series (one colour) with one value per category; `None` where it has no data.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// The value put in each bar's `data-series`.
    pub key: String,
    pub label: String,
    pub bars: Vec<Option<Bar>>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ChartData {
    /// The element id of the figure; the table is `{id}-table`, the CSV link `{id}-csv`.
    pub id: String,
    pub title: String,
    pub x_label: String,
    /// With its unit, e.g. "Attempts to first sustained clonus (count)".
    pub y_label: String,
    /// The values put in each bar's `data-category`, and their labels on the x axis.
    pub categories: Vec<(String, String)>,
    pub series: Vec<Series>,
    /// The y axis' range; `None` for 0 to a round number above the tallest whisker.
    pub y_range: Option<(f64, f64)>,
    pub reference: Option<(f64, String)>,
    /// Categories (by index) to mark with a star, and the mark's title.
    pub marks: Vec<(usize, String)>,
}

pub const WIDTH: f64 = 760.0;
pub const HEIGHT: f64 = 360.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 16.0;
const TOP: f64 = 28.0;
const BOTTOM: f64 = 74.0;
const COLOURS: [&str; 6] = [
    "#1f5f99", "#c8551b", "#2e7d4f", "#7b3f98", "#8a6d00", "#555555",
];

/// Round tick values from `lo` to at least `hi`: steps of 1, 2 or 5 × 10ⁿ, about 5 of them.
pub fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-9);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * mag);
    let mut out = Vec::new();
    let mut v = (lo / step).floor() * step;
    while v < hi + step * 0.999 && out.len() < 20 {
        out.push((v / step).round() * step);
        if v >= hi - 1e-9 {
            break;
        }
        v += step;
    }
    out
}

/// The y range drawn: the chart's own, or 0 to the top tick above every mean + SD.
pub fn y_range(data: &ChartData) -> (f64, f64) {
    if let Some(r) = data.y_range {
        return r;
    }
    let top = data
        .series
        .iter()
        .flat_map(|s| s.bars.iter().flatten())
        .map(|b| b.mean + b.sd.unwrap_or(0.0))
        .chain(data.reference.iter().map(|r| r.0))
        .fold(1.0_f64, f64::max);
    let t = ticks(0.0, top);
    (0.0, t.last().copied().unwrap_or(top).max(top))
}

/// Where one bar goes, in the SVG's coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placed {
    pub category: usize,
    pub series: usize,
    pub x: f64,
    pub width: f64,
    pub y_mean: f64,
    /// The whisker's ends (mean ± SD, clamped to the axis).
    pub y_lo: f64,
    pub y_hi: f64,
    pub bar: Bar,
}

pub fn y_of(v: f64, (lo, hi): (f64, f64)) -> f64 {
    let plot_h = HEIGHT - TOP - BOTTOM;
    let f = ((v - lo) / (hi - lo)).clamp(0.0, 1.0);
    TOP + plot_h * (1.0 - f)
}

/// The centre of category `i` of `n` on the x axis, and the width each category has.
pub fn category_x(i: usize, n: usize) -> (f64, f64) {
    let plot_w = WIDTH - LEFT - RIGHT;
    let band = plot_w / n.max(1) as f64;
    (LEFT + band * (i as f64 + 0.5), band)
}

/// Every bar with data, placed.
pub fn layout(data: &ChartData) -> Vec<Placed> {
    let range = y_range(data);
    let n_series = data.series.len().max(1);
    let mut out = Vec::new();
    for (ci, _) in data.categories.iter().enumerate() {
        let (cx, band) = category_x(ci, data.categories.len());
        let width = (band * 0.8 / n_series as f64).min(60.0);
        let start = cx - width * n_series as f64 / 2.0;
        for (si, s) in data.series.iter().enumerate() {
            let Some(bar) = s.bars.get(ci).copied().flatten() else {
                continue;
            };
            let sd = bar.sd.unwrap_or(0.0);
            out.push(Placed {
                category: ci,
                series: si,
                x: start + width * si as f64,
                width,
                y_mean: y_of(bar.mean, range),
                y_lo: y_of(bar.mean - sd, range),
                y_hi: y_of(bar.mean + sd, range),
                bar,
            });
        }
    }
    out
}

/// A category's label cut to the width its band has (about 7 px a character at 12 px); the
/// whole label is the text's title and in the table.
pub fn fit_label(label: &str, band: f64) -> String {
    let room = ((band / 7.0).floor() as usize).max(3);
    if label.chars().count() <= room {
        label.to_owned()
    } else {
        label.chars().take(room - 1).chain(['…']).collect()
    }
}

/// An SVG coordinate, to a tenth of a pixel.
pub(crate) fn num(v: f64) -> String {
    format!("{v:.1}")
}

/// The frame every chart here draws: the y axis at `left`, the x axis at `bottom` from `left`
/// to `right`, and their labels (the y label turned, centred on the plot's height).
pub(crate) fn axes_frame(
    (left, right, top, bottom): (f64, f64, f64, f64),
    x_label: String,
    y_label: String,
) -> impl IntoView {
    let y_mid = (top + bottom) / 2.0;
    view! {
        <line x1=num(left) x2=num(left) y1=num(top) y2=num(bottom) stroke="#333"/>
        <line x1=num(left) x2=num(right) y1=num(bottom) y2=num(bottom) stroke="#333"/>
        <text class="axis-label" x=num((left + right) / 2.0) y=num(bottom + 38.0)
            font-size="13" text-anchor="middle">{x_label}</text>
        <text class="axis-label" x="16" y=num(y_mid) font-size="13" text-anchor="middle"
            transform=format!("rotate(-90 16 {y_mid:.1})")>{y_label}</text>
    }
}

/// A number as the table and the CSV show it: up to 3 decimals, no trailing zeros.
pub fn fmt(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

fn opt(v: Option<f64>) -> String {
    v.map(fmt).unwrap_or_else(|| "—".into())
}

/// One CSV cell of text, quoted; a cell a spreadsheet would read as a formula is written as
/// text.
pub fn csv_cell(s: &str) -> String {
    let s = if s.starts_with(['=', '+', '-', '@', '\t', '\r']) && s.parse::<f64>().is_err() {
        format!("'{s}")
    } else {
        s.to_owned()
    };
    format!("\"{}\"", s.replace('"', "\"\""))
}

/// The chart's numbers as CSV rows: category, series, n, mean, sd.
pub fn csv(data: &ChartData) -> String {
    let quote = |s: &str| csv_cell(s);
    let mut out = format!("{},{},n,mean,sd\n", quote(&data.x_label), quote("series"));
    for (ci, (_, label)) in data.categories.iter().enumerate() {
        for s in &data.series {
            if let Some(b) = s.bars.get(ci).copied().flatten() {
                out.push_str(&format!(
                    "{},{},{},{},{}\n",
                    quote(label),
                    quote(&s.label),
                    b.n,
                    fmt(b.mean),
                    b.sd.map(fmt).unwrap_or_default()
                ));
            }
        }
    }
    out
}

/// A `data:` URL of `text`, for a download link.
pub fn csv_href(text: &str) -> String {
    format!(
        "data:text/csv;charset=utf-8,{}",
        protocol::api::encode_component(text)
    )
}

#[component]
pub fn BarChart(data: ChartData, #[prop(optional)] csv_name: Option<String>) -> impl IntoView {
    let range = y_range(&data);
    let placed = layout(&data);
    let plot_bottom = HEIGHT - BOTTOM;
    let csv_text = csv(&data);
    let csv_name = csv_name.unwrap_or_else(|| format!("{}.csv", data.id));
    let id = data.id.clone();
    let y_ticks = ticks(range.0, range.1)
        .into_iter()
        .filter(|t| *t >= range.0 - 1e-9 && *t <= range.1 + 1e-9)
        .map(|t| {
            let y = y_of(t, range);
            view! {
                <g class="tick">
                    <line x1=num(LEFT - 4.0) x2=num(WIDTH - RIGHT) y1=num(y) y2=num(y) stroke="#e2e2e2"/>
                    <text x=num(LEFT - 8.0) y=num(y + 4.0) font-size="12" text-anchor="end">{fmt(t)}</text>
                </g>
            }
        })
        .collect_view();
    let n_cat = data.categories.len();
    let x_labels = data
        .categories
        .iter()
        .enumerate()
        .map(|(i, (_, label))| {
            let (cx, band) = category_x(i, n_cat);
            view! {
                <text x=num(cx) y=num(plot_bottom + 18.0) font-size="12" text-anchor="middle">
                    <title>{label.clone()}</title>
                    {fit_label(label, band)}
                </text>
            }
        })
        .collect_view();
    let bars = placed
        .iter()
        .map(|p| {
            let s = &data.series[p.series];
            let (cat_key, cat_label) = &data.categories[p.category];
            let colour = COLOURS[p.series % COLOURS.len()];
            let mid = p.x + p.width / 2.0;
            let title = format!(
                "{cat_label} · {}: mean {} ± {} (n = {})",
                s.label,
                fmt(p.bar.mean),
                opt(p.bar.sd),
                p.bar.n
            );
            view! {
                <g class="bar" data-category=cat_key.clone() data-series=s.key.clone()
                    data-mean=fmt(p.bar.mean) data-sd=p.bar.sd.map(fmt).unwrap_or_default()
                    data-n=p.bar.n.to_string()>
                    <title>{title}</title>
                    <rect x=num(p.x + 1.0) y=num(p.y_mean) width=num((p.width - 2.0).max(1.0))
                        height=num((plot_bottom - p.y_mean).max(0.0)) fill=colour/>
                    {p.bar.sd.map(|_| view! {
                        <g class="whisker" stroke="#222" stroke-width="1.5">
                            <line x1=num(mid) x2=num(mid) y1=num(p.y_lo) y2=num(p.y_hi)/>
                            <line x1=num(mid - 6.0) x2=num(mid + 6.0) y1=num(p.y_lo) y2=num(p.y_lo)/>
                            <line x1=num(mid - 6.0) x2=num(mid + 6.0) y1=num(p.y_hi) y2=num(p.y_hi)/>
                        </g>
                    })}
                    <text x=num(mid) y=num(p.y_hi.min(p.y_mean) - 4.0) font-size="11" text-anchor="middle">
                        {fmt(p.bar.mean)}
                    </text>
                </g>
            }
        })
        .collect_view();
    let reference = data.reference.clone().map(|(v, label)| {
        let y = y_of(v, range);
        view! {
            <g class="reference" data-value=fmt(v)>
                <line x1=num(LEFT) x2=num(WIDTH - RIGHT) y1=num(y) y2=num(y) stroke="#b00020" stroke-dasharray="6 4" stroke-width="1.5"/>
                <text x=num(WIDTH - RIGHT - 4.0) y=num(y - 5.0) font-size="12" text-anchor="end" fill="#b00020">{label}</text>
            </g>
        }
    });
    let marks = data
        .marks
        .iter()
        .map(|(ci, title)| {
            let (cx, _) = category_x(*ci, n_cat);
            let key = data.categories.get(*ci).map(|c| c.0.clone()).unwrap_or_default();
            view! {
                <text class="reject-mark" data-category=key x=num(cx) y=num(TOP - 8.0) font-size="18"
                    text-anchor="middle" font-weight="bold"><title>{title.clone()}</title>"*"</text>
            }
        })
        .collect_view();
    let legend = data
        .series
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let x = LEFT + 150.0 * (i % 4) as f64;
            let y = HEIGHT - 22.0 + 16.0 * (i / 4) as f64;
            view! {
                <g class="legend-item">
                    <rect x=num(x) y=num(y - 10.0) width="12" height="12" fill=COLOURS[i % COLOURS.len()]/>
                    <text x=num(x + 16.0) y=num(y) font-size="12">{s.label.clone()}</text>
                </g>
            }
        })
        .collect_view();
    let table_rows = data
        .categories
        .iter()
        .enumerate()
        .flat_map(|(ci, (_, label))| data.series.iter().map(move |s| (ci, label.clone(), s)))
        .map(|(ci, label, s)| {
            let b = s.bars.get(ci).copied().flatten();
            view! {
                <tr data-category=data.categories[ci].0.clone() data-series=s.key.clone()>
                    <th scope="row">{label}</th>
                    <td>{s.label.clone()}</td>
                    <td class="num">{b.map(|b| b.n.to_string()).unwrap_or_else(|| "0".into())}</td>
                    <td class="num">{opt(b.map(|b| b.mean))}</td>
                    <td class="num">{opt(b.and_then(|b| b.sd))}</td>
                </tr>
            }
        })
        .collect_view();
    view! {
        <figure class="chart" id=id.clone() aria-labelledby=format!("{id}-title")>
            <figcaption id=format!("{id}-title")>{data.title.clone()}</figcaption>
            <svg viewBox=format!("0 0 {WIDTH} {HEIGHT}") width="100%" role="img"
                aria-label=format!("{}: bar chart of means with ±SD whiskers; the numbers are in the table below", data.title)>
                {y_ticks}
                {bars}
                {reference}
                {marks}
                {x_labels}
                {axes_frame((LEFT, WIDTH - RIGHT, TOP, plot_bottom), data.x_label.clone(), data.y_label.clone())}
                {legend}
            </svg>
            <table class="chart-table" id=format!("{id}-table")>
                <caption>{data.title.clone()}</caption>
                <thead><tr>
                    <th scope="col">{data.x_label.clone()}</th>
                    <th scope="col">"Series"</th>
                    <th scope="col">"n"</th>
                    <th scope="col">"Mean"</th>
                    <th scope="col">"SD"</th>
                </tr></thead>
                <tbody>{table_rows}</tbody>
            </table>
            <a class="csv-link" id=format!("{id}-csv") href=csv_href(&csv_text) download=csv_name>"Download CSV"</a>
        </figure>
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(bars: Vec<Option<Bar>>) -> ChartData {
        ChartData {
            id: "c".into(),
            title: "T".into(),
            x_label: "Configuration".into(),
            y_label: "Attempts (count)".into(),
            categories: vec![
                ("seated".into(), "Seated".into()),
                ("supine".into(), "Supine".into()),
            ],
            series: vec![Series {
                key: "all".into(),
                label: "All".into(),
                bars,
            }],
            y_range: None,
            reference: None,
            marks: vec![],
        }
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 5.0), vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(ticks(0.0, 7.3), vec![0.0, 2.0, 4.0, 6.0, 8.0]);
        assert_eq!(ticks(1.0, 5.0), vec![1.0, 2.0, 3.0, 4.0, 5.0]);
        let t = ticks(0.0, 0.3);
        assert!(t.last().copied().unwrap() >= 0.3, "{t:?}");
    }

    #[test]
    fn bars_stand_on_the_axis_with_whiskers_at_mean_plus_minus_sd() {
        let d = data(vec![
            Some(Bar {
                mean: 3.0,
                sd: Some(1.0),
                n: 4,
            }),
            None,
        ]);
        assert_eq!(y_range(&d), (0.0, 4.0));
        let p = layout(&d);
        assert_eq!(p.len(), 1, "no bar where there is no data");
        let bottom = HEIGHT - BOTTOM;
        assert!((p[0].y_mean - y_of(3.0, (0.0, 4.0))).abs() < 1e-9);
        assert!(
            (p[0].y_hi - TOP).abs() < 1e-9,
            "mean + SD is the top of the axis"
        );
        assert!(p[0].y_lo < bottom && p[0].y_lo > p[0].y_mean);
        assert!(p[0].x + p[0].width <= category_x(0, 2).0 + category_x(0, 2).1 / 2.0);
    }

    #[test]
    fn the_csv_holds_each_bar_and_neutralises_formulas() {
        let mut d = data(vec![
            Some(Bar {
                mean: 2.5,
                sd: None,
                n: 1,
            }),
            None,
        ]);
        d.categories[0].1 = "=cmd".into();
        assert_eq!(
            csv(&d),
            "\"Configuration\",\"series\",n,mean,sd\n\"'=cmd\",\"All\",1,2.5,\n"
        );
        assert_eq!(fmt(0.1234), "0.123");
        assert_eq!(fmt(2.0), "2");
        assert_eq!(fit_label("seated", 300.0), "seated");
        assert_eq!(fit_label("df-velocity-threshold", 70.0), "df-veloci…");
    }
}
