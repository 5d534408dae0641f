//! Reading the results page's charts and the analytics API's reports as the same rows, so a
//! test compares what a person sees with what the API says, cell for cell. Each row is a list
//! of strings, sorted; numbers are written as the page's charts write them ([`fmt`]).

use crate::Browser;
use fantoccini::Locator;
use serde_json::Value;

/// A number as the page's charts write it (`web/src/components/chart.rs`'s `num`).
pub fn fmt(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_owned()
}

fn opt(v: &Value) -> String {
    v.as_f64().map(fmt).unwrap_or_default()
}

/// Every element matching `css`, as the values of `attrs`, sorted.
pub async fn rows_of(b: &Browser, css: &str, attrs: &[&str]) -> anyhow::Result<Vec<Vec<String>>> {
    let mut out = Vec::new();
    for e in b.client.find_all(Locator::Css(css)).await? {
        let mut row = Vec::new();
        for a in attrs {
            row.push(e.attr(a).await?.unwrap_or_default());
        }
        out.push(row);
    }
    out.sort();
    Ok(out)
}

/// The attributes a bar of the bar charts carries.
pub const BAR_ATTRS: [&str; 5] = [
    "data-category",
    "data-series",
    "data-mean",
    "data-sd",
    "data-n",
];

/// The bars of the chart `chart` (a CSS selector): (category, series, mean, sd, n).
pub async fn bars_of(b: &Browser, chart: &str) -> anyhow::Result<Vec<Vec<String>>> {
    rows_of(b, &format!("{chart} g.bar"), &BAR_ATTRS).await
}

/// The cells of an API matrix: (row, column, count), sorted.
pub fn api_cells(m: &Value) -> Vec<Vec<String>> {
    let labels = |k: &str| -> Vec<String> {
        m[k].as_array()
            .into_iter()
            .flatten()
            .filter_map(|v| v.as_str().map(str::to_owned))
            .collect()
    };
    let (rows, cols) = (labels("rows"), labels("columns"));
    let mut out = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        for (j, c) in cols.iter().enumerate() {
            out.push(vec![
                r.clone(),
                c.clone(),
                m["counts"][i][j].as_u64().unwrap_or(u64::MAX).to_string(),
            ]);
        }
    }
    out.sort();
    out
}

/// The clonus chart's bars as `/analytics/clonus` makes them, overall: one per configuration
/// with a mean of attempts to the first sustained clonus.
pub fn api_clonus_bars(report: &Value) -> Vec<Vec<String>> {
    let mut out: Vec<_> = report["configurations"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|c| {
            let s = &c["attempts_to_first_sustained"];
            Some(vec![
                c["configuration"].as_str()?.to_owned(),
                "all".to_owned(),
                fmt(s["mean"].as_f64()?),
                opt(&s["sd"]),
                s["n"].as_u64()?.to_string(),
            ])
        })
        .collect();
    out.sort();
    out
}

/// The clonus chart's bars broken down along `dimension` (`job_title`, …), as the API's
/// breakdown makes them: one per group and configuration.
pub fn api_breakdown_bars(report: &Value, dimension: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for c in report["configurations"].as_array().into_iter().flatten() {
        let cfg = c["configuration"].as_str().unwrap_or_default();
        for b in c["breakdown"].as_array().into_iter().flatten() {
            if b["dimension"] != dimension {
                continue;
            }
            for g in b["groups"].as_array().into_iter().flatten() {
                let s = &g["summary"];
                if let (Some(group), Some(mean), Some(n)) =
                    (g["group"].as_str(), s["mean"].as_f64(), s["n"].as_u64())
                {
                    out.push(vec![
                        group.to_owned(),
                        cfg.to_owned(),
                        fmt(mean),
                        opt(&s["sd"]),
                        n.to_string(),
                    ]);
                }
            }
        }
    }
    out.sort();
    out
}

/// The Likert chart's bars as `/analytics/likert?group_by=parameter_set` makes them: one per
/// item and parameter set.
pub fn api_likert_bars(likert: &Value) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for item in likert["items"].as_array().into_iter().flatten() {
        for g in item["groups"].as_array().into_iter().flatten() {
            out.push(vec![
                item["item"].as_str().unwrap_or_default().to_owned(),
                g["group"]["parameter_set"]
                    .as_str()
                    .unwrap_or_default()
                    .to_owned(),
                fmt(g["mean"].as_f64().unwrap_or(f64::NAN)),
                opt(&g["sd"]),
                g["n"].to_string(),
            ]);
        }
    }
    out.sort();
    out
}

/// The reflex chart's bars as `/analytics/reflex` makes them: per level and overall, pooled
/// and as the mean over participants.
pub fn api_reflex_bars(reflex: &Value) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for l in reflex["levels"].as_array().into_iter().flatten() {
        let level = l["level"].as_str().unwrap_or_default().to_owned();
        if let Some(p) = l["agreement_pct"].as_f64() {
            out.push(vec![
                level.clone(),
                "pooled".into(),
                fmt(p),
                String::new(),
                l["items"].to_string(),
            ]);
        }
        let o = &l["over_participants"];
        if let Some(m) = o["mean"].as_f64() {
            out.push(vec![
                level,
                "participants".into(),
                fmt(m),
                opt(&o["sd"]),
                o["n"].to_string(),
            ]);
        }
    }
    out.sort();
    out
}

/// The attributes a point of the learning curves carries.
pub const POINT_ATTRS: [&str; 4] = ["data-series", "data-x", "data-y", "data-sd"];

/// The learning curves' points as `/analytics/learning-curves` makes them: the cohort's mean
/// accuracy and each trainee's (by pseudonym), session by session.
pub fn api_curve_points(curves: &Value) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for p in curves["cohort"].as_array().into_iter().flatten() {
        let a = &p["accuracy_pct"];
        if let Some(m) = a["mean"].as_f64() {
            out.push(vec![
                "cohort".to_owned(),
                p["session_index"].to_string(),
                fmt(m),
                opt(&a["sd"]),
            ]);
        }
    }
    for t in curves["per_trainee"].as_array().into_iter().flatten() {
        let who = t["participant"].as_str().unwrap_or_default();
        for s in t["sessions"].as_array().into_iter().flatten() {
            if let Some(a) = s["accuracy_pct"].as_f64() {
                out.push(vec![
                    who.to_owned(),
                    s["session_index"].to_string(),
                    fmt(a),
                    String::new(),
                ]);
            }
        }
    }
    out.sort();
    out
}
