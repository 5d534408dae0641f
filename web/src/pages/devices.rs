//! `/devices`: every trainer the user may see, with its online state, refreshed every 2 s; for
//! administrators also the enrolments (current and revoked). Enrolling is `server device
//! enroll` on the server's machine: it writes the device's private keys, which never pass
//! through a browser.

use crate::api::{self, ApiError};
use crate::auth::Auth;
use crate::components::errors_fallback;
use leptos::prelude::*;
use leptos::task::spawn_local;
use leptos_router::components::A;
use protocol::DeviceInfo;
use protocol::api::{DEVICE_ENROLMENTS_PATH, DEVICES_PATH, DeviceEnrolment};
use std::time::Duration;

const REFRESH: Duration = Duration::from_secs(2);

/// Polls `GET /api/v1/devices` while the page is open; the last good list stays on screen
/// when one refresh fails, with the error beside it.
pub fn poll_devices() -> (
    RwSignal<Option<Vec<DeviceInfo>>>,
    RwSignal<Option<ApiError>>,
) {
    let devices = RwSignal::new(None::<Vec<DeviceInfo>>);
    let error = RwSignal::new(None::<ApiError>);
    let in_flight = StoredValue::new(false);
    let load = move || {
        if in_flight.try_get_value().unwrap_or(true) {
            return;
        }
        in_flight.set_value(true);
        spawn_local(async move {
            let result = api::get::<Vec<DeviceInfo>>(DEVICES_PATH).await;
            in_flight.try_set_value(false);
            match result {
                Ok(list) => {
                    devices.try_set(Some(list));
                    error.try_set(None);
                }
                Err(e) => {
                    error.try_set(Some(e));
                }
            }
        });
    };
    load();
    if let Ok(handle) = set_interval_with_handle(load, REFRESH) {
        on_cleanup(move || handle.clear());
    }
    (devices, error)
}

#[component]
pub fn Devices() -> impl IntoView {
    let (devices, error) = poll_devices();
    view! {
        <section class="devices-page">
            <h1>"Devices"</h1>
            <ErrorBoundary fallback=errors_fallback>
                {move || error.get().map(Err::<(), _>)}
            </ErrorBoundary>
            {move || match devices.get() {
                None => view! { <p class="loading" aria-busy="true">"Loading devices…"</p> }.into_any(),
                Some(list) if list.is_empty() => view! {
                    <ul id="devices" data-loaded="true"></ul>
                    <p id="no-devices">"No trainer has been seen yet."</p>
                }.into_any(),
                Some(_) => view! { <DeviceList devices/> }.into_any(),
            }}
            {move || Auth::expect().user().filter(|m| m.role == protocol::Role::Admin).map(|_| view! { <Enrolments/> })}
        </section>
    }
}

#[component]
fn Enrolments() -> impl IntoView {
    let rows = LocalResource::new(|| api::get::<Vec<DeviceEnrolment>>(DEVICE_ENROLMENTS_PATH));
    view! {
        <div class="card" id="enrolments-card">
            <h2>"Enrolled devices"</h2>
            <p class="muted">
                "Enrol a trainer on the server's machine with "
                <code>"server device enroll --site SITE --device ID --trainer arm --out DIR"</code>
                " and give DIR to the trainer's " <code>"gateway run --credentials DIR"</code>
                ": it holds the device's private keys, which never pass through a browser. Then write the site router's file again ("
                <code>"server router config"</code> ") and restart the router. "
                <code>"server device revoke"</code> " ends an enrolment."
            </p>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading enrolments…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || rows.get().map(|r| r.map(|list| view! { <EnrolmentTable list/> }))}
                </ErrorBoundary>
            </Suspense>
        </div>
    }
}

#[component]
fn EnrolmentTable(list: Vec<DeviceEnrolment>) -> impl IntoView {
    if list.is_empty() {
        return view! { <p id="no-enrolments">"No device is enrolled."</p> }.into_any();
    }
    let body = list
        .into_iter()
        .map(|e| {
            let state = if e.revoked_at.is_some() { "revoked" } else { "current" };
            view! {
                <tr class="enrolment" data-device=e.device.clone() data-site=e.site.clone() data-state=state>
                    <td>{e.site.clone()}</td>
                    <td><code>{e.device.clone()}</code></td>
                    <td>{e.trainer.map(trainer_label).unwrap_or("—")}</td>
                    <td><code>{e.key_fingerprint.clone()}</code></td>
                    <td>{e.enrolled_at.clone()}</td>
                    <td>{match (e.revoked_at.clone(), e.revoked_reason.clone()) {
                        (None, _) => "current".to_string(),
                        (Some(at), Some(why)) => format!("revoked {at}: {why}"),
                        (Some(at), None) => format!("revoked {at}"),
                    }}</td>
                </tr>
            }
        })
        .collect_view();
    view! {
        <div class="table-scroll">
            <table class="data" id="enrolments">
                <caption>"Every enrolment, oldest first"</caption>
                <thead><tr>
                    <th scope="col">"Site"</th><th scope="col">"Device"</th><th scope="col">"Trainer"</th>
                    <th scope="col">"Key"</th><th scope="col">"Enrolled"</th><th scope="col">"State"</th>
                </tr></thead>
                <tbody>{body}</tbody>
            </table>
        </div>
    }
    .into_any()
}

#[component]
fn DeviceList(devices: RwSignal<Option<Vec<DeviceInfo>>>) -> impl IntoView {
    // Keyed on what is shown, so an unchanged row keeps its DOM (and keyboard focus).
    view! {
        <ul id="devices" data-loaded="true">
            <For
                each=move || devices.get().unwrap_or_default()
                key=|d| (d.id.clone(), d.site.clone(), d.trainer, d.online, d.last_seen_at.clone())
                let:device
            >
                <DeviceRow device/>
            </For>
        </ul>
    }
}

#[component]
fn DeviceRow(device: DeviceInfo) -> impl IntoView {
    let live = format!("/devices/{}/live", api::encode_component(&device.id));
    let state = if device.online { "online" } else { "offline" };
    view! {
        <li
            class="device"
            data-device=device.id.clone()
            data-online=device.online.to_string()
            data-trainer=device.trainer.as_str()
        >
            <span class="device-id">{device.id.clone()}</span>
            <span class="device-trainer">{trainer_label(device.trainer)}</span>
            <span class="device-site">"Site " {device.site.clone()}</span>
            <span class=format!("badge {state}") role="status">{state}</span>
            {device
                .last_seen_at
                .clone()
                .filter(|_| !device.online)
                .map(|t| view! { <span class="device-seen">"last seen " {t}</span> })}
            <A href=live attr:class="button">"Live view"</A>
        </li>
    }
}

pub fn trainer_label(kind: protocol::TrainerKind) -> &'static str {
    match kind {
        protocol::TrainerKind::Ankle => "Ankle trainer",
        protocol::TrainerKind::Arm => "Arm trainer",
    }
}
