//! The simulated people of the sample study, as plain data and pure functions: who the
//! trainees are, how a trainee of a given skill judges a condition they felt, which maneuver
//! they try when inducing clonus, and how they rate a parameter set on the post-test
//! questionnaire. Every draw comes from the caller's seeded random source.
//!
//! These are choices made for sample data, not the research's measurements; they are shaped
//! after what the research reports so that the sample's charts look like its figures:
//! physicians induce sustained clonus in fewer attempts than physical therapists, the second
//! configuration takes fewer attempts than the first, neighbouring severities are the usual
//! confusion, and the Day 1 (original) set's sustaining torque threshold and oscillation
//! amplitude are rated "too high" while the Day 2 (revised) set is rated about right with less
//! spread ("Development and Validation of Lower- and Upper-Extremity Robotic Medical Education
//! Task Trainers for Neurologic Exams", ch. 2, Fig. 2.9).

use protocol::{ConditionId, Configuration, Degree, JobTitle, Maneuver};
use rand::Rng;
use rand::seq::SliceRandom;

/// The research's Day 1 (original) and Day 2 (revised) ankle clonus sets, as the gateway
/// names them.
pub const DAY1_SET: &str = "ankle-day1@1";
pub const DAY2_SET: &str = "ankle-day2@1";

/// The configurations in the order the research tested them (seated first).
pub const CONFIGURATIONS: [Configuration; 2] = [Configuration::Seated, Configuration::Supine];

/// A trainee stops trying a configuration after this many attempts without sustained clonus.
pub const MAX_ATTEMPTS_PER_CONFIGURATION: usize = 6;

/// One simulated trainee.
#[derive(Debug, Clone, PartialEq)]
pub struct Trainee {
    /// 1-based.
    pub number: usize,
    pub name: String,
    /// The part before `@` of their e-mail address.
    pub email_local: String,
    pub job_title: JobTitle,
    pub degree: Degree,
    pub experience_years: u8,
    pub assessments_per_month: u16,
    /// Probability of naming the condition felt on the first day, 0–1.
    pub rating_skill: f64,
    /// Probability of the right clonus technique on the first attempt of the first day, 0–1.
    pub technique_skill: f64,
    /// What both probabilities gain per day of practice.
    pub learning_per_day: f64,
}

/// Job title, degree, years of experience and assessments per month, cycled over the cohort.
const PROFILES: [(JobTitle, Degree, u8, u16); 6] = [
    (JobTitle::Physician, Degree::Doctorate, 12, 40),
    (JobTitle::PhysicalTherapist, Degree::Doctorate, 8, 25),
    (JobTitle::Resident, Degree::Doctorate, 2, 15),
    (JobTitle::Student, Degree::Bachelor, 0, 2),
    (JobTitle::Nurse, Degree::Bachelor, 5, 8),
    (JobTitle::PhysicalTherapist, Degree::Master, 3, 12),
];

/// `n` trainees, their skills drawn around what their profile suggests.
pub fn cohort(n: usize, rng: &mut impl Rng) -> Vec<Trainee> {
    (1..=n)
        .map(|number| {
            let (job_title, degree, experience_years, assessments_per_month) =
                PROFILES[(number - 1) % PROFILES.len()];
            let experience = f64::from(experience_years.min(15)) / 15.0;
            // Physicians induce clonus in their work; therapists suppress it (research ch. 2).
            let technique_bias = match job_title {
                JobTitle::Physician | JobTitle::Resident => 0.15,
                JobTitle::PhysicalTherapist => -0.15,
                _ => 0.0,
            };
            Trainee {
                number,
                name: format!("Sample trainee {number}"),
                email_local: format!("sample-trainee-{number}"),
                job_title,
                degree,
                experience_years,
                assessments_per_month,
                rating_skill: (0.35 + 0.3 * experience + rng.gen_range(-0.05..0.05))
                    .clamp(0.05, 0.95),
                technique_skill: (0.3
                    + 0.3 * experience
                    + technique_bias
                    + rng.gen_range(-0.05..0.05))
                .clamp(0.05, 0.95),
                learning_per_day: 0.12 + rng.gen_range(0.0..0.06),
            }
        })
        .collect()
}

/// A probability after `days_before` days of practice (0 on the first day).
fn with_practice(base: f64, learning_per_day: f64, days_before: u32) -> f64 {
    (base + learning_per_day * f64::from(days_before)).clamp(0.05, 0.95)
}

