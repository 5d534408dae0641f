//! The sample study, made through the API: the people of [`crate::plan`] invited, put in a
//! cohort, enrolled with consent, and then, day after day, each trainee on the ankle (clonus
//! induction on the day's parameter set, the questionnaire per configuration, the DTR blind
//! test) while the arm runs their classification test.

use crate::client::Client;
use crate::plan::{self, Trainee};
use anyhow::{Context, bail};
use protocol::api::{
    AcceptInviteRequest, AddMemberRequest, Answer, Cohort, CreateCohortRequest, CreateSession,
    CreateStudyRequest, EnrolRequest, EnrolmentView, Instrument, InvitationView, InviteRequest,
    JudgmentRequest, NextRequest, Presented, SessionView, StudyView, SubmitResponse, UserView,
};
use protocol::{Command, ConditionId, Configuration, Maneuver, Role, SessionMode, TestProtocol};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::time::{Duration, Instant};

/// The sample study's protocol code: one per site, so a second run finds it and stops.
pub const SAMPLE_STUDY_CODE: &str = "sample";
const SAMPLE_COHORT: &str = "Sample cohort";
/// The clonus post-test questionnaire (preloaded as instrument 1).
const CLONUS_QUESTIONNAIRE: i64 = 1;
const CONSENT_VERSION: &str = "sample-1";

/// Who runs the sample study and where.
#[derive(Debug, Clone)]
pub struct Options {
    /// The site's base URL, e.g. `http://127.0.0.1:8080`.
    pub url: String,
    /// `(e-mail, password)` of an administrator, the cohort's instructor and the study's
    /// researcher at the site.
    pub admin: (String, String),
    pub instructor: (String, String),
    pub researcher: (String, String),
    /// The site's simulated ankle and arm trainers (device codes).
    pub ankle: String,
    pub arm: String,
    pub trainees: usize,
    pub days: u32,
    pub seed: u64,
    /// How long to wait for both trainers to come online.
    pub online_within: Duration,
    /// Make the study a multi-site study central knows by this global id (federated, and so
    /// not marked sample: its records leave the site for central).
    pub federated: Option<uuid::Uuid>,
    /// The last this many trainees practise and take the tests but are never enrolled: no
    /// consent, so nothing of theirs may leave the site.
    pub holdouts: usize,
}

/// The study a run makes: the site's sample study, or the multi-site study `global`.
pub fn study_code(federated: Option<uuid::Uuid>) -> String {
    match federated {
        None => SAMPLE_STUDY_CODE.to_owned(),
        Some(g) => format!("fed-{}", &g.simple().to_string()[..12]),
    }
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The site has a sample study already (its id); nothing was done.
    AlreadyThere(i64),
    Made {
        study_id: i64,
        trials: usize,
        tests: usize,
        responses: usize,
    },
}

