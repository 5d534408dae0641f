//! Analytics and export figures on generated data: 3 sites, 500 trainees, 100 000 trials
//! (practice, arm classification, DTR blind and clonus-induction sessions with their test
//! items) and 20 000 questionnaire responses (6 answers each).
//!
//! `cargo bench -p server --bench analytics` (release build, loopback, ≈ 1 minute). Prints,
//! per analytics endpoint, the latency of `NMT_BENCH_RUNS` (default 5) requests as the admin
//! (the widest scope) and as an instructor, and fails if a median is over 200 ms; then
//! streams the 100 000-trial CSV export and prints rows/s, MB/s and the process's peak RSS
//! (VmHWM, reset through /proc/self/clear_refs before the export) beside the peak of a
//! 10 000-row export, which shows the memory does not grow with the export. Not part of
//! `cargo test`.

use server::testkit::TestClient;
use server::testkit::db::fixtures;
use server::{Application, Settings};
use std::time::Instant;

const SITES: [&str; 3] = ["north", "south", "east"];
const TRAINEES: usize = 500;
const RESPONSES: usize = 20_000;
const BUDGET_MS: f64 = 200.0;
const T0: i64 = 1_735_689_600_000;

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// VmHWM / VmRSS of this process in KiB (Linux).
fn proc_kib(key: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find(|l| l.starts_with(key))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// Resets VmHWM to the current RSS (Linux ≥ 4.0).
fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// A tiny deterministic generator (xorshift), so runs are comparable.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

async fn seed(db: &sqlx::SqlitePool) -> anyhow::Result<(usize, Vec<i64>)> {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut tx = server::testkit::db::begin_write(db).await?;
    let mut site_ids = Vec::new();
    let mut devices = Vec::new();
    for code in SITES {
        let id = fixtures::site(&mut tx, code).await?;
        site_ids.push(id);
        let arm = fixtures::new_device(&mut tx, id, "arm-1", "arm").await?;
        let ankle = fixtures::new_device(&mut tx, id, "ankle-1", "ankle").await?;
        devices.push((arm, ankle));
    }
    let jobs = [
        "student",
        "resident",
        "physician",
        "physical_therapist",
        "nurse",
    ];
    let degrees = ["none", "bachelor", "master", "doctorate"];
    let mut trainees = Vec::new();
    for k in 0..TRAINEES {
        let site = k % SITES.len();
        let (email, name) = (format!("trainee{k}@bench.local"), format!("Trainee {k}"));
        let person = fixtures::Person {
            job_title: Some(jobs[k % jobs.len()]),
            degree: Some(degrees[k % degrees.len()]),
            experience_years: Some((k % 25) as f64),
            assessments_per_month: Some((k % 40) as f64),
            ..fixtures::Person::student(&email, &name, site_ids[site])
        };
        let id = fixtures::person(&mut tx, &person).await?;
        trainees.push((id, site));
    }
    // A bench instructor per site, with a cohort of 60 of that site's trainees.
    let mut instructors = Vec::new();
    for (s, site_id) in site_ids.iter().enumerate() {
        let email = format!("instructor{s}@bench.local");
        let ins = fixtures::person(
            &mut tx,
            &fixtures::Person {
                role: "instructor",
                ..fixtures::Person::student(&email, "I", *site_id)
            },
        )
        .await?;
        let cohort = fixtures::cohort(&mut tx, *site_id, "C", ins).await?;
        for (t, _) in trainees.iter().filter(|(_, ts)| *ts == s).take(60) {
            fixtures::cohort_member(&mut tx, cohort, *t).await?;
        }
        instructors.push(ins);
    }
    let arm: Vec<String> = protocol::TrainerKind::Arm
        .conditions()
        .iter()
        .map(|c| c.to_string())
        .collect();
    let mut trials = 0usize;
    // Per trainee: 4 practice × 20, 4 classification × 15, 4 DTR blind × 9, 2 clonus × 12 = 200.
    let plan: [(&str, Option<&str>, usize, usize); 4] = [
        ("practice", None, 4, 20),
        ("classification", Some("arm-classification"), 4, 15),
        ("blind", Some("dtr-blind"), 4, 9),
        ("practice", Some("clonus-induction"), 2, 12),
    ];
    for (n, (trainee, site)) in trainees.iter().enumerate() {
        let (arm_dev, ankle_dev) = devices[*site];
        let mut at = T0 + (n as i64) * 1000;
        for (mode, protocol, sessions, per) in plan {
            for _ in 0..sessions {
                at += 86_400_000;
                let sid = uuid::Uuid::now_v7().to_string();
                let dev = if protocol == Some("arm-classification") || protocol.is_none() {
                    arm_dev
                } else {
                    ankle_dev
                };
                fixtures::session(
                    &mut tx,
                    &fixtures::Session {
                        id: &sid,
                        site_id: site_ids[*site],
                        trainee_id: *trainee,
                        device_id: Some(dev),
                        mode,
                        configuration: None,
                        protocol,
                        status: "ended",
                        started_at_ms: at,
                        ended_at_ms: Some(at + 3_600_000),
                    },
                )
                .await?;
                for k in 0..per {
                    let tid = uuid::Uuid::now_v7().to_string();
                    let (condition, judgment, configuration, outcome, set) = match protocol {
                        None => (
                            arm[rng.below(15) as usize].clone(),
                            None,
                            None,
                            None,
                            "arm-default@1",
                        ),
                        Some("arm-classification") => {
                            let c = arm[k].clone();
                            let j = if rng.below(10) < 8 {
                                c.clone()
                            } else {
                                arm[rng.below(15) as usize].clone()
                            };
                            (c, Some(j), None, None, "arm-default@1")
                        }
                        Some("dtr-blind") => {
                            let c = format!("dtr-{}", 2 + k / 3);
                            let j = if rng.below(10) < 7 {
                                c.clone()
                            } else {
                                format!("dtr-{}", 2 + rng.below(3))
                            };
                            (c, Some(j), None, None, "ankle-default@1")
                        }
                        _ => {
                            let cfg = if k < per / 2 { "seated" } else { "supine" };
                            let o = if rng.below(3) == 0 {
                                "sustained"
                            } else {
                                "unsustained"
                            };
                            (
                                "clonus".to_owned(),
                                None,
                                Some(cfg),
                                Some(o),
                                "ankle-default@1",
                            )
                        }
                    };
                    let t = at + k as i64 * 60_000;
                    let trial = fixtures::Trial {
                        session_id: Some(&sid),
                        trainee_id: Some(*trainee),
                        jitter_pct: 10.0,
                        configuration,
                        outcome,
                        judgment: judgment.as_deref(),
                        metrics_json: Some("{\"rmse_nm\":0.12}"),
                        ended_at_ms: Some(t + 4000),
                        sample_count: 4000,
                        ..fixtures::Trial::new(&tid, dev, site_ids[*site], &condition, set, t)
                    };
                    fixtures::trial(&mut tx, &trial).await?;
                    trials += 1;
                    if protocol.is_some() {
                        let item = fixtures::TestItem {
                            session_id: &sid,
                            position: k as i64 + 1,
                            condition: &condition,
                            configuration,
                            trial_id: Some(&tid),
                            presented_at_ms: Some(t),
                            judgment: judgment.as_deref(),
                            judged_at_ms: Some(t + 3000),
                        };
                        fixtures::test_item(&mut tx, &item).await?;
                    }
                }
            }
        }
    }
    let items = fixtures::item_ids(&mut tx, 1).await?;
    for k in 0..RESPONSES {
        let (trainee, site) = trainees[k % TRAINEES];
        let submission = uuid::Uuid::now_v7().to_string();
        let response = fixtures::Response {
            submission_id: &submission,
            instrument_id: 1,
            respondent_id: trainee,
            site_id: site_ids[site],
            session_id: None,
            configuration: Some(if k % 2 == 0 { "seated" } else { "supine" }),
            parameter_set: Some(if k % 3 == 0 {
                "clonus-day1@1"
            } else {
                "clonus-day2@1"
            }),
            submitted_at_ms: T0 + k as i64 * 60_000,
        };
        let rid = fixtures::response(&mut tx, &response).await?;
        for item in &items {
            fixtures::answer_item(&mut tx, rid, *item, 1 + rng.below(5) as i64).await?;
        }
    }
    tx.commit().await?;
    fixtures::analyze(&mut *db.acquire().await?).await?;
    Ok((trials, instructors))
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let runs = env_usize("NMT_BENCH_RUNS", 5).max(1);
    let dir = tempfile::tempdir()?;
    let app = Application::build(Settings::demo_under(dir.path())).await?;
    let db = app.db();
    let port = app.port();
    let t0 = Instant::now();
    let (trials, instructors) = seed(&db).await?;
    println!(
        "seeded {trials} trials, {TRAINEES} trainees, {} sites (+ demo), {RESPONSES} responses in {:.1} s",
        SITES.len(),
        t0.elapsed().as_secs_f64()
    );
    // Bench instructors log in with the bench password.
    let hash = server::testkit::auth::password::hash(
        "bench-password".into(),
        server::testkit::auth::password::HashParams {
            memory_kib: 1024,
            iterations: 1,
        },
    )
    .await?;
    fixtures::set_password_hash(&mut *db.acquire().await?, instructors[0], &hash).await?;
    tokio::spawn(app.run_until_stopped());
    let base = format!("http://127.0.0.1:{port}");
    let admin = TestClient::login(&base, "admin@demo.local", "demo")
        .await?
        .http;
    let instructor = TestClient::login(&base, "instructor0@bench.local", "bench-password")
        .await?
        .http;

    let endpoints = [
        "/api/v1/analytics/classification",
        "/api/v1/analytics/classification?exclude=5,6&site=north",
        "/api/v1/analytics/reflex",
        "/api/v1/analytics/clonus",
        "/api/v1/analytics/likert?instrument=1&group_by=parameter_set,job_title",
        "/api/v1/analytics/ttest?instrument=1&item=sustaining-torque-threshold&a=clonus-day1@1&b=clonus-day2@1&alternative=greater",
        "/api/v1/analytics/learning-curves",
        "/api/v1/analytics/learning-curves?per_trainee=false",
    ];
    let mut over = Vec::new();
    for (who, client) in [("admin", &admin), ("instructor", &instructor)] {
        for path in endpoints {
            let mut ms = Vec::new();
            let mut bytes = 0;
            for _ in 0..runs {
                let t = Instant::now();
                let r = client.get(format!("{base}{path}")).send().await?;
                anyhow::ensure!(r.status() == 200, "{path}: {}", r.status());
                bytes = r.bytes().await?.len();
                ms.push(t.elapsed().as_secs_f64() * 1000.0);
            }
            ms.sort_by(f64::total_cmp);
            let median = ms[ms.len() / 2];
            let max = ms[ms.len() - 1];
            let verdict = if median <= BUDGET_MS {
                "ok"
            } else {
                "OVER BUDGET"
            };
            println!(
                "{who:>10} {path:<120} median {median:7.1} ms  max {max:7.1} ms  {bytes:>8} B  {verdict}"
            );
            if median > BUDGET_MS {
                over.push(format!("{who} {path}: {median:.1} ms"));
            }
        }
    }

    // Exports: 10 000 rows (the first day's practice session of every trainee: 20 of their
    // 200 trials), then all 100 000, each with the peak RSS reset.
    let to_10k = server::testkit::clock::ms_to_rfc3339(T0 + 2 * 86_400_000);
    for (label, query) in [
        ("export 1/10 of the trials", format!("?to={to_10k}")),
        ("export all trials", String::new()),
    ] {
        let url = format!("{base}/api/v1/exports/trials.csv{query}");
        let reset = reset_peak();
        let rss_before = proc_kib("VmRSS:").unwrap_or(0);
        let t = Instant::now();
        let mut r = admin.get(&url).send().await?;
        anyhow::ensure!(r.status() == 200, "{url}: {}", r.status());
        let total: u64 = r
            .headers()
            .get("x-total-rows")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        let (mut bytes, mut lines) = (0u64, 0u64);
        while let Some(chunk) = r.chunk().await? {
            bytes += chunk.len() as u64;
            lines += chunk.iter().filter(|b| **b == b'\n').count() as u64;
        }
        let secs = t.elapsed().as_secs_f64();
        let rows = lines.saturating_sub(1);
        anyhow::ensure!(
            rows == total,
            "{label}: {rows} rows streamed, X-Total-Rows said {total}"
        );
        let peak = proc_kib("VmHWM:").unwrap_or(0);
        println!(
            "{label}: {rows} rows, {:.1} MB in {secs:.2} s = {:.0} rows/s, {:.1} MB/s; RSS before {:.1} MiB, peak during {:.1} MiB{}",
            bytes as f64 / 1e6,
            rows as f64 / secs,
            bytes as f64 / 1e6 / secs,
            rss_before as f64 / 1024.0,
            peak as f64 / 1024.0,
            if reset {
                ""
            } else {
                " (VmHWM not reset: no /proc/self/clear_refs)"
            }
        );
    }
    if !over.is_empty() {
        anyhow::bail!(
            "analytics over the {BUDGET_MS} ms budget:\n{}",
            over.join("\n")
        );
    }
    Ok(())
}
