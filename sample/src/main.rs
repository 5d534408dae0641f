//! `sample`: makes the demo's sample study on a running site (see the crate's documentation).
//! `cargo xtask demo` runs it once the simulated trainers are online; it stops at once when
//! the site has a sample study already.

use clap::Parser;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(
    about = "Make a site's sample study: simulated trainees who practise and take the \
                   research's tests on its simulated trainers, through its HTTP API"
)]
struct Args {
    /// The site's base URL.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    url: String,
    /// The password of the three staff accounts below.
    #[arg(long, env = "NMT_SAMPLE_PASSWORD", default_value = "demo")]
    password: String,
    #[arg(long, default_value = "admin@demo.local")]
    admin: String,
    #[arg(long, default_value = "instructor@demo.local")]
    instructor: String,
    #[arg(long, default_value = "researcher@demo.local")]
    researcher: String,
    #[arg(long, default_value = "ankle-1")]
    ankle: String,
    #[arg(long, default_value = "arm-1")]
    arm: String,
    /// How many simulated trainees (1–50).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..=50))]
    trainees: u16,
    /// Days of practice and tests each (1–10); day 1 runs the research's original clonus
    /// set, later days the revised one.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=10))]
    days: u32,
    /// One seed, one cohort.
    #[arg(long, default_value_t = 2026)]
    seed: u64,
    /// Seconds to wait for both trainers to come online.
    #[arg(long, default_value_t = 120)]
    online_within_s: u64,
    /// Make a multi-site study with this global id (as registered at central) instead of the
    /// site's sample study: federated, so its consenting participants' records go to central.
    #[arg(long)]
    federated: Option<uuid::Uuid>,
    /// The last N trainees are never enrolled (no consent): their records stay at the site.
    #[arg(long, default_value_t = 0)]
    holdouts: usize,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> std::process::ExitCode {
    match run(Args::parse()).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // The whole chain on one line, without a backtrace: it is what a person reads.
            eprintln!("sample: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

async fn run(a: Args) -> anyhow::Result<()> {
    let staff = |email: &str| (email.to_owned(), a.password.clone());
    let opts = sample::Options {
        url: a.url.clone(),
        admin: staff(&a.admin),
        instructor: staff(&a.instructor),
        researcher: staff(&a.researcher),
        ankle: a.ankle.clone(),
        arm: a.arm.clone(),
        trainees: usize::from(a.trainees),
        days: a.days,
        seed: a.seed,
        online_within: Duration::from_secs(a.online_within_s),
        federated: a.federated,
        holdouts: a.holdouts,
    };
    let say = |line: String| eprintln!("sample: {line}");
    match sample::run(&opts, &say).await? {
        sample::Outcome::AlreadyThere(id) => say(format!(
            "the site has its sample study already (id {id}); nothing to do"
        )),
        sample::Outcome::Made {
            study_id,
            trials,
            tests,
            responses,
        } => say(format!(
            "done: sample study {study_id} with {trials} trials, {tests} tests and \
             {responses} questionnaire responses"
        )),
    }
    Ok(())
}