/// Makes the sample study, saying each step through `progress`.
pub async fn run(opts: &Options, progress: &(dyn Fn(String) + Sync)) -> anyhow::Result<Outcome> {
    if opts.trainees == 0 || opts.days == 0 {
        bail!("the sample needs at least one trainee and one day");
    }
    let admin = Client::login(&opts.url, &opts.admin.0, &opts.admin.1).await?;
    let instructor = Client::login(&opts.url, &opts.instructor.0, &opts.instructor.1).await?;
    let researcher = Client::login(&opts.url, &opts.researcher.0, &opts.researcher.1).await?;
    let studies: Vec<StudyView> = researcher.get("/api/v1/studies?limit=500").await?;
    let code = study_code(opts.federated);
    if opts.holdouts >= opts.trainees {
        bail!(
            "at least one trainee must be enrolled ({} holdouts of {})",
            opts.holdouts,
            opts.trainees
        );
    }
    if let Some(s) = studies.iter().find(|s| s.code == code) {
        return Ok(Outcome::AlreadyThere(s.id));
    }
    wait_online(&instructor, &[&opts.ankle, &opts.arm], opts.online_within).await?;

    let mut rng = StdRng::seed_from_u64(opts.seed);
    let cohort = plan::cohort(opts.trainees, &mut rng);
    let domain = opts
        .admin
        .0
        .split_once('@')
        .map(|(_, d)| d.to_owned())
        .unwrap_or_else(|| "sample.local".into());
    progress(format!(
        "inviting {} simulated trainees and putting them in “{SAMPLE_COHORT}”",
        cohort.len()
    ));
    let mut people = Vec::new();
    for t in &cohort {
        let email = format!("{}@{domain}", t.email_local);
        let client = sign_up(&opts.url, &admin, t, &email).await?;
        people.push((t.clone(), client));
    }
    let c: Cohort = admin
        .post(
            "/api/v1/cohorts",
            &CreateCohortRequest {
                name: SAMPLE_COHORT.into(),
                instructor_id: Some(instructor.me.id),
            },
            201,
        )
        .await?;
    for (_, p) in &people {
        admin
            .post_unit(
                &format!("/api/v1/cohorts/{}/members", c.id),
                &AddMemberRequest { user_id: p.me.id },
                204,
            )
            .await?;
    }
    let study: StudyView = researcher
        .post(
            "/api/v1/studies",
            &CreateStudyRequest {
                code: code.clone(),
                title: match opts.federated {
                    None => {
                        "Sample study: the research's protocols, taken by simulated trainees".into()
                    }
                    Some(_) => {
                        "Multi-site study: the research's protocols, taken by simulated trainees"
                            .into()
                    }
                },
                sample: opts.federated.is_none(),
                global_id: opts.federated,
                federated: opts.federated.map(|_| true),
            },
            201,
        )
        .await?;
    let enrolled = people.len() - opts.holdouts;
    for (_, p) in people.iter().take(enrolled) {
        let _: EnrolmentView = instructor
            .post(
                &format!("/api/v1/studies/{}/participants", study.id),
                &EnrolRequest {
                    user_id: Some(p.me.id),
                    consent_version: CONSENT_VERSION.into(),
                },
                201,
            )
            .await?;
    }
    progress(format!(
        "study {code} made (id {}); running {} day(s) of practice and tests",
        study.id, opts.days
    ));
    let questionnaire: Instrument = instructor
        .get(&format!("/api/v1/instruments/{CLONUS_QUESTIONNAIRE}"))
        .await?;

    let mut totals = (0usize, 0usize, 0usize);
    for day in 1..=opts.days {
        for (k, (t, p)) in people.iter().enumerate() {
            let started = Instant::now();
            // Each trainee's day draws from its own stream, so the ankle's and the arm's work
            // can run side by side and still be one seed's.
            let mut ankle_rng = StdRng::seed_from_u64(rng.r#gen());
            let mut arm_rng = StdRng::seed_from_u64(rng.r#gen());
            let day_ctx = Day {
                trainee: t,
                client: p,
                instructor: &instructor,
                study_id: (k < enrolled).then_some(study.id),
                days_before: day - 1,
            };
            // The clonus session starts first, so that every trainee's sessions come in one
            // order (clonus induction, arm test, DTR test) and the cohort's learning curve
            // compares like with like at each session index.
            let clonus = start_clonus(&day_ctx, &opts.ankle).await?;
            let (ankle, arm) = tokio::join!(
                ankle_day(
                    &day_ctx,
                    clonus,
                    &opts.ankle,
                    &questionnaire,
                    &mut ankle_rng
                ),
                test(
                    &day_ctx,
                    &opts.arm,
                    TestProtocol::ArmClassification,
                    Maneuver::PassiveStretch,
                    &mut arm_rng
                ),
            );
            let ankle = ankle.with_context(|| format!("{}, day {day}, ankle", t.name))?;
            let arm = arm.with_context(|| format!("{}, day {day}, arm", t.name))?;
            totals.0 += ankle.trials + arm.trials;
            totals.1 += ankle.tests + arm.tests;
            totals.2 += ankle.responses;
            progress(format!(
                "day {day}, {}: clonus {} · DTR {}/9 right · arm {}/15 right ({:.0} s)",
                t.name,
                ankle.clonus_summary,
                ankle.right,
                arm.right,
                started.elapsed().as_secs_f64()
            ));
        }
    }
    Ok(Outcome::Made {
        study_id: study.id,
        trials: totals.0,
        tests: totals.1,
        responses: totals.2,
    })
}

/// A trainee's account: invited by the administrator (or, when an earlier run stopped half
/// way, given a password reset), the invitation accepted with a random password this program
/// forgets, their profile filled in, and signed in. Nobody can sign in as a sample trainee
/// afterwards; an administrator's password reset gives the account to a person.
async fn sign_up(url: &str, admin: &Client, t: &Trainee, email: &str) -> anyhow::Result<Client> {
    let invite = admin
        .send(
            reqwest::Method::POST,
            "/api/v1/users",
            &InviteRequest {
                email: email.to_owned(),
                name: t.name.clone(),
                role: Role::Student,
            },
        )
        .await?;
    let invitation: InvitationView = match invite.status {
        201 => serde_json::from_slice(&invite.body).context("decoding an invitation")?,
        409 => {
            let users: Vec<UserView> = admin.get("/api/v1/users?role=student&limit=500").await?;
            let user = users
                .iter()
                .find(|u| u.email == email)
                .with_context(|| format!("{email} exists but is not a student here"))?;
            admin
                .post(
                    &format!("/api/v1/users/{}/password-reset", user.id),
                    &serde_json::json!({}),
                    200,
                )
                .await?
        }
        s => bail!(
            "inviting {email} was refused ({s}): {}",
            String::from_utf8_lossy(&invite.body)
        ),
    };
    // From the operating system's entropy, not the cohort's seed: a seed is no secret (the
    // default is in `--help`), and a password drawn from it could be reproduced.
    let password: String = {
        let mut os = rand::thread_rng();
        (0..24)
            .map(|_| char::from(os.sample(rand::distributions::Alphanumeric)))
            .collect()
    };
    let anonymous = Client::login_free(url)?;
    anonymous
        .post_unit(
            protocol::api::ACCEPT_INVITE_PATH,
            &AcceptInviteRequest {
                token: invitation.invite_token,
                password: password.clone(),
            },
            200,
        )
        .await?;
    let client = Client::login(url, email, &password).await?;
    client
        .patch_unit(
            "/api/v1/users/me",
            &serde_json::json!({
                "job_title": t.job_title,
                "degree": t.degree,
                "experience_years": t.experience_years,
                "assessments_per_month": t.assessments_per_month,
            }),
        )
        .await?;
    Ok(client)
}

async fn wait_online(api: &Client, devices: &[&str], within: Duration) -> anyhow::Result<()> {
    let deadline = Instant::now() + within;
    loop {
        let list: Vec<protocol::DeviceInfo> = api.get(protocol::api::DEVICES_PATH).await?;
        let missing: Vec<&str> = devices
            .iter()
            .copied()
            .filter(|d| !list.iter().any(|x| x.id == *d && x.online))
            .collect();
        if missing.is_empty() {
            return Ok(());
        }
        if Instant::now() > deadline {
            bail!(
                "the trainer(s) {} did not come online within {} s",
                missing.join(", "),
                within.as_secs()
            );
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

struct Day<'a> {
    trainee: &'a Trainee,
    client: &'a Client,
    instructor: &'a Client,
    /// The study the day's sessions belong to (none for a holdout).
    study_id: Option<i64>,
    days_before: u32,
}

#[derive(Default)]
struct DayCount {
    trials: usize,
    tests: usize,
    responses: usize,
    right: usize,
    clonus_summary: String,
}

/// How long a maneuver takes the virtual trainee, with the approach and a margin for the
/// trial's start.
fn maneuver_time(m: Maneuver) -> Duration {
    Duration::from_millis(match m {
        Maneuver::PassiveStretch => 2_900,
        Maneuver::SlowDorsiflex => 5_000,
        Maneuver::FastDorsiflexRelease | Maneuver::Tap => 2_500,
        _ => 4_500,
    })
}

async fn end_session(d: &Day<'_>, sid: &str) -> anyhow::Result<SessionView> {
    d.client
        .post(
            &format!("/api/v1/sessions/{sid}/end"),
            &serde_json::json!({}),
            200,
        )
        .await
}

async fn create_session(d: &Day<'_>, body: &CreateSession) -> anyhow::Result<SessionView> {
    d.client.post("/api/v1/sessions", body, 201).await
}

/// The day's clonus-induction session on the ankle, on the day's parameter set.
async fn start_clonus(d: &Day<'_>, device: &str) -> anyhow::Result<SessionView> {
    create_session(
        d,
        &CreateSession {
            trainee_id: None,
            device: device.to_owned(),
            mode: SessionMode::Practice,
            configuration: None,
            protocol: Some(TestProtocol::ClonusInduction),
            study_id: d.study_id,
            parameter_set: Some(plan::set_of_day(d.days_before + 1).to_owned()),
        },
    )
    .await
}

async fn ankle_day(
    d: &Day<'_>,
    session: SessionView,
    device: &str,
    questionnaire: &Instrument,
    rng: &mut StdRng,
) -> anyhow::Result<DayCount> {
    let set = plan::set_of_day(d.days_before + 1);
    let sid = session.session.id.clone();
    let site = session.session.site.clone();
    let mut count = DayCount::default();
    let mut summary = Vec::new();
    let mut attempts_today = 0;
    for configuration in plan::CONFIGURATIONS {
        let mut first = None;
        for attempt in 1..=plan::MAX_ATTEMPTS_PER_CONFIGURATION {
            let maneuver = plan::clonus_maneuver(d.trainee, d.days_before, attempts_today, rng);
            attempts_today += 1;
            let presented: Presented = d
                .client
                .post_to_trainer(
                    &format!("/api/v1/sessions/{sid}/next"),
                    &NextRequest {
                        configuration: Some(configuration),
                        maneuver: Some(maneuver),
                    },
                    200,
                )
                .await?;
            count.trials += 1;
            tokio::time::sleep(maneuver_time(maneuver)).await;
            // The trainee lets go and feels whether clonus went on: the trial is stopped and
            // its stored outcome read.
            let stop = d
                .client
                .send(
                    reqwest::Method::POST,
                    &format!("/api/v1/devices/{site}/{device}/commands"),
                    &Command::StopTrial,
                )
                .await?;
            if stop.status != 200 && stop.status != 502 {
                bail!("stopping the attempt was refused ({})", stop.status);
            }
            let outcome = outcome_of(d.client, &sid, &presented.trial_id).await?;
            if outcome.as_deref() == Some("sustained") {
                first = Some(attempt);
                break;
            }
        }
        summary.push(format!(
            "{}: {}",
            configuration,
            first.map_or("not sustained".to_owned(), |a| format!("attempt {a}"))
        ));
        count.responses +=
            answer_questionnaire(d, &sid, configuration, set, questionnaire, rng).await?;
    }
    end_session(d, &sid).await?;
    count.tests += 1;
    count.clonus_summary = summary.join(", ");
    let dtr = test(d, device, TestProtocol::DtrBlind, Maneuver::Tap, rng).await?;
    count.trials += dtr.trials;
    count.tests += dtr.tests;
    count.right = dtr.right;
    Ok(count)
}

/// The attempt's outcome once its trial is stored (the gateway delivers it after the stop).
async fn outcome_of(api: &Client, sid: &str, trial_id: &str) -> anyhow::Result<Option<String>> {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let view: SessionView = api.get(&format!("/api/v1/sessions/{sid}")).await?;
        let item = view
            .items
            .iter()
            .find(|i| i.trial_id.as_deref() == Some(trial_id));
        if let Some(outcome) = item.and_then(|i| i.outcome.clone()) {
            return Ok(Some(outcome));
        }
        if Instant::now() > deadline {
            return Ok(None);
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

async fn answer_questionnaire(
    d: &Day<'_>,
    sid: &str,
    configuration: Configuration,
    set: &str,
    questionnaire: &Instrument,
    rng: &mut StdRng,
) -> anyhow::Result<usize> {
    let answers = questionnaire
        .items
        .iter()
        .map(|i| Answer {
            item: i.code.clone(),
            score: plan::questionnaire_score(&i.code, set, rng),
        })
        .collect();
    d.client
        .post_unit(
            "/api/v1/responses",
            &SubmitResponse {
                submission_id: uuid::Uuid::now_v7().to_string(),
                instrument_id: questionnaire.instrument.id,
                session_id: Some(sid.to_owned()),
                configuration: Some(configuration.as_str().to_owned()),
                parameter_set: Some(set.to_owned()),
                answers,
            },
            201,
        )
        .await?;
    Ok(1)
}

/// A blind or classification test to its end: each item presented on the device and felt
/// through `maneuver`, then judged as the trainee's rater would. The condition the rater felt
/// is read with the instructor's session (the trainee's own view hides it until the end).
async fn test(
    d: &Day<'_>,
    device: &str,
    protocol: TestProtocol,
    maneuver: Maneuver,
    rng: &mut StdRng,
) -> anyhow::Result<DayCount> {
    let mode = match protocol {
        TestProtocol::ArmClassification => SessionMode::Classification,
        _ => SessionMode::Blind,
    };
    let session = create_session(
        d,
        &CreateSession {
            trainee_id: None,
            device: device.to_owned(),
            mode,
            configuration: None,
            protocol: Some(protocol),
            study_id: d.study_id,
            parameter_set: None,
        },
    )
    .await?;
    let sid = session.session.id.clone();
    let key: SessionView = d.instructor.get(&format!("/api/v1/sessions/{sid}")).await?;
    let mut count = DayCount::default();
    for item in &key.items {
        let truth: ConditionId = item
            .condition
            .as_deref()
            .context("the instructor's view hides a condition")?
            .parse()
            .map_err(|e| anyhow::anyhow!("an item's condition: {e}"))?;
        let _: Presented = d
            .client
            .post_to_trainer(
                &format!("/api/v1/sessions/{sid}/next"),
                &NextRequest {
                    configuration: None,
                    maneuver: Some(maneuver),
                },
                200,
            )
            .await?;
        count.trials += 1;
        tokio::time::sleep(maneuver_time(maneuver)).await;
        let judgment = plan::judge(d.trainee, d.days_before, truth, rng);
        count.right += usize::from(judgment == truth);
        d.client
            .post_unit(
                &format!("/api/v1/sessions/{sid}/judgments"),
                &JudgmentRequest {
                    position: item.position,
                    judgment,
                },
                204,
            )
            .await?;
    }
    end_session(d, &sid).await?;
    count.tests = 1;
    Ok(count)
}
