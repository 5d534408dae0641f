//! Operations and abuse limits: the audit log records who logged in, failed, exported and
//! commanded a device, refuses edits, and shows tampering; guesses are limited before the slow
//! hash; the demo seed stays off a reachable server.

use crate::helpers::{ADMIN, INSTRUCTOR, STUDENT, spawn_app, spawn_app_with};
use reqwest::StatusCode;
use serde_json::{Value, json};
use server::testkit::db::audit::verify;

async fn audit_actions(app: &crate::helpers::TestApp) -> Vec<(String, String, String)> {
    sqlx::query_as("SELECT action, entity, entity_id FROM audit_log ORDER BY id")
        .fetch_all(&app.db)
        .await
        .unwrap()
}

#[tokio::test]
async fn logins_failed_logins_and_logouts_are_audited() {
    let app = spawn_app().await;
    let anon = app.anonymous();
    let r = anon
        .post(
            "/api/v1/auth/login",
            &json!({"email": STUDENT, "password": "wrong"}),
        )
        .await;
    assert_eq!(r.status(), 401);
    let student = app.login_demo(STUDENT).await;
    let r = student.post("/api/v1/auth/logout", &json!({})).await;
    assert_eq!(r.status(), 204);
    let log = audit_actions(&app).await;
    let id = student.id().to_string();
    for expected in [
        ("login_failed", "login", STUDENT.to_owned()),
        ("login", "user", id.clone()),
        ("logout", "user", id.clone()),
    ] {
        let found = log
            .iter()
            .any(|(a, e, i)| (a.as_str(), e.as_str(), i) == (expected.0, expected.1, &expected.2));
        assert!(found, "{expected:?} not in {log:?}");
    }
}

