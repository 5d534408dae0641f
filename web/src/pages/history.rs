//! `/history`: my trials by condition and date (an instructor sees their trainees', a
//! researcher the pseudonymised ones), each linking to its record and replay.

use crate::api::{self, encode_component};
use crate::components::errors_fallback;
use leptos::prelude::*;
use leptos_router::components::A;
use protocol::ConditionId;
use protocol::api::{TRIALS_PATH, TrialView};
use std::collections::BTreeMap;

/// The trial-list query for the chosen filters (`from`/`to` are `YYYY-MM-DD`, whole days in
/// UTC; `to` is inclusive).
pub fn trials_query(condition: &str, from: &str, to: &str, limit: u32) -> String {
    let mut q = format!("{TRIALS_PATH}?limit={limit}");
    if !condition.is_empty() {
        q.push_str(&format!("&condition={}", encode_component(condition)));
    }
    if !from.is_empty() {
        q.push_str(&format!(
            "&from={}",
            encode_component(&format!("{from}T00:00:00Z"))
        ));
    }
    if !to.is_empty() {
        q.push_str(&format!(
            "&to={}",
            encode_component(&format!("{to}T23:59:59.999Z"))
        ));
    }
    q
}

/// Trials per condition label (hidden ones under their own heading), most trials first.
pub fn count_by_condition(trials: &[TrialView]) -> Vec<(String, usize)> {
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for t in trials {
        *counts.entry(t.condition_label()).or_default() += 1;
    }
    let mut v: Vec<_> = counts.into_iter().collect();
    v.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    v
}

/// `2025-03-01T10:22:33.123Z` → `2025-03-01 10:22:33`.
pub fn short_time(rfc3339: &str) -> String {
    let s = rfc3339.replace('T', " ");
    s.split(['.', 'Z', '+']).next().unwrap_or(&s).to_string()
}

#[component]
pub fn History() -> impl IntoView {
    let condition = RwSignal::new(String::new());
    let from = RwSignal::new(String::new());
    let to = RwSignal::new(String::new());
    let trials = LocalResource::new(move || {
        let q = trials_query(&condition.get(), &from.get(), &to.get(), 200);
        async move { api::get::<Vec<TrialView>>(&q).await }
    });
    let options = ConditionId::all()
        .into_iter()
        .map(|c| view! { <option value=c.to_string()>{c.label()}</option> })
        .collect_view();
    view! {
        <section id="history-page">
            <h1>"History"</h1>
            <form class="row filters" on:submit=|ev| ev.prevent_default()>
                <div>
                    <label for="history-condition">"Condition"</label>
                    <select id="history-condition" on:change=move |ev| condition.set(event_target_value(&ev))>
                        <option value="">"All conditions"</option>
                        {options}
                    </select>
                </div>
                <div>
                    <label for="history-from">"From"</label>
                    <input id="history-from" type="date" bind:value=from/>
                </div>
                <div>
                    <label for="history-to">"To"</label>
                    <input id="history-to" type="date" bind:value=to/>
                </div>
                <button type="button" class="secondary" on:click=move |_| trials.refetch()>"Refresh"</button>
            </form>
            <Transition fallback=|| view! { <p class="loading" aria-busy="true">"Loading trials…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || trials.get().map(|r| r.map(|list| view! { <TrialTable trials=list/> }))}
                </ErrorBoundary>
            </Transition>
        </section>
    }
}

#[component]
fn TrialTable(trials: Vec<TrialView>) -> impl IntoView {
    if trials.is_empty() {
        return view! { <p id="no-trials">"No trials yet for these filters."</p> }.into_any();
    }
    let counts = count_by_condition(&trials)
        .into_iter()
        .map(|(label, n)| view! { <li><strong>{n}</strong> " × " {label}</li> })
        .collect_view();
    let rows = trials
        .into_iter()
        .map(|t| {
            let href = format!("/trials/{}", encode_component(&t.id));
            view! {
                <tr class="trial" data-trial=t.id.clone() data-condition=t.condition.clone().unwrap_or_default()
                    data-session=t.session_id.clone().unwrap_or_default()>
                    <td>{short_time(&t.started_at)}</td>
                    <td>{t.device.clone()}</td>
                    <td>{t.condition_label()}</td>
                    <td>{t.mode.map_or("—", |m| m.as_str())}</td>
                    <td>{t.outcome.clone().unwrap_or_else(|| "—".into())}</td>
                    <td>{t.sample_count}</td>
                    <td>{t.tick_gaps}</td>
                    <td><A href=href>"Open"</A></td>
                </tr>
            }
        })
        .collect_view();
    view! {
        <h2>"By condition"</h2>
        <ul id="trial-counts">{counts}</ul>
        <div class="table-scroll">
            <table id="trials">
                <thead>
                    <tr>
                        <th scope="col">"Started"</th>
                        <th scope="col">"Device"</th>
                        <th scope="col">"Condition"</th>
                        <th scope="col">"Mode"</th>
                        <th scope="col">"Outcome"</th>
                        <th scope="col">"Samples"</th>
                        <th scope="col">"Missing ticks"</th>
                        <th scope="col"><span class="sr-only">"Record"</span></th>
                    </tr>
                </thead>
                <tbody>{rows}</tbody>
            </table>
        </div>
    }
    .into_any()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filters_become_query_parameters() {
        assert_eq!(trials_query("", "", "", 50), "/api/v1/trials?limit=50");
        assert_eq!(
            trials_query("lr-2", "2025-03-01", "2025-03-02", 10),
            "/api/v1/trials?limit=10&condition=lr-2&from=2025-03-01T00%3A00%3A00Z&to=2025-03-02T23%3A59%3A59.999Z"
        );
    }

    #[test]
    fn times_read_without_the_machine_parts() {
        assert_eq!(
            short_time("2025-03-01T10:22:33.123Z"),
            "2025-03-01 10:22:33"
        );
        assert_eq!(short_time("2025-03-01T10:22:33Z"), "2025-03-01 10:22:33");
        assert_eq!(
            short_time("2025-03-01T10:22:33+00:00"),
            "2025-03-01 10:22:33"
        );
    }
}
