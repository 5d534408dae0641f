use crate::helpers::spawn_app;

#[tokio::test]
async fn health_answers_ok_with_the_version() {
    let app = spawn_app().await;
    let r = app.anonymous().get("/api/health").await;
    assert_eq!(r.status(), 200);
    let v: serde_json::Value = r.json().await.unwrap();
    assert_eq!(v["status"], "ok");
    assert_eq!(v["version"], env!("CARGO_PKG_VERSION"));
}

#[tokio::test]
async fn the_openapi_document_lists_the_contract_endpoints() {
    let app = spawn_app().await;
    let r = app.anonymous().get("/api/v1/openapi.json").await;
    assert_eq!(r.status(), 200);
    let v: serde_json::Value = r.json().await.unwrap();
    assert!(v["openapi"].as_str().unwrap().starts_with("3."));
    for path in ["/api/health", "/api/v1/auth/login", "/api/v1/devices"] {
        assert!(v["paths"].get(path).is_some(), "{path} documented");
    }
}
