//! Issue 7 (researcher): a researcher picks a study on `/research` and downloads one of its
//! de-identified exports. The page counts the rows as they stream in against the server's
//! count ("n of N rows", a `<progress>`), then offers the file as a link. The count it ends on
//! must be the server's `X-Total-Rows` for the same export (asked here with the researcher's
//! own cookie), and the file behind the link must be byte for byte what the server sends.
//! The study has enough participants for the CSV to span several of the server's 64 KiB
//! chunks, so rows cut across chunk boundaries are counted too.

use e2e::{ApiClient, Browser, Server};
use fantoccini::Locator;
use futures::{StreamExt, TryStreamExt};
use serde_json::json;
use std::time::Duration;

const T: Duration = Duration::from_secs(60);
/// Participants of the study: each line of `participants.csv` is about 60 bytes, so this is
/// a little over two 64 KiB chunks.
const PARTICIPANTS: u64 = 2400;

/// `X-Total-Rows` and the body of an export, read with `client`'s session.
async fn server_export(
    client: &ApiClient,
    server: &Server,
    path: &str,
) -> anyhow::Result<(u64, String)> {
    let res = client.http.get(server.url(path)).send().await?;
    anyhow::ensure!(res.status() == 200, "GET {path}: {}", res.status());
    let total = res
        .headers()
        .get("x-total-rows")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok())
        .ok_or_else(|| anyhow::anyhow!("GET {path}: no X-Total-Rows"))?;
    Ok((total, res.text().await?))
}

