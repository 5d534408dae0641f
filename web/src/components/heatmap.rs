//! An SVG heat map of a confusion matrix: true label by row, judged label by column, each
//! cell shaded by its share of the row (so a row's shades read as "of the items of this
//! condition, how many were judged so") and its count written in it when it is not empty, a
//! legend of the shades. Its numbers are also a table and a CSV file (`chart.rs`'s helpers).
//! The layout is pure (`cells`, `size`), so its arithmetic is tested without a browser. The
//! SVG keeps its own pixel width and scrolls inside its box on a narrow screen.

use super::chart::{csv_cell, csv_href, fmt};
use leptos::prelude::*;

#[derive(Debug, Clone, PartialEq)]
pub struct HeatData {
    /// The element id of the figure; the table is `{id}-table`, the CSV link `{id}-csv`.
    pub id: String,
    pub title: String,
    /// What the rows are, e.g. "True condition".
    pub row_label: String,
    /// What the columns are, e.g. "Judged condition".
    pub col_label: String,
    /// Each row's key (its cells' `data-row`) and label.
    pub rows: Vec<(String, String)>,
    /// Each column's key (its cells' `data-col`) and label.
    pub cols: Vec<(String, String)>,
    /// `counts[i][j]`: items of row `i` judged column `j`.
    pub counts: Vec<Vec<u64>>,
}

/// The side of a cell, px.
pub const CELL_PX: f64 = 32.0;
/// Room for the row labels, the column labels (turned) and the legend, px.
const LEFT_PX: f64 = 128.0;
const TOP_PX: f64 = 124.0;
/// The last column's turned label reaches past the grid.
const RIGHT_PX: f64 = 72.0;
const LEGEND_PX: f64 = 64.0;
/// The legend's width from the left edge, px.
const LEGEND_W_PX: f64 = 400.0;
/// The shade of a full row share: rgb(31, 95, 153).
const SHADE: (f64, f64, f64) = (31.0, 95.0, 153.0);

/// One cell, placed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    pub row: usize,
    pub col: usize,
    pub x_px: f64,
    pub y_px: f64,
    pub count: u64,
    /// `count` over its row's total, 0 to 100; 0 in an empty row.
    pub row_pct: f64,
}

/// The SVG's width and height, px.
pub fn size(data: &HeatData) -> (f64, f64) {
    (
        (LEFT_PX + CELL_PX * data.cols.len() as f64 + RIGHT_PX).max(LEGEND_W_PX),
        TOP_PX + CELL_PX * data.rows.len() as f64 + LEGEND_PX,
    )
}

/// Every cell of the matrix, row by row (a missing count is 0).
pub fn cells(data: &HeatData) -> Vec<Cell> {
    let mut out = Vec::new();
    for (i, _) in data.rows.iter().enumerate() {
        let row = data.counts.get(i).map(Vec::as_slice).unwrap_or(&[]);
        let total: u64 = row.iter().sum();
        for (j, _) in data.cols.iter().enumerate() {
            let count = row.get(j).copied().unwrap_or(0);
            out.push(Cell {
                row: i,
                col: j,
                x_px: LEFT_PX + CELL_PX * j as f64,
                y_px: TOP_PX + CELL_PX * i as f64,
                count,
                row_pct: if total == 0 {
                    0.0
                } else {
                    100.0 * count as f64 / total as f64
                },
            });
        }
    }
    out
}

/// The fill of a cell with `row_pct`: white at 0, [`SHADE`] at 100.
pub fn fill(row_pct: f64) -> String {
    let f = (row_pct / 100.0).clamp(0.0, 1.0);
    let mix = |c: f64| (255.0 + (c - 255.0) * f).round() as u8;
    format!("rgb({}, {}, {})", mix(SHADE.0), mix(SHADE.1), mix(SHADE.2))
}

/// Dark cells take white text.
fn ink(row_pct: f64) -> &'static str {
    if row_pct > 55.0 { "#fff" } else { "#111" }
}

/// The matrix as CSV rows: true, judged, count, row %.
pub fn csv(data: &HeatData) -> String {
    let mut out = format!(
        "{},{},count,row_pct\n",
        csv_cell(&data.row_label),
        csv_cell(&data.col_label)
    );
    for c in cells(data) {
        out.push_str(&format!(
            "{},{},{},{}\n",
            csv_cell(&data.rows[c.row].1),
            csv_cell(&data.cols[c.col].1),
            c.count,
            fmt(c.row_pct)
        ));
    }
    out
}

