//! Curriculum progress recomputation for a cohort of 500 trainees with 200 trials each
//! (100 000 trials, 48 000 judged test items): the full path — load the history from SQLite,
//! evaluate every criterion, store the progress — and the pure evaluation alone.
//!
//! `cargo bench -p server --bench curriculum` (release build). Prints figures; asserts
//! nothing about time. `NMT_BENCH_ROUNDS` (default 5) recomputations are timed.

use server::testkit::curriculum;
use server::testkit::db::{self, fixtures};
use server::testkit::demo_device;
use server::{Application, Settings};
use std::time::Instant;

const TRAINEES: usize = 500;

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let rounds = env_u64("NMT_BENCH_ROUNDS", 5).max(1);
    let dir = tempfile::tempdir()?;
    let app = Application::build(Settings::demo_under(dir.path())).await?;
    let db = app.db();

    let t0 = Instant::now();
    let (device_id, site_id) = demo_device(&db, "ankle-1", protocol::TrainerKind::Ankle).await?;
    let mut tx = db::begin_write(&db).await?;
    let instructor = fixtures::user_id(&mut tx, "instructor@demo.local").await?;
    let cohort = fixtures::cohort(&mut tx, site_id, "bench", instructor).await?;
    let arm = protocol::TrainerKind::Arm.conditions();
    let outcomes = ["no_clonus", "unsustained", "sustained", "sustained"];
    let (mut trials, mut items) = (0usize, 0usize);
    let base_ms = 1_700_000_000_000_i64;
    for u in 0..TRAINEES {
        let (email, name) = (format!("bench{u}@demo.local"), format!("Trainee {u}"));
        let user =
            fixtures::person(&mut tx, &fixtures::Person::student(&email, &name, site_id)).await?;
        fixtures::cohort_member(&mut tx, cohort, user).await?;
        let mut t_ms = base_ms;
        // 10 clonus sessions × 10 trials, alternating configurations; 4 classification tests
        // × 15 items; 4 blind DTR tests × 9 items; 4 practice trials: 200 trials.
        let mut sessions: Vec<(Option<&str>, &str, Option<&str>, usize)> = vec![];
        for s in 0..10 {
            let conf = if s % 2 == 0 { "seated" } else { "supine" };
            sessions.push((Some(conf), "practice", None, 10));
        }
        for _ in 0..4 {
            sessions.push((None, "classification", Some("arm-classification"), 15));
            sessions.push((Some("seated"), "blind", Some("dtr-blind"), 9));
        }
        sessions.push((None, "practice", None, 4));
        for (si, (conf, mode, proto, n)) in sessions.into_iter().enumerate() {
            let sid = uuid::Uuid::now_v7().to_string();
            fixtures::session(
                &mut tx,
                &fixtures::Session {
                    id: &sid,
                    site_id,
                    trainee_id: user,
                    device_id: Some(device_id),
                    mode,
                    configuration: conf,
                    protocol: proto,
                    status: "ended",
                    started_at_ms: t_ms,
                    ended_at_ms: None,
                },
            )
            .await?;
            for k in 0..n {
                t_ms += 1000;
                let condition = match proto {
                    Some("arm-classification") => arm[k % arm.len()].to_string(),
                    Some(_) => format!("dtr-{}", 2 + k % 3),
                    None if si < 10 => "clonus".to_string(),
                    None => arm[k % arm.len()].to_string(),
                };
                let tid = uuid::Uuid::now_v7().to_string();
                let trial = fixtures::Trial {
                    session_id: Some(&sid),
                    trainee_id: Some(user),
                    outcome: (condition == "clonus").then(|| outcomes[(u + k + si) % 4]),
                    ..fixtures::Trial::new(
                        &tid,
                        device_id,
                        site_id,
                        &condition,
                        "ankle-day1@1",
                        t_ms,
                    )
                };
                fixtures::trial(&mut tx, &trial).await?;
                trials += 1;
                if proto.is_some() {
                    // Right most of the time, wrong now and then.
                    let judgment = if (u + k + si) % 7 == 0 {
                        arm[(k + 3) % arm.len()].to_string()
                    } else {
                        condition.clone()
                    };
                    let item = fixtures::TestItem {
                        session_id: &sid,
                        position: k as i64 + 1,
                        condition: &condition,
                        configuration: None,
                        trial_id: Some(&tid),
                        presented_at_ms: Some(t_ms),
                        judgment: Some(&judgment),
                        judged_at_ms: Some(t_ms + 500),
                    };
                    fixtures::test_item(&mut tx, &item).await?;
                    items += 1;
                }
            }
        }
    }
    tx.commit().await?;
    fixtures::analyze(&mut *db.acquire().await?).await?;
    println!(
        "seeded {TRAINEES} trainees, {trials} trials, {items} judged test items in {:.1} s",
        t0.elapsed().as_secs_f64()
    );

    let mut full_ms = vec![];
    let mut mastered = 0usize;
    for _ in 0..rounds {
        let t = Instant::now();
        let n = db::curriculum::recompute_cohort(&db, cohort).await?;
        full_ms.push(t.elapsed().as_secs_f64() * 1e3);
        assert_eq!(n, TRAINEES);
    }
    let stored = db::curriculum::cohort_progress(&db, cohort).await?;
    let model = db::curriculum::model(&db, cohort).await?;
    for progress in stored.values() {
        mastered += curriculum::statuses(&model, progress)
            .iter()
            .filter(|m| m.status == curriculum::ModuleStatus::Mastered)
            .count();
    }
    full_ms.sort_by(f64::total_cmp);
    println!(
        "recompute_cohort (load + evaluate + store), {TRAINEES} trainees × 200 trials: \
         median {:.0} ms, min {:.0} ms, max {:.0} ms over {rounds} rounds",
        full_ms[full_ms.len() / 2],
        full_ms[0],
        full_ms[full_ms.len() - 1]
    );
    println!("modules mastered across the cohort: {mastered}");

    // The pure evaluation alone, on the same histories rebuilt in memory.
    let histories = pure_histories(&db, cohort).await?;
    let t = Instant::now();
    let mut n = 0usize;
    for h in &histories {
        n += curriculum::evaluate(&model, h).len();
    }
    println!(
        "pure evaluate over {} trainees ({n} criterion results): {:.1} ms",
        histories.len(),
        t.elapsed().as_secs_f64() * 1e3
    );
    Ok(())
}