/// The parameter set the ankle runs on for a day (1-based): the original set on the first
/// day, the revised one after it.
pub fn set_of_day(day: u32) -> &'static str {
    if day <= 1 { DAY1_SET } else { DAY2_SET }
}

/// The conditions a rater who misjudges `c` most often names instead: the neighbouring
/// severities of the same behaviour, lead-pipe and cogwheel of the same severity, and
/// healthy tone against the mildest of each abnormal one.
pub fn neighbours(c: ConditionId) -> Vec<ConditionId> {
    use ConditionId::*;
    let steps = |n: u8, lo: u8, hi: u8, f: fn(u8) -> ConditionId| {
        [n.checked_sub(1), n.checked_add(1)]
            .into_iter()
            .flatten()
            .filter(|m| (lo..=hi).contains(m))
            .map(f)
            .collect::<Vec<_>>()
    };
    match c {
        Healthy => vec![LeadPipe(1), Cogwheel(1), SpBiceps(1), SpTriceps(1)],
        LeadPipe(n) => [steps(n, 1, 3, LeadPipe), vec![Cogwheel(n)]].concat(),
        Cogwheel(n) => [steps(n, 1, 3, Cogwheel), vec![LeadPipe(n)]].concat(),
        SpBiceps(n) => {
            let mut v = steps(n, 1, 4, SpBiceps);
            if n == 1 {
                v.push(Healthy);
            }
            v
        }
        SpTriceps(n) => {
            let mut v = steps(n, 1, 4, SpTriceps);
            if n == 1 {
                v.push(Healthy);
            }
            v
        }
        Dtr(n) => steps(n, 2, 4, Dtr),
        Clonus => vec![],
    }
}

/// What `trainee` answers for an item whose condition was `truth`, after `days_before` days
/// of practice: the truth with their skill's probability; else mostly a neighbour (see
/// [`neighbours`]), sometimes any other condition of the same trainer.
pub fn judge(
    trainee: &Trainee,
    days_before: u32,
    truth: ConditionId,
    rng: &mut impl Rng,
) -> ConditionId {
    let p = with_practice(trainee.rating_skill, trainee.learning_per_day, days_before);
    if rng.gen_bool(p) {
        return truth;
    }
    let near = neighbours(truth);
    if !near.is_empty() && rng.gen_bool(0.8) {
        return *near.choose(rng).unwrap_or(&truth);
    }
    let others: Vec<ConditionId> = truth
        .trainer()
        .conditions()
        .into_iter()
        .filter(|c| *c != truth && *c != ConditionId::Clonus)
        .collect();
    *others.choose(rng).unwrap_or(&truth)
}

/// The ways to get clonus induction wrong that the simulated ankle tells apart.
const WRONG_TECHNIQUES: [Maneuver; 4] = [
    Maneuver::SlowDorsiflex,
    Maneuver::FastDorsiflexRelease,
    Maneuver::FastDorsiflexNoContact,
    Maneuver::FastDorsiflexInverted,
];

/// The maneuver `trainee` tries at their `attempts_today`-th attempt (0-based, over both
/// configurations) after `days_before` days: the right technique (a fast dorsiflexion, then
/// holding the torque) grows likelier with each attempt, as the research's subjects adapted.
pub fn clonus_maneuver(
    trainee: &Trainee,
    days_before: u32,
    attempts_today: usize,
    rng: &mut impl Rng,
) -> Maneuver {
    let base = with_practice(
        trainee.technique_skill,
        trainee.learning_per_day,
        days_before,
    );
    let p = (base + 0.12 * attempts_today as f64).clamp(0.05, 0.95);
    if rng.gen_bool(p) {
        Maneuver::FastDorsiflexHold
    } else {
        *WRONG_TECHNIQUES
            .choose(rng)
            .unwrap_or(&Maneuver::SlowDorsiflex)
    }
}

