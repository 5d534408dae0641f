//! The ankle's hand-placement map: the forefoot sensors, lit when the live events imply
//! contact.

use leptos::prelude::*;
use protocol::{Event, EventKind};

/// What the live stream tells about the hand on the forefoot: clonus is only triggered with
/// the hand on the sensors, so a trigger or beat since the last trial start means contact.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Contact {
    Unknown,
    Inferred,
}

fn contact_from(events: &[Event]) -> Contact {
    // Newest first: stop at the start of the current trial.
    for e in events {
        match e.kind {
            EventKind::ClonusTriggered | EventKind::ClonusBeat | EventKind::ClonusSustained => {
                return Contact::Inferred;
            }
            EventKind::TrialStarted => return Contact::Unknown,
            _ => {}
        }
    }
    Contact::Unknown
}

/// The foot's eight hand-placement sensors (forefoot FSRs) as a small map. The trace does
/// not carry per-sensor forces, so the map shows only what the events imply, and says so.
#[component]
pub(super) fn SensorMap(events: RwSignal<Vec<Event>>) -> impl IntoView {
    let contact = Memo::new(move |_| events.with(|e| contact_from(e)));
    // Two rows of four under the forefoot, toes up.
    let sensors = (0..8)
        .map(|i| {
            let (col, row) = (i % 4, i / 4);
            let cx = 22.0 + 18.0 * col as f64;
            let cy = 26.0 + 18.0 * row as f64;
            view! {
                <circle class="fsr" data-sensor=i cx=cx cy=cy r="7"
                    fill=move || if contact.get() == Contact::Inferred { "#1e7a3c" } else { "#c9c9c9" }>
                    <title>{format!("sensor {}", i + 1)}</title>
                </circle>
            }
        })
        .collect_view();
    view! {
        <div class="card" id="sensor-map" data-contact=move || match contact.get() {
            Contact::Unknown => "unknown",
            Contact::Inferred => "inferred",
        }>
            <h2>"Hand placement"</h2>
            <svg viewBox="0 0 100 70" width="120" role="img" aria-label="The eight forefoot sensors">
                <path d="M10 60 Q8 10 50 6 Q92 10 90 60 Z" fill="none" stroke="#888"/>
                {sensors}
            </svg>
            <p class="muted">
                {move || match contact.get() {
                    Contact::Inferred => "Hand on the forefoot (inferred: clonus was triggered, which needs contact).",
                    Contact::Unknown => "Per-sensor forces are not in the live trace; contact is shown once clonus is triggered.",
                }}
            </p>
        </div>
    }
}
