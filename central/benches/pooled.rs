//! Central's pooled analytics at the issue's scale: a study of `NMT_BENCH_SITES` sites (20)
//! with `NMT_BENCH_TRIALS` trials each (100 000), every trial an item of a finished test (six
//! in ten of the arm's classification test, three in ten of the DTR blind test, one in ten of
//! a clonus induction), 50 participants and 10 questionnaire responses of 6 items per
//! participant and site, and each session's own record. The rows are generated in PostgreSQL itself (a real server from
//! `pgtest`), then each endpoint is asked `NMT_BENCH_ROUNDS` (10) times through central's real
//! HTTP edge, logged in as the study's researcher; p50 and max are printed. A figure, not an
//! assertion.
//!
//! `cargo bench -p central --bench pooled` (release). `NMT_BENCH_SITES=3 NMT_BENCH_TRIALS=10000`
//! for a quick look.

use central::people::{self, Role};
use central::{OnWithdrawal, store};
use std::time::{Duration, Instant};
use uuid::Uuid;

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

const ARM: [&str; 15] = [
    "healthy",
    "lr-1",
    "lr-2",
    "lr-3",
    "cr-1",
    "cr-2",
    "cr-3",
    "sp-biceps-1",
    "sp-biceps-2",
    "sp-biceps-3",
    "sp-biceps-4",
    "sp-triceps-1",
    "sp-triceps-2",
    "sp-triceps-3",
    "sp-triceps-4",
];
const DTR: [&str; 4] = ["dtr-1", "dtr-2", "dtr-3", "dtr-4"];

fn sql_array(items: &[&str]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("'{s}'")).collect();
    format!("ARRAY[{}]", quoted.join(","))
}

