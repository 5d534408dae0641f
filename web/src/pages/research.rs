//! `/research`: the researcher's study picker and exports. The server has no export
//! endpoint yet, so the export controls say so and stay disabled instead of pretending.

use crate::api;
use crate::api::bodies::{STUDIES_PATH, StudyView};
use crate::components::errors_fallback;
use leptos::prelude::*;

#[component]
pub fn Research() -> impl IntoView {
    let studies =
        LocalResource::new(|| api::get::<Vec<StudyView>>(format!("{STUDIES_PATH}?limit=500")));
    let chosen = RwSignal::new(String::new());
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
            <div class="card" id="exports" data-available="false">
                <h2>"Exports"</h2>
                <p class="notice" role="status">
                    "Exports (de-identified trials, traces and responses as CSV/Parquet, with progress) are coming: "
                    "this server does not offer an export endpoint yet."
                </p>
                <button id="export-start" type="button" disabled=true aria-disabled="true">"Export the study"</button>
            </div>
        </section>
    }
}
