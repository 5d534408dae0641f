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

use server::settings::Settings;
use server::startup::Application;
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
    let mut tx = server::db::begin_write(db).await?;
    let mut site_ids = Vec::new();
    let mut devices = Vec::new();
    for code in SITES {
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO sites (code, name, created_at_ms) VALUES (?, ?, 0) RETURNING id",
        )
        .bind(code)
        .bind(code)
        .fetch_one(&mut *tx)
        .await?;
        site_ids.push(id);
        let arm: i64 = sqlx::query_scalar("INSERT INTO devices (site_id, code, trainer, first_seen_at_ms) VALUES (?, 'arm-1', 'arm', 0) RETURNING id")
            .bind(id)
            .fetch_one(&mut *tx)
            .await?;
        let ankle: i64 = sqlx::query_scalar("INSERT INTO devices (site_id, code, trainer, first_seen_at_ms) VALUES (?, 'ankle-1', 'ankle', 0) RETURNING id")
            .bind(id)
            .fetch_one(&mut *tx)
            .await?;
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
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO users (email, name, role, site_id, job_title, degree, experience_years, assessments_per_month, created_at_ms) \
             VALUES (?, ?, 'student', ?, ?, ?, ?, ?, 0) RETURNING id",
        )
        .bind(format!("trainee{k}@bench.local"))
        .bind(format!("Trainee {k}"))
        .bind(site_ids[site])
        .bind(jobs[k % jobs.len()])
        .bind(degrees[k % degrees.len()])
        .bind((k % 25) as i64)
        .bind((k % 40) as i64)
        .fetch_one(&mut *tx)
        .await?;
        trainees.push((id, site));
    }
    // A bench instructor per site, with a cohort of 60 of that site's trainees.
    let mut instructors = Vec::new();
    for (s, site_id) in site_ids.iter().enumerate() {
        let ins: i64 = sqlx::query_scalar(
            "INSERT INTO users (email, name, role, site_id, created_at_ms) VALUES (?, 'I', 'instructor', ?, 0) RETURNING id",
        )
        .bind(format!("instructor{s}@bench.local"))
        .bind(site_id)
        .fetch_one(&mut *tx)
        .await?;
        let cohort: i64 = sqlx::query_scalar("INSERT INTO cohorts (site_id, name, instructor_id, created_at_ms) VALUES (?, 'C', ?, 0) RETURNING id")
            .bind(site_id)
            .bind(ins)
            .fetch_one(&mut *tx)
            .await?;
        for (t, _) in trainees.iter().filter(|(_, ts)| *ts == s).take(60) {
            sqlx::query(
                "INSERT INTO cohort_members (cohort_id, user_id, added_at_ms) VALUES (?, ?, 0)",
            )
            .bind(cohort)
            .bind(t)
            .execute(&mut *tx)
            .await?;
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
                sqlx::query("INSERT INTO practice_sessions (id, site_id, trainee_id, device_id, mode, protocol, status, started_at_ms, ended_at_ms) VALUES (?, ?, ?, ?, ?, ?, 'ended', ?, ?)")
                    .bind(&sid).bind(site_ids[*site]).bind(trainee).bind(dev).bind(mode).bind(protocol).bind(at).bind(at + 3_600_000)
                    .execute(&mut *tx).await?;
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
                    sqlx::query(
                        "INSERT INTO trials (id, device_id, site_id, session_id, trainee_id, condition, parameter_set, jitter_pct, configuration, \
                         outcome, judgment, metrics_json, started_at_ms, ended_at_ms, sample_count, created_at_ms) \
                         VALUES (?, ?, ?, ?, ?, ?, ?, 10, ?, ?, ?, '{\"rmse_nm\":0.12}', ?, ?, 4000, 0)",
                    )
                    .bind(&tid).bind(dev).bind(site_ids[*site]).bind(&sid).bind(trainee).bind(&condition).bind(set)
                    .bind(configuration).bind(outcome).bind(&judgment).bind(t).bind(t + 4000)
                    .execute(&mut *tx).await?;
                    trials += 1;
                    if protocol.is_some() {
                        sqlx::query("INSERT INTO test_items (session_id, position, condition, configuration, trial_id, presented_at_ms, judgment, judged_at_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?)")
                            .bind(&sid).bind(k as i64 + 1).bind(&condition).bind(configuration).bind(&tid).bind(t).bind(&judgment).bind(t + 3000)
                            .execute(&mut *tx).await?;
                    }
                }
            }
        }
    }
    let items: Vec<i64> = sqlx::query_scalar(
        "SELECT id FROM instrument_items WHERE instrument_id = 1 ORDER BY position",
    )
    .fetch_all(&mut *tx)
    .await?;
    for k in 0..RESPONSES {
        let (trainee, site) = trainees[k % TRAINEES];
        let rid: i64 = sqlx::query_scalar(
            "INSERT INTO questionnaire_responses (submission_id, instrument_id, respondent_id, site_id, configuration, parameter_set, submitted_at_ms) \
             VALUES (?, 1, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(uuid::Uuid::now_v7().to_string())
        .bind(trainee)
        .bind(site_ids[site])
        .bind(if k % 2 == 0 { "seated" } else { "supine" })
        .bind(if k % 3 == 0 { "clonus-day1@1" } else { "clonus-day2@1" })
        .bind(T0 + k as i64 * 60_000)
        .fetch_one(&mut *tx)
        .await?;
        for item in &items {
            sqlx::query(
                "INSERT INTO response_answers (response_id, item_id, score) VALUES (?, ?, ?)",
            )
            .bind(rid)
            .bind(item)
            .bind(1 + rng.below(5) as i64)
            .execute(&mut *tx)
            .await?;
        }
    }
    tx.commit().await?;
    sqlx::query("ANALYZE").execute(db).await?;
    Ok((trials, instructors))
}

async fn login(base: &str, email: &str, password: &str) -> anyhow::Result<reqwest::Client> {
    let client = reqwest::Client::builder().cookie_store(true).build()?;
    let r = client
        .post(format!("{base}/api/v1/auth/login"))
        .json(&serde_json::json!({"email": email, "password": password}))
        .send()
        .await?;
    anyhow::ensure!(r.status() == 200, "login of {email} failed: {}", r.status());
    Ok(client)
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let runs = env_usize("NMT_BENCH_RUNS", 5).max(1);
    let dir = tempfile::tempdir()?;
    let app = Application::build(Settings::demo_under(dir.path())).await?;
    let db = app.state().db.clone();
    let port = app.port();
    let t0 = Instant::now();
    let (trials, instructors) = seed(&db).await?;
    println!(
        "seeded {trials} trials, {TRAINEES} trainees, {} sites (+ demo), {RESPONSES} responses in {:.1} s",
        SITES.len(),
        t0.elapsed().as_secs_f64()
    );
    // Bench instructors log in with the bench password.
    let hash = server::auth::password::hash(
        "bench-password".into(),
        server::auth::password::HashParams {
            memory_kib: 1024,
            iterations: 1,
        },
    )
    .await?;
    sqlx::query("UPDATE users SET password_hash = ? WHERE id = ?")
        .bind(&hash)
        .bind(instructors[0])
        .execute(&db)
        .await?;
    tokio::spawn(app.run_until_stopped());
    let base = format!("http://127.0.0.1:{port}");
    let admin = login(&base, "admin@demo.local", "demo").await?;
    let instructor = login(&base, "instructor0@bench.local", "bench-password").await?;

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
    let to_10k = server::clock::ms_to_rfc3339(T0 + 2 * 86_400_000);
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