async fn load(pool: &sqlx::PgPool, study: Uuid, sites: usize, trials: usize) -> anyhow::Result<()> {
    let arm = sql_array(&ARM);
    let dtr = sql_array(&DTR);
    for s in 0..sites {
        let site = format!("site-{s:02}");
        let t0 = Instant::now();
        let mut tx = pool.begin().await?;
        sqlx::query(
            "INSERT INTO participants (study_id, pseudonym, site, consent_version, consent_given_at, job_title, experience_years) \
             SELECT $1, 'S-' || substr(md5($2 || '-' || p), 1, 24), $2, 'v1', now(), \
               (ARRAY['physician','resident','physical_therapist'])[1 + p % 3], p % 25 \
             FROM generate_series(0, 49) p",
        )
        .bind(study)
        .bind(&site)
        .execute(&mut *tx)
        .await?;
        // One ledger row per trial, as `store` would have written it (the items' below).
        sqlx::query(
            "INSERT INTO fed_records (record_id, site, study_id, pseudonym, kind, content_sha256) \
             SELECT md5($2 || '-t-' || i)::uuid, $2, $1, 'S-' || substr(md5($2 || '-' || ((i / 15) % 50)), 1, 24), 'trial', \
               decode(md5($2 || 'trial' || i) || md5('trial' || i), 'hex') \
             FROM generate_series(0, $3 - 1) i",
        )
        .bind(study)
        .bind(&site)
        .bind(trials as i64)
        .execute(&mut *tx)
        .await?;
        sqlx::query(&format!(
            "WITH g AS (SELECT i, i / 15 AS sess, (i / 15) % 10 AS kind FROM generate_series(0, $3 - 1) i) \
             INSERT INTO trials (trial_id, record_id, study_id, site, pseudonym, device, trainer, session_id, mode, condition, \
               parameter_set, jitter_pct, jitter, attempt, configuration, outcome, summary, started_at, ended_at, sample_count, tick_gaps) \
             SELECT md5($2 || '-trial-' || i)::uuid, md5($2 || '-t-' || i)::uuid, $1, $2, \
               'S-' || substr(md5($2 || '-' || ((sess) % 50)), 1, 24), \
               CASE WHEN kind < 6 THEN 'arm-1' ELSE 'ankle-1' END, CASE WHEN kind < 6 THEN 'arm' ELSE 'ankle' END, \
               md5($2 || '-s-' || sess)::uuid, CASE WHEN kind < 6 THEN 'classification' WHEN kind < 9 THEN 'blind' ELSE 'practice' END, \
               CASE WHEN kind < 6 THEN ({arm})[1 + i % 15] WHEN kind < 9 THEN ({dtr})[1 + i % 4] ELSE 'clonus' END, \
               CASE WHEN kind < 6 THEN 'arm-default@4' ELSE 'ankle-day1@1' END, 0, '{{}}'::jsonb, \
               CASE WHEN kind = 9 THEN 1 + i % 15 END, CASE WHEN kind = 9 THEN (ARRAY['seated','supine'])[1 + (i % 15) / 8] END, \
               CASE WHEN kind = 9 THEN (CASE WHEN i % 4 = 0 THEN 'sustained' ELSE 'unsustained' END) END, \
               jsonb_build_object('rmse_nm', 0.1), now() - (i || ' seconds')::interval, now() - (i || ' seconds')::interval + interval '5 seconds', \
               5000, 0 FROM g"
        ))
        .bind(study)
        .bind(&site)
        .bind(trials as i64)
        .execute(&mut *tx)
        .await?;
        // Each session's own record, as a site sends it: the clonus report orders a
        // participant's sessions by their start.
        for sql in [
            "INSERT INTO fed_records (record_id, site, study_id, pseudonym, kind, content_sha256) \
             SELECT md5(t.session_id::text || '-sess')::uuid, $2, $1, MIN(t.pseudonym), 'session', \
               decode(md5(t.session_id::text) || md5('s' || t.session_id::text), 'hex') \
             FROM trials t WHERE t.site = $2 AND t.study_id = $1 GROUP BY t.session_id",
            "INSERT INTO sessions (session_id, record_id, study_id, site, pseudonym, device, mode, protocol, started_at, ended_at) \
             SELECT t.session_id, md5(t.session_id::text || '-sess')::uuid, $1, $2, MIN(t.pseudonym), MIN(t.device), MIN(t.mode), \
               CASE MIN(t.mode) WHEN 'classification' THEN 'arm-classification' WHEN 'blind' THEN 'dtr-blind' ELSE 'clonus-induction' END, \
               MIN(t.started_at), MAX(t.ended_at) \
             FROM trials t WHERE t.site = $2 AND t.study_id = $1 GROUP BY t.session_id",
        ] {
            sqlx::query(sql)
                .bind(study)
                .bind(&site)
                .execute(&mut *tx)
                .await?;
        }
        sqlx::query(
            "INSERT INTO fed_records (record_id, site, study_id, pseudonym, kind, content_sha256) \
             SELECT md5(t.trial_id::text || '-j')::uuid, $2, $1, t.pseudonym, 'judgment', \
               decode(md5(t.trial_id::text) || md5(t.trial_id::text || 'j'), 'hex') \
             FROM trials t WHERE t.site = $2 AND t.study_id = $1",
        )
        .bind(study)
        .bind(&site)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO fed_records (record_id, site, study_id, pseudonym, kind, content_sha256) \
             SELECT md5($2 || '-r-' || r)::uuid, $2, $1, 'S-' || substr(md5($2 || '-' || (r % 50)), 1, 24), 'response', \
               decode(md5($2 || 'r' || r) || md5('r' || r), 'hex') FROM generate_series(0, 499) r",
        )
        .bind(study)
        .bind(&site)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO test_items (session_id, position, record_id, study_id, site, pseudonym, protocol, condition, judgment, \
               configuration, trial_id, presented_at, judged_at) \
             SELECT t.session_id, 1 + (row_number() OVER (PARTITION BY t.session_id ORDER BY t.trial_id))::int, \
               md5(t.trial_id::text || '-j')::uuid, $1, $2, t.pseudonym, \
               CASE t.mode WHEN 'classification' THEN 'arm-classification' WHEN 'blind' THEN 'dtr-blind' ELSE 'clonus-induction' END, \
               t.condition, CASE WHEN t.mode = 'practice' THEN NULL WHEN random() < 0.8 THEN t.condition ELSE 'healthy' END, \
               t.configuration, t.trial_id, t.started_at, t.ended_at FROM trials t WHERE t.site = $2 AND t.study_id = $1",
        )
        .bind(study)
        .bind(&site)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO responses (site, submission_id, record_id, study_id, pseudonym, instrument, instrument_version, scale_min, scale_max, \
               parameter_set, submitted_at) \
             SELECT $2, 'r-' || r, md5($2 || '-r-' || r)::uuid, $1, 'S-' || substr(md5($2 || '-' || (r % 50)), 1, 24), \
               'clonus-post', 1, 1, 5, (ARRAY['ankle-day1@1','ankle-day2@1'])[1 + r % 2], now() FROM generate_series(0, 499) r",
        )
        .bind(study)
        .bind(&site)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO response_answers (site, submission_id, item, score) \
             SELECT $1, 'r-' || r, it, 1 + (r + length(it)) % 5 FROM generate_series(0, 499) r, \
               unnest(ARRAY['threshold','amplitude','frequency','duration','onset','overall']) it",
        )
        .bind(&site)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        eprintln!(
            "pooled: site {site} loaded ({trials} trials) in {:.1} s",
            t0.elapsed().as_secs_f64()
        );
    }
    sqlx::query("ANALYZE").execute(pool).await?;
    Ok(())
}

