//! `/research`: the researcher's study picker and the study's exports. Each file the server
//! offers for a study (`STUDY_EXPORT_FILES`, and the study's xAPI statements) downloads with
//! progress — "n of N rows" against the server's count — and ends as a link that saves it.
//! Below, the study's recording datasets (`datasets.rs`).

use crate::api;
use crate::api::ApiError;
use crate::api::download::{self, Download, Progress, RowFormat};
use crate::components::errors_fallback;
use leptos::prelude::*;
use leptos::task::spawn_local;
use protocol::api::{
    STUDIES_PATH, STUDY_EXPORT_FILES, StudyView, XAPI_EXPORT_FILE, study_export_path,
    study_xapi_path,
};
use web_sys::AbortController;

#[component]
pub fn Research() -> impl IntoView {
    let studies =
        LocalResource::new(|| api::get::<Vec<StudyView>>(format!("{STUDIES_PATH}?limit=500")));
    let chosen = RwSignal::new(String::new());
    let study_id = Memo::new(move |_| chosen.get().parse::<i64>().ok());
    view! {
        <section id="research-page">
            <h1>"Studies"</h1>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading studies…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || studies.get().map(|r| r.map(|list| {
                        if list.is_empty() {
                            return view! { <p id="no-studies">"You do not take part in a study yet."</p> }.into_any();
                        }
                        view! {
                            <label for="study-select">"Study"</label>
                            <select id="study-select" prop:value=move || chosen.get()
                                on:change=move |ev| chosen.set(event_target_value(&ev))>
                                <option value="">"Choose a study…"</option>
                                {list.iter().map(|s| view! {
                                    <option value=s.id.to_string()>
                                        {format!("{} · {} ({} sites, {} participants)", s.code, s.title, s.sites, s.participants)}
                                    </option>
                                }).collect_view()}
                            </select>
                        }.into_any()
                    }))}
                </ErrorBoundary>
            </Suspense>
            <div class="card" id="exports" data-study=move || study_id.get().map(|id| id.to_string())>
                <h2>"Exports"</h2>
                {move || match study_id.get() {
                    None => view! {
                        <p class="muted" id="exports-hint">"Choose a study to list its exports."</p>
                    }.into_any(),
                    Some(id) => view! { <StudyExports study_id=id/> }.into_any(),
                }}
            </div>
            <div class="card" id="datasets" data-study=move || study_id.get().map(|id| id.to_string())>
                <h2>"Datasets"</h2>
                <p class="muted">
                    "Recordings of clinicians stretching patients' elbows on the PVRM rig (ch. 5 of “" {crate::pages::RESEARCH_TITLE} "”), "
                    "analysed into catch angle, H and Q per MAS level; the result becomes a parameter set "
                    "an instructor can select on an arm trainer."
                </p>
                {move || match study_id.get() {
                    None => view! {
                        <p class="muted" id="datasets-hint">"Choose a study to list its datasets."</p>
                    }.into_any(),
                    Some(id) => view! { <super::datasets::StudyDatasets study_id=id/> }.into_any(),
                }}
            </div>
        </section>
    }
}

/// The export files of one study. Rebuilt when another study is chosen, which ends the
/// previous study's downloads and frees their files.
#[component]
fn StudyExports(study_id: i64) -> impl IntoView {
    view! {
        <p class="muted">
            "De-identified: participants appear under the study's keyed pseudonyms (S-…), only those "
            "whose consent is current, and only records made at the study's sites."
        </p>
        <ul class="export-list" id="export-files">
            {STUDY_EXPORT_FILES.iter().map(|file| view! {
                <ExportFile file path=study_export_path(study_id, file)
                    fallback_name=format!("study-{study_id}-{file}") note=None/>
            }).collect_view()}
            <ExportFile file=XAPI_EXPORT_FILE path=study_xapi_path(study_id)
                fallback_name=format!("study-{study_id}-xapi.json")
                note=Some("xAPI statements of the study's participants, named by their enrolment pseudonyms (P-…)")/>
        </ul>
    }
}

/// Where one file's download is.
#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Idle,
    Counting,
    Reading(Progress),
    Done(Download),
    Failed(ApiError),
}

impl Phase {
    fn name(&self) -> &'static str {
        match self {
            Phase::Idle => "idle",
            Phase::Counting => "counting",
            Phase::Reading(_) => "reading",
            Phase::Done(_) => "done",
            Phase::Failed(_) => "failed",
        }
    }

    fn progress(&self) -> Option<Progress> {
        match self {
            Phase::Reading(p) => Some(*p),
            Phase::Done(d) => Some(d.progress),
            _ => None,
        }
    }

    fn busy(&self) -> bool {
        matches!(self, Phase::Counting | Phase::Reading(_))
    }

    /// The object URL this phase holds, to be freed when it is replaced.
    fn url(&self) -> Option<&str> {
        match self {
            Phase::Done(d) => Some(&d.url),
            _ => None,
        }
    }
}

/// "12 of 40 rows", with a byte count once data flows.
fn rows_text(p: Progress) -> String {
    let rows = if p.total == 1 { "row" } else { "rows" };
    let mut s = format!("{} of {} {rows}", p.rows, p.total);
    if p.bytes > 0 {
        s.push_str(&format!(" · {}", size_text(p.bytes)));
    }
    s
}

fn size_text(bytes: u64) -> String {
    match bytes {
        b if b >= 1 << 20 => format!("{:.1} MB", b as f64 / (1u64 << 20) as f64),
        b if b >= 1 << 10 => format!("{:.1} kB", b as f64 / (1u64 << 10) as f64),
        b => format!("{b} B"),
    }
}