#[tokio::test]
async fn exports_are_audited_with_their_row_count() {
    let app = spawn_app().await;
    let admin = app.login_demo(ADMIN).await;
    let r = admin.get("/api/v1/exports/trials.csv").await;
    assert_eq!(r.status(), 200);
    let rows: i64 = r.headers()["x-total-rows"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    let _ = r.text().await;
    let (actor, details): (Option<i64>, String) = sqlx::query_as(
        "SELECT actor_id, after_json FROM audit_log WHERE action = 'export' AND entity_id = 'trials.csv'",
    )
    .fetch_one(&app.db)
    .await
    .unwrap();
    assert_eq!(actor, Some(admin.id()));
    let details: Value = serde_json::from_str(&details).unwrap();
    assert_eq!(details["rows"], rows);
}

#[tokio::test]
async fn device_commands_are_audited() {
    let app = spawn_app().await;
    server::testkit::demo_device(&app.db, "ankle-1", protocol::TrainerKind::Ankle)
        .await
        .unwrap();
    let instructor = app.login_demo(INSTRUCTOR).await;
    let _ = instructor
        .post(
            "/api/v1/devices/ankle-1/commands",
            &json!({"cmd": "e_stop"}),
        )
        .await;
    let log = audit_actions(&app).await;
    assert!(
        log.iter()
            .any(|(a, _, i)| a == "device_command" && i.ends_with("/ankle-1")),
        "{log:?}"
    );
}

#[tokio::test]
async fn the_audit_log_refuses_update_and_delete() {
    let app = spawn_app().await;
    let _ = app.login_demo(STUDENT).await;
    for sql in [
        "UPDATE audit_log SET action = 'nothing'",
        "DELETE FROM audit_log",
    ] {
        let e = sqlx::query(sql).execute(&app.db).await.unwrap_err();
        assert!(e.to_string().contains("append-only"), "{sql}: {e}");
    }
    let v = verify(&app.db).await.unwrap();
    assert!(v.broken.is_none(), "{v:?}");
    assert!(v.chained >= 2, "{v:?}");
}

#[tokio::test]
async fn audit_verify_finds_a_row_edited_behind_the_servers_back() {
    let app = spawn_app().await;
    let _ = app.login_demo(STUDENT).await;
    let _ = app.login_demo(ADMIN).await;
    // Someone with the file drops the trigger and rewrites history.
    sqlx::query("DROP TRIGGER audit_log_append_only_update")
        .execute(&app.db)
        .await
        .unwrap();
    let id: i64 = sqlx::query_scalar("SELECT MIN(id) FROM audit_log WHERE action = 'login'")
        .fetch_one(&app.db)
        .await
        .unwrap();
    sqlx::query("UPDATE audit_log SET entity_id = '999' WHERE id = ?")
        .bind(id)
        .execute(&app.db)
        .await
        .unwrap();
    let v = verify(&app.db).await.unwrap();
    assert_eq!(v.broken.map(|b| b.0), Some(id));
}

#[tokio::test]
async fn concurrent_wrong_logins_cannot_all_pass_the_limiter() {
    let app = spawn_app_with(|s| s.login_max_failures = 3).await;
    let tries = (0..12).map(|_| {
        let anon = app.anonymous();
        async move {
            anon.post(
                "/api/v1/auth/login",
                &json!({"email": STUDENT, "password": "wrong"}),
            )
            .await
            .status()
        }
    });
    let statuses = futures::future::join_all(tries).await;
    let verified = statuses
        .iter()
        .filter(|s| **s == StatusCode::UNAUTHORIZED)
        .count();
    assert_eq!(verified, 3, "{statuses:?}");
    assert!(statuses.contains(&StatusCode::TOO_MANY_REQUESTS));
}

#[tokio::test]
async fn invitation_guesses_are_rate_limited_and_never_hashed() {
    let app = spawn_app_with(|s| s.login_max_failures = 3).await;
    let anon = app.anonymous();
    let mut statuses = vec![];
    for i in 0..5 {
        let r = anon
            .post(
                "/api/v1/auth/accept-invite",
                &json!({"token": format!("{i:064}"), "password": "a long new password"}),
            )
            .await;
        statuses.push(r.status());
    }
    assert_eq!(
        statuses,
        [
            StatusCode::NOT_FOUND,
            StatusCode::NOT_FOUND,
            StatusCode::NOT_FOUND,
            StatusCode::TOO_MANY_REQUESTS,
            StatusCode::TOO_MANY_REQUESTS
        ]
    );
}

#[tokio::test]
async fn a_weak_new_password_is_refused() {
    let app = spawn_app().await;
    let instructor = app.login_demo(INSTRUCTOR).await;
    let r = instructor
        .post(
            "/api/v1/users",
            &json!({"email": "weak@demo.local", "name": "Weak", "role": "student"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let inv: Value = r.json().await.unwrap();
    let token = inv["invite_token"].as_str().unwrap();
    for weak in ["elevenchars", "Password1234"] {
        let r = app
            .anonymous()
            .post(
                "/api/v1/auth/accept-invite",
                &json!({"token": token, "password": weak}),
            )
            .await;
        assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY, "{weak}");
    }
}

#[tokio::test]
async fn the_demo_seed_is_refused_on_a_reachable_server() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = server::Settings::demo_under(dir.path());
    s.host = "0.0.0.0".parse().unwrap();
    let e = server::Application::build(s.clone())
        .await
        .err()
        .expect("refused");
    assert!(
        format!("{e:#}").contains("--i-know-this-is-a-demo"),
        "{e:#}"
    );
    s.i_know_this_is_a_demo = true;
    assert!(server::Application::build(s).await.is_ok());
}

#[tokio::test]
async fn a_password_change_needs_the_current_one_and_ends_other_sessions() {
    let app = spawn_app().await;
    let here = app.login_demo(STUDENT).await;
    let elsewhere = app.login_demo(STUDENT).await;
    let change =
        |current: &str, new: &str| json!({"current_password": current, "new_password": new});
    let r = here
        .post(
            "/api/v1/auth/password",
            &change("wrong", "a long new password"),
        )
        .await;
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    let r = here
        .post("/api/v1/auth/password", &change("demo", "short"))
        .await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let r = here
        .post(
            "/api/v1/auth/password",
            &change("demo", "a long new password"),
        )
        .await;
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    assert_eq!(
        here.get("/api/v1/auth/me").await.status(),
        200,
        "this session goes on"
    );
    assert_eq!(
        elsewhere.get("/api/v1/auth/me").await.status(),
        401,
        "the other session ended"
    );
    app.login(STUDENT, "a long new password").await;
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
async fn a_disabled_user_is_logged_out_and_cannot_log_in_until_re_enabled() {
    let app = spawn_app().await;
    let student = app.login_demo(STUDENT).await;
    let admin = app.login_demo(ADMIN).await;
    let path = format!("/api/v1/users/{}/account", student.id());
    let r = admin
        .send(
            reqwest::Method::PATCH,
            &path,
            Some(&json!({"disabled": true})),
        )
        .await;
    assert_eq!(r.status(), 200);
    let state: Value = r.json().await.unwrap();
    assert_eq!(state["disabled"], true);
    assert_eq!(state["sessions_revoked"], 1);
    assert_eq!(student.get("/api/v1/auth/me").await.status(), 401);
    let r = app
        .anonymous()
        .post(
            "/api/v1/auth/login",
            &json!({"email": STUDENT, "password": "demo"}),
        )
        .await;
    assert_eq!(r.status(), 401);
    let r = admin
        .send(
            reqwest::Method::PATCH,
            &path,
            Some(&json!({"disabled": false})),
        )
        .await;
    assert_eq!(r.status(), 200);
    app.login_demo(STUDENT).await;
    // Only administrators change accounts.
    let instructor = app.login_demo(INSTRUCTOR).await;
    let r = instructor
        .send(
            reqwest::Method::PATCH,
            &path,
            Some(&json!({"disabled": true})),
        )
        .await;
    assert_eq!(r.status(), 403);
}

#[tokio::test]
async fn a_role_change_takes_effect_at_once_and_is_audited() {
    let app = spawn_app().await;
    let instructor = app.login_demo(INSTRUCTOR).await;
    let admin = app.login_demo(ADMIN).await;
    let r = admin
        .send(
            reqwest::Method::PATCH,
            &format!("/api/v1/users/{}/account", instructor.id()),
            Some(&json!({"role": "researcher"})),
        )
        .await;
    assert_eq!(r.status(), 200);
    assert_eq!(instructor.get("/api/v1/auth/me").await.status(), 401);
    let again = app.login_demo(INSTRUCTOR).await;
    let me: Value = again.get_json("/api/v1/auth/me").await.unwrap();
    assert_eq!(me["role"], "researcher");
    let log = audit_actions(&app).await;
    assert!(
        log.iter()
            .any(|(a, _, i)| a == "account_change" && *i == instructor.id().to_string())
    );
    let r = admin
        .send(
            reqwest::Method::PATCH,
            &format!("/api/v1/users/{}/account", admin.id()),
            Some(&json!({"disabled": true})),
        )
        .await;
    assert_eq!(r.status(), 409, "no administrator disables themselves");
}

#[tokio::test]
async fn an_admin_revokes_every_session_of_a_user() {
    let app = spawn_app().await;
    let a = app.login_demo(STUDENT).await;
    let b = app.login_demo(STUDENT).await;
    let admin = app.login_demo(ADMIN).await;
    let r = admin
        .send(
            reqwest::Method::DELETE,
            &format!("/api/v1/users/{}/sessions", a.id()),
            None,
        )
        .await;
    assert_eq!(r.status(), 200);
    let state: Value = r.json().await.unwrap();
    assert_eq!(state["sessions_revoked"], 2);
    assert_eq!(a.get("/api/v1/auth/me").await.status(), 401);
    assert_eq!(b.get("/api/v1/auth/me").await.status(), 401);
    // A student may not end someone else's sessions.
    let c = app.login_demo(STUDENT).await;
    let r = c
        .send(
            reqwest::Method::DELETE,
            &format!("/api/v1/users/{}/sessions", admin.id()),
            None,
        )
        .await;
    assert_eq!(r.status(), 403);
}

#[tokio::test]
async fn an_idle_session_ends() {
    let app = spawn_app_with(|s| s.session_idle_minutes = 1).await;
    let student = app.login_demo(STUDENT).await;
    assert_eq!(student.get("/api/v1/auth/me").await.status(), 200);
    // Two minutes pass without use.
    sqlx::query("UPDATE auth_sessions SET last_seen_at_ms = last_seen_at_ms - 120000, created_at_ms = created_at_ms - 120000")
        .execute(&app.db)
        .await
        .unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(2100)).await; // the session cache's TTL
    assert_eq!(student.get("/api/v1/auth/me").await.status(), 401);
}

#[tokio::test]
async fn an_admin_reset_ends_the_old_password_and_its_token_sets_a_new_one_once() {
    let app = spawn_app().await;
    let student = app.login_demo(STUDENT).await;
    let admin = app.login_demo(ADMIN).await;
    let r = admin
        .post(
            &format!("/api/v1/users/{}/password-reset", student.id()),
            &json!({}),
        )
        .await;
    assert_eq!(r.status(), 200);
    let reset: Value = r.json().await.unwrap();
    let token = reset["invite_token"].as_str().unwrap();
    assert_eq!(student.get("/api/v1/auth/me").await.status(), 401);
    let login = json!({"email": STUDENT, "password": "demo"});
    let r = app.anonymous().post("/api/v1/auth/login", &login).await;
    assert_eq!(r.status(), 401, "the old password no longer works");
    let accept = json!({"token": token, "password": "a fresh long password"});
    let r = app
        .anonymous()
        .post("/api/v1/auth/accept-invite", &accept)
        .await;
    assert_eq!(r.status(), 200);
    let r = app
        .anonymous()
        .post("/api/v1/auth/accept-invite", &accept)
        .await;
    assert_eq!(r.status(), 404, "the token works once");
    let again = app.login(STUDENT, "a fresh long password").await;
    let r = again
        .post(
            &format!("/api/v1/users/{}/password-reset", admin.id()),
            &json!({}),
        )
        .await;
    assert_eq!(r.status(), 403, "only administrators reset passwords");
}

#[tokio::test]
async fn the_user_list_shows_who_is_disabled_and_who_has_a_link_open() {
    // The web app's Users page reads its status column from here.
    let app = spawn_app().await;
    let student = app.login_demo(STUDENT).await;
    let admin = app.login_demo(ADMIN).await;
    let status = |list: &Value, id: i64| {
        let u = list
            .as_array()
            .unwrap()
            .iter()
            .find(|u| u["id"] == id)
            .unwrap_or_else(|| panic!("user {id} not listed: {list}"))
            .clone();
        (u["disabled"].clone(), u["pending_invitation"].clone())
    };
    let list: Value = admin.get("/api/v1/users").await.json().await.unwrap();
    assert_eq!(status(&list, student.id()), (json!(false), json!(false)));
    let r = admin
        .send(
            reqwest::Method::PATCH,
            &format!("/api/v1/users/{}/account", student.id()),
            Some(&json!({"disabled": true})),
        )
        .await;
    assert_eq!(r.status(), 200);
    let list: Value = admin.get("/api/v1/users").await.json().await.unwrap();
    assert_eq!(status(&list, student.id()), (json!(true), json!(false)));
    let r = admin
        .post(
            &format!("/api/v1/users/{}/password-reset", student.id()),
            &json!({}),
        )
        .await;
    assert_eq!(r.status(), 200);
    let reset: Value = r.json().await.unwrap();
    assert_eq!(reset["user"]["pending_invitation"], true);
    let one: Value = admin
        .get(&format!("/api/v1/users/{}", student.id()))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        (&one["disabled"], &one["pending_invitation"]),
        (&json!(true), &json!(true))
    );
}
