//! Issue 18 (accounts in the web app) and issue 21 (administration in the browser), in real
//! Chromium against the real server: an administrator invites a user, who sets a password
//! through the one-time link (a too-short one refused with the server's words beside the
//! field) and logs in; the administrator disables them (their session ends, their login is
//! refused), re-enables them, changes their role, issues a reset link that works once, and
//! ends their sessions. A user changes their own password (a wrong current one refused; their
//! other sessions end). An instructor makes a cohort and changes its members. The audit page
//! lists the logins just made, newest first. And at 1366×900 the instructor's "Log out" stays
//! on the header's first row.

use e2e::{ApiClient, Browser, Server, eventually};
use fantoccini::Locator;
use serde_json::{Value, json};
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

async fn type_into(b: &Browser, css: &str, text: &str) -> anyhow::Result<()> {
    let el = b.wait_css(css, T).await?;
    el.clear().await?;
    el.send_keys(text).await?;
    Ok(())
}

async fn click(b: &Browser, css: &str) -> anyhow::Result<()> {
    b.wait_css(css, T).await?.click().await?;
    Ok(())
}

async fn text_of(b: &Browser, css: &str) -> anyhow::Result<String> {
    Ok(b.wait_css(css, T).await?.text().await?)
}

fn row(email: &str) -> String {
    format!("#users tr.user[data-email=\"{email}\"]")
}

/// Asks for an action on a user's row, checks that nothing happened before the confirmation,
/// then confirms it.
async fn confirmed(b: &Browser, email: &str, button: &str, action: &str) -> anyhow::Result<()> {
    let row = row(email);
    let before = b.attr(&row, "data-status").await?;
    let notice = "#user-action-result .notice";
    let said_before = match b.client.find(Locator::Css(notice)).await {
        Ok(el) => Some(el.text().await?),
        Err(_) => None,
    };
    click(b, &format!("{row} button.{button}")).await?;
    b.wait_css(&format!("{row} .confirm[data-action=\"{action}\"]"), T)
        .await?;
    anyhow::ensure!(
        b.attr(&row, "data-status").await? == before,
        "{action} took effect before it was confirmed"
    );
    click(b, &format!("{row} .confirm button.confirm-yes")).await?;
    // The answer to this action, not the last one's.
    eventually(T, "the action's answer", || {
        let said_before = said_before.clone();
        async move {
            let now = match b.client.find(Locator::Css(notice)).await {
                Ok(el) => Some(el.text().await?),
                Err(_) => None,
            };
            Ok(now.filter(|n| Some(n) != said_before.as_ref()).map(|_| ()))
        }
    })
    .await?;
    Ok(())
}

async fn status_is(b: &Browser, email: &str, status: &str) -> anyhow::Result<()> {
    b.wait_attr(&row(email), "data-status", T, |s| s == status)
        .await?;
    Ok(())
}

/// The one-time link on the page, as shown once.
async fn one_time_link(b: &Browser, kind: &str) -> anyhow::Result<String> {
    b.wait_css(&format!("#one-time-link[data-kind=\"{kind}\"]"), T)
        .await?;
    let url = b
        .wait_css("#one-time-url", T)
        .await?
        .prop("value")
        .await?
        .unwrap_or_default();
    anyhow::ensure!(
        url.contains("/set-password#") && url.len() > 64,
        "not a one-time link: {url:?}"
    );
    Ok(url)
}

/// Sets a password on a `/set-password#…` page; `None` when it was accepted, else the field
/// error shown (or the form's error) in words.
async fn set_password(b: &Browser, link: &str, password: &str) -> anyhow::Result<Option<String>> {
    // From elsewhere: a link that differs from the current address only in its fragment
    // would not load the page again.
    b.client.goto("about:blank").await?;
    b.client.goto(link).await?;
    type_into(b, "#password", password).await?;
    let address = b.client.current_url().await?;
    anyhow::ensure!(
        address.fragment().is_none(),
        "the token stays in the address bar: {address}"
    );
    type_into(b, "#confirm_password", password).await?;
    click(b, "button#set-password").await?;
    let shown = b
        .wait_css(
            "#password-set, #password-error, #set-password-page .error",
            T,
        )
        .await?;
    if shown.attr("id").await?.as_deref() == Some("password-set") {
        return Ok(None);
    }
    Ok(Some(shown.text().await?))
}