/// A score on the clonus post-test questionnaire (1–5, 3 = about right) for `item` after
/// inducing clonus on `set`.
pub fn questionnaire_score(item: &str, set: &str, rng: &mut impl Rng) -> i64 {
    let revised = set != DAY1_SET;
    let (mean, spread) = match (revised, item) {
        (false, "sustaining-torque-threshold") => (4.2, 0.8),
        (false, "oscillation-amplitude") => (4.0, 0.8),
        (false, "mean-oscillation-position") => (3.2, 0.6),
        (false, _) => (3.4, 0.9),
        (true, "mean-oscillation-position") => (3.2, 0.6),
        (true, _) => (3.1, 0.45),
    };
    // A sum of three uniforms: bell-shaped, bounded, with the given spread (SD of each
    // uniform on [-a, a] is a/√3; of the sum, a).
    let noise: f64 = (0..3).map(|_| rng.gen_range(-spread..spread)).sum();
    ((mean + noise).round() as i64).clamp(1, 5)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    #[test]
    fn a_seed_gives_one_cohort_and_profiles_cycle() {
        let a = cohort(8, &mut StdRng::seed_from_u64(3));
        let b = cohort(8, &mut StdRng::seed_from_u64(3));
        assert_eq!(a, b);
        assert_eq!(a[0].job_title, a[6].job_title);
        assert_eq!(a[7].email_local, "sample-trainee-8");
        for t in &a {
            assert!((0.05..=0.95).contains(&t.rating_skill), "{t:?}");
            assert!((0.05..=0.95).contains(&t.technique_skill), "{t:?}");
        }
        let c = cohort(8, &mut StdRng::seed_from_u64(4));
        assert_ne!(a, c, "another seed, other skills");
    }

    #[test]
    fn neighbours_stay_within_the_behaviours_range() {
        use ConditionId::*;
        assert_eq!(neighbours(Dtr(2)), vec![Dtr(3)]);
        assert_eq!(neighbours(Dtr(3)), vec![Dtr(2), Dtr(4)]);
        assert_eq!(neighbours(SpBiceps(4)), vec![SpBiceps(3)]);
        assert_eq!(neighbours(SpTriceps(1)), vec![SpTriceps(2), Healthy]);
        assert_eq!(neighbours(LeadPipe(3)), vec![LeadPipe(2), Cogwheel(3)]);
        for c in ConditionId::all() {
            for n in neighbours(c) {
                assert_eq!(n.trainer(), c.trainer(), "{c} -> {n}");
                assert_ne!(n, c);
            }
        }
    }

    #[test]
    fn practice_makes_the_rater_right_more_often_and_errors_are_mostly_neighbours() {
        let t = &cohort(4, &mut StdRng::seed_from_u64(1))[3]; // the student
        let mut rng = StdRng::seed_from_u64(9);
        let arm = protocol::TrainerKind::Arm.conditions();
        let (mut right, mut near, mut wrong) = ([0u32; 2], 0u32, 0u32);
        for day in 0..2 {
            for _ in 0..400 {
                for &c in &arm {
                    let j = judge(t, day * 3, c, &mut rng);
                    assert_eq!(j.trainer(), c.trainer());
                    if j == c {
                        right[day as usize] += 1;
                    } else {
                        wrong += 1;
                        if neighbours(c).contains(&j) {
                            near += 1;
                        }
                    }
                }
            }
        }
        assert!(right[1] > right[0], "{right:?}");
        assert!(f64::from(near) / f64::from(wrong) > 0.7, "{near}/{wrong}");
    }

    #[test]
    fn the_right_technique_grows_likelier_within_the_day() {
        let t = &cohort(2, &mut StdRng::seed_from_u64(1))[1]; // a therapist
        let mut rng = StdRng::seed_from_u64(5);
        let share = |attempt: usize, rng: &mut StdRng| {
            (0..2000)
                .filter(|_| clonus_maneuver(t, 0, attempt, rng) == Maneuver::FastDorsiflexHold)
                .count()
        };
        let first = share(0, &mut rng);
        let fourth = share(3, &mut rng);
        assert!(fourth > first, "{first} then {fourth}");
        for _ in 0..200 {
            assert!(clonus_maneuver(t, 0, 0, &mut rng).is_for(protocol::TrainerKind::Ankle));
        }
    }

    #[test]
    fn the_original_sets_torque_threshold_is_rated_too_high_and_the_revision_about_right() {
        let mut rng = StdRng::seed_from_u64(2);
        let mean = |item: &str, set: &str, rng: &mut StdRng| {
            (0..2000)
                .map(|_| questionnaire_score(item, set, rng) as f64)
                .sum::<f64>()
                / 2000.0
        };
        let d1 = mean("sustaining-torque-threshold", DAY1_SET, &mut rng);
        let d2 = mean("sustaining-torque-threshold", DAY2_SET, &mut rng);
        assert!(d1 > 3.8 && (2.8..3.4).contains(&d2), "{d1} {d2}");
        for _ in 0..500 {
            assert!((1..=5).contains(&questionnaire_score("x", DAY1_SET, &mut rng)));
        }
        assert_eq!(set_of_day(1), DAY1_SET);
        assert_eq!(set_of_day(2), DAY2_SET);
        assert_eq!(set_of_day(5), DAY2_SET);
    }
}