fn px(v: f64) -> String {
    format!("{v:.1}")
}

#[component]
pub fn HeatMap(data: HeatData, #[prop(optional)] csv_name: Option<String>) -> impl IntoView {
    let (w, h) = size(&data);
    let id = data.id.clone();
    let csv_name = csv_name.unwrap_or_else(|| format!("{id}.csv"));
    let csv_text = csv(&data);
    let total: u64 = data.counts.iter().flatten().sum();
    let grid_bottom = TOP_PX + CELL_PX * data.rows.len() as f64;
    let grid_right = LEFT_PX + CELL_PX * data.cols.len() as f64;
    let rects = cells(&data)
        .into_iter()
        .map(|c| {
            let (row_key, row_label) = &data.rows[c.row];
            let (col_key, col_label) = &data.cols[c.col];
            let title = format!(
                "{row_label} judged {col_label}: {} ({}% of the row)",
                c.count,
                fmt(c.row_pct)
            );
            view! {
                <g class="cell" data-row=row_key.clone() data-col=col_key.clone()
                    data-count=c.count.to_string() data-row-pct=fmt(c.row_pct)>
                    <title>{title}</title>
                    <rect x=px(c.x_px) y=px(c.y_px) width=px(CELL_PX) height=px(CELL_PX)
                        fill=fill(c.row_pct) stroke="#d8d8d8"/>
                    {(c.count > 0).then(|| view! {
                        <text x=px(c.x_px + CELL_PX / 2.0) y=px(c.y_px + CELL_PX / 2.0 + 4.5)
                            font-size="13" text-anchor="middle" fill=ink(c.row_pct)>{c.count}</text>
                    })}
                </g>
            }
        })
        .collect_view();
    // The diagonal (judged right) outlined, drawn over every cell so no neighbour hides it.
    let diagonal = cells(&data)
        .into_iter()
        .filter(|c| data.rows[c.row].0 == data.cols[c.col].0)
        .map(|c| {
            view! {
                <rect class="diagonal" x=px(c.x_px + 0.75) y=px(c.y_px + 0.75) width=px(CELL_PX - 1.5)
                    height=px(CELL_PX - 1.5) fill="none" stroke="#444" stroke-width="1.5"/>
            }
        })
        .collect_view();
    let row_labels = data
        .rows
        .iter()
        .enumerate()
        .map(|(i, (_, label))| {
            view! {
                <text x=px(LEFT_PX - 6.0) y=px(TOP_PX + CELL_PX * (i as f64 + 0.5) + 4.0)
                    font-size="12" text-anchor="end">{label.clone()}</text>
            }
        })
        .collect_view();
    let col_labels = data
        .cols
        .iter()
        .enumerate()
        .map(|(j, (_, label))| {
            let x = LEFT_PX + CELL_PX * (j as f64 + 0.5);
            let y = TOP_PX - 6.0;
            view! {
                <text x=px(x) y=px(y) font-size="12" text-anchor="start"
                    transform=format!("rotate(-55 {x:.1} {y:.1})")>{label.clone()}</text>
            }
        })
        .collect_view();
    // The legend: five swatches from 0 to 100 % of the row.
    let legend_y = grid_bottom + 30.0;
    let legend = [0.0, 25.0, 50.0, 75.0, 100.0]
        .into_iter()
        .enumerate()
        .map(|(k, pct)| {
            let x = 140.0 + 52.0 * k as f64;
            view! {
                <rect x=px(x) y=px(legend_y - 11.0) width="14" height="14" fill=fill(pct) stroke="#999"/>
                <text x=px(x + 18.0) y=px(legend_y) font-size="12">{format!("{pct}%")}</text>
            }
        })
        .collect_view();
    let head = data
        .cols
        .iter()
        .map(|(_, l)| view! { <th scope="col">{l.clone()}</th> })
        .collect_view();
    let body = data
        .rows
        .iter()
        .enumerate()
        .map(|(i, (key, label))| {
            let tds = data
                .cols
                .iter()
                .enumerate()
                .map(|(j, _)| {
                    let n = data
                        .counts
                        .get(i)
                        .and_then(|r| r.get(j))
                        .copied()
                        .unwrap_or(0);
                    view! { <td class="num">{n}</td> }
                })
                .collect_view();
            view! { <tr data-row=key.clone()><th scope="row">{label.clone()}</th>{tds}</tr> }
        })
        .collect_view();
    view! {
        <figure class="chart heat-map" id=id.clone() data-total=total.to_string() aria-labelledby=format!("{id}-title")>
            <figcaption id=format!("{id}-title")>{data.title.clone()}</figcaption>
            <div class="chart-scroll">
                <svg viewBox=format!("0 0 {w} {h}") width=px(w) height=px(h)
                    style=format!("width: {w:.0}px; height: {h:.0}px; max-width: none") role="img"
                    aria-label=format!("{}: heat map of counts; the numbers are in the table below", data.title)>
                    {col_labels}
                    {row_labels}
                    {rects}
                    {diagonal}
                    <text class="axis-label" x=px((LEFT_PX + grid_right) / 2.0) y="14" font-size="13"
                        text-anchor="middle" font-weight="600">{format!("{} →", data.col_label)}</text>
                    <text class="axis-label" x="8" y="40" font-size="13" font-weight="600">
                        {format!("{} ↓", data.row_label)}
                    </text>
                    <text x="8" y=px(legend_y) font-size="12">"Shade: % of the row"</text>
                    {legend}
                </svg>
            </div>
            <details class="chart-numbers">
            <summary>"The numbers as a table"</summary>
            <div class="table-scroll">
                <table class="chart-table heat-table" id=format!("{id}-table")>
                    <caption>{format!("{} (counts; rows: {}, columns: {})", data.title, data.row_label, data.col_label)}</caption>
                    <thead><tr><th scope="col">{format!("{} \\ {}", data.row_label, data.col_label)}</th>{head}</tr></thead>
                    <tbody>{body}</tbody>
                </table>
            </div>
            </details>
            <a class="csv-link" id=format!("{id}-csv") href=csv_href(&csv_text) download=csv_name>"Download CSV"</a>
        </figure>
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(counts: Vec<Vec<u64>>) -> HeatData {
        let labels = |n: usize| (0..n).map(|i| (format!("k{i}"), format!("L{i}"))).collect();
        HeatData {
            id: "h".into(),
            title: "T".into(),
            row_label: "True".into(),
            col_label: "Judged".into(),
            rows: labels(2),
            cols: labels(3),
            counts,
        }
    }

    #[test]
    fn cells_tile_the_grid_and_shade_by_row_share() {
        let d = data(vec![vec![3, 1, 0], vec![0, 0, 0]]);
        let c = cells(&d);
        assert_eq!(c.len(), 6, "every cell, empty ones too");
        assert_eq!(
            (c[1].x_px - c[0].x_px, c[3].y_px - c[0].y_px),
            (CELL_PX, CELL_PX)
        );
        assert_eq!(
            (c[0].row_pct, c[1].row_pct, c[2].row_pct),
            (75.0, 25.0, 0.0)
        );
        assert!(
            c[3..].iter().all(|c| c.row_pct == 0.0),
            "an empty row: no NaN"
        );
        let (w, h) = size(&d);
        assert!(
            c.iter()
                .all(|c| c.x_px + CELL_PX <= w && c.y_px + CELL_PX <= h)
        );
        // 15 conditions + none/other fit a 820 px screen's card without the page scrolling.
        let wide = HeatData {
            cols: (0..16).map(|i| (i.to_string(), i.to_string())).collect(),
            ..d
        };
        assert!(size(&wide).0 <= 740.0, "{}", size(&wide).0);
        assert_eq!(
            size(&data(vec![])).0,
            LEGEND_W_PX,
            "a small matrix is as wide as its legend"
        );
    }

    #[test]
    fn shades_run_from_white_to_the_full_colour_and_the_csv_has_each_cell() {
        assert_eq!(fill(0.0), "rgb(255, 255, 255)");
        assert_eq!(fill(100.0), "rgb(31, 95, 153)");
        assert_eq!(fill(250.0), fill(100.0));
        let d = data(vec![vec![1, 1, 0]]);
        let text = csv(&d);
        assert_eq!(text.lines().count(), 1 + 6);
        assert!(text.starts_with("\"True\",\"Judged\",count,row_pct\n\"L0\",\"L0\",1,50\n"));
    }
}
