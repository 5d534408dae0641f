//! The authorization matrix: every endpoint × every role × own record / someone else's at
//! the same site / another site's → the expected status. Each cell runs against a fresh app
//! and fixture, so cells cannot influence each other. Anonymous requests are a fifth column
//! and must all get 401.

use crate::fixture::Fixture;
use crate::helpers::*;
use futures::StreamExt;
use reqwest::Method;
use serde_json::{Value, json};

const ROLES: [&str; 4] = [STUDENT, INSTRUCTOR, RESEARCHER, ADMIN];

struct Case {
    name: &'static str,
    method: Method,
    path: fn(&Fixture) -> String,
    body: fn(&Fixture) -> Option<Value>,
    /// Expected status for student, instructor, researcher, admin.
    expect: [u16; 4],
}

fn none(_: &Fixture) -> Option<Value> {
    None
}

macro_rules! case {
    ($name:literal, $m:ident, $path:expr, $body:expr, [$s:literal, $i:literal, $r:literal, $a:literal]) => {
        Case {
            name: $name,
            method: Method::$m,
            path: $path,
            body: $body,
            expect: [$s, $i, $r, $a],
        }
    };
}

fn cases() -> Vec<Case> {
    vec![
        // Trials: own, same-site other trainee, other site.
        case!(
            "trial own",
            GET,
            |f| format!("/api/v1/trials/{}", f.trial_s1),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "trial same-site other",
            GET,
            |f| format!("/api/v1/trials/{}", f.trial_s2),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "trial trace same-site other",
            GET,
            |f| format!("/api/v1/trials/{}/trace", f.trial_s2),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "trial other site",
            GET,
            |f| format!("/api/v1/trials/{}", f.trial_sb),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "trials by other-site device",
            GET,
            |_| "/api/v1/trials?device=arm-b&site=other".into(),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "trials by own device",
            GET,
            |_| "/api/v1/trials?device=arm-a".into(),
            none,
            [200, 200, 200, 200]
        ),
        // Sessions.
        case!(
            "session own",
            GET,
            |f| format!("/api/v1/sessions/{}", f.session_s1),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "session other site",
            GET,
            |f| format!("/api/v1/sessions/{}", f.session_sb),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "sessions list",
            GET,
            |_| "/api/v1/sessions".into(),
            none,
            [200, 200, 200, 200]
        ),
        // Users.
        case!(
            "user self (student)",
            GET,
            |f| format!("/api/v1/users/{}", f.s1),
            none,
            [200, 200, 404, 200]
        ),
        case!(
            "user same-site other",
            GET,
            |f| format!("/api/v1/users/{}", f.s2),
            none,
            [404, 200, 404, 200]
        ),
        case!(
            "user other site",
            GET,
            |f| format!("/api/v1/users/{}", f.sb),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "users list",
            GET,
            |_| "/api/v1/users".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "update own profile",
            PATCH,
            |_| "/api/v1/users/me".into(),
            |_| Some(json!({"job_title": "resident", "experience_years": 3})),
            [200, 200, 200, 200]
        ),
        // Sites.
        case!(
            "site own",
            GET,
            |f| format!("/api/v1/sites/{}", f.site_a),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "site other",
            GET,
            |f| format!("/api/v1/sites/{}", f.site_b),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "create site",
            POST,
            |_| "/api/v1/sites".into(),
            |_| Some(json!({"code": "new-site", "name": "New"})),
            [403, 403, 403, 201]
        ),
        // Invitations.
        case!(
            "invite student own site",
            POST,
            |_| "/api/v1/users".into(),
            |_| Some(json!({"email": "new@demo.local", "name": "New", "role": "student"})),
            [403, 201, 403, 201]
        ),
        case!(
            "invite student other site",
            POST,
            |_| "/api/v1/users".into(),
            |f| Some(
                json!({"email": "new@other.local", "name": "New", "role": "student", "site_id": f.site_b})
            ),
            [403, 403, 403, 201]
        ),
        case!(
            "invite admin",
            POST,
            |_| "/api/v1/users".into(),
            |_| Some(json!({"email": "boss@demo.local", "name": "Boss", "role": "admin"})),
            [403, 403, 403, 201]
        ),
        // Cohorts.
        case!(
            "cohort own",
            GET,
            |f| format!("/api/v1/cohorts/{}", f.cohort_a),
            none,
            [200, 200, 404, 200]
        ),
        case!(
            "cohort other site",
            GET,
            |f| format!("/api/v1/cohorts/{}", f.cohort_b),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "create cohort",
            POST,
            |_| "/api/v1/cohorts".into(),
            |f| Some(json!({"name": "Second", "instructor_id": f.ia})),
            [403, 201, 403, 201]
        ),
        case!(
            "add member own cohort",
            POST,
            |f| format!("/api/v1/cohorts/{}/members", f.cohort_a),
            |f| Some(json!({"user_id": f.s2})),
            [403, 204, 404, 204]
        ),
        case!(
            "add member other-site cohort",
            POST,
            |f| format!("/api/v1/cohorts/{}/members", f.cohort_b),
            |f| Some(json!({"user_id": f.sb})),
            [404, 404, 404, 409]
        ),
        case!(
            "remove member own cohort",
            DELETE,
            |f| format!("/api/v1/cohorts/{}/members/{}", f.cohort_a, f.s1),
            none,
            [403, 204, 404, 204]
        ),
        // Devices.
        case!(
            "devices",
            GET,
            |_| "/api/v1/devices".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "command own-site device",
            POST,
            |_| "/api/v1/devices/demo/arm-a/commands".into(),
            |_| Some(json!({"cmd": "e_stop"})),
            [200, 200, 403, 200]
        ),
        case!(
            "command other-site device",
            POST,
            |_| "/api/v1/devices/other/arm-b/commands".into(),
            |_| Some(json!({"cmd": "e_stop"})),
            [404, 404, 404, 200]
        ),
        case!(
            "command own-site device by id",
            POST,
            |_| "/api/v1/devices/arm-a/commands".into(),
            |_| Some(json!({"cmd": "e_stop"})),
            [200, 200, 403, 200]
        ),
        case!(
            "command other-site device by id",
            POST,
            |_| "/api/v1/devices/arm-b/commands".into(),
            |_| Some(json!({"cmd": "e_stop"})),
            [404, 404, 404, 200]
        ),
        // Parameter sets and instruments.
        case!(
            "parameter sets",
            GET,
            |_| "/api/v1/parameter-sets".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "create parameter set",
            POST,
            |_| "/api/v1/parameter-sets".into(),
            |_| Some(
                json!({"name": "arm-custom", "trainer": "arm", "params": {"tau_avg_nm": 1.2}})
            ),
            [403, 201, 403, 201]
        ),
        case!(
            "instrument preloaded",
            GET,
            |_| "/api/v1/instruments/1".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "instrument other site",
            GET,
            |f| format!("/api/v1/instruments/{}", f.instrument_b),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "create instrument",
            POST,
            |_| "/api/v1/instruments".into(),
            |_| Some(new_instrument()),
            [403, 201, 403, 201]
        ),
        case!(
            "version instrument",
            POST,
            |_| "/api/v1/instruments/4/versions".into(),
            |_| Some(json!({"items": [{"code": "q", "prompt": "Q"}], "scale_labels": labels()})),
            [403, 201, 403, 201]
        ),
        case!(
            "instrument summary",
            GET,
            |_| "/api/v1/instruments/4/summary".into(),
            none,
            [200, 200, 200, 200]
        ),
        // Responses.
        case!(
            "response own",
            GET,
            |f| format!("/api/v1/responses/{}", f.response_s1),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "response other site",
            GET,
            |f| format!("/api/v1/responses/{}", f.response_sb),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "submit response",
            POST,
            |_| "/api/v1/responses".into(),
            |_| Some(
                json!({"submission_id": uuid::Uuid::now_v7(), "instrument_id": 4, "answers": [{"item": "useful-for-learning", "score": 5}]})
            ),
            [201, 201, 201, 201]
        ),
        // Sessions and tests.
        case!(
            "start session for self/s1",
            POST,
            |_| "/api/v1/sessions".into(),
            |f| Some(
                json!({"trainee_id": f.s1, "device": "arm-a", "mode": "classification", "protocol": "arm-classification"})
            ),
            [201, 201, 404, 201]
        ),
        case!(
            "start session for same-site other",
            POST,
            |_| "/api/v1/sessions".into(),
            |f| Some(json!({"trainee_id": f.s2, "device": "arm-a", "mode": "practice"})),
            [404, 403, 404, 201]
        ),
        case!(
            "start session for other site",
            POST,
            |_| "/api/v1/sessions".into(),
            |f| Some(json!({"trainee_id": f.sb, "device": "arm-b", "mode": "practice"})),
            [404, 404, 404, 201]
        ),
        case!(
            "end own session (ended)",
            POST,
            |f| format!("/api/v1/sessions/{}/end", f.session_s1),
            none,
            [409, 409, 403, 409]
        ),
        case!(
            "end other-site session",
            POST,
            |f| format!("/api/v1/sessions/{}/end", f.session_sb),
            none,
            [404, 404, 404, 409]
        ),
        // Curriculum.
        case!(
            "curriculum",
            GET,
            |_| "/api/v1/curriculum".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "progress of s1",
            GET,
            |f| format!("/api/v1/curriculum/progress?user={}", f.s1),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "progress of same-site other",
            GET,
            |f| format!("/api/v1/curriculum/progress?user={}", f.s2),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "progress of other site",
            GET,
            |f| format!("/api/v1/curriculum/progress?user={}", f.sb),
            none,
            [404, 404, 404, 200]
        ),
        // Curriculum per cohort (cohort A is the demo instructor's, with the demo student).
        case!(
            "curriculum of other-site cohort",
            GET,
            |f| format!("/api/v1/curriculum?cohort={}", f.cohort_b),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "cohort progress",
            GET,
            |f| format!("/api/v1/cohorts/{}/curriculum/progress", f.cohort_a),
            none,
            [403, 200, 404, 200]
        ),
        case!(
            "cohort progress other site",
            GET,
            |f| format!("/api/v1/cohorts/{}/curriculum/progress", f.cohort_b),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "edit criterion",
            PUT,
            |f| format!(
                "/api/v1/cohorts/{}/curriculum/criteria/dtr-blind",
                f.cohort_a
            ),
            |_| Some(json!({"items": 9, "min_correct": 7})),
            [403, 200, 404, 200]
        ),
        case!(
            "edit criterion other site",
            PUT,
            |f| format!(
                "/api/v1/cohorts/{}/curriculum/criteria/dtr-blind",
                f.cohort_b
            ),
            |_| Some(json!({"items": 9, "min_correct": 7})),
            [404, 404, 404, 200]
        ),
        // Studies.
        case!(
            "study",
            GET,
            |f| format!("/api/v1/studies/{}", f.study),
            none,
            [200, 200, 200, 200]
        ),
        // Each role reads what it may of a study it sees (which rows: `studies.rs`).
        case!(
            "study sites",
            GET,
            |f| format!("/api/v1/studies/{}/sites", f.study),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "study participants",
            GET,
            |f| format!("/api/v1/studies/{}/participants", f.study),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "create study",
            POST,
            |_| "/api/v1/studies".into(),
            |_| Some(json!({"code": "new-study", "title": "New"})),
            [403, 403, 201, 201]
        ),
        case!(
            "add study site",
            POST,
            |f| format!("/api/v1/studies/{}/sites", f.study),
            |f| Some(json!({"site_id": f.site_b})),
            [403, 403, 204, 204]
        ),
        case!(
            "enrol same-site other",
            POST,
            |f| format!("/api/v1/studies/{}/participants", f.study),
            |f| Some(json!({"user_id": f.s2, "consent_version": "v1"})),
            [404, 201, 404, 201]
        ),
        case!(
            "enrol other-site user",
            POST,
            |f| format!("/api/v1/studies/{}/participants", f.study),
            |f| Some(json!({"user_id": f.sb, "consent_version": "v1"})),
            [404, 404, 404, 403]
        ),
        // Analytics: scoped reads (what each role gets is checked in `analytics_leak_nothing`);
        // a cohort or study filter outside the scope is not found.
        case!(
            "analytics classification",
            GET,
            |_| "/api/v1/analytics/classification".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "analytics reflex",
            GET,
            |_| "/api/v1/analytics/reflex".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "analytics clonus",
            GET,
            |_| "/api/v1/analytics/clonus".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "analytics likert",
            GET,
            |_| "/api/v1/analytics/likert?instrument=4".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "analytics likert other-site instrument",
            GET,
            |f| format!("/api/v1/analytics/likert?instrument={}", f.instrument_b),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "analytics ttest",
            GET,
            |_| "/api/v1/analytics/ttest?instrument=4&item=useful-for-learning&a=x&b=y".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "analytics learning curves",
            GET,
            |_| "/api/v1/analytics/learning-curves".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "analytics own cohort",
            GET,
            |f| format!("/api/v1/analytics/learning-curves?cohort={}", f.cohort_a),
            none,
            [200, 200, 404, 200]
        ),
        case!(
            "analytics other-site cohort",
            GET,
            |f| format!("/api/v1/analytics/classification?cohort={}", f.cohort_b),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "analytics other site",
            GET,
            |_| "/api/v1/analytics/clonus?site=other".into(),
            none,
            [404, 404, 404, 200]
        ),
        case!(
            "analytics study filter",
            GET,
            |f| format!("/api/v1/analytics/learning-curves?study={}", f.study),
            none,
            [200, 200, 200, 200]
        ),
        // Exports.
        case!(
            "export trials",
            GET,
            |_| "/api/v1/exports/trials.csv".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "export responses",
            GET,
            |_| "/api/v1/exports/responses.csv".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "export xapi",
            GET,
            |_| "/api/v1/exports/xapi.json".into(),
            none,
            [200, 200, 200, 200]
        ),
        case!(
            "study export",
            GET,
            |f| format!("/api/v1/exports/studies/{}/trials.csv", f.study),
            none,
            [403, 403, 200, 200]
        ),
        // The fixture's trace bytes are not a real trace: only the admin gets as far as the
        // decoder, which refuses them (500, logged); everyone else never learns the trial exists.
        case!(
            "trace of other-site trial",
            GET,
            |f| format!("/api/v1/exports/trials/{}/trace.csv", f.trial_sb),
            none,
            [404, 404, 404, 200]
        ),
        // Audit.
        case!(
            "audit",
            GET,
            |_| "/api/v1/audit".into(),
            none,
            [403, 403, 403, 200]
        ),
    ]
}

