use crate::helpers::*;
use protocol::TrainerKind;
use reqwest::StatusCode;

#[tokio::test]
async fn devices_are_listed_for_the_actors_site_only_and_admins_see_all() {
    let app = spawn_app().await;
    let now = server::testkit::clock::now_ms();
    server::testkit::db::devices::upsert(&app.db, "demo", "arm-1", TrainerKind::Arm, now)
        .await
        .unwrap();
    server::testkit::db::devices::upsert(&app.db, "demo", "ankle-1", TrainerKind::Ankle, now)
        .await
        .unwrap();
    server::testkit::db::devices::upsert(&app.db, "other", "arm-9", TrainerKind::Arm, now)
        .await
        .unwrap();

    let student = app.login_demo(STUDENT).await;
    let r = student.get("/api/v1/devices").await;
    assert_eq!(r.status(), 200);
    let list: Vec<protocol::DeviceInfo> = r.json().await.unwrap();
    let ids: Vec<_> = list
        .iter()
        .map(|d| (d.site.as_str(), d.id.as_str()))
        .collect();
    assert_eq!(ids, [("demo", "ankle-1"), ("demo", "arm-1")]);
    assert!(list.iter().all(|d| !d.online), "nothing is alive");
    assert!(list.iter().all(|d| d.last_seen_at.is_some()));
    assert_eq!(list[0].trainer, TrainerKind::Ankle);

    let admin = app.login_demo(ADMIN).await;
    let all: Vec<protocol::DeviceInfo> = admin.get("/api/v1/devices").await.json().await.unwrap();
    assert_eq!(all.len(), 3);
}

#[tokio::test]
async fn devices_need_a_login() {
    let app = spawn_app().await;
    let (code, _) = error_of(
        app.anonymous().get("/api/v1/devices").await,
        StatusCode::UNAUTHORIZED,
    )
    .await;
    assert_eq!(code, "unauthenticated");
}

#[tokio::test]
async fn device_pages_are_bounded() {
    let app = spawn_app().await;
    let s = app.login_demo(STUDENT).await;
    let (_, field) = error_of(
        s.get("/api/v1/devices?limit=0").await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(field.as_deref(), Some("limit"));
    let (_, field) = error_of(
        s.get("/api/v1/devices?limit=abc").await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(field.as_deref(), Some("limit"));
    let (_, field) = error_of(
        s.get("/api/v1/devices?colour=red").await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(field.as_deref(), Some("colour"));
}

#[tokio::test]
async fn administrators_list_enrolments_current_and_revoked() {
    let app = spawn_app().await;
    server::testkit::enroll(&app.db, "demo", "arm-7").await;
    server::testkit::enroll(&app.db, "demo", "arm-8").await;
    server::testkit::db::enrolments::revoke(&app.db, "demo", "arm-8", "lost")
        .await
        .unwrap();
    let admin = app.login_demo(ADMIN).await;
    let r = admin.get("/api/v1/devices/enrolments").await;
    assert_eq!(r.status(), 200);
    let list: Vec<protocol::api::DeviceEnrolment> = r.json().await.unwrap();
    let find = |d: &str| {
        list.iter()
            .find(|e| e.site == "demo" && e.device == d)
            .unwrap_or_else(|| panic!("{d} not listed: {list:?}"))
    };
    assert!(find("arm-7").revoked_at.is_none());
    assert_eq!(find("arm-8").revoked_reason.as_deref(), Some("lost"));
    assert!(find("arm-8").revoked_at.is_some());
    assert_eq!(find("arm-7").key_fingerprint.len(), 16);
    for who in [STUDENT, INSTRUCTOR] {
        let r = app
            .login_demo(who)
            .await
            .get("/api/v1/devices/enrolments")
            .await;
        assert_eq!(r.status(), StatusCode::FORBIDDEN, "{who}");
    }
}
