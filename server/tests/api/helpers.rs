//! `spawn_app()` and typed request helpers.

use reqwest::{Response, StatusCode};
use serde_json::Value;
use server::Settings;
pub use server::testkit::TestClient;
use server::testkit::{IngestCounters, RecordingLink, build_with_recording_link, db};
use sqlx::SqlitePool;
use std::sync::Arc;
use tempfile::TempDir;

pub struct TestApp {
    pub base: String,
    pub db: SqlitePool,
    pub link: Arc<RecordingLink>,
    pub _dir: TempDir,
    pub stop: Arc<tokio::sync::Notify>,
    pub counters: Arc<IngestCounters>,
}

/// The demo users' e-mails by role.
pub const STUDENT: &str = "student@demo.local";
pub const INSTRUCTOR: &str = "instructor@demo.local";
pub const RESEARCHER: &str = "researcher@demo.local";
pub const ADMIN: &str = "admin@demo.local";

pub fn test_settings(dir: &TempDir) -> Settings {
    Settings::demo_under(dir.path())
}

pub async fn spawn_app() -> TestApp {
    spawn_app_with(|_| {}).await
}

pub async fn spawn_app_with(tweak: impl FnOnce(&mut Settings)) -> TestApp {
    server::init_telemetry();
    let dir = tempfile::tempdir().expect("tempdir");
    let mut settings = test_settings(&dir);
    write_web_bundle(&settings.web_dir);
    tweak(&mut settings);
    let (app, link) = build_with_recording_link(settings)
        .await
        .expect("the app builds");
    let base = format!("http://127.0.0.1:{}", app.port());
    let db = app.db();
    let counters = app.ingest_counters();
    let stop = app.stop_handle();
    tokio::spawn(app.run_until_stopped());
    TestApp {
        base,
        db,
        link,
        _dir: dir,
        stop,
        counters,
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
    pub fn anonymous(&self) -> TestClient {
        TestClient::anonymous(&self.base)
    }

    /// Logs in and panics unless it worked.
    pub async fn login(&self, email: &str, password: &str) -> TestClient {
        TestClient::login(&self.base, email, password)
            .await
            .unwrap_or_else(|e| panic!("login of {email}: {e:#}"))
    }

    pub async fn login_demo(&self, email: &str) -> TestClient {
        self.login(email, "demo").await
    }

    /// Row counts of every table.
    pub async fn counts(&self) -> Vec<(String, i64)> {
        db::fixtures::row_counts(&self.db).await.unwrap()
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
