//! The one HTTP test client: a cookie jar, the session's CSRF token on every request, and
//! the signed-in user as `GET /auth/me` tells it.

use anyhow::{Context, bail};
use reqwest::{Method, Response, StatusCode};
use serde_json::Value;

/// Where a running server answers, as a base URL (`http://127.0.0.1:{port}`).
pub trait BaseUrl {
    fn base_url(&self) -> String;
}

impl BaseUrl for str {
    fn base_url(&self) -> String {
        self.to_owned()
    }
}

impl BaseUrl for String {
    fn base_url(&self) -> String {
        self.clone()
    }
}

/// A client of one server, anonymous or signed in. The plain methods (`get`, `post`, `send`,
/// `post_raw`) return the response as it came and panic only when the request cannot be
/// made; the `_json` methods read the body and are `Result`s for callers that use `?`.
#[derive(Clone)]
pub struct TestClient {
    /// With a cookie jar: the session cookie goes along by itself.
    pub http: reqwest::Client,
    pub base: String,
    /// Sent as `X-CSRF-Token` on every request when present.
    pub csrf: Option<String>,
    /// The session cookie as a `Cookie` header value, for clients that are not `http`
    /// (WebSocket handshakes, external tools).
    pub cookie: Option<String>,
    /// The login reply (`id`, `email`, `role`, `csrf_token`, …); `Null` when anonymous.
    pub me: Value,
}

impl TestClient {
    pub fn anonymous(server: &(impl BaseUrl + ?Sized)) -> TestClient {
        let http = reqwest::Client::builder()
            .cookie_store(true)
            .build()
            .expect("a reqwest client builds");
        TestClient::with_http(server, http)
    }

    /// An anonymous client over `http`, which must keep cookies.
    pub fn with_http(server: &(impl BaseUrl + ?Sized), http: reqwest::Client) -> TestClient {
        TestClient {
            http,
            base: server.base_url(),
            csrf: None,
            cookie: None,
            me: Value::Null,
        }
    }

    /// Signs in; an error unless the server said 200.
    pub async fn login(
        server: &(impl BaseUrl + ?Sized),
        email: &str,
        password: &str,
    ) -> anyhow::Result<TestClient> {
        let mut c = TestClient::anonymous(server);
        c.sign_in(email, password).await?;
        Ok(c)
    }

    /// Signs this client in as `email`.
    pub async fn sign_in(&mut self, email: &str, password: &str) -> anyhow::Result<()> {
        let res = self
            .http
            .post(self.url("/api/v1/auth/login"))
            .json(&serde_json::json!({"email": email, "password": password}))
            .send()
            .await?;
        let status = res.status();
        let cookie = res
            .headers()
            .get_all(reqwest::header::SET_COOKIE)
            .iter()
            .filter_map(|v| v.to_str().ok())
            .filter_map(|v| v.split(';').next())
            .collect::<Vec<_>>()
            .join("; ");
        let me: Value = res.json().await.unwrap_or_default();
        if status != StatusCode::OK {
            bail!("login as {email} failed: {status} {me}");
        }
        self.csrf = me["csrf_token"].as_str().map(str::to_owned);
        self.cookie = Some(cookie);
        self.me = me;
        Ok(())
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    /// The signed-in user's id.
    pub fn id(&self) -> i64 {
        self.me["id"].as_i64().expect("a signed-in client")
    }

    pub async fn get(&self, path: &str) -> Response {
        self.send(Method::GET, path, None).await
    }

    pub async fn post(&self, path: &str, body: &Value) -> Response {
        self.send(Method::POST, path, Some(body)).await
    }

    pub async fn send(&self, method: Method, path: &str, body: Option<&Value>) -> Response {
        let mut rb = self.http.request(method, self.url(path));
        if let Some(csrf) = &self.csrf {
            rb = rb.header("X-CSRF-Token", csrf);
        }
        if let Some(b) = body {
            rb = rb.json(b);
        }
        rb.send().await.expect("the request reaches the server")
    }

    /// Sends a raw body with a content type.
    pub async fn post_raw(&self, path: &str, content_type: &str, body: Vec<u8>) -> Response {
        let mut rb = self
            .http
            .post(self.url(path))
            .header("content-type", content_type)
            .body(body);
        if let Some(csrf) = &self.csrf {
            rb = rb.header("X-CSRF-Token", csrf);
        }
        rb.send().await.expect("the request reaches the server")
    }

    /// GET that must succeed; its JSON body.
    pub async fn get_json(&self, path: &str) -> anyhow::Result<Value> {
        let res = self.http.get(self.url(path)).send().await?;
        let status = res.status();
        let body: Value = res.json().await?;
        if !status.is_success() {
            bail!("GET {path}: {status} {body}");
        }
        Ok(body)
    }

    /// POST JSON; the status and the JSON body (`Null` when there is none).
    pub async fn post_json(&self, path: &str, body: &Value) -> anyhow::Result<(u16, Value)> {
        let mut req = self.http.post(self.url(path)).json(body);
        if let Some(t) = &self.csrf {
            req = req.header("X-CSRF-Token", t);
        }
        let res = req.send().await?;
        let status = res.status().as_u16();
        let text = res.text().await?;
        Ok((status, serde_json::from_str(&text).unwrap_or(Value::Null)))
    }

    /// The signed-in user's id, as the server tells it now.
    pub async fn my_id(&self) -> anyhow::Result<i64> {
        self.get_json("/api/v1/auth/me")
            .await?
            .get("id")
            .and_then(Value::as_i64)
            .context("`GET /auth/me` has no id")
    }
}
