//! HTTP hardening: the security headers on every response (API, static files, errors), HSTS
//! only with `--secure-cookies`, and the live WebSocket's `Origin` check with its counter.

use crate::helpers::*;
use reqwest::StatusCode;

async fn headers_of(c: &TestClient, path: &str) -> reqwest::header::HeaderMap {
    c.get(path).await.headers().clone()
}

#[tokio::test]
async fn every_response_carries_the_security_headers_and_hsts_only_with_secure_cookies() {
    let app = spawn_app().await;
    let anon = app.anonymous();
    let student = app.login_demo(STUDENT).await;
    for (who, path) in [
        (&anon, "/"),
        (&anon, "/app.js"),
        (&anon, "/some/spa/route"),
        (&anon, "/api/health"),
        (&anon, "/api/v1/sessions"),
        (&anon, "/api/v1/nowhere"),
        (&student, "/api/v1/auth/me"),
        (&student, "/api/v1/exports/trials.csv"),
    ] {
        let h = headers_of(who, path).await;
        let csp = h["content-security-policy"].to_str().unwrap();
        assert!(
            csp.contains("script-src 'self' 'wasm-unsafe-eval'"),
            "{path}: {csp}"
        );
        assert!(csp.contains("frame-ancestors 'none'"), "{path}: {csp}");
        assert_eq!(h["x-frame-options"], "DENY", "{path}");
        assert_eq!(h["x-content-type-options"], "nosniff", "{path}");
        assert_eq!(h["referrer-policy"], "no-referrer", "{path}");
        assert!(
            h.get("strict-transport-security").is_none(),
            "{path}: HSTS over plain HTTP"
        );
    }
    let secure = spawn_app_with(|s| s.secure_cookies = true).await;
    let h = headers_of(&secure.anonymous(), "/api/health").await;
    assert!(
        h["strict-transport-security"]
            .to_str()
            .unwrap()
            .starts_with("max-age=31536000")
    );
}

/// A WebSocket handshake of the live view with `origin` (none: no header).
async fn handshake(app: &TestApp, c: &TestClient, origin: Option<&str>) -> reqwest::Response {
    let mut rb = c
        .http
        .get(c.url("/api/v1/devices/no-such-device/live"))
        .header("connection", "upgrade")
        .header("upgrade", "websocket")
        .header("sec-websocket-version", "13")
        .header("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ==");
    if let Some(o) = origin {
        rb = rb.header("origin", o);
    }
    let _ = app;
    rb.send().await.unwrap()
}

#[tokio::test]
async fn the_live_socket_refuses_a_foreign_or_missing_origin_and_counts_it() {
    let app = spawn_app_with(|s| s.allowed_origins = vec!["https://nmt.example".into()]).await;
    let student = app.login_demo(STUDENT).await;
    let own = app.base.clone();
    let refused = |v: &serde_json::Value| v["live_origin_refused"].as_u64().unwrap();
    let before = refused(&student.get_json("/api/v1/ingest").await.unwrap());
    for origin in [
        Some("https://evil.example"),
        None,
        Some("http://127.0.0.1:1"),
    ] {
        let r = handshake(&app, &student, origin).await;
        let (code, field) = error_of(r, StatusCode::FORBIDDEN).await;
        assert_eq!(
            (code.as_str(), field.as_deref()),
            ("origin_refused", Some("origin"))
        );
    }
    let after = refused(&student.get_json("/api/v1/ingest").await.unwrap());
    assert_eq!(after - before, 3);
    // Its own origin and the allowed one pass the check (then the device is unknown).
    for origin in [own.as_str(), "https://nmt.example"] {
        let r = handshake(&app, &student, Some(origin)).await;
        assert_eq!(r.status(), StatusCode::NOT_FOUND, "{origin}");
    }
}
