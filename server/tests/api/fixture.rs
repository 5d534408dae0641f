//! A world with two sites, for authorization tests: site `demo` (A) with the demo users, a
//! second student outside the instructor's cohort, and site `other` (B) with a student and an
//! instructor; each trainee has a session, a trial and a questionnaire response.

use crate::helpers::*;
use protocol::{ConditionId, TrainerKind};
use server::testkit::db;
use server::testkit::db::trials::TrialInsert;
use server::testkit::domain::{Email, Role, SessionMode};
use uuid::Uuid;

pub struct Fixture {
    pub site_a: i64,
    pub site_b: i64,
    pub s1: i64,
    pub s2: i64,
    pub sb: i64,
    pub ia: i64,
    pub ib: i64,
    pub ra: i64,
    pub cohort_a: i64,
    pub cohort_b: i64,
    pub trial_s1: String,
    pub trial_s2: String,
    pub trial_sb: String,
    pub session_s1: String,
    pub session_sb: String,
    pub response_s1: i64,
    pub response_sb: i64,
    pub study: i64,
    pub instrument_b: i64,
}

pub async fn user(app: &TestApp, email: &str, role: Role, site: i64) -> i64 {
    let hash = server::testkit::auth::password::hash(
        "password-1".into(),
        server::testkit::auth::password::HashParams {
            memory_kib: 64,
            iterations: 1,
        },
    )
    .await
    .unwrap();
    let mut tx = db::begin_write(&app.db).await.unwrap();
    let u = db::users::create(
        &mut tx,
        &Email::parse(email).unwrap(),
        email,
        role,
        site,
        Some(&hash),
        &Default::default(),
        None,
        None,
    )
    .await
    .unwrap();
    tx.commit().await.unwrap();
    u.id
}

async fn id_of(app: &TestApp, email: &str) -> i64 {
    sqlx::query_scalar("SELECT id FROM users WHERE email = ?")
        .bind(email)
        .fetch_one(&app.db)
        .await
        .unwrap()
}

pub fn trial(
    site: &str,
    device: &str,
    trainer: TrainerKind,
    trainee: Option<i64>,
    condition: ConditionId,
    session: Option<&str>,
) -> TrialInsert {
    TrialInsert {
        id: Uuid::now_v7(),
        site: site.into(),
        device: device.into(),
        trainer,
        session_id: session.map(|s| s.parse().unwrap()),
        trainee_id: trainee,
        condition,
        parameter_set: format!("{trainer}-default@1"),
        jitter_pct: 10.0,
        jitter: Some(serde_json::json!({"tau_avg_nm": 1.05})),
        attempt: Some(1),
        configuration: None,
        maneuver: Some("passive-stretch".into()),
        outcome: None,
        metrics: Some(serde_json::json!({"rmse_nm": 0.1})),
        started_at_ms: server::testkit::clock::now_ms(),
        ended_at_ms: None,
        sample_count: 2000,
        tick_gaps: 0,
        // A real (empty) trace, so that `GET /trials/{id}/trace` can decode it.
        trace: Some((
            "cbor+zstd".into(),
            zstd::encode_all(
                &protocol::encode(&protocol::TraceColumns {
                    v: 1,
                    ..Default::default()
                })[..],
                1,
            )
            .unwrap(),
        )),
    }
}

pub async fn session(app: &TestApp, site: i64, trainee: i64, device: &str) -> String {
    let device_id: i64 =
        sqlx::query_scalar("SELECT id FROM devices WHERE code = ? AND site_id = ?")
            .bind(device)
            .bind(site)
            .fetch_one(&app.db)
            .await
            .unwrap();
    let id = Uuid::now_v7().to_string();
    let mut tx = db::begin_write(&app.db).await.unwrap();
    let new = db::sessions::NewSession {
        id: &id,
        site_id: site,
        trainee_id: trainee,
        instructor_id: None,
        device_id: Some(device_id),
        study_id: None,
        mode: SessionMode::Practice,
        configuration: None,
        protocol: None,
        parameter_set: None,
        sequence: &[],
    };
    db::sessions::create(&mut tx, &new, trainee).await.unwrap();
    // Ended, so later sessions on the device are not refused.
    db::sessions::end(&mut tx, &id, trainee).await.unwrap();
    tx.commit().await.unwrap();
    id
}