/// Tries the login form; the menu on success, the error's words otherwise.
async fn try_login(
    b: &Browser,
    server: &Server,
    email: &str,
    pw: &str,
) -> anyhow::Result<Result<(), String>> {
    b.open(server, "/login").await?;
    type_into(b, "#email", email).await?;
    type_into(b, "#password", pw).await?;
    click(b, "button#login").await?;
    let shown = b.wait_css("nav#nav, #login-error .error", T).await?;
    if shown.attr("id").await?.as_deref() == Some("nav") {
        Ok(Ok(()))
    } else {
        Ok(Err(shown.text().await?))
    }
}

/// Issue 21: "Log out" (and the name beside it) on the same row as the menu's first link,
/// however many links the role has: the menu wraps inside its own space.
async fn logout_on_the_first_row(b: &Browser) -> anyhow::Result<()> {
    let rows = b
        .client
        .execute(
            "const l = document.querySelector('#logout').getBoundingClientRect();
             const n = document.querySelector('nav#nav li').getBoundingClientRect();
             const w = document.documentElement.clientWidth;
             return [l.top, l.bottom, n.top, n.bottom, w];",
            vec![],
        )
        .await?;
    let f = |i: usize| rows[i].as_f64().unwrap_or(f64::NAN);
    eprintln!(
        "header at width {}: logout {}–{}, first link {}–{}",
        f(4),
        f(0),
        f(1),
        f(2),
        f(3)
    );
    anyhow::ensure!(
        f(0) < f(3) && f(2) < f(1),
        "\"Log out\" is not on the first link's row: {rows:?}"
    );
    Ok(())
}

