//! `/progress`: my curriculum — each module's mastery criteria with how far I am.

use crate::api;
use crate::components::errors_fallback;
use leptos::prelude::*;
use protocol::api::{CURRICULUM_PATH, Curriculum, PROGRESS_PATH, Progress};

#[component]
pub fn ProgressPage() -> impl IntoView {
    let data = LocalResource::new(|| async {
        let curriculum = api::get::<Curriculum>(CURRICULUM_PATH).await?;
        let progress = api::get::<Vec<Progress>>(PROGRESS_PATH).await?;
        Ok::<_, api::ApiError>((curriculum, progress))
    });
    view! {
        <section id="progress-page">
            <h1>"Curriculum progress"</h1>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading progress…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || data.get().map(|r| r.map(|(c, p)| view! { <Modules curriculum=c progress=p/> }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

#[component]
fn Modules(curriculum: Curriculum, progress: Vec<Progress>) -> impl IntoView {
    let mut modules = curriculum.modules;
    modules.sort_by_key(|m| m.position);
    modules
        .into_iter()
        .map(|m| {
            let rows = curriculum
                .criteria
                .iter()
                .filter(|c| c.module_id == m.id)
                .map(|c| {
                    let p = progress.iter().find(|p| p.criterion_id == c.id);
                    let value = p.map(|p| p.value).unwrap_or(0.0);
                    let met = p.is_some_and(|p| p.met);
                    let fraction = if c.threshold > 0.0 { (value / c.threshold).clamp(0.0, 1.0) } else { 1.0 };
                    view! {
                        <tr class="criterion" data-criterion=c.code.clone() data-met=met.to_string()>
                            <th scope="row">{c.description.clone()}</th>
                            <td>
                                <progress max="1" value=fraction aria-label=format!("{value:.0} of {:.0}", c.threshold)></progress>
                                " " {format!("{value:.0} / {:.0}", c.threshold)}
                            </td>
                            <td>{if met { "✓ met" } else { "not yet" }}</td>
                        </tr>
                    }
                })
                .collect_view();
            view! {
                <div class="card module" data-module=m.code.clone()>
                    <h2>{m.title.clone()}</h2>
                    <p>{m.description.clone()}</p>
                    <table><tbody>{rows}</tbody></table>
                </div>
            }
        })
        .collect_view()
}
