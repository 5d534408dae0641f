//! Issue 7 (5): a student cannot open the instructor pages. The menu does not offer them and
//! the page says so — but that alone proves nothing, so the requests those pages make are
//! sent from the student's own browser session and the server must refuse them: 403 for the
//! instructor's actions, and another trainee's data — their records, their cohort, the
//! cohort's analytics — stays out of reach (404: the server does not confirm that records
//! outside the actor's scope exist).

use e2e::{ApiClient, Browser, Server};
use fantoccini::Locator;
use serde_json::json;
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_student_cannot_open_the_instructor_pages() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    // A second student at the demo site, whose data the first must not reach.
    let instructor = ApiClient::login(&server, "instructor@demo.local", "demo").await?;
    let (status, other) = instructor
        .post_json(
            "/api/v1/users",
            &json!({"email": "other@demo.local", "name": "Other Student", "role": "student"}),
        )
        .await?;
    assert_eq!(status, 201, "instructor invites a student: {other}");
    let other_id = other["id"]
        .as_i64()
        .or_else(|| other["user"]["id"].as_i64())
        .ok_or_else(|| anyhow::anyhow!("invite answer without an id: {other}"))?;

    let b = Browser::start().await?;
    b.login(&server, "student@demo.local", "demo").await?;
    let nav = b.client.find(Locator::Css("nav#nav")).await?;
    assert_eq!(nav.attr("data-role").await?.as_deref(), Some("student"));
    // The app above booted under the server's Content-Security-Policy: its inline boot module
    // allowed by hash, the wasm compiled under 'wasm-unsafe-eval', the API on 'self'.
    let csp = b
        .client
        .execute_async(
            r#"const done = arguments[arguments.length - 1];
               fetch("/").then(r => done(r.headers.get("content-security-policy"))).catch(e => done(String(e)));"#,
            vec![],
        )
        .await?;
    let csp = csp.as_str().unwrap_or_default();
    assert!(
        csp.contains("'wasm-unsafe-eval'")
            && csp.contains("'sha256-")
            && !csp.contains("'unsafe-eval'"),
        "the page is served under the CSP: {csp}"
    );
    for href in ["/instructor", "/cohort"] {
        assert!(
            nav.find_all(Locator::Css(&format!("a[href=\"{href}\"]")))
                .await?
                .is_empty(),
            "the student's menu offers {href}"
        );
    }
    for (path, shot) in [
        ("/instructor", "student-instructor-refused"),
        ("/cohort", "student-cohort-refused"),
    ] {
        b.open(&server, path).await?;
        b.wait_css("#forbidden", T).await?;
        assert!(
            b.client
                .find_all(Locator::Css("#device-panel, #cohort-page"))
                .await?
                .is_empty(),
            "no instructor content rendered at {path}"
        );
        let s = b.screenshot(shot).await?;
        eprintln!("screenshot: {}", s.display());
    }

    // What the instructor pages send, from this browser (student cookie, student CSRF token);
    // the bodies are valid ones (the instructor's own requests succeed with them), so the
    // refusal is about the role, not the input.
    let instructor_id = instructor.my_id().await?;
    let cohorts = instructor.get_json("/api/v1/cohorts").await?;
    let cohort = cohorts[0]["id"]
        .as_i64()
        .ok_or_else(|| anyhow::anyhow!("the demo instructor has no cohort: {cohorts}"))?;
    let refused: Vec<(&str, String, serde_json::Value)> = vec![
        // Device panel: a new version of a parameter set.
        (
            "POST",
            "/api/v1/parameter-sets".into(),
            json!({"name": "arm-custom", "trainer": "arm", "params": {"tau_avg_nm": 1.2}}),
        ),
        // Cohort dashboard: invite a trainee, create a cohort, add a member.
        (
            "POST",
            "/api/v1/users".into(),
            json!({"email": "x@demo.local", "name": "X", "role": "student"}),
        ),
        (
            "POST",
            "/api/v1/cohorts".into(),
            json!({"name": "Mine", "instructor_id": instructor_id}),
        ),
        (
            "POST",
            format!("/api/v1/cohorts/{cohort}/members"),
            json!({"user_id": other_id}),
        ),
    ];
    for (method, path, body) in refused {
        let (status, body) = b.fetch(method, &path, Some(body)).await?;
        assert_eq!(status, 403, "{method} {path} as a student: {body}");
        assert_eq!(
            body["error"]["code"], "forbidden",
            "{method} {path}: {body}"
        );
    }
    // The cohort dashboard's drill-down reads another trainee's records: out of scope.
    for path in [
        format!("/api/v1/curriculum/progress?user={other_id}"),
        format!("/api/v1/users/{other_id}"),
    ] {
        let (status, body) = b.fetch("GET", &path, None).await?;
        assert_eq!(status, 404, "GET {path} as a student: {body}");
    }
    // The cohort dashboard's analytics of a cohort the student is not in (the other
    // student's): the server refuses them, naming the `cohort` filter, where the cohort's
    // instructor gets them. (The analytics API scopes rather than forbids: a student may read
    // analytics of their own records, so the refusal of someone else's cohort is 404 — the
    // server does not confirm that the cohort exists — not 403.)
    let (status, theirs) = instructor
        .post_json(
            "/api/v1/cohorts",
            &json!({"name": "Other cohort", "instructor_id": instructor_id}),
        )
        .await?;
    assert_eq!(status, 201, "instructor creates a cohort: {theirs}");
    let theirs = theirs["id"]
        .as_i64()
        .ok_or_else(|| anyhow::anyhow!("cohort without an id: {theirs}"))?;
    let (status, body) = instructor
        .post_json(
            &format!("/api/v1/cohorts/{theirs}/members"),
            &json!({"user_id": other_id}),
        )
        .await?;
    assert_eq!(status, 204, "instructor adds the other student: {body}");
    let (status, body) = b
        .fetch("GET", &format!("/api/v1/cohorts/{theirs}"), None)
        .await?;
    assert_eq!(status, 404, "the other cohort as a student: {body}");
    let instruments = instructor.get_json("/api/v1/instruments").await?;
    let instrument = instruments[0]["id"]
        .as_i64()
        .ok_or_else(|| anyhow::anyhow!("no questionnaire to summarise: {instruments}"))?;
    // Likert summarises one questionnaire: it takes the instrument as well.
    for (analysis, more) in [
        ("classification", String::new()),
        ("reflex", String::new()),
        ("clonus", String::new()),
        ("likert", format!("&instrument={instrument}")),
        ("learning-curves", String::new()),
    ] {
        let path = format!("/api/v1/analytics/{analysis}?cohort={theirs}{more}");
        instructor
            .get_json(&path)
            .await
            .map_err(|e| e.context(format!("the instructor reads {path}")))?;
        let (status, body) = b.fetch("GET", &path, None).await?;
        assert_eq!(status, 404, "GET {path} as a student: {body}");
        assert_eq!(
            (&body["error"]["code"], &body["error"]["field"]),
            (&json!("not_found"), &json!("cohort")),
            "GET {path}: {body}"
        );
    }
    // A test for another trainee cannot be started either.
    let (status, body) = b
        .fetch(
            "POST",
            "/api/v1/sessions",
            Some(json!({"trainee_id": other_id, "device": "arm-1", "mode": "classification", "protocol": "arm-classification"})),
        )
        .await?;
    assert_eq!(
        status, 404,
        "a student starts a test for someone else: {body}"
    );
    // The same browser's own reads still work, so the refusals above are about the role.
    let (status, _) = b.fetch("GET", "/api/v1/curriculum/progress", None).await?;
    assert_eq!(status, 200);
    b.close().await?;
    Ok(())
}
