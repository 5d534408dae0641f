//! A stored trial's outcome and technique feedback.

use leptos::prelude::*;
use protocol::api::TrialView;

/// A trial's outcome and technique feedback.
#[component]
pub(crate) fn TrialResult(trial: TrialView) -> impl IntoView {
    let summary = trial.summary();
    let technique = summary
        .as_ref()
        .map(|s| s.technique.clone())
        .unwrap_or_default();
    view! {
        <div class="trial-result" id="trial-result" data-trial=trial.id.clone()>
            <h3>"Result"</h3>
            <dl>
                <dt>"Condition"</dt>
                <dd>{trial.condition_label()}</dd>
                <dt>"Outcome"</dt>
                <dd>{trial.outcome.clone().unwrap_or_else(|| "—".into())}</dd>
                <dt>"Samples"</dt>
                <dd>{trial.sample_count} " (" {trial.tick_gaps} " missing ticks)"</dd>
            </dl>
            {(!technique.is_empty()).then(|| view! {
                <table class="technique">
                    <caption>"Technique feedback"</caption>
                    <thead><tr><th scope="col">"Measure"</th><th scope="col">"Value"</th><th scope="col">"Threshold"</th><th scope="col">"OK"</th><th scope="col">"Hint"</th></tr></thead>
                    <tbody>
                        {technique.into_iter().map(|m| view! {
                            <tr data-ok=m.ok.to_string()>
                                <th scope="row">{m.metric.clone()}</th>
                                <td>{format!("{:.1} {}", m.value, m.unit)}</td>
                                <td>{format!("{:.1} {}", m.threshold, m.unit)}</td>
                                <td>{if m.ok { "yes" } else { "no" }}</td>
                                <td>{m.hint.clone()}</td>
                            </tr>
                        }).collect_view()}
                    </tbody>
                </table>
            })}
        </div>
    }
}