async fn measure(
    http: &reqwest::Client,
    base: &str,
    endpoints: &[&str],
    rounds: usize,
    when: &str,
) -> anyhow::Result<()> {
    println!("{when}:");
    println!("{:<90} {:>8} {:>8}", "endpoint", "p50", "max");
    for e in endpoints {
        let mut ms = Vec::new();
        for _ in 0..rounds {
            let t = Instant::now();
            let r = http.get(format!("{base}/{e}")).send().await?;
            anyhow::ensure!(r.status() == 200, "{e}: {}", r.text().await?);
            let _ = r.bytes().await?;
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        ms.sort_by(f64::total_cmp);
        println!(
            "{:<90} {:>8.1} {:>8.1}",
            e,
            ms[ms.len() / 2],
            ms[ms.len() - 1]
        );
    }
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let sites = env("NMT_BENCH_SITES", 20);
    let trials = env("NMT_BENCH_TRIALS", 100_000);
    let rounds = env("NMT_BENCH_ROUNDS", 10).max(1);
    let pg = pgtest::PgServer::start().map_err(|e| anyhow::anyhow!("{e}"))?;
    let pool = store::connect(&pg.url()).await?;
    let names: Vec<String> = (0..sites).map(|s| format!("site-{s:02}")).collect();
    for n in &names {
        store::add_site(&pool, n, n, &"0".repeat(64), "bench").await?;
    }
    let study = Uuid::now_v7();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    store::add_study(
        &pool,
        study,
        "bench",
        "Bench",
        OnWithdrawal::Exclude,
        &refs,
        "bench",
    )
    .await?;
    let t0 = Instant::now();
    load(&pool, study, sites, trials).await?;
    eprintln!(
        "pooled: {} trials loaded in {:.1} s",
        sites * trials,
        t0.elapsed().as_secs_f64()
    );
    let params = webauth::password::HashParams {
        memory_kib: 19_456,
        iterations: 2,
    };
    let hash = webauth::password::hash("bench password".into(), params).await?;
    people::add(
        &pool,
        "bench@central.test",
        "Bench",
        Role::Researcher,
        &hash,
        "bench",
    )
    .await?;
    people::add_researcher(&pool, study, "bench@central.test", "bench").await?;

    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let url = format!("http://{}", listener.local_addr()?);
    tokio::spawn(central::http::serve(
        listener,
        central::http::HttpState::new(pool.clone(), url.clone()),
        std::future::pending(),
    ));
    let http = reqwest::Client::builder()
        .cookie_store(true)
        .timeout(Duration::from_secs(600))
        .build()?;
    http.post(format!("{url}/api/v1/auth/login"))
        .json(&serde_json::json!({"email": "bench@central.test", "password": "bench password"}))
        .send()
        .await?
        .error_for_status()?;
    let base = format!("{url}/api/v1/studies/{study}/analytics");
    let endpoints = [
        "classification",
        "classification?by_site=true",
        "reflex",
        "clonus",
        "likert?instrument=clonus-post&group_by=site",
        "likert?instrument=clonus-post&group_by=parameter_set,job_title",
        "ttest?instrument=clonus-post&group_by=parameter_set&item=threshold&a=ankle-day1@1&b=ankle-day2@1",
    ];
    println!(
        "central pooled analytics, {sites} sites × {trials} trials, {rounds} rounds each (ms):"
    );
    measure(&http, &base, &endpoints, rounds, "right after the load").await?;
    // Autovacuum visits a table after this many inserts (autovacuum_vacuum_insert_threshold)
    // and sets the visibility map that index-only scans need; a site's catch-up or a night
    // later, the store reads as it does after this.
    let t = Instant::now();
    sqlx::query("VACUUM (ANALYZE) test_items, trials, participants, responses, response_answers")
        .execute(&pool)
        .await?;
    eprintln!(
        "pooled: VACUUM (ANALYZE) took {:.1} s",
        t.elapsed().as_secs_f64()
    );
    measure(
        &http,
        &base,
        &endpoints,
        rounds,
        "after VACUUM (ANALYZE), as autovacuum leaves it",
    )
    .await?;
    if std::env::var_os("NMT_BENCH_HOLD").is_some() {
        eprintln!(
            "pooled: holding the store for a look: {} (Ctrl-C ends)",
            pg.url()
        );
        tokio::signal::ctrl_c().await?;
    }
    Ok(())
}
