//! A study's sites and participants as its pages read them (issue 21): enrolment and consent
//! counted per site, every enrolment for its researcher by pseudonym only, the enrolling
//! instructor's site with names, a participant only themselves; a withdrawal moves the counts.

use crate::helpers::*;
use protocol::api::{EnrolmentView, StudyParticipantView, StudySiteView};
use serde_json::{Value, json};

async fn created(r: reqwest::Response) -> Value {
    let status = r.status();
    let body: Value = r.json().await.unwrap();
    assert_eq!(status, 201, "{body}");
    body
}

async fn list<T: serde::de::DeserializeOwned>(c: &TestClient, path: &str) -> Vec<T> {
    let r = c.get(path).await;
    assert_eq!(r.status(), 200, "GET {path}");
    r.json().await.unwrap()
}

#[tokio::test]
async fn sites_and_participants_show_enrolment_and_consent_to_each_role() {
    let app = spawn_app().await;
    let researcher = app.login_demo(RESEARCHER).await;
    let instructor = app.login_demo(INSTRUCTOR).await;
    let student = app.login_demo(STUDENT).await;
    let admin = app.login_demo(ADMIN).await;
    let study = created(
        researcher
            .post(
                "/api/v1/studies",
                &json!({"code": "clonus-2026", "title": "Clonus across sites"}),
            )
            .await,
    )
    .await;
    let id = study["id"].as_i64().unwrap();
    // A second site joins; an instructor there has nobody enrolled yet.
    let north = created(
        admin
            .post("/api/v1/sites", &json!({"code": "north", "name": "North"}))
            .await,
    )
    .await;
    let r = researcher
        .post(
            &format!("/api/v1/studies/{id}/sites"),
            &json!({"site_id": north["id"]}),
        )
        .await;
    assert_eq!(r.status(), 204);

    // The demo instructor enrols the demo student and an invited trainee, with consent.
    let invited = created(
        instructor
            .post(
                "/api/v1/users",
                &json!({"email": "p1@demo.local", "name": "Pat One", "role": "student"}),
            )
            .await,
    )
    .await;
    let mut pseudonyms = Vec::new();
    for user_id in [student.id(), invited["user"]["id"].as_i64().unwrap()] {
        let e: EnrolmentView = serde_json::from_value(
            created(
                instructor
                    .post(
                        &format!("/api/v1/studies/{id}/participants"),
                        &json!({"user_id": user_id, "consent_version": "v2"}),
                    )
                    .await,
            )
            .await,
        )
        .unwrap();
        pseudonyms.push(e.pseudonym);
    }

    let sites_path = format!("/api/v1/studies/{id}/sites");
    let sites: Vec<StudySiteView> = list(&researcher, &sites_path).await;
    let counts: Vec<(&str, bool, i64, i64, i64)> = sites
        .iter()
        .map(|s| {
            (
                s.code.as_str(),
                s.lead,
                s.enrolled,
                s.consenting,
                s.withdrawn,
            )
        })
        .collect();
    assert_eq!(
        counts,
        [("demo", true, 2, 2, 0), ("north", false, 0, 0, 0)],
        "the lead site first, with its two consenting participants"
    );

    let path = format!("/api/v1/studies/{id}/participants");
    // The researcher: everyone, by pseudonym only.
    let seen: Vec<StudyParticipantView> = list(&researcher, &path).await;
    let mut got: Vec<String> = seen.iter().map(|p| p.pseudonym.clone()).collect();
    got.sort();
    let mut want = pseudonyms.clone();
    want.sort();
    assert_eq!(got, want);
    assert!(
        seen.iter()
            .all(|p| p.user_id.is_none() && p.name.is_none() && p.consenting()),
        "{seen:?}"
    );
    assert!(
        seen.iter()
            .all(|p| p.site == "demo" && p.consent_version == "v2")
    );
    // The instructor, who enrolled them at their site: who each pseudonym is.
    let seen: Vec<StudyParticipantView> = list(&instructor, &path).await;
    assert_eq!(seen.len(), 2);
    assert!(
        seen.iter()
            .any(|p| p.user_id == Some(student.id()) && p.name.as_deref() == Some("Demo Student"))
    );
    // The student: only their own enrolment.
    let own: Vec<StudyParticipantView> = list(&student, &path).await;
    assert_eq!(own.len(), 1);
    assert_eq!(own[0].user_id, Some(student.id()));
    assert_eq!(own[0].pseudonym, pseudonyms[0]);

    // The student withdraws: their row says when, the site's counts move.
    let r = student
        .send(
            reqwest::Method::DELETE,
            &format!("/api/v1/studies/{id}/participants/me"),
            None,
        )
        .await;
    assert_eq!(r.status(), 204);
    let own: Vec<StudyParticipantView> = list(&student, &path).await;
    assert!(own[0].withdrawn_at.is_some() && !own[0].consenting());
    let sites: Vec<StudySiteView> = list(&admin, &sites_path).await;
    assert_eq!(
        (sites[0].enrolled, sites[0].consenting, sites[0].withdrawn),
        (2, 1, 1)
    );
}

#[tokio::test]
async fn a_study_one_cannot_see_has_no_sites_or_participants() {
    let app = spawn_app().await;
    let admin = app.login_demo(ADMIN).await;
    let study = created(
        admin
            .post(
                "/api/v1/studies",
                &json!({"code": "admin-only", "title": "Not the researcher's"}),
            )
            .await,
    )
    .await;
    let id = study["id"].as_i64().unwrap();
    let researcher = app.login_demo(RESEARCHER).await;
    for path in [
        format!("/api/v1/studies/{id}/sites"),
        format!("/api/v1/studies/{id}/participants"),
    ] {
        let (code, _) = error_of(researcher.get(&path).await, reqwest::StatusCode::NOT_FOUND).await;
        assert_eq!(code, "not_found", "{path}");
    }
    let r = admin
        .get(&format!("/api/v1/studies/{id}/participants?limit=0"))
        .await;
    let (_, field) = error_of(r, reqwest::StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(field.as_deref(), Some("limit"));
}

#[tokio::test]
async fn a_sample_study_is_marked_as_such_and_never_federated() {
    let app = spawn_app().await;
    let researcher = app.login_demo(RESEARCHER).await;
    let real = created(
        researcher
            .post(
                "/api/v1/studies",
                &json!({"code": "real-1", "title": "A real one"}),
            )
            .await,
    )
    .await;
    assert_eq!(real["sample"], false, "{real}");
    let r = researcher
        .post(
            "/api/v1/studies",
            &json!({"code": "sample-x", "title": "Sample", "sample": true, "federated": true}),
        )
        .await;
    let (_, field) = error_of(r, reqwest::StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(field.as_deref(), Some("sample"));
    let sample = created(
        researcher
            .post(
                "/api/v1/studies",
                &json!({"code": "sample", "title": "Sample", "sample": true}),
            )
            .await,
    )
    .await;
    assert_eq!(sample["sample"], true, "{sample}");
    assert_eq!(sample["federated"], false, "{sample}");
    let all: Vec<protocol::api::StudyView> = list(&researcher, "/api/v1/studies").await;
    let flags: Vec<(String, bool)> = all.into_iter().map(|s| (s.code, s.sample)).collect();
    assert_eq!(
        flags,
        vec![("real-1".to_owned(), false), ("sample".to_owned(), true)]
    );
}
