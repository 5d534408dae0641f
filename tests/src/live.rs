//! Watching a device's live WebSocket and driving the HTTP API with a plain session cookie:
//! what the live-view tests and benchmarks share.

use anyhow::{Context, bail};
use futures::{SinkExt, StreamExt};
use protocol::LiveMessage;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

use crate::{ApiClient, Server};

/// A signed-in user with what a WebSocket handshake and external tools need by hand: the
/// session cookie, the CSRF token and the user's id.
#[derive(Clone)]
pub struct Login {
    pub client: ApiClient,
    pub ws_base: String,
    pub cookie: String,
    pub csrf: String,
    pub user_id: i64,
}

impl Login {
    pub async fn new(server: &Server, email: &str, password: &str) -> anyhow::Result<Login> {
        let client = ApiClient::login(server, email, password).await?;
        let csrf = client
            .csrf
            .clone()
            .context("login reply without csrf_token")?;
        let user_id = client.me["id"].as_i64().context("login reply without id")?;
        Ok(Login {
            ws_base: format!("ws://127.0.0.1:{}", server.port),
            cookie: client.cookie.clone().unwrap_or_default(),
            csrf,
            user_id,
            client,
        })
    }

    /// GET as this user; the status and the JSON body.
    pub async fn get(&self, path: &str) -> anyhow::Result<(u16, serde_json::Value)> {
        let res = self.client.http.get(self.client.url(path)).send().await?;
        let status = res.status().as_u16();
        Ok((status, res.json().await.unwrap_or_default()))
    }

    /// POST JSON as this user (with the CSRF header); the status and the JSON body.
    pub async fn post(
        &self,
        path: &str,
        body: serde_json::Value,
    ) -> anyhow::Result<(u16, serde_json::Value)> {
        self.client.post_json(path, &body).await
    }

    /// POST that must succeed; its JSON body.
    pub async fn post_ok(
        &self,
        path: &str,
        body: serde_json::Value,
    ) -> anyhow::Result<serde_json::Value> {
        let (status, v) = self.post(path, body).await?;
        if !(200..300).contains(&status) {
            bail!("POST {path}: {status} {v}");
        }
        Ok(v)
    }

    /// Opens the live WebSocket of a device.
    pub async fn live(&self, device: &str) -> anyhow::Result<LiveSocket> {
        let mut req =
            format!("{}/api/v1/devices/{device}/live", self.ws_base).into_client_request()?;
        req.headers_mut().insert("cookie", self.cookie.parse()?);
        // As a browser on the app's own page: the server refuses other origins.
        let origin = self.ws_base.replacen("ws", "http", 1);
        req.headers_mut().insert("origin", origin.parse()?);
        let (ws, _) = tokio_tungstenite::connect_async(req)
            .await
            .with_context(|| format!("live WebSocket of {device}"))?;
        Ok(LiveSocket { ws })
    }
}

/// A live message and when it arrived (wall clock, ns since the epoch).
pub struct Arrival {
    pub at_unix_ns: u64,
    pub message: LiveMessage,
}

pub struct LiveSocket {
    ws: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
}

pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

impl LiveSocket {
    /// The next message, or `None` when nothing came within `timeout`.
    pub async fn next(&mut self, timeout: Duration) -> anyhow::Result<Option<Arrival>> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let msg = match tokio::time::timeout(left, self.ws.next()).await {
                Err(_) => return Ok(None),
                Ok(None) => bail!("the live socket closed"),
                Ok(Some(m)) => m?,
            };
            let at_unix_ns = unix_ns();
            match msg {
                Message::Text(t) => {
                    let message: LiveMessage = serde_json::from_str(t.as_str())
                        .with_context(|| format!("undecodable live message {t}"))?;
                    return Ok(Some(Arrival {
                        at_unix_ns,
                        message,
                    }));
                }
                Message::Ping(p) => self.ws.send(Message::Pong(p)).await?,
                Message::Close(_) => bail!("the live socket closed"),
                _ => {}
            }
        }
    }

    /// Everything that arrives within `window`.
    pub async fn collect(&mut self, window: Duration) -> anyhow::Result<Vec<Arrival>> {
        let deadline = Instant::now() + window;
        let mut all = vec![];
        while let Some(a) = self
            .next(deadline.saturating_duration_since(Instant::now()))
            .await?
        {
            all.push(a);
        }
        Ok(all)
    }
}
