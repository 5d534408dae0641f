//! Commands to the device: [`send_command`], the one way a page sends one, and the
//! always-visible [`EStop`].

use crate::api::{self, ApiError};
use crate::components::errors_fallback;
use leptos::prelude::*;
use leptos::task::spawn_local;
use protocol::Command;
use protocol::api::{CommandAck, device_commands_path};

/// Sends one command to the device; the reply's refusal reads as an error.
pub(crate) async fn send_command(
    site: &str,
    device: &str,
    command: &Command,
) -> Result<CommandAck, ApiError> {
    let reply: CommandAck = api::post(&device_commands_path(site, device), command).await?;
    if reply.ok {
        Ok(reply)
    } else {
        Err(ApiError {
            status: 200,
            code: "device_refused".into(),
            message: "The device refused the command.".into(),
            field: Some("cmd".into()),
        })
    }
}

/// The always-visible emergency stop (and, for instructors, its reset).
#[component]
pub(crate) fn EStop(
    /// `None` until the device's site is known; the button then says so instead of sending.
    site: Signal<Option<String>>,
    device: String,
    can_reset: Signal<bool>,
) -> impl IntoView {
    let outcome = RwSignal::new(None::<Result<(), ApiError>>);
    let device = StoredValue::new(device);
    let send = move |command: Command| {
        let device = device.get_value();
        let Some(site) = site.get_untracked() else {
            outcome.set(Some(Err(ApiError::local(
                "not_ready",
                "The device is still being looked up; try again in a moment.",
                None,
            ))));
            return;
        };
        spawn_local(async move {
            let r = send_command(&site, &device, &command).await.map(|_| ());
            outcome.try_set(Some(r));
        });
    };
    view! {
        <div class="estop-box">
            <ErrorBoundary fallback=errors_fallback>{move || outcome.get()}</ErrorBoundary>
            <Show when=move || can_reset.get()>
                <button id="estop-reset" type="button" class="secondary" on:click=move |_| send(Command::ResetEStop)>
                    "Reset e-stop"
                </button>
            </Show>
            <button
                id="estop"
                type="button"
                class="estop"
                aria-label="Emergency stop: torque off now"
                on:click=move |_| send(Command::EStop)
            >
                "E-STOP"
            </button>
        </div>
    }
}