async fn pure_histories(
    db: &sqlx::SqlitePool,
    cohort: i64,
) -> anyhow::Result<Vec<curriculum::History>> {
    #[allow(clippy::type_complexity)] // one row of the query below, read once
    let rows: Vec<(i64, i64, Option<String>, Option<String>, String, Option<String>)> = sqlx::query_as(
        "SELECT t.trainee_id, t.started_at_ms, t.session_id, COALESCE(t.configuration, ps.configuration), t.condition, t.outcome \
         FROM trials t LEFT JOIN practice_sessions ps ON ps.id = t.session_id \
         WHERE t.condition = 'clonus' AND t.trainee_id IN (SELECT user_id FROM cohort_members WHERE cohort_id = ?) \
         ORDER BY t.trainee_id, t.started_at_ms",
    )
    .bind(cohort)
    .fetch_all(db)
    .await?;
    let mut by: std::collections::BTreeMap<i64, curriculum::History> = Default::default();
    for (u, at_ms, session, configuration, condition, outcome) in rows {
        by.entry(u).or_default().trials.push(curriculum::TrialFact {
            at_ms,
            session,
            configuration,
            condition,
            outcome,
        });
    }
    let rows: Vec<(i64, i64, String, Option<String>, String, String)> = sqlx::query_as(
        "SELECT ps.trainee_id, i.judged_at_ms, ps.id, ps.protocol, i.condition, i.judgment FROM test_items i \
         JOIN practice_sessions ps ON ps.id = i.session_id WHERE i.judgment IS NOT NULL \
         ORDER BY ps.trainee_id, i.judged_at_ms",
    )
    .fetch_all(db)
    .await?;
    for (u, at_ms, session, protocol, condition, judgment) in rows {
        by.entry(u)
            .or_default()
            .judgments
            .push(curriculum::JudgmentFact {
                at_ms,
                session,
                protocol,
                condition,
                judgment,
            });
    }
    Ok(by.into_values().collect())
}
