//! Issue 21: axe-core on every page for every role. Each demo role logs in in real Chromium
//! and visits every page its menu offers, its account page and the detail pages those lead to
//! (a device's live view, a trial, a study and its results); the login page is checked logged
//! out. On each, axe-core 4.12 (the `axe.min.js` that `axe-playwright-python` ships, installed
//! by `cargo xtask test` into the test virtualenv) runs the WCAG 2.1 A and AA rules; the test
//! fails on any violation, listing every one with the page, rule, impact and elements.

use e2e::{Browser, Server, axe_source, start_gateway};
use fantoccini::Locator;
use std::collections::BTreeSet;
use std::time::Duration;

const ROLES: [&str; 4] = ["student", "instructor", "researcher", "admin"];

/// Waits for the page's heading and its first data, then runs axe-core on it.
async fn check(b: &Browser, axe: &str, page: &str) -> anyhow::Result<Vec<String>> {
    b.wait_css("main h1, main h2", Duration::from_secs(20))
        .await
        .map_err(|e| anyhow::anyhow!("{page}: {e}"))?;
    // Resources load after the heading; the pages poll every second or so.
    tokio::time::sleep(Duration::from_millis(800)).await;
    b.axe_violations(axe, page).await
}

/// At 820 px (a tablet) the page must not scroll sideways: its content fits, or scrolls inside
/// its own box. The administration pages are also saved as screenshots at 1366 and 820 px.
async fn at_tablet_width(b: &Browser, role: &str, page: &str) -> anyhow::Result<Option<String>> {
    let slug = page.trim_matches('/').replace('/', "-");
    let admin_page = role == "admin"
        && ["users", "cohorts", "devices", "audit", "account"].contains(&slug.as_str());
    if admin_page {
        b.client.set_window_size(1366, 900).await?;
        tokio::time::sleep(Duration::from_millis(300)).await;
        let shot = b.screenshot(&format!("admin-{slug}-1366")).await?;
        eprintln!("screenshot: {}", shot.display());
    }
    b.client.set_window_size(820, 1000).await?;
    tokio::time::sleep(Duration::from_millis(400)).await;
    let widths = b
        .client
        .execute(
            "return [document.documentElement.scrollWidth, document.documentElement.clientWidth];",
            vec![],
        )
        .await?;
    if admin_page {
        let shot = b.screenshot(&format!("admin-{slug}-820")).await?;
        eprintln!("screenshot: {}", shot.display());
    }
    b.client.set_window_size(1280, 900).await?;
    let (scroll, client) = (
        widths[0].as_u64().unwrap_or(0),
        widths[1].as_u64().unwrap_or(0),
    );
    Ok((scroll > client).then(|| format!("{role} {page}: {scroll} px of content in {client} px")))
}

/// The first link on the page whose address starts with `prefix` (and is not `prefix` alone).
async fn first_link(b: &Browser, prefix: &str, containing: &str) -> anyhow::Result<Option<String>> {
    for a in b
        .client
        .find_all(Locator::Css(&format!("main a[href^=\"{prefix}\"]")))
        .await?
    {
        if let Some(h) = a.attr("href").await?
            && h.len() > prefix.len()
            && h.contains(containing)
        {
            return Ok(Some(h));
        }
    }
    Ok(None)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_page_of_every_role_passes_axe_core() -> anyhow::Result<()> {
    let axe = axe_source()?;
    let server = Server::start(true).await?;
    // A trial to open, and a device whose live view to check.
    let _arm = start_gateway(&server, "demo", "arm-1", "arm", &["--autopilot"])?;
    let admin = e2e::ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let researcher = e2e::ApiClient::login(&server, "researcher@demo.local", "demo").await?;
    let (status, study) = researcher
        .post_json(
            "/api/v1/studies",
            &serde_json::json!({"code": "a11y-walk", "title": "Accessibility walk"}),
        )
        .await?;
    anyhow::ensure!(status == 201, "a study for the walk: {status} {study}");
    e2e::eventually(Duration::from_secs(60), "a stored trial", || {
        let api = &admin;
        async move {
            let v = api.get_json("/api/v1/trials?limit=1").await?;
            Ok(v.as_array().is_some_and(|a| !a.is_empty()).then_some(()))
        }
    })
    .await?;

    let mut violations = vec![];
    let mut overflows = vec![];
    let mut visited: Vec<String> = vec![];
    let b = Browser::start().await?;
    b.open(&server, "/login").await?;
    violations.extend(check(&b, &axe, "logged out /login").await?);
    visited.push("logged out /login".into());
    // The check itself can fail: an unlabelled image and an unnamed button, put on the page,
    // are found.
    b.client
        .execute(
            "const m = document.querySelector('main'); \
             m.insertAdjacentHTML('beforeend', '<img id=\"planted\" src=\"/x.png\"><button id=\"planted-b\"></button>');",
            vec![],
        )
        .await?;
    let planted = check(&b, &axe, "planted").await?;
    for rule in ["image-alt", "button-name"] {
        anyhow::ensure!(
            planted.iter().any(|v| v.contains(&format!(": {rule} "))),
            "axe did not find the planted {rule}: {planted:?}"
        );
    }
    for role in ROLES {
        b.login(&server, &format!("{role}@demo.local"), "demo")
            .await?;
        let mut pages: BTreeSet<String> = BTreeSet::new();
        for a in b
            .client
            .find_all(Locator::Css("nav#nav a[href^=\"/\"]"))
            .await?
        {
            if let Some(h) = a.attr("href").await? {
                pages.insert(h);
            }
        }
        pages.insert("/account".into());
        let mut queue: Vec<String> = pages.iter().cloned().collect();
        let mut seen = BTreeSet::new();
        while let Some(page) = queue.pop() {
            if !seen.insert(page.clone()) {
                continue;
            }
            b.open(&server, &page).await?;
            violations.extend(check(&b, &axe, &format!("{role} {page}")).await?);
            visited.push(format!("{role} {page}"));
            overflows.extend(at_tablet_width(&b, role, &page).await?);
            // The detail pages the list pages lead to.
            let follow = match page.as_str() {
                "/devices" => first_link(&b, "/devices/", "/live").await?,
                "/history" => first_link(&b, "/trials/", "").await?,
                "/studies" => first_link(&b, "/studies/", "").await?,
                p if p.starts_with("/studies/") && !p.ends_with("/results") => {
                    Some(format!("{p}/results"))
                }
                _ => None,
            };
            queue.extend(follow);
        }
        b.client
            .find(Locator::Css("#logout"))
            .await?
            .click()
            .await?;
        b.wait_css("#email", Duration::from_secs(20)).await?;
    }
    println!(
        "axe-core 4.12 on {} pages: {} violations\n{}",
        visited.len(),
        violations.len(),
        visited.join("\n")
    );
    anyhow::ensure!(
        overflows.is_empty(),
        "pages wider than an 820 px window:\n{}",
        overflows.join("\n")
    );
    anyhow::ensure!(
        violations.is_empty(),
        "{} accessibility violations:\n{}",
        violations.len(),
        violations.join("\n")
    );
    Ok(())
}
