//! A study's recording datasets (pvrm, issue 20), on `/research` under the chosen study: a
//! zip of the recording directory uploads with progress, its analysis's progress is polled,
//! and once done the per-MAS-level table (beside the research's values), the trials with
//! their decisions, a per-trial plot (angle, velocity, torque, EMG envelope on one time axis,
//! catch and release marked) and the button that makes a parameter set from it.

use crate::api;
use crate::api::ApiError;
use crate::api::upload::{self, Sent};
use crate::components::errors_fallback;
use leptos::prelude::*;
use leptos::task::spawn_local;
use protocol::api::{
    CreateDatasetParameterSet, DatasetLevelRow, DatasetResult, DatasetStatus, DatasetSummary,
    DatasetTrialRow, DatasetTrialSeries, DatasetView, MeanSd, ParameterSetView,
    dataset_parameter_set_path, dataset_path, dataset_series_path, encode_component,
    study_datasets_path,
};
use std::time::Duration;
use wasm_bindgen::JsCast;

/// How often a running analysis is polled.
const POLL: Duration = Duration::from_secs(1);

#[component]
pub fn StudyDatasets(study_id: i64) -> impl IntoView {
    let reload = RwSignal::new(0u32);
    let list = LocalResource::new(move || {
        reload.track();
        api::get::<Vec<DatasetSummary>>(study_datasets_path(study_id))
    });
    let chosen = RwSignal::new(None::<i64>);
    view! {
        <Upload study_id on_uploaded=move |d: DatasetSummary| {
            chosen.set(Some(d.id));
            reload.update(|n| *n += 1);
        }/>
        <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading datasets…"</p> }>
            <ErrorBoundary fallback=errors_fallback>
                {move || list.get().map(|r| r.map(|list| {
                    if list.is_empty() {
                        return view! { <p class="muted" id="no-datasets">"No dataset uploaded yet."</p> }.into_any();
                    }
                    view! {
                        <ul class="dataset-list" id="dataset-list">
                            {list.into_iter().map(|d| {
                                let id = d.id;
                                view! {
                                    <li data-dataset=id.to_string() data-status=d.status.as_str()>
                                        <button type="button" class="link" on:click=move |_| chosen.set(Some(id))>
                                            {format!("#{} · {} · {} · {}", d.id, d.file_name, size_text(d.size_bytes), d.status.as_str())}
                                        </button>
                                    </li>
                                }
                            }).collect_view()}
                        </ul>
                    }.into_any()
                }))}
            </ErrorBoundary>
        </Suspense>
        {move || chosen.get().map(|id| view! { <DatasetDetail id on_final=move || reload.update(|n| *n += 1)/> })}
    }
}

fn size_text(bytes: i64) -> String {
    let b = bytes.max(0) as f64;
    match bytes {
        b2 if b2 >= 1 << 20 => format!("{:.1} MB", b / (1u64 << 20) as f64),
        b2 if b2 >= 1 << 10 => format!("{:.1} kB", b / (1u64 << 10) as f64),
        _ => format!("{bytes} B"),
    }
}