/// One export file: a button that downloads it with progress, then a link that saves it.
/// Ids carry the file's stem (`export-progress-trials`, `export-link-trials`, ...).
#[component]
fn ExportFile(
    file: &'static str,
    path: String,
    fallback_name: String,
    note: Option<&'static str>,
) -> impl IntoView {
    let stem = file.split('.').next().unwrap_or(file);
    let phase = RwSignal::new(Phase::Idle);
    let aborter = StoredValue::new_local(None::<AbortController>);
    let path = StoredValue::new(path);
    let fallback_name = StoredValue::new(fallback_name);
    let progress = Memo::new(move |_| phase.with(Phase::progress));
    // `(value, max)` of the bar; an empty export is complete at once, and `max` must stay
    // positive.
    let bar = move || {
        let p = progress.get().unwrap_or(Progress {
            rows: 0,
            total: 0,
            bytes: 0,
        });
        let done = phase.with(|p| matches!(p, Phase::Done(_)));
        let max = p.total.max(1);
        let value = if done && p.total == 0 {
            1
        } else {
            p.rows.min(max)
        };
        (value, max)
    };

    // Leaving the page (or choosing another study) stops the transfer and frees the file.
    on_cleanup(move || {
        aborter.try_update_value(|a| {
            if let Some(a) = a.take() {
                a.abort();
            }
        });
        phase.try_with_untracked(|p| {
            if let Some(url) = p.url() {
                download::revoke(url);
            }
        });
    });

    let start = move |_| {
        if phase.with_untracked(Phase::busy) {
            return;
        }
        phase.update(|p| {
            if let Some(url) = p.url() {
                download::revoke(url);
            }
            *p = Phase::Counting;
        });
        let controller = AbortController::new().ok();
        let signal = controller.as_ref().map(AbortController::signal);
        aborter.set_value(controller);
        let path = path.get_value();
        let fallback_name = fallback_name.get_value();
        spawn_local(async move {
            let result = download::download(
                &path,
                &fallback_name,
                RowFormat::of(file),
                signal.as_ref(),
                |p| {
                    phase.try_set(Phase::Reading(p));
                },
            )
            .await;
            let next = match result {
                Ok(d) => Phase::Done(d),
                Err(e) => Phase::Failed(e),
            };
            // The page may be gone: then nobody will save the file, so free it now.
            if let Some(Phase::Done(d)) = phase.try_set(next) {
                download::revoke(&d.url);
            }
        });
    };

    view! {
        <li class="export" id=format!("export-{stem}") data-file=file
            data-state=move || phase.with(Phase::name)
            data-rows=move || phase.with(|p| p.progress().map(|p| p.rows.to_string()))
            data-total=move || phase.with(|p| p.progress().map(|p| p.total.to_string()))>
            <span class="export-name">
                <code>{file}</code>
                {note.map(|n| view! { <span class="export-note muted">{n}</span> })}
            </span>
            <button type="button" class="secondary" id=format!("export-start-{stem}")
                disabled=move || phase.with(Phase::busy) on:click=start>
                {move || match phase.with(Phase::name) {
                    "counting" => "Counting…",
                    "reading" => "Downloading…",
                    "done" => "Download again",
                    _ => "Download",
                }}
            </button>
            <div class="export-status" hidden=move || phase.with(|p| matches!(p, Phase::Idle | Phase::Failed(_)))>
                {move || phase.with(|p| matches!(p, Phase::Counting)).then(|| view! {
                    <span class="export-rows muted" role="status">"Counting rows…"</span>
                })}
                <Show when=move || progress.get().is_some()>
                    <progress id=format!("export-progress-{stem}") max=move || bar().1
                        value=move || bar().0 aria-label=format!("{file}: rows received")/>
                    <span class="export-rows" id=format!("export-rows-{stem}") role="status">
                        {move || progress.get().map(rows_text)}
                    </span>
                </Show>
                {move || phase.with(|p| match p {
                    Phase::Done(d) => {
                        let changed = d.progress.rows != d.progress.total;
                        view! {
                            <a class="button" id=format!("export-link-{stem}") href=d.url.clone()
                                download=d.filename.clone()>
                                {format!("Save {}", d.filename)}
                            </a>
                            {changed.then(|| view! {
                                <p class="notice export-changed">
                                    "The data changed while it was read: the file holds the rows that arrived."
                                </p>
                            })}
                        }.into_any()
                    }
                    _ => ().into_any(),
                })}
            </div>
            <div class="export-error" id=format!("export-error-{stem}")
                hidden=move || phase.with(|p| !matches!(p, Phase::Failed(_)))>
                <ErrorBoundary fallback=errors_fallback>
                    {move || phase.with(|p| match p {
                        Phase::Failed(e) => Some(Err::<(), _>(e.clone())),
                        _ => None,
                    })}
                </ErrorBoundary>
            </div>
        </li>
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(rows: u64, total: u64, bytes: u64, expected: &str) {
        assert_eq!(rows_text(Progress { rows, total, bytes }), expected);
    }

    #[test]
    fn progress_reads_as_rows_of_the_total() {
        check(0, 40, 0, "0 of 40 rows");
        check(12, 40, 900, "12 of 40 rows · 900 B");
        check(1, 1, 2048, "1 of 1 row · 2.0 kB");
        check(0, 0, 3 << 20, "0 of 0 rows · 3.0 MB");
    }
}