fn labels() -> Value {
    json!([{"value": 1, "label": "a"}, {"value": 2, "label": "b"}, {"value": 3, "label": "c"}, {"value": 4, "label": "d"}, {"value": 5, "label": "e"}])
}

fn new_instrument() -> Value {
    json!({"code": "site-survey", "title": "Survey", "items": [{"code": "q1", "prompt": "How was it?"}], "scale_labels": labels()})
}

/// Runs one cell on a fresh app; `role` None is anonymous. Returns the status.
async fn cell(case: &Case, role: Option<&str>) -> u16 {
    let app = spawn_app().await;
    let f = Fixture::build(&app).await;
    let s = match role {
        Some(email) => app.login_demo(email).await,
        None => app.anonymous(),
    };
    let body = (case.body)(&f);
    s.send(case.method.clone(), &(case.path)(&f), body.as_ref())
        .await
        .status()
        .as_u16()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_authorization_matrix_holds() {
    let cases = cases();
    let mut jobs = Vec::new();
    for (ci, c) in cases.iter().enumerate() {
        for (ri, role) in ROLES.iter().enumerate() {
            jobs.push((ci, Some(*role), c.expect[ri]));
        }
        jobs.push((ci, None, 401));
    }
    let total = jobs.len();
    let results: Vec<(usize, Option<&str>, u16, u16)> = futures::stream::iter(jobs)
        .map(|(ci, role, want)| {
            let case = &cases[ci];
            async move { (ci, role, want, cell(case, role).await) }
        })
        .buffer_unordered(8)
        .collect()
        .await;
    let failures: Vec<String> = results
        .iter()
        .filter(|(_, _, want, got)| want != got)
        .map(|(ci, role, want, got)| {
            format!(
                "{} as {}: expected {want}, got {got}",
                cases[*ci].name,
                role.unwrap_or("anonymous")
            )
        })
        .collect();
    println!(
        "authorization matrix: {} endpoints x {} roles (+ anonymous) = {total} cells",
        cases.len(),
        ROLES.len()
    );
    assert!(
        failures.is_empty(),
        "{} of {total} cells wrong:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// Lists never carry other people's records: the trial ids each role gets from
/// `GET /trials` are exactly those it may see.
#[tokio::test]
async fn lists_leak_nothing() {
    let app = spawn_app().await;
    let f = Fixture::build(&app).await;
    let expect: [(&str, Vec<&str>); 4] = [
        (STUDENT, vec![&f.trial_s1]),
        (INSTRUCTOR, vec![&f.trial_s1]),
        (RESEARCHER, vec![&f.trial_s1]),
        (ADMIN, vec![&f.trial_s1, &f.trial_s2, &f.trial_sb]),
    ];
    for (email, want) in expect {
        let s = app.login_demo(email).await;
        let trials: Vec<Value> = s
            .get("/api/v1/trials?limit=500")
            .await
            .json()
            .await
            .unwrap();
        let mut got: Vec<String> = trials
            .iter()
            .map(|t| t["id"].as_str().unwrap().to_owned())
            .collect();
        got.sort();
        let mut want: Vec<String> = want.into_iter().map(str::to_owned).collect();
        want.sort();
        assert_eq!(got, want, "trials seen by {email}");
        // Researchers see pseudonyms, never user ids.
        if email == RESEARCHER {
            assert!(trials.iter().all(|t| t["trainee_id"].is_null()
                && t["participant"].as_str().unwrap().starts_with("P-")));
        }
        let users: Vec<Value> = s.get("/api/v1/users?limit=500").await.json().await.unwrap();
        let sites: Vec<i64> = users
            .iter()
            .map(|u| u["site_id"].as_i64().unwrap())
            .collect();
        match email {
            ADMIN => assert!(sites.contains(&f.site_b)),
            INSTRUCTOR => assert!(
                sites.iter().all(|s| *s == f.site_a) && users.len() == 5,
                "{users:?}"
            ),
            _ => assert_eq!(users.len(), 1, "{email} sees only themselves"),
        }
        let responses: Vec<Value> = s.get("/api/v1/responses").await.json().await.unwrap();
        let ids: Vec<i64> = responses
            .iter()
            .map(|r| r["id"].as_i64().unwrap())
            .collect();
        if email == ADMIN {
            assert_eq!(ids.len(), 2);
        } else {
            assert_eq!(ids, vec![f.response_s1], "responses seen by {email}");
        }
        let sessions: Vec<Value> = s.get("/api/v1/sessions").await.json().await.unwrap();
        let ids: Vec<&str> = sessions.iter().map(|r| r["id"].as_str().unwrap()).collect();
        if email == ADMIN {
            assert_eq!(ids.len(), 2);
        } else {
            assert_eq!(ids, vec![f.session_s1.as_str()], "sessions seen by {email}");
        }
    }
    let _ = (f.sb, f.ib, f.ra, f.s2);
}

/// Analytics and exports carry nobody's records beyond the reader's scope: the trainees in
/// learning curves and the rows of each CSV export are exactly those the role may see, and
/// researchers see pseudonyms only.
#[tokio::test]
async fn analytics_and_exports_leak_nothing() {
    let app = spawn_app().await;
    let f = Fixture::build(&app).await;
    let s1 = f.s1.to_string();
    for (email, trainees, trials, responses) in [
        (STUDENT, 1, 1, 1),
        (INSTRUCTOR, 1, 1, 1),
        (RESEARCHER, 1, 1, 1),
        (ADMIN, 2, 3, 2),
    ] {
        let s = app.login_demo(email).await;
        let curves: Value = s
            .get("/api/v1/analytics/learning-curves")
            .await
            .json()
            .await
            .unwrap();
        assert_eq!(curves["trainees"], trainees, "curves seen by {email}");
        let names: Vec<&str> = curves["per_trainee"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t["participant"].as_str().unwrap())
            .collect();
        match email {
            RESEARCHER => assert!(names.iter().all(|n| n.starts_with("P-")), "{names:?}"),
            ADMIN => assert!(names.contains(&s1.as_str())),
            _ => assert_eq!(names, vec![s1.as_str()], "{email}"),
        }
        for (file, want) in [("trials.csv", trials), ("responses.csv", responses)] {
            let body = s
                .get(&format!("/api/v1/exports/{file}"))
                .await
                .text()
                .await
                .unwrap();
            let rows: Vec<&str> = body.lines().skip(1).collect();
            assert_eq!(rows.len(), want, "{file} seen by {email}: {body}");
            for row in &rows {
                let participant = row.split(',').next().unwrap();
                if email == RESEARCHER {
                    assert!(participant.starts_with("P-"), "{row}");
                } else if email != ADMIN {
                    assert_eq!(participant, s1, "{file} seen by {email}");
                }
            }
        }
    }
}