/// The file picker and the upload's progress.
#[component]
fn Upload(study_id: i64, on_uploaded: impl Fn(DatasetSummary) + Copy + 'static) -> impl IntoView {
    let sent = RwSignal::new(None::<Sent>);
    let busy = RwSignal::new(false);
    let error = RwSignal::new(None::<ApiError>);
    let input = NodeRef::<leptos::html::Input>::new();
    let start = move |_| {
        if busy.get_untracked() {
            return;
        }
        let file = input
            .get_untracked()
            .and_then(|i| i.files())
            .and_then(|f| f.get(0));
        let Some(file) = file else {
            error.set(Some(ApiError::local(
                "invalid_field",
                "Choose a zip of the recording directory first.",
                Some("file"),
            )));
            return;
        };
        busy.set(true);
        error.set(None);
        sent.set(Some(Sent {
            bytes: 0,
            total: file.size() as u64,
        }));
        let path = format!(
            "{}?file_name={}",
            study_datasets_path(study_id),
            encode_component(&file.name())
        );
        spawn_local(async move {
            let blob: &web_sys::Blob = file.unchecked_ref();
            let result =
                upload::post_file::<DatasetSummary>(&path, "application/zip", blob, move |s| {
                    sent.try_set(Some(s));
                })
                .await;
            busy.try_set(false);
            match result {
                Ok(d) => on_uploaded(d),
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    view! {
        <div class="row" id="dataset-upload">
            <div>
                <label for="dataset-file">"Dataset (zip of the recording directory)"</label>
                <input id="dataset-file" type="file" accept=".zip,application/zip" node_ref=input/>
            </div>
            <button type="button" id="dataset-upload-start" disabled=move || busy.get() on:click=start>
                {move || if busy.get() { "Uploading…" } else { "Upload and analyse" }}
            </button>
        </div>
        {move || sent.get().map(|s| view! {
            <p class="export-status">
                <progress id="dataset-upload-progress" max=s.total.max(1) value=s.bytes.min(s.total.max(1))
                    aria-label="Upload: bytes sent"/>
                <span role="status" id="dataset-upload-bytes">
                    {format!("{} of {}", size_text(s.bytes as i64), size_text(s.total as i64))}
                </span>
            </p>
        })}
        <div id="dataset-upload-error">
            <ErrorBoundary fallback=errors_fallback>
                {move || error.get().map(Err::<(), _>)}
            </ErrorBoundary>
        </div>
    }
}

/// One dataset: polled until its analysis ends, then its tables.
#[component]
fn DatasetDetail(id: i64, on_final: impl Fn() + Copy + 'static) -> impl IntoView {
    let view_ = RwSignal::new(None::<DatasetView>);
    let error = RwSignal::new(None::<ApiError>);
    let alive = StoredValue::new(true);
    // The poll ends when the panel goes (another dataset chosen, the page left).
    on_cleanup(move || {
        alive.try_set_value(false);
    });
    spawn_local(async move {
        loop {
            match api::get::<DatasetView>(dataset_path(id)).await {
                Ok(v) => {
                    let done = v.dataset.status.is_final();
                    view_.try_set(Some(v));
                    if done {
                        on_final();
                        break;
                    }
                }
                Err(e) => {
                    error.try_set(Some(e));
                    break;
                }
            }
            if !alive.try_get_value().unwrap_or(false) {
                break;
            }
            crate::time::sleep(POLL).await;
        }
    });
    view! {
        <div class="card" id="dataset-detail" data-dataset=id.to_string()
            data-status=move || view_.with(|v| v.as_ref().map(|v| v.dataset.status.as_str()))>
            <ErrorBoundary fallback=errors_fallback>
                {move || error.get().map(Err::<(), _>)}
            </ErrorBoundary>
            {move || view_.get().map(|v| {
                let d = v.dataset.clone();
                view! {
                    <h3>{format!("Dataset #{} · {}", d.id, d.file_name)}</h3>
                    <p class="muted">{format!("sha256 {} · {}", d.dataset_sha256, size_text(d.size_bytes))}</p>
                    <p>
                        <progress id="dataset-analysis-progress" max=d.progress_total.max(1)
                            value=d.progress_done.min(d.progress_total.max(1)) aria-label="Analysis: subjects done"/>
                        <span role="status" id="dataset-analysis-status">
                            {format!("{} · {} of {} subjects", d.status.as_str(), d.progress_done, d.progress_total)}
                        </span>
                    </p>
                    {d.error.clone().map(|e| view! { <p class="error" id="dataset-failure">{e}</p> })}
                    {match (d.status, v.result) {
                        (DatasetStatus::Done, Some(r)) => view! { <DatasetResultView id=d.id result=r/> }.into_any(),
                        _ => ().into_any(),
                    }}
                }
            })}
        </div>
    }
}

fn num(x: Option<f64>, decimals: usize) -> String {
    x.map_or_else(|| "–".into(), |x| format!("{x:.decimals$}"))
}

/// "77.5 ± 5.0", "77.5" without an SD, "–" without a mean.
fn mean_sd_text(m: Option<&MeanSd>, decimals: usize) -> String {
    match m.map(|m| (m.mean, m.sd)) {
        Some((Some(mean), Some(sd))) => format!("{mean:.decimals$} ± {sd:.decimals$}"),
        Some((Some(mean), None)) => format!("{mean:.decimals$}"),
        _ => "–".into(),
    }
}

#[component]
fn DatasetResultView(id: i64, result: DatasetResult) -> impl IntoView {
    let plotted = RwSignal::new(None::<usize>);
    let levels = result.levels.clone();
    let trials = result.trials.clone();
    let first = trials
        .iter()
        .find(|t| t.included && t.has_series)
        .map(|t| t.n);
    plotted.set(first);
    view! {
        <h4>"Per MAS level (mean ± SD over subjects), beside “" {crate::pages::RESEARCH_TITLE} "” (§4.2B)"</h4>
        <LevelTable levels/>
        <CreateSet id/>
        <h4>"Trials"</h4>
        <TrialTable trials plotted/>
        {move || plotted.get().map(|n| view! { <TrialPlot id n/> })}
    }
}

#[component]
fn LevelTable(levels: Vec<DatasetLevelRow>) -> impl IntoView {
    view! {
        <table id="dataset-levels">
            <thead>
                <tr>
                    <th>"MAS"</th><th>"n subjects / trials"</th>
                    <th>"Catch angle (°)"</th><th>"Research"</th>
                    <th>"H (Nm/(rad/s))"</th><th>"Research"</th>
                    <th>"Q"</th><th>"Research"</th>
                </tr>
            </thead>
            <tbody>
                {levels.into_iter().map(|l| view! {
                    <tr data-mas=l.mas.to_string()>
                        <td>{l.mas}</td>
                        <td>{format!("{} / {}", l.n_subjects, l.n_trials)}</td>
                        <td class="ours">{mean_sd_text(Some(&l.catch_angle_deg), 1)}</td>
                        <td class="research">{mean_sd_text(l.research_catch_angle_deg.as_ref(), 1)}</td>
                        <td class="ours">{mean_sd_text(Some(&l.h_nm_per_rad_s), 2)}</td>
                        <td class="research">{mean_sd_text(l.research_h.as_ref(), 2)}</td>
                        <td class="ours">{mean_sd_text(Some(&l.q), 3)}</td>
                        <td class="research">{mean_sd_text(l.research_q.as_ref(), 3)}</td>
                    </tr>
                }).collect_view()}
            </tbody>
        </table>
    }
}

#[component]
fn TrialTable(trials: Vec<DatasetTrialRow>, plotted: RwSignal<Option<usize>>) -> impl IntoView {
    view! {
        <table id="dataset-trials">
            <thead>
                <tr>
                    <th>"Subject"</th><th>"Trial"</th><th>"Muscle"</th><th>"MAS"</th>
                    <th>"Peak velocity (°/s)"</th><th>"Catch angle (°)"</th><th>"H"</th><th>"Q"</th>
                    <th>"Decision"</th><th></th>
                </tr>
            </thead>
            <tbody>
                {trials.into_iter().map(|t| {
                    let n = t.n;
                    let decision = match (&t.rule, &t.reason) {
                        _ if t.included => "included".to_string(),
                        (Some(rule), Some(reason)) => format!("dropped: {rule} ({reason})"),
                        (Some(rule), None) => format!("dropped: {rule}"),
                        _ => "dropped".into(),
                    };
                    view! {
                        <tr data-n=n.to_string() data-included=t.included.to_string()>
                            <td>{t.subject.clone()}</td>
                            <td>{t.trial.clone()}</td>
                            <td>{t.muscle.clone().unwrap_or_else(|| "–".into())}</td>
                            <td>{t.mas.map_or_else(|| "–".into(), |m| m.to_string())}</td>
                            <td>{num(t.peak_velocity_dps, 0)}</td>
                            <td>{num(t.catch_angle_deg, 1)}</td>
                            <td>{num(t.h_nm_per_rad_s, 2)}</td>
                            <td>{num(t.q, 3)}</td>
                            <td>{decision}</td>
                            <td>
                                {t.has_series.then(|| view! {
                                    <button type="button" class="secondary" on:click=move |_| plotted.set(Some(n))>"Plot"</button>
                                })}
                            </td>
                        </tr>
                    }
                }).collect_view()}
            </tbody>
        </table>
    }
}

/// The button (and name field) that makes the next version of a parameter set from the
/// dataset; instructors then find it in a device's parameter-set list.
#[component]
fn CreateSet(id: i64) -> impl IntoView {
    let name = RwSignal::new(format!("pvrm-dataset-{id}"));
    let busy = RwSignal::new(false);
    let outcome = RwSignal::new(None::<Result<ParameterSetView, ApiError>>);
    let create = move |_| {
        if busy.get_untracked() {
            return;
        }
        busy.set(true);
        let req = CreateDatasetParameterSet {
            name: name.get_untracked(),
        };
        spawn_local(async move {
            let r = api::post::<_, ParameterSetView>(dataset_parameter_set_path(id), &req).await;
            busy.try_set(false);
            outcome.try_set(Some(r));
        });
    };
    view! {
        <div class="row" id="dataset-create-set">
            <div>
                <label for="dataset-set-name">"Parameter set name"</label>
                <input id="dataset-set-name" type="text" maxlength="40" bind:value=name/>
            </div>
            <button type="button" id="dataset-create-set-button" disabled=move || busy.get() on:click=create>
                "Create parameter set"
            </button>
        </div>
        <div id="dataset-create-set-outcome" aria-live="polite">
            <ErrorBoundary fallback=errors_fallback>
                {move || outcome.get().map(|r| r.map(|s| view! {
                    <p class="notice" role="status" id="dataset-created-set" data-label=s.label.clone()>
                        {format!("Created {}: instructors can now select it on an arm trainer.", s.label)}
                    </p>
                }))}
            </ErrorBoundary>
        </div>
    }
}

/// One panel's line on a shared time axis: `(t, y)` scaled into `width × height`.
fn polyline(t: &[f64], y: &[f64], width: f64, height: f64) -> String {
    let (t0, t1) = bounds(t);
    let (y0, y1) = bounds(y);
    let sx = if t1 > t0 { width / (t1 - t0) } else { 0.0 };
    let sy = if y1 > y0 { height / (y1 - y0) } else { 0.0 };
    t.iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| format!("{:.1},{:.1}", (a - t0) * sx, height - (b - y0) * sy))
        .collect::<Vec<_>>()
        .join(" ")
}

fn bounds(v: &[f64]) -> (f64, f64) {
    v.iter()
        .filter(|x| x.is_finite())
        .fold(None, |acc: Option<(f64, f64)>, &x| match acc {
            None => Some((x, x)),
            Some((lo, hi)) => Some((lo.min(x), hi.max(x))),
        })
        .unwrap_or((0.0, 1.0))
}

/// Where time `at` falls on the axis of `t`, in `0..width`.
fn x_of(t: &[f64], at: f64, width: f64) -> Option<f64> {
    let (t0, t1) = bounds(t);
    (t1 > t0 && (t0..=t1).contains(&at)).then(|| (at - t0) / (t1 - t0) * width)
}

const PLOT_W: f64 = 720.0;
const PANEL_H: f64 = 90.0;
const GAP: f64 = 22.0;

#[component]
fn TrialPlot(id: i64, n: usize) -> impl IntoView {
    let series =
        LocalResource::new(move || api::get::<DatasetTrialSeries>(dataset_series_path(id, n)));
    view! {
        <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading the trial…"</p> }>
            <ErrorBoundary fallback=errors_fallback>
                {move || series.get().map(|r| r.map(|s| view! { <SeriesSvg s/> }))}
            </ErrorBoundary>
        </Suspense>
    }
}

#[component]
fn SeriesSvg(s: DatasetTrialSeries) -> impl IntoView {
    let mut panels: Vec<(&'static str, Vec<f64>)> = vec![
        ("Elbow angle θE (°)", s.elbow_angle_deg.clone()),
        ("Velocity θ̇E (°/s)", s.elbow_velocity_dps.clone()),
        ("Muscle torque τ (Nm)", s.torque_muscle_nm.clone()),
    ];
    if let Some(e) = &s.emg_envelope_mv {
        panels.push(("sEMG envelope (mV)", e.clone()));
    }
    let height = panels.len() as f64 * (PANEL_H + GAP) + GAP;
    let (t0, t1) = bounds(&s.t_s);
    let marks: Vec<(&'static str, &'static str, f64)> = [
        ("catch", "plot-catch", s.catch_time_s),
        ("release", "plot-release", s.release_time_s),
    ]
    .into_iter()
    .filter_map(|(name, class, at)| {
        at.and_then(|a| x_of(&s.t_s, a, PLOT_W))
            .map(|x| (name, class, x))
    })
    .collect();
    view! {
        <figure id="dataset-trial-plot" data-n=s.n.to_string()>
            <figcaption>{format!("{} · {} (time {:.2}–{:.2} s)", s.subject, s.trial, t0, t1)}</figcaption>
            <svg viewBox=format!("-60 0 {} {height}", PLOT_W + 70.0) width="100%" role="img"
                aria-label="Angle, velocity, torque and EMG envelope on one time axis, catch and release marked">
                {panels.iter().enumerate().map(|(i, (label, y))| {
                    let top = GAP + i as f64 * (PANEL_H + GAP);
                    let (lo, hi) = bounds(y);
                    view! {
                        <g transform=format!("translate(0 {top})")>
                            <text x="0" y="-6" font-size="11">{*label}</text>
                            <text x="-4" y="8" font-size="9" text-anchor="end">{format!("{hi:.1}")}</text>
                            <text x="-4" y=PANEL_H.to_string() font-size="9" text-anchor="end">{format!("{lo:.1}")}</text>
                            <rect x="0" y="0" width=PLOT_W.to_string() height=PANEL_H.to_string() fill="none" stroke="#ccc"/>
                            <polyline points=polyline(&s.t_s, y, PLOT_W, PANEL_H) fill="none" stroke="currentColor" stroke-width="1.2"/>
                        </g>
                    }
                }).collect_view()}
                {marks.into_iter().map(|(name, class, x)| view! {
                    <g class=class>
                        <line x1=format!("{x:.1}") x2=format!("{x:.1}") y1=GAP.to_string() y2=(height - GAP).to_string()
                            stroke=if name == "catch" { "#c0392b" } else { "#2471a3" } stroke-dasharray="4 3"/>
                        <text x=format!("{:.1}", x + 3.0) y=(height - 6.0).to_string() font-size="10">{name}</text>
                    </g>
                }).collect_view()}
            </svg>
        </figure>
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sd_read_as_the_note_writes_them() {
        let m = |mean, sd| MeanSd { mean, sd };
        assert_eq!(
            mean_sd_text(Some(&m(Some(77.46), Some(5.0))), 1),
            "77.5 ± 5.0"
        );
        assert_eq!(mean_sd_text(Some(&m(Some(2.0), None)), 2), "2.00");
        assert_eq!(mean_sd_text(Some(&m(None, None)), 2), "–");
        assert_eq!(mean_sd_text(None, 2), "–");
    }

    #[test]
    fn lines_and_marks_share_the_time_axis() {
        let t = [0.0, 1.0, 2.0];
        assert_eq!(
            polyline(&t, &[0.0, 5.0, 10.0], 100.0, 10.0),
            "0.0,10.0 50.0,5.0 100.0,0.0"
        );
        assert_eq!(x_of(&t, 1.5, 100.0), Some(75.0));
        assert_eq!(x_of(&t, 3.0, 100.0), None);
        // A flat line stays drawable.
        assert_eq!(
            polyline(&t, &[1.0, 1.0, 1.0], 100.0, 10.0),
            "0.0,10.0 50.0,10.0 100.0,10.0"
        );
    }
}
