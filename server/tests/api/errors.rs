use crate::helpers::*;
use reqwest::StatusCode;

#[tokio::test]
async fn unknown_api_paths_are_json_404s() {
    let app = spawn_app().await;
    let anon = app.anonymous();
    for path in ["/api/v1/nope", "/api/nope", "/api/v1/devices/x/y/z", "/api"] {
        let (code, _) = error_of(anon.get(path).await, StatusCode::NOT_FOUND).await;
        assert_eq!(code, "not_found", "{path}");
    }
}

#[tokio::test]
async fn wrong_methods_are_json_405s() {
    let app = spawn_app().await;
    let (code, _) = error_of(
        app.anonymous().get("/api/v1/auth/login").await,
        StatusCode::METHOD_NOT_ALLOWED,
    )
    .await;
    assert_eq!(code, "method_not_allowed");
}

#[tokio::test]
async fn bodies_must_be_json_and_small() {
    let app = spawn_app().await;
    let anon = app.anonymous();
    let r = anon
        .post_raw("/api/v1/auth/login", "text/plain", b"email=a".to_vec())
        .await;
    let (code, _) = error_of(r, StatusCode::UNSUPPORTED_MEDIA_TYPE).await;
    assert_eq!(code, "unsupported_media_type");
    let r = anon
        .post_raw(
            "/api/v1/auth/login",
            "application/json",
            b"{\"email\":".to_vec(),
        )
        .await;
    let (code, _) = error_of(r, StatusCode::BAD_REQUEST).await;
    assert_eq!(code, "malformed_json");
    let big = vec![b' '; 10 * 1024 * 1024];
    let r = anon
        .post_raw("/api/v1/auth/login", "application/json", big)
        .await;
    let (code, field) = error_of(r, StatusCode::PAYLOAD_TOO_LARGE).await;
    assert_eq!(code, "payload_too_large");
    assert_eq!(field.as_deref(), Some("body"));
}