/// Waits until the export of `stem` has ended; a failed one fails the test with its message.
async fn wait_done(b: &Browser, stem: &str) -> anyhow::Result<()> {
    let li = format!("#export-{stem}");
    let state = b
        .wait_attr(&li, "data-state", T, |s| s == "done" || s == "failed")
        .await?;
    if state == "failed" {
        let text = b
            .client
            .find(Locator::Css(&format!("#export-error-{stem}")))
            .await?
            .text()
            .await?;
        anyhow::bail!("the export of {stem} failed in the page: {text}");
    }
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_researcher_downloads_a_study_export_with_progress() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let researcher = ApiClient::login(&server, "researcher@demo.local", "demo").await?;
    let (status, study) = researcher
        .post_json(
            "/api/v1/studies",
            &json!({"code": "dtr-grading", "title": "DTR grading across sites"}),
        )
        .await?;
    assert_eq!(status, 201, "the researcher creates a study: {study}");
    let study_id = study["id"]
        .as_i64()
        .ok_or_else(|| anyhow::anyhow!("study without an id: {study}"))?;

    // The demo site's instructor invites trainees and enrols them with their consent.
    let instructor = ApiClient::login(&server, "instructor@demo.local", "demo").await?;
    let instructor = &instructor;
    futures::stream::iter(0..PARTICIPANTS)
        .map(|i| async move {
            let (status, invited) = instructor
                .post_json(
                    "/api/v1/users",
                    &json!({"email": format!("p{i}@demo.local"), "name": format!("Participant {i}"), "role": "student"}),
                )
                .await?;
            anyhow::ensure!(status == 201, "invite {i}: {status} {invited}");
            let id = invited["user"]["id"]
                .as_i64()
                .ok_or_else(|| anyhow::anyhow!("invitation without a user id: {invited}"))?;
            let (status, enrolled) = instructor
                .post_json(
                    &format!("/api/v1/studies/{study_id}/participants"),
                    &json!({"user_id": id, "consent_version": "v1"}),
                )
                .await?;
            anyhow::ensure!(status == 201, "enrol {i}: {status} {enrolled}");
            Ok(())
        })
        .buffer_unordered(8)
        .try_collect::<Vec<()>>()
        .await?;

    let b = Browser::start().await?;
    b.login(&server, "researcher@demo.local", "demo").await?;
    b.wait_css("nav#nav a[href=\"/research\"]", T)
        .await?
        .click()
        .await?;
    b.wait_css(&format!("#study-select option[value=\"{study_id}\"]"), T)
        .await?;
    b.wait_css("#exports-hint", T).await?;
    b.client
        .find(Locator::Css("#study-select"))
        .await?
        .select_by_value(&study_id.to_string())
        .await?;
    b.wait_css("#export-files #export-participants", T).await?;
    // Every file the server offers for a study is listed, and nothing is running yet.
    for file in protocol::api::STUDY_EXPORT_FILES {
        let stem = file.trim_end_matches(".csv");
        assert_eq!(
            b.attr(&format!("#export-{stem}"), "data-state")
                .await?
                .as_deref(),
            Some("idle"),
            "{file} is listed, idle"
        );
    }

    // Every value the row's state and row count take, as the page sets them (a mutation
    // record keeps the value each change replaced; the last value is read at the end).
    b.client
        .execute(
            "const el = document.querySelector('#export-participants');
             window.nmtSeen = {state: [], rows: []};
             new MutationObserver(records => {
                 for (const r of records) {
                     const key = r.attributeName === 'data-state' ? 'state' : 'rows';
                     window.nmtSeen[key].push(r.oldValue);
                 }
             }).observe(el, {attributes: true, attributeOldValue: true,
                             attributeFilter: ['data-state', 'data-rows']});",
            vec![],
        )
        .await?;
    b.client
        .find(Locator::Css("#export-start-participants"))
        .await?
        .click()
        .await?;
    wait_done(&b, "participants").await?;
    let seen = b
        .client
        .execute(
            "const el = document.querySelector('#export-participants');
             return {state: [...window.nmtSeen.state, el.getAttribute('data-state')],
                     rows: [...window.nmtSeen.rows, el.getAttribute('data-rows')]};",
            vec![],
        )
        .await?;
    let values = |key: &str| -> Vec<Option<String>> {
        seen[key]
            .as_array()
            .map(|a| a.iter().map(|v| v.as_str().map(str::to_owned)).collect())
            .unwrap_or_default()
    };
    let mut states: Vec<String> = values("state").into_iter().flatten().collect();
    states.dedup();
    assert_eq!(
        states,
        ["idle", "counting", "reading", "done"],
        "the export's phases"
    );
    // The count came first (rows start at 0 of N), then rows only grew.
    let counted: Vec<u64> = values("rows")
        .into_iter()
        .flatten()
        .map(|v| v.parse())
        .collect::<Result<_, _>>()?;
    assert_eq!(
        counted.first(),
        Some(&0),
        "rows counted from 0: {counted:?}"
    );
    assert!(
        counted.windows(2).all(|w| w[0] <= w[1]),
        "rows never go back: {counted:?}"
    );
    eprintln!("rows shown while reading: {counted:?}");

    // What the page shows at the end.
    let bar = b
        .wait_css("progress#export-progress-participants", T)
        .await?;
    let value: u64 = bar.attr("value").await?.unwrap_or_default().parse()?;
    let max: u64 = bar.attr("max").await?.unwrap_or_default().parse()?;
    let rows: u64 = b
        .attr("#export-participants", "data-rows")
        .await?
        .unwrap_or_default()
        .parse()?;
    let total: u64 = b
        .attr("#export-participants", "data-total")
        .await?
        .unwrap_or_default()
        .parse()?;
    let words = b
        .client
        .find(Locator::Css("#export-rows-participants"))
        .await?
        .text()
        .await?;

    // What the server says for the same export, with the researcher's cookie.
    let path = format!("/api/v1/exports/studies/{study_id}/participants.csv");
    let (server_total, server_body) = server_export(&researcher, &server, &path).await?;
    assert_eq!(server_total, PARTICIPANTS, "every enrolled participant");
    assert_eq!(
        (rows, total, value, max),
        (server_total, server_total, server_total, server_total),
        "rows, total and bar of the page against X-Total-Rows"
    );
    assert!(
        words.starts_with(&format!("{server_total} of {server_total} rows")),
        "{words}"
    );
    let head = researcher
        .http
        .head(server.url(&path))
        .send()
        .await?
        .headers()
        .get("x-total-rows")
        .and_then(|v| v.to_str().ok().map(str::to_owned));
    assert_eq!(head, Some(server_total.to_string()), "HEAD gives the count");
    assert!(
        server_body.len() > 2 * 64 * 1024,
        "the export spans several chunks ({} bytes)",
        server_body.len()
    );

    // The link saves the file the server sent.
    let link = b.wait_css("a#export-link-participants", T).await?;
    assert_eq!(
        link.attr("download").await?,
        Some(format!("study-{study_id}-participants.csv"))
    );
    let href = link.attr("href").await?.unwrap_or_default();
    assert!(href.starts_with("blob:"), "an object URL: {href}");
    let saved = b
        .client
        .execute_async(
            "const [href, done] = arguments; fetch(href).then(r => r.text()).then(done, e => done(String(e)));",
            vec![json!(href)],
        )
        .await?;
    let saved = saved.as_str().unwrap_or_default();
    assert_eq!(saved.len(), server_body.len(), "the saved file's size");
    assert!(
        saved == server_body,
        "the saved file is the server's export"
    );
    assert_eq!(
        saved.lines().count() as u64,
        PARTICIPANTS + 1,
        "header + rows"
    );
    assert!(
        saved.lines().skip(1).all(|l| l.starts_with("S-")) && !saved.contains("@demo.local"),
        "de-identified: pseudonyms, no e-mails"
    );

    // An empty export is complete at once: 0 of 0 rows, and still a file (the header).
    b.client
        .find(Locator::Css("#export-start-judgments"))
        .await?
        .click()
        .await?;
    wait_done(&b, "judgments").await?;
    let (judgments, _) = server_export(
        &researcher,
        &server,
        &format!("/api/v1/exports/studies/{study_id}/judgments.csv"),
    )
    .await?;
    assert_eq!(
        b.attr("#export-judgments", "data-rows").await?,
        Some(judgments.to_string())
    );
    b.wait_css("a#export-link-judgments", T).await?;

    // The study's xAPI statements: counted by statement lines, against the same header.
    b.client
        .find(Locator::Css("#export-start-xapi"))
        .await?
        .click()
        .await?;
    wait_done(&b, "xapi").await?;
    let (statements, body) = server_export(
        &researcher,
        &server,
        &format!("/api/v1/exports/xapi.json?study={study_id}"),
    )
    .await?;
    let array: serde_json::Value = serde_json::from_str(&body)?;
    assert_eq!(array.as_array().map(Vec::len), Some(statements as usize));
    assert_eq!(
        b.attr("#export-xapi", "data-rows").await?,
        Some(statements.to_string())
    );
    assert_eq!(
        b.attr("a#export-link-xapi", "download").await?,
        Some("xapi-statements.json".to_owned())
    );

    b.scroll_to("#exports").await?;
    let s = b.screenshot("research-export").await?;
    eprintln!("screenshot: {}", s.display());

    // At tablet width the page still fits: nothing wider than the screen, the bar and the
    // link on screen.
    b.client.set_window_size(820, 1180).await?;
    let overflow = b
        .client
        .execute(
            "const d = document.documentElement; return d.scrollWidth - d.clientWidth;",
            vec![],
        )
        .await?;
    assert!(
        overflow.as_i64().is_some_and(|o| o <= 0),
        "the research page is wider than a tablet by {overflow} px"
    );
    for css in [
        "progress#export-progress-participants",
        "a#export-link-participants",
        "#study-select",
    ] {
        assert!(
            b.client
                .find(Locator::Css(css))
                .await?
                .is_displayed()
                .await?,
            "{css} shown at tablet width"
        );
    }
    b.scroll_to("#exports").await?;
    let s = b.screenshot("research-export-tablet").await?;
    eprintln!("screenshot: {}", s.display());
    b.close().await?;
    Ok(())
}
