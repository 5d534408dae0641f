use crate::helpers::*;

#[tokio::test]
async fn the_web_bundle_is_served_with_spa_fallback() {
    let app = spawn_app().await;
    let anon = app.anonymous();
    let r = anon.get("/").await;
    assert_eq!(r.status(), 200);
    assert!(r.text().await.unwrap().contains("index"));
    // Client-side routes fall back to index.html.
    let r = anon.get("/devices/arm-1").await;
    assert_eq!(r.status(), 200);
    assert!(r.text().await.unwrap().contains("index"));
}

#[tokio::test]
async fn precompressed_files_are_served_when_accepted() {
    let app = spawn_app().await;
    let plain = reqwest::Client::new();
    let url = format!("{}/app.js", app.base);
    let r = plain.get(&url).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.headers().get("content-encoding").is_none());
    assert_eq!(r.text().await.unwrap(), "console.log('plain');");
    let r = plain
        .get(&url)
        .header("accept-encoding", "gzip")
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers().get("content-encoding").unwrap(), "gzip");
    let bytes = r.bytes().await.unwrap();
    let mut out = String::new();
    std::io::Read::read_to_string(&mut flate2::read::GzDecoder::new(&bytes[..]), &mut out).unwrap();
    assert_eq!(out, "console.log('from gzip');");
}
