use crate::helpers::*;
use reqwest::StatusCode;
use serde_json::json;

#[tokio::test]
async fn demo_users_log_in_and_see_themselves() {
    let app = spawn_app().await;
    for (email, role) in [
        (STUDENT, "student"),
        (INSTRUCTOR, "instructor"),
        (RESEARCHER, "researcher"),
        (ADMIN, "admin"),
    ] {
        let s = app.login_demo(email).await;
        let r = s.get("/api/v1/auth/me").await;
        assert_eq!(r.status(), 200);
        let me: serde_json::Value = r.json().await.unwrap();
        assert_eq!(me["email"], email);
        assert_eq!(me["role"], role);
        assert_eq!(me["site"], "demo");
        assert_eq!(me["csrf_token"].as_str().unwrap().len(), 64);
    }
}

#[tokio::test]
async fn the_session_cookie_is_httponly_and_samesite_strict() {
    let app = spawn_app().await;
    let r = app
        .anonymous()
        .post(
            "/api/v1/auth/login",
            &json!({"email": STUDENT, "password": "demo"}),
        )
        .await;
    assert_eq!(r.status(), 200);
    let cookie = r
        .headers()
        .get("set-cookie")
        .unwrap()
        .to_str()
        .unwrap()
        .to_owned();
    assert!(cookie.starts_with("nmt_session="), "{cookie}");
    assert!(cookie.contains("HttpOnly"), "{cookie}");
    assert!(cookie.contains("SameSite=Strict"), "{cookie}");
    assert!(cookie.contains("Max-Age="), "{cookie}");
    // Only a digest of the token is stored.
    let token = cookie
        .split(';')
        .next()
        .unwrap()
        .trim_start_matches("nmt_session=")
        .to_owned();
    let stored: Vec<(String,)> = sqlx::query_as("SELECT token_hash FROM auth_sessions")
        .fetch_all(&app.db)
        .await
        .unwrap();
    assert_eq!(stored.len(), 1);
    assert_ne!(stored[0].0, token);
}

#[tokio::test]
async fn passwords_are_argon2id_hashes() {
    let app = spawn_app().await;
    let hashes: Vec<(String,)> = sqlx::query_as("SELECT password_hash FROM users")
        .fetch_all(&app.db)
        .await
        .unwrap();
    assert_eq!(hashes.len(), 4);
    assert!(hashes.iter().all(|(h,)| h.starts_with("$argon2id$")));
}

#[tokio::test]
async fn wrong_passwords_and_unknown_users_get_401() {
    let app = spawn_app().await;
    let anon = app.anonymous();
    for (email, pw) in [(STUDENT, "nope"), ("ghost@demo.local", "demo")] {
        let r = anon
            .post(
                "/api/v1/auth/login",
                &json!({"email": email, "password": pw}),
            )
            .await;
        let (code, _) = error_of(r, StatusCode::UNAUTHORIZED).await;
        assert_eq!(code, "bad_credentials");
    }
    let r = anon.get("/api/v1/auth/me").await;
    let (code, _) = error_of(r, StatusCode::UNAUTHORIZED).await;
    assert_eq!(code, "unauthenticated");
}

#[tokio::test]
async fn login_input_is_validated_with_the_field_named() {
    let app = spawn_app().await;
    let anon = app.anonymous();
    let cases = [
        (json!({"email": "not-an-email", "password": "x"}), "email"),
        (json!({"email": STUDENT}), "password"),
        (
            json!({"email": STUDENT, "password": "demo", "remember": true}),
            "remember",
        ),
        (json!({"email": 42, "password": "demo"}), "email"),
    ];
    for (body, field) in cases {
        let r = anon.post("/api/v1/auth/login", &body).await;
        let (code, f) = error_of(r, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert_eq!(code, "invalid_field");
        assert_eq!(f.as_deref(), Some(field), "{body}");
    }
}

#[tokio::test]
async fn failed_logins_are_rate_limited() {
    let app = spawn_app_with(|s| s.login_max_failures = 3).await;
    let anon = app.anonymous();
    for _ in 0..3 {
        let r = anon
            .post(
                "/api/v1/auth/login",
                &json!({"email": STUDENT, "password": "wrong"}),
            )
            .await;
        assert_eq!(r.status(), 401);
    }
    // Even the right password is refused while the limit holds.
    let r = anon
        .post(
            "/api/v1/auth/login",
            &json!({"email": STUDENT, "password": "demo"}),
        )
        .await;
    assert!(r.headers().get("retry-after").is_some());
    let (code, _) = error_of(r, StatusCode::TOO_MANY_REQUESTS).await;
    assert_eq!(code, "rate_limited");
}

#[tokio::test]
async fn logout_ends_the_session_and_needs_the_csrf_token() {
    let app = spawn_app().await;
    let mut s = app.login_demo(STUDENT).await;
    let csrf = s.csrf.take();
    let r = s.post("/api/v1/auth/logout", &json!({})).await;
    let (code, field) = error_of(r, StatusCode::FORBIDDEN).await;
    assert_eq!(code, "csrf_failed");
    assert_eq!(field.as_deref(), Some("X-CSRF-Token"));
    s.csrf = Some("0".repeat(64));
    assert_eq!(
        s.post("/api/v1/auth/logout", &json!({})).await.status(),
        403
    );
    s.csrf = csrf;
    assert_eq!(s.get("/api/v1/auth/me").await.status(), 200);
    assert_eq!(
        s.post("/api/v1/auth/logout", &json!({})).await.status(),
        204
    );
    assert_eq!(s.get("/api/v1/auth/me").await.status(), 401);
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM auth_sessions")
        .fetch_one(&app.db)
        .await
        .unwrap();
    assert_eq!(n, 0);
}

#[tokio::test]
async fn expired_sessions_are_refused() {
    let app = spawn_app().await;
    let s = app.login_demo(STUDENT).await;
    sqlx::query("UPDATE auth_sessions SET expires_at_ms = 0")
        .execute(&app.db)
        .await
        .unwrap();
    assert_eq!(s.get("/api/v1/auth/me").await.status(), 401);
}

#[tokio::test]
async fn without_seed_demo_there_are_no_users() {
    let app = spawn_app_with(|s| s.seed_demo = false).await;
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM users")
        .fetch_one(&app.db)
        .await
        .unwrap();
    assert_eq!(n, 0);
    let r = app
        .anonymous()
        .post(
            "/api/v1/auth/login",
            &json!({"email": STUDENT, "password": "demo"}),
        )
        .await;
    assert_eq!(r.status(), 401);
}

#[tokio::test]
async fn seeding_twice_is_idempotent() {
    let dir = tempfile::tempdir().unwrap();
    let mut counts = Vec::new();
    for _ in 0..2 {
        let settings = test_settings(&dir);
        let app = server::Application::build(settings).await.unwrap();
        counts.push(
            server::testkit::db::fixtures::row_counts(&app.db())
                .await
                .unwrap(),
        );
        app.db().close().await;
    }
    assert_eq!(counts[0], counts[1]);
    let users = counts[0].iter().find(|(t, _)| t == "users").unwrap().1;
    assert_eq!(users, 4);
}
