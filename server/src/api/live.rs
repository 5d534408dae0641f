//! `GET /api/v1/devices/{id}/live`, upgraded to a WebSocket.

use crate::api::error::{ApiError, ApiResult};
use crate::auth::Actor;
use crate::state::AppState;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, Query, State};
use axum::response::Response;
use protocol::LiveMessage;
use protocol::keys::DeviceKey;
use std::sync::Arc;
use tokio::sync::broadcast;

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveQuery {
    /// The site, needed only when the actor sees two devices with the same id.
    pub site: Option<String>,
}

pub async fn live(
    State(state): State<AppState>,
    actor: Actor,
    Path(id): Path<String>,
    Query(q): Query<LiveQuery>,
    headers: axum::http::HeaderMap,
    upgrade: WebSocketUpgrade,
) -> ApiResult<Response> {
    // The cookie goes along with a handshake from any page: only this app's own may open it.
    if let Err(refusal) = crate::api::hardening::check_origin(&headers, &state.http.allowed_origins)
    {
        state.http.count_origin_refused();
        let message = match refusal {
            crate::api::hardening::OriginRefusal::Missing => {
                "a live view needs the `Origin` header a browser sends".to_owned()
            }
            crate::api::hardening::OriginRefusal::Foreign(o) => format!(
                "the origin `{o}` may not open a live view (this server's own, or one given with --allowed-origin)"
            ),
        };
        return Err(
            ApiError::new(axum::http::StatusCode::FORBIDDEN, "origin_refused", message)
                .with_field("origin"),
        );
    }
    let rows =
        crate::db::devices::find_by_code(&state.db, &actor.scope(), &id, q.site.as_deref()).await?;
    let row = match rows.as_slice() {
        [] => return Err(ApiError::not_found("device")),
        [one] => one,
        _ => {
            return Err(ApiError::conflict(
                "site",
                format!("several sites have a device `{id}`: add ?site=CODE"),
            ));
        }
    };
    let key =
        DeviceKey::new(&row.site, &row.code).map_err(|e| ApiError::internal(anyhow::anyhow!(e)))?;
    // A test that was open before this server started is known only to the database.
    if crate::db::sessions::device_has_open_test(&state.db, row.id).await? {
        state.live.set_under_test(&key, true);
    }
    let tests =
        crate::auth::policy::authorize(&actor, crate::auth::policy::Action::WatchLiveDuringTest)
            .is_err()
            .then(|| state.live.under_test(&key));
    let rx = state.live.subscribe(&key);
    Ok(upgrade.on_upgrade(move |socket| pump(socket, rx, tests)))
}

fn text(msg: &LiveMessage) -> String {
    serde_json::to_string(msg).expect("live messages serialise")
}

/// Forwards the device's messages to one client until either side goes away. With
/// `tests` (a trainee's view), nothing is forwarded while a test runs on the device: the
/// client gets `withheld` when one starts and `resumed` when it ends.
async fn pump(
    mut socket: WebSocket,
    mut rx: broadcast::Receiver<Arc<str>>,
    mut tests: Option<tokio::sync::watch::Receiver<bool>>,
) {
    let mut withheld = false;
    loop {
        let under_test = tests
            .as_mut()
            .map(|w| *w.borrow_and_update())
            .unwrap_or(false);
        if under_test != withheld {
            withheld = under_test;
            let notice = if withheld {
                LiveMessage::Withheld {
                    reason: "blind_test".into(),
                }
            } else {
                LiveMessage::Resumed
            };
            if socket
                .send(Message::Text(text(&notice).into()))
                .await
                .is_err()
            {
                break;
            }
        }
        tokio::select! {
            changed = async {
                match tests.as_mut() {
                    Some(w) => w.changed().await,
                    None => std::future::pending().await,
                }
            } => {
                if changed.is_err() {
                    tests = None;
                }
            }
            msg = rx.recv() => {
                let text = match msg {
                    // Checked again here: the test may have started since the top of
                    // the loop, and the flag is set before the device is told.
                    _ if withheld || tests.as_ref().is_some_and(|w| *w.borrow()) => continue,
                    Ok(text) => text.to_string(),
                    Err(broadcast::error::RecvError::Lagged(n)) => text(&LiveMessage::Lost { count: n }),
                    Err(broadcast::error::RecvError::Closed) => break,
                };
                if socket.send(Message::Text(text.into())).await.is_err() {
                    break;
                }
            }
            incoming = socket.recv() => match incoming {
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                Some(Ok(_)) => {} // clients have nothing to say; pings are answered by axum
            }
        }
    }
}