async fn me_status(b: &Browser) -> anyhow::Result<u16> {
    Ok(b.fetch("GET", "/api/v1/auth/me", None).await?.0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_admin_invites_disables_re_enables_promotes_and_resets_a_user() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let admin = Browser::start().await?;
    admin.client.set_window_size(1366, 900).await?;
    admin.login(&server, "admin@demo.local", "demo").await?;
    // The administrator's menu is the longest.
    logout_on_the_first_row(&admin).await?;
    let nav = admin.wait_css("nav#nav", T).await?;
    for href in ["/users", "/audit", "/cohorts"] {
        nav.find(Locator::Css(&format!("a[href=\"{href}\"]")))
            .await
            .map_err(|e| anyhow::anyhow!("the admin's menu has no {href}: {e}"))?;
    }
    click(&admin, "nav#nav a[href=\"/users\"]").await?;
    admin.wait_css("#users tr.user", T).await?;

    // An invitation with a bad address is refused in the server's words, beside the field.
    type_into(&admin, "#invite-email", "not-an-address").await?;
    type_into(&admin, "#invite-name", "New Person").await?;
    click(&admin, "button#invite").await?;
    let refusal = text_of(&admin, "#email-error").await?;
    anyhow::ensure!(!refusal.trim().is_empty(), "no words for the bad address");

    let email = "new.person@demo.local";
    type_into(&admin, "#invite-email", email).await?;
    admin
        .client
        .find(Locator::Css("#invite-role"))
        .await?
        .select_by_value("student")
        .await?;
    click(&admin, "button#invite").await?;
    let invite = one_time_link(&admin, "invitation").await?;
    click(&admin, "#copy-link").await?;
    admin.wait_css("#copied", T).await?;
    status_is(&admin, email, "pending").await?;
    eprintln!(
        "screenshot: {}",
        admin.screenshot("accounts-invited").await?.display()
    );

    // The invitee, in a browser of their own.
    let user = Browser::start().await?;
    let refused = set_password(&user, &invite, "short").await?;
    let words = refused.ok_or_else(|| anyhow::anyhow!("a 5-character password was accepted"))?;
    anyhow::ensure!(
        words.contains("12"),
        "the policy's words should say how long: {words:?}"
    );
    anyhow::ensure!(
        user.attr("#password", "aria-invalid").await?.as_deref() == Some("true"),
        "the refused field is not marked invalid"
    );
    eprintln!(
        "screenshot: {}",
        user.screenshot("accounts-password-too-short")
            .await?
            .display()
    );
    // The refusal did not use the link up.
    let first_password = "violet tractor morning 41";
    anyhow::ensure!(
        set_password(&user, &invite, first_password)
            .await?
            .is_none(),
        "the invitee's good password was refused"
    );
    click(&user, "#to-login").await?;
    try_login(&user, &server, email, first_password)
        .await?
        .map_err(|e| anyhow::anyhow!("the invitee cannot log in: {e}"))?;
    assert_eq!(
        user.attr("nav#nav", "data-role").await?.as_deref(),
        Some("student")
    );

    // Disabled: their session ends at once and the login is refused.
    admin.open(&server, "/users").await?;
    status_is(&admin, email, "active").await?;
    confirmed(&admin, email, "disable", "disable").await?;
    status_is(&admin, email, "disabled").await?;
    eprintln!(
        "screenshot: {}",
        admin.screenshot("accounts-disabled").await?.display()
    );
    assert_eq!(
        me_status(&user).await?,
        401,
        "the disabled user's session lives on"
    );
    assert!(
        try_login(&user, &server, email, first_password)
            .await?
            .is_err(),
        "a disabled user logged in"
    );

    // Re-enabled: the same password works again.
    confirmed(&admin, email, "enable", "enable").await?;
    status_is(&admin, email, "active").await?;
    try_login(&user, &server, email, first_password)
        .await?
        .map_err(|e| anyhow::anyhow!("the re-enabled user cannot log in: {e}"))?;

    // A role change ends the session; the next login carries the new role.
    let role_select = format!("{} select.role-select", row(email));
    admin
        .client
        .find(Locator::Css(&role_select))
        .await?
        .select_by_value("instructor")
        .await?;
    confirmed(&admin, email, "change-role", "role").await?;
    admin
        .wait_attr(&row(email), "data-role", T, |r| r == "instructor")
        .await?;
    assert_eq!(
        me_status(&user).await?,
        401,
        "the old role's session lives on"
    );
    try_login(&user, &server, email, first_password)
        .await?
        .map_err(|e| anyhow::anyhow!("login after the role change: {e}"))?;
    assert_eq!(
        user.attr("nav#nav", "data-role").await?.as_deref(),
        Some("instructor")
    );

    // A reset: the old password stops, the link sets a new one once.
    confirmed(&admin, email, "reset", "reset").await?;
    let reset = one_time_link(&admin, "reset").await?;
    anyhow::ensure!(reset != invite, "the reset link is the invitation's");
    eprintln!(
        "screenshot: {}",
        admin.screenshot("accounts-reset-link").await?.display()
    );
    assert_eq!(
        me_status(&user).await?,
        401,
        "the session outlived the reset"
    );
    assert!(
        try_login(&user, &server, email, first_password)
            .await?
            .is_err(),
        "the old password works after a reset"
    );
    let second_password = "amber kettle harbour 73";
    anyhow::ensure!(
        set_password(&user, &reset, second_password)
            .await?
            .is_none(),
        "the reset link did not set the password"
    );
    let again = set_password(&user, &reset, "another fine password 99").await?;
    let words = again.ok_or_else(|| anyhow::anyhow!("the reset link worked twice"))?;
    anyhow::ensure!(
        words.contains("expired or been used"),
        "the used link's refusal: {words:?}"
    );
    try_login(&user, &server, email, second_password)
        .await?
        .map_err(|e| anyhow::anyhow!("login with the reset password: {e}"))?;

    // Ending every session of theirs.
    confirmed(&admin, email, "revoke", "revoke").await?;
    let said = text_of(&admin, "#user-action-result .notice").await?;
    anyhow::ensure!(said.contains("1 session ended"), "revoke said {said:?}");
    assert_eq!(
        me_status(&user).await?,
        401,
        "the session outlived the revoke"
    );

    // The administrator's own row offers nothing that would lock them out.
    let own = row("admin@demo.local");
    assert!(
        admin
            .client
            .find_all(Locator::Css(&format!(
                "{own} button.disable, {own} select.role-select"
            )))
            .await?
            .is_empty(),
        "the admin may disable themselves"
    );
    user.close().await?;
    admin.close().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_user_changes_their_own_password_and_the_header_fits_at_1366() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let other_session = ApiClient::login(&server, "instructor@demo.local", "demo").await?;
    let b = Browser::start().await?;
    b.client.set_window_size(1366, 900).await?;
    b.login(&server, "instructor@demo.local", "demo").await?;

    // Issue 21: "Log out" on the menu's first row, not wrapped below it.
    logout_on_the_first_row(&b).await?;
    eprintln!(
        "screenshot: {}",
        b.screenshot("accounts-header-instructor-1366")
            .await?
            .display()
    );

    click(&b, "#account-link").await?;
    b.wait_css("#password-form", T).await?;
    let new_password = "granite lantern seventy 8";
    // A wrong current password: refused beside that field, and still logged in.
    type_into(&b, "#current_password", "not my password").await?;
    type_into(&b, "#new_password", new_password).await?;
    type_into(&b, "#confirm_password", new_password).await?;
    click(&b, "button#change-password").await?;
    let words = text_of(&b, "#current_password-error").await?;
    anyhow::ensure!(!words.trim().is_empty(), "no words for the wrong password");
    b.wait_css("nav#nav", T).await?;
    assert_eq!(
        me_status(&b).await?,
        200,
        "a wrong current password ended the session"
    );
    eprintln!(
        "screenshot: {}",
        b.screenshot("accounts-wrong-current").await?.display()
    );

    // A policy refusal beside the new password.
    type_into(&b, "#current_password", "demo").await?;
    type_into(&b, "#new_password", "tooshort").await?;
    type_into(&b, "#confirm_password", "tooshort").await?;
    click(&b, "button#change-password").await?;
    let words = text_of(&b, "#new_password-error").await?;
    anyhow::ensure!(words.contains("12"), "the policy's words: {words:?}");
    // Two different new passwords never leave the page.
    type_into(&b, "#new_password", new_password).await?;
    type_into(&b, "#confirm_password", "something else entirely").await?;
    click(&b, "button#change-password").await?;
    b.wait_css("#confirm_password-error", T).await?;

    type_into(&b, "#confirm_password", new_password).await?;
    click(&b, "button#change-password").await?;
    let said = text_of(&b, "#password-changed").await?;
    anyhow::ensure!(said.contains("other session"), "the success says {said:?}");
    eprintln!(
        "screenshot: {}",
        b.screenshot("accounts-password-changed").await?.display()
    );
    assert_eq!(me_status(&b).await?, 200, "this session should stay");
    assert_eq!(
        other_session.get("/api/v1/auth/me").await.status(),
        401,
        "the other session outlived the change"
    );
    let anon = ApiClient::anonymous(&server);
    let r = anon
        .post(
            "/api/v1/auth/login",
            &json!({"email": "instructor@demo.local", "password": "demo"}),
        )
        .await;
    assert_eq!(r.status(), 401, "the old password still works");
    ApiClient::login(&server, "instructor@demo.local", new_password).await?;
    b.close().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_instructor_makes_a_cohort_and_changes_its_members() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let api = ApiClient::login(&server, "instructor@demo.local", "demo").await?;
    let student = ApiClient::login(&server, "student@demo.local", "demo")
        .await?
        .my_id()
        .await?;
    let b = Browser::start().await?;
    b.login(&server, "instructor@demo.local", "demo").await?;
    click(&b, "nav#nav a[href=\"/cohorts\"]").await?;
    b.wait_css("#create-cohort", T).await?;
    type_into(&b, "#cohort-name", "Browser cohort").await?;
    click(&b, "#create-cohort-button").await?;
    let card = "article.cohort-card[data-name=\"Browser cohort\"]";
    b.wait_css(card, T).await?;
    let id: i64 = b
        .attr(card, "data-cohort")
        .await?
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| anyhow::anyhow!("the card has no cohort id"))?;
    // The same name again: the server's conflict, beside the name.
    type_into(&b, "#cohort-name", "Browser cohort").await?;
    click(&b, "#create-cohort-button").await?;
    b.wait_css("#name-error", T).await?;

    let members = |v: Value| -> Vec<i64> {
        v["member_ids"]
            .as_array()
            .map(|a| a.iter().filter_map(Value::as_i64).collect())
            .unwrap_or_default()
    };
    b.client
        .find(Locator::Css(&format!("#add-member-{id}")))
        .await?
        .select_by_value(&student.to_string())
        .await?;
    click(&b, &format!("{card} button.add-member")).await?;
    b.wait_css(&format!("{card} li.member[data-user=\"{student}\"]"), T)
        .await?;
    let got = members(api.get_json(&format!("/api/v1/cohorts/{id}")).await?);
    assert_eq!(got, vec![student], "the server's members after the add");
    eprintln!(
        "screenshot: {}",
        b.screenshot("cohorts-member-added").await?.display()
    );

    click(
        &b,
        &format!("{card} li.member[data-user=\"{student}\"] button.remove-member"),
    )
    .await?;
    b.wait_css(&format!("{card} .confirm"), T).await?;
    let still = members(api.get_json(&format!("/api/v1/cohorts/{id}")).await?);
    assert_eq!(still, vec![student], "removed before the confirmation");
    click(&b, &format!("{card} .confirm button.confirm-yes")).await?;
    eventually(T, "the member is removed on the server", || async {
        let now = members(api.get_json(&format!("/api/v1/cohorts/{id}")).await?);
        Ok(now.is_empty().then_some(()))
    })
    .await?;
    b.wait_attr(card, "data-members", T, |n| n == "0").await?;
    b.close().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_audit_page_lists_the_logins_just_made_newest_first() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let student = ApiClient::login(&server, "student@demo.local", "demo").await?;
    let student_id = student.my_id().await?;
    let r = ApiClient::anonymous(&server)
        .post(
            "/api/v1/auth/login",
            &json!({"email": "researcher@demo.local", "password": "wrong"}),
        )
        .await;
    assert_eq!(r.status(), 401);
    let b = Browser::start().await?;
    b.login(&server, "admin@demo.local", "demo").await?;
    click(&b, "nav#nav a[href=\"/audit\"]").await?;
    b.wait_css("#audit tr.audit-row", T).await?;
    let rows = b
        .client
        .find_all(Locator::Css("#audit tr.audit-row"))
        .await?;
    let mut seen = Vec::new();
    for r in &rows {
        seen.push((
            r.attr("data-id")
                .await?
                .and_then(|v| v.parse::<i64>().ok())
                .unwrap_or(-1),
            r.attr("data-action").await?.unwrap_or_default(),
            r.attr("data-entity-id").await?.unwrap_or_default(),
        ));
    }
    let ids: Vec<i64> = seen.iter().map(|s| s.0).collect();
    let mut sorted = ids.clone();
    sorted.sort_by(|a, b| b.cmp(a));
    assert_eq!(ids, sorted, "not newest first");
    let pos = |action: &str, entity_id: &str| {
        seen.iter()
            .position(|s| s.1 == action && s.2 == entity_id)
            .ok_or_else(|| anyhow::anyhow!("no {action} of {entity_id} on the page: {seen:?}"))
    };
    let admin_id = ApiClient::login(&server, "admin@demo.local", "demo")
        .await?
        .my_id()
        .await?;
    let student_login = pos("login", &student_id.to_string())?;
    let failed = pos("login_failed", "researcher@demo.local")?;
    let admin_login = pos("login", &admin_id.to_string())?;
    assert!(
        admin_login < failed && failed < student_login,
        "the admin's browser login came last, so it is listed first: {seen:?}"
    );
    // Who did it, by e-mail.
    let who = text_of(
        &b,
        &format!(
            "#audit tr.audit-row:nth-child({}) td:nth-child(2)",
            student_login + 1
        ),
    )
    .await?;
    assert_eq!(who, "student@demo.local");
    eprintln!(
        "screenshot: {}",
        b.screenshot("audit-logins").await?.display()
    );
    // Fewer than a page: no older page offered, and page 2 of the address is empty.
    assert!(b.client.find_all(Locator::Css("#older")).await?.is_empty());
    b.open(&server, "/audit?page=2").await?;
    b.wait_css("#audit-empty", T).await?;
    b.wait_css("#newer", T).await?;
    b.close().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_admin_sees_the_enrolled_devices_and_others_do_not() -> anyhow::Result<()> {
    // The harness enrols its test devices with `server device enroll` before the server
    // starts; the page lists exactly what the server's enrolment table holds.
    let server = Server::start(true).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    let listed = api.get_json("/api/v1/devices/enrolments").await?;
    let expected: Vec<String> = listed
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|e| e["device"].as_str().map(str::to_owned))
                .collect()
        })
        .unwrap_or_default();
    anyhow::ensure!(
        !expected.is_empty(),
        "the harness enrolled no device: {listed}"
    );
    let b = Browser::start().await?;
    b.login(&server, "admin@demo.local", "demo").await?;
    b.open(&server, "/devices").await?;
    b.wait_css("#enrolments tr.enrolment", T).await?;
    let mut shown = Vec::new();
    for r in b
        .client
        .find_all(Locator::Css("#enrolments tr.enrolment"))
        .await?
    {
        shown.push(r.attr("data-device").await?.unwrap_or_default());
    }
    assert_eq!(shown, expected);
    eprintln!(
        "screenshot: {}",
        b.screenshot("devices-enrolments").await?.display()
    );
    click(&b, "#logout").await?;
    b.wait_css("#email", T).await?;
    b.login(&server, "instructor@demo.local", "demo").await?;
    assert_eq!(
        b.attr("nav#nav", "data-role").await?.as_deref(),
        Some("instructor")
    );
    b.open(&server, "/devices").await?;
    b.wait_css("#devices[data-loaded]", T).await?;
    assert!(
        b.client
            .find_all(Locator::Css("#enrolments-card"))
            .await?
            .is_empty(),
        "an instructor sees the enrolments"
    );
    b.close().await?;
    Ok(())
}
