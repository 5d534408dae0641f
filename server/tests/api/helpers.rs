//! `spawn_app()` and typed request helpers.

use reqwest::{Client, Response, StatusCode};
use serde_json::Value;
use server::link::RecordingLink;
use server::settings::Settings;
use server::startup::Application;
use sqlx::SqlitePool;
use std::sync::Arc;
use tempfile::TempDir;

pub struct TestApp {
    pub base: String,
    pub db: SqlitePool,
    pub link: Arc<RecordingLink>,
    pub _dir: TempDir,
    pub stop: Arc<tokio::sync::Notify>,
    pub presence: server::ingest::Presence,
}

/// A logged-in (or anonymous) client with its own cookie jar and CSRF token.
pub struct Session {
    pub client: Client,
    pub base: String,
    pub csrf: Option<String>,
    pub me: Value,
}

/// The demo users' e-mails by role.
pub const STUDENT: &str = "student@demo.local";
pub const INSTRUCTOR: &str = "instructor@demo.local";
pub const RESEARCHER: &str = "researcher@demo.local";
pub const ADMIN: &str = "admin@demo.local";

/// Cheap hashing so tests stay fast.
pub fn test_settings(dir: &TempDir) -> Settings {
    let mut s = Settings::defaults();
    s.port = 0;
    s.data_dir = dir.path().join("data");
    s.web_dir = dir.path().join("web");
    s.no_zenoh = true;
    s.seed_demo = true;
    s.argon2_memory_kib = 64;
    s.argon2_iterations = 1;
    s
}

pub async fn spawn_app() -> TestApp {
    spawn_app_with(|_| {}).await
}

pub async fn spawn_app_with(tweak: impl FnOnce(&mut Settings)) -> TestApp {
    server::telemetry::init();
    let dir = tempfile::tempdir().expect("tempdir");
    let mut settings = test_settings(&dir);
    write_web_bundle(&settings.web_dir);
    tweak(&mut settings);
    let link = Arc::new(RecordingLink::default());
    let app = Application::build_with_link(settings, Some(link.clone()))
        .await
        .expect("the app builds");
    let base = format!("http://127.0.0.1:{}", app.port());
    let db = app.state().db.clone();
    let presence = app.state().presence.clone();
    let stop = app.stop_handle();
    tokio::spawn(app.run_until_stopped());
    TestApp {
        base,
        db,
        link,
        _dir: dir,
        stop,
        presence,
    }
}

fn write_web_bundle(dir: &std::path::Path) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(
        dir.join("index.html"),
        "<!doctype html><title>nmt</title><p>index</p>",
    )
    .unwrap();
    std::fs::write(dir.join("app.js"), "console.log('plain');").unwrap();
    // A precompressed sibling whose content differs, so tests can tell which one was served.
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    std::io::Write::write_all(&mut gz, b"console.log('from gzip');").unwrap();
    std::fs::write(dir.join("app.js.gz"), gz.finish().unwrap()).unwrap();
}

impl TestApp {
    pub fn anonymous(&self) -> Session {
        Session {
            client: client(),
            base: self.base.clone(),
            csrf: None,
            me: Value::Null,
        }
    }

    /// Logs in and panics unless it worked.
    pub async fn login(&self, email: &str, password: &str) -> Session {
        let mut s = self.anonymous();
        let r = s
            .post(
                "/api/v1/auth/login",
                &serde_json::json!({"email": email, "password": password}),
            )
            .await;
        assert_eq!(r.status(), StatusCode::OK, "login of {email}");
        let me: Value = r.json().await.unwrap();
        s.csrf = me["csrf_token"].as_str().map(str::to_owned);
        s.me = me;
        s
    }

    pub async fn login_demo(&self, email: &str) -> Session {
        self.login(email, "demo").await
    }

    /// Row counts of every table.
    pub async fn counts(&self) -> Vec<(String, i64)> {
        server::db::row_counts(&self.db).await.unwrap()
    }
}

fn client() -> Client {
    Client::builder().cookie_store(true).build().unwrap()
}

impl Session {
    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    pub async fn get(&self, path: &str) -> Response {
        self.client.get(self.url(path)).send().await.unwrap()
    }

    pub async fn post(&self, path: &str, body: &Value) -> Response {
        self.send(reqwest::Method::POST, path, Some(body)).await
    }

    pub async fn send(
        &self,
        method: reqwest::Method,
        path: &str,
        body: Option<&Value>,
    ) -> Response {
        let mut rb = self.client.request(method, self.url(path));
        if let Some(csrf) = &self.csrf {
            rb = rb.header("X-CSRF-Token", csrf);
        }
        if let Some(b) = body {
            rb = rb.json(b);
        }
        rb.send().await.unwrap()
    }

    /// Sends a raw body with a content type.
    pub async fn post_raw(&self, path: &str, content_type: &str, body: Vec<u8>) -> Response {
        let mut rb = self
            .client
            .post(self.url(path))
            .header("content-type", content_type)
            .body(body);
        if let Some(csrf) = &self.csrf {
            rb = rb.header("X-CSRF-Token", csrf);
        }
        rb.send().await.unwrap()
    }

    pub fn id(&self) -> i64 {
        self.me["id"].as_i64().unwrap()
    }
}

/// Asserts the error shape and returns (code, field).
pub async fn error_of(r: Response, status: StatusCode) -> (String, Option<String>) {
    assert_eq!(r.status(), status, "unexpected status");
    let v: Value = r.json().await.expect("an error body is JSON");
    let e = &v["error"];
    assert!(e["message"].is_string(), "error has a message: {v}");
    (
        e["code"].as_str().unwrap().to_owned(),
        e["field"].as_str().map(str::to_owned),
    )
}