pub async fn response(app: &TestApp, respondent: i64, site: i64) -> i64 {
    let item: i64 = sqlx::query_scalar("SELECT id FROM instrument_items WHERE instrument_id = 4")
        .fetch_one(&app.db)
        .await
        .unwrap();
    let sub = Uuid::now_v7().to_string();
    let mut tx = db::begin_write(&app.db).await.unwrap();
    let r = db::instruments::NewResponse {
        submission_id: &sub,
        instrument_id: 4,
        respondent_id: respondent,
        site_id: site,
        session_id: None,
        configuration: None,
        parameter_set: None,
        answers: &[(item, 5)],
    };
    let id = db::instruments::insert_response(&mut tx, &r).await.unwrap();
    tx.commit().await.unwrap();
    id
}

impl Fixture {
    pub async fn build(app: &TestApp) -> Fixture {
        let now = server::testkit::clock::now_ms();
        db::devices::upsert(&app.db, "demo", "arm-a", TrainerKind::Arm, now)
            .await
            .unwrap();
        db::devices::upsert(&app.db, "demo", "ankle-a", TrainerKind::Ankle, now)
            .await
            .unwrap();
        db::devices::upsert(&app.db, "other", "arm-b", TrainerKind::Arm, now)
            .await
            .unwrap();
        let site_a: i64 = sqlx::query_scalar("SELECT id FROM sites WHERE code = 'demo'")
            .fetch_one(&app.db)
            .await
            .unwrap();
        let site_b: i64 = sqlx::query_scalar("SELECT id FROM sites WHERE code = 'other'")
            .fetch_one(&app.db)
            .await
            .unwrap();
        let s1 = id_of(app, STUDENT).await;
        let ia = id_of(app, INSTRUCTOR).await;
        let ra = id_of(app, RESEARCHER).await;
        let s2 = user(app, "student2@demo.local", Role::Student, site_a).await;
        let sb = user(app, "student@other.local", Role::Student, site_b).await;
        let ib = user(app, "instructor@other.local", Role::Instructor, site_b).await;
        let cohort_a: i64 = sqlx::query_scalar("SELECT id FROM cohorts WHERE instructor_id = ?")
            .bind(ia)
            .fetch_one(&app.db)
            .await
            .unwrap();
        let cohort_b = {
            let mut tx = db::begin_write(&app.db).await.unwrap();
            let c = db::cohorts::create(&mut tx, site_b, "B cohort", ib, ib)
                .await
                .unwrap();
            db::cohorts::add_member(&mut tx, c.id, sb, ib)
                .await
                .unwrap();
            tx.commit().await.unwrap();
            c.id
        };
        let session_s1 = session(app, site_a, s1, "arm-a").await;
        let session_sb = session(app, site_b, sb, "arm-b").await;
        let mut ids = Vec::new();
        for (site, device, trainee, sess) in [
            ("demo", "arm-a", s1, Some(session_s1.as_str())),
            ("demo", "arm-a", s2, None),
            ("other", "arm-b", sb, Some(session_sb.as_str())),
        ] {
            let t = trial(
                site,
                device,
                TrainerKind::Arm,
                Some(trainee),
                ConditionId::LeadPipe(2),
                sess,
            );
            db::trials::insert_idempotent(&app.db, &t).await.unwrap();
            ids.push(t.id.to_string());
        }
        let response_s1 = response(app, s1, site_a).await;
        let response_sb = response(app, sb, site_b).await;
        // A study of the demo researcher with the demo student enrolled.
        let study = {
            let mut tx = db::begin_write(&app.db).await.unwrap();
            let id = db::studies::create(&mut tx, "clonus-2025", "Clonus study", site_a, ra, true)
                .await
                .unwrap();
            db::studies::enrol(&mut tx, id, s1, "v1", s1).await.unwrap();
            tx.commit().await.unwrap();
            id
        };
        let instrument_b = {
            let scope = server::testkit::db::Scope {
                user_id: ib,
                role: Role::Instructor,
                site_id: site_b,
            };
            let mut tx = db::begin_write(&app.db).await.unwrap();
            let items = [db::instruments::NewItem {
                code: "q1",
                prompt: "Q1",
                group: None,
                required: true,
            }];
            let labels: Vec<(i64, &str)> = (1..=5).map(|v| (v, "x")).collect();
            let i = db::instruments::create(
                &mut tx, &scope, "b-only", 1, "B only", None, site_b, &items, &labels, ib,
            )
            .await
            .unwrap();
            tx.commit().await.unwrap();
            i.instrument.id
        };
        Fixture {
            site_a,
            site_b,
            s1,
            s2,
            sb,
            ia,
            ib,
            ra,
            cohort_a,
            cohort_b,
            trial_s1: ids[0].clone(),
            trial_s2: ids[1].clone(),
            trial_sb: ids[2].clone(),
            session_s1,
            session_sb,
            response_s1,
            response_sb,
            study,
            instrument_b,
        }
    }
}
