//! The analysis: per trial (catch angle, H, Q and the inclusion decision), per subject and
//! muscle (the mean over valid trials) and per MAS level (mean ± SD over subjects), as the
//! research's §4.2B(5) describes it.

use crate::format::{Condition, Dataset, Muscle, Subject, TrialKind};
use crate::process::{self, Filters, ProcessConfig, TrialSeries};
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;

/// The extraction's thresholds: the research's where it gives them, **[choice]** elsewhere.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ExtractConfig {
    /// A stretch whose peak speed stays below vL = 60 °/s is no fast stretch ((4.4); rule c).
    pub min_peak_velocity_dps: f64,
    /// **[choice]** A catch amplitude below 0.5 Nm is "very little catch" (rule b).
    pub min_catch_nm: f64,
    /// **[choice]** The pre-catch torque is the mean over 150 ms … 50 ms before the peak
    /// velocity: at the peak the catch has already begun to rise (it is what slows the limb),
    /// and one sample of torque there is at the mercy of the streams' alignment.
    pub pre_window_s: [f64; 2],
    /// **[choice]** The catch torque is the maximum within 250 ms after the peak velocity
    /// (the catch plateau of (4.5) lasts D / θ̇, 0.2–0.6 s at the research's D).
    pub catch_window_s: f64,
    /// **[choice]** The stretch (and the hold at its end) lasts until the limb is 3° back from
    /// its furthest angle since the end of the catch window (the gateway's `reversal_deg`; a
    /// bounce while the catch rises is not the end, the model runs its catch whatever the
    /// motion); the release torque is looked for between the catch torque and then.
    pub reversal_deg: f64,
    /// **[choice]** The trainer's post-catch tone (4.6), table 4.1's kpost per MAS level and
    /// the gateway's bpost: Q is solved from (4.5)–(4.6) as the Q for which the trainer,
    /// rendering these, reproduces the release torque observed. The research's formula read
    /// literally, `(release − pre) / (H θ̇)`, counts the post-catch tone that has built up by
    /// the release as release, and a trainer given that Q adds the same tone again; both are
    /// reported (`q`, `q_literal`), the parameter set takes `q`.
    pub post_catch_stiffness_nm_per_deg: [f64; 4],
    pub post_catch_damping_nm_per_dps: f64,
    /// A trial whose sEMG envelope stays above 70 % of MVIC for 0.5 s is rejected (seed 5.5).
    pub voluntary_fraction: f64,
    pub voluntary_s: f64,
    /// **[choice]** Triceps stretch angles are mirrored onto the biceps' scale,
    /// `θ = 195° − θE`, the gateway's `mirror_sum_deg`, so both pool per level as the research
    /// pooled them and the parameter set's catch angles read as the biceps'.
    pub mirror_sum_deg: f64,
}

impl Default for ExtractConfig {
    fn default() -> Self {
        Self {
            min_peak_velocity_dps: 60.0,
            min_catch_nm: 0.5,
            pre_window_s: [0.15, 0.05],
            catch_window_s: 0.25,
            reversal_deg: 3.0,
            post_catch_stiffness_nm_per_deg: [0.0, 0.0, 0.05, 0.05],
            post_catch_damping_nm_per_dps: 0.005,
            voluntary_fraction: 0.7,
            voluntary_s: 0.5,
            mirror_sum_deg: 195.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct AnalysisConfig {
    pub process: ProcessConfig,
    pub extract: ExtractConfig,
    /// Keep each stretch trial's series (decimated to 100 Hz) in the report, for plots.
    pub keep_series: bool,
}

/// The rule that dropped a trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// Rule a: subjects with elbow contracture.
    Contracture,
    /// Rule c: only trials at the clinician's preferred (fast) speed.
    ClinicianSpeed,
    /// Rule b: no catch or very little catch.
    LittleCatch,
    /// Seed 5.5: sEMG above 70 % of MVIC for 0.5 s.
    VoluntaryContraction,
    /// No MVIC recording: the 70 % rule cannot be applied.
    NoMvic,
    /// The stretched muscle has no MAS level ≥ 1 in `subject.toml`.
    NoLevel,
    /// Catch angle, H and Q describe spasticity; rigidity and healthy subjects are reported
    /// but not extracted.
    NotSpasticity,
    /// The trial's streams could not be aligned or filtered.
    Processing,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "decision", rename_all = "snake_case")]
pub enum Decision {
    Included,
    Excluded { rule: Rule, reason: String },
}

impl Decision {
    pub fn is_included(&self) -> bool {
        matches!(self, Decision::Included)
    }
}

/// What one stretch trial measured (stretch coordinates: the stretched muscle's angle,
/// speed and torque, positive when they stretch or resist it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrialMetrics {
    pub peak_velocity_dps: f64,
    pub peak_time_s: f64,
    /// The angle at peak angular velocity (§4.2B(5)), on the biceps' scale.
    pub catch_angle_deg: f64,
    /// The elbow angle θE there.
    pub catch_elbow_angle_deg: f64,
    pub pre_catch_torque_nm: f64,
    pub catch_torque_nm: f64,
    pub release_torque_nm: f64,
    /// catch − pre-catch torque, i.e. H·θ̇catch_init.
    pub catch_amplitude_nm: f64,
    /// H = (catch − pre-catch torque) / peak velocity, **[choice]** per rad/s (models.md §3).
    pub h_nm_per_rad_s: f64,
    /// Q from (4.5)–(4.6): `(release level of τ − kpost(θ − θpost) − bpost θ̇ − pre) / (H·θ̇)`,
    /// θpost where the torque has begun to fall from the catch. None when no release is seen
    /// before the stretch ends (the torque never falls 10 % of the catch amplitude): a catch
    /// that stalls the limb.
    pub q: Option<f64>,
    /// Q = (release − pre-end torque) / (H·θ̇), the research's formula read literally.
    pub q_literal: f64,
    /// The longest run of each muscle's sEMG envelope above the voluntary threshold, s.
    pub emg_above_threshold_s: [Option<f64>; 2],
    /// Where the torque has fallen 10 % of the catch amplitude from the catch (the
    /// release's edge), s; None when no release is seen.
    pub release_time_s: Option<f64>,
}

/// A stretch trial's series for plots (every 4th F/T sample: 100 Hz).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeriesOut {
    pub t_s: Vec<f64>,
    pub elbow_angle_deg: Vec<f64>,
    pub elbow_velocity_dps: Vec<f64>,
    pub torque_clinician_nm: Vec<f64>,
    pub torque_muscle_nm: Vec<f64>,
    /// Each muscle's sEMG envelope (biceps, triceps) on `t_s`, linearly interpolated from
    /// its own clock; empty when the envelope could not be made.
    pub emg_envelope_mv: [Vec<f64>; 2],
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialReport {
    pub trial: String,
    pub kind: TrialKind,
    pub muscle: Option<Muscle>,
    pub mas: Option<u8>,
    pub metrics: Option<TrialMetrics>,
    pub decision: Decision,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub series: Option<SeriesOut>,
}

/// One subject's muscle group: the mean over its valid trials.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SubjectMean {
    pub muscle: Muscle,
    pub mas: u8,
    pub n_trials: usize,
    pub catch_angle_deg: f64,
    pub h_nm_per_rad_s: f64,
    /// Over the trials whose release was seen (none if no trial's was).
    pub q: Option<f64>,
    pub n_q_trials: usize,
    pub q_literal: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubjectReport {
    pub subject: String,
    pub dir: String,
    pub condition: Condition,
    pub clinician: String,
    /// V_MVC of the biceps and the triceps: the largest over their MVIC trials of the largest
    /// 1 s mean of the rectified sEMG (**[choice]**).
    pub mvic_mv: [Option<f64>; 2],
    pub trials: Vec<TrialReport>,
    pub means: Vec<SubjectMean>,
}

/// Mean and sample SD (ddof = 1; none for fewer than two values).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    pub sd: Option<f64>,
}

impl Stat {
    pub fn of(xs: &[f64]) -> Option<Stat> {
        if xs.is_empty() {
            return None;
        }
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let sd = (xs.len() > 1)
            .then(|| (xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0)).sqrt());
        Some(Stat { mean, sd })
    }
}

/// The research's own per-level figures (§4.2B(5): Chapter 5 and [130] pooled, biceps and
/// triceps, mean ± SD) and the trainer's table 4.1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResearchLevel {
    pub catch_angle_deg: (f64, f64),
    /// Printed as Nm/°/s; **[choice]** applied per rad/s, as the trainer does (models.md §3).
    pub h: (f64, f64),
    pub q: (f64, f64),
    pub table_4_1_catch_angle_deg: f64,
    /// The MAS-3 value did not survive extraction of table 4.1.
    pub table_4_1_h: Option<f64>,
    pub table_4_1_q: f64,
}

pub const RESEARCH: [ResearchLevel; 4] = [
    ResearchLevel {
        catch_angle_deg: (109.0, 13.1),
        h: (1.73, 0.61),
        q: (0.71, 0.08),
        table_4_1_catch_angle_deg: 110.0,
        table_4_1_h: Some(1.8),
        table_4_1_q: 0.075,
    },
    ResearchLevel {
        catch_angle_deg: (75.5, 8.7),
        h: (1.67, 0.75),
        q: (0.67, 0.12),
        table_4_1_catch_angle_deg: 80.0,
        table_4_1_h: Some(1.8),
        table_4_1_q: 0.15,
    },
    ResearchLevel {
        catch_angle_deg: (82.1, 10.5),
        h: (2.49, 1.17),
        q: (0.71, 0.02),
        table_4_1_catch_angle_deg: 80.0,
        table_4_1_h: None,
        table_4_1_q: 0.4,
    },
    ResearchLevel {
        catch_angle_deg: (76.8, 1.1),
        h: (3.81, 1.58),
        q: (0.65, 0.23),
        table_4_1_catch_angle_deg: 80.0,
        table_4_1_h: Some(3.8),
        table_4_1_q: 0.5,
    },
];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelSummary {
    pub mas: u8,
    /// Subject × muscle units averaged (a subject with both muscles at this level counts twice).
    pub n_subjects: usize,
    pub n_trials: usize,
    pub catch_angle_deg: Stat,
    pub h_nm_per_rad_s: Stat,
    /// Over the subjects with a Q.
    pub q: Stat,
    pub q_literal: Stat,
    pub research: Option<ResearchLevel>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Analysis {
    pub dataset_sha256: String,
    pub config: AnalysisConfig,
    pub subjects: Vec<SubjectReport>,
    pub levels: Vec<LevelSummary>,
}

/// The analysis was stopped by its progress callback.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the analysis was cancelled after {done} of {total} subjects")]
pub struct Cancelled {
    pub done: usize,
    pub total: usize,
}

/// Why a design of the configured filters fails (a configuration error, not input's).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    #[error("the configured filters cannot be designed: {0}")]
    Config(#[from] crate::filter::FilterError),
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
}

/// Analyses a dataset. `progress(done, total)` is called before the first subject and after
/// each; returning `ControlFlow::Break` stops the analysis (a server's time limit).
pub fn analyze(
    ds: &Dataset,
    config: &AnalysisConfig,
    mut progress: impl FnMut(usize, usize) -> ControlFlow<()>,
) -> Result<Analysis, AnalysisError> {
    let filters = Filters::new(&config.process)?;
    let total = ds.subjects.len();
    let mut subjects = Vec::with_capacity(total);
    if progress(0, total).is_break() {
        return Err(Cancelled { done: 0, total }.into());
    }
    for (i, s) in ds.subjects.iter().enumerate() {
        subjects.push(analyze_subject(s, config, &filters));
        if progress(i + 1, total).is_break() {
            return Err(Cancelled { done: i + 1, total }.into());
        }
    }
    let levels = levels(&subjects);
    Ok(Analysis {
        dataset_sha256: ds.sha256.clone(),
        config: *config,
        subjects,
        levels,
    })
}

fn muscle_index(m: Muscle) -> usize {
    match m {
        Muscle::Biceps => 0,
        Muscle::Triceps => 1,
    }
}

fn excluded(rule: Rule, reason: impl Into<String>) -> Decision {
    Decision::Excluded {
        rule,
        reason: reason.into(),
    }
}

/// One subject: every trial decided, the per-muscle means of the included ones.
pub fn analyze_subject(s: &Subject, config: &AnalysisConfig, f: &Filters) -> SubjectReport {
    let x = &config.extract;
    let mut mvic_mv: [Option<f64>; 2] = [None, None];
    for t in &s.trials {
        if let TrialKind::Mvic(m) = t.kind {
            let ch = match m {
                Muscle::Biceps => &t.emg.biceps_mv,
                Muscle::Triceps => &t.emg.triceps_mv,
            };
            if let Ok(peak) = process::mvic_level(ch, f) {
                let slot = &mut mvic_mv[muscle_index(m)];
                *slot = Some(slot.map_or(peak, |v: f64| v.max(peak)));
            }
        }
    }
    let mut trials = Vec::new();
    for t in &s.trials {
        let muscle = match t.kind {
            TrialKind::Mvic(_) => continue,
            TrialKind::Slow => None,
            TrialKind::Fast(m) => Some(m),
        };
        let mas = muscle.and_then(|m| s.info.mas(m));
        let mut report = TrialReport {
            trial: t.name.clone(),
            kind: t.kind,
            muscle,
            mas,
            metrics: None,
            decision: Decision::Included,
            series: None,
        };
        let Some(rig) = &t.rig else { continue };
        let series = if muscle.is_some() || config.keep_series {
            Some(process::trial_series(rig, &t.emg, &s.info, f))
        } else {
            None
        };
        if config.keep_series
            && let Some(Ok(ts)) = &series
        {
            report.series = Some(decimate(ts, &t.emg, f));
        }
        report.decision = match (muscle, series) {
            _ if s.info.contracture => excluded(
                Rule::Contracture,
                "subject has an elbow contracture (subject.toml: contracture = true)",
            ),
            (None, _) => excluded(
                Rule::ClinicianSpeed,
                "slow trial: only stretches at the clinician's preferred speed set the parameters",
            ),
            _ if s.info.condition != Condition::Spasticity => excluded(
                Rule::NotSpasticity,
                format!(
                    "{:?} subject: catch angle, H and Q are spasticity measures",
                    s.info.condition
                ),
            ),
            (Some(m), _) if !matches!(mas, Some(1..=4)) => excluded(
                Rule::NoLevel,
                format!("{} has no MAS level 1–4 in subject.toml", m.as_str()),
            ),
            (Some(_), Some(Err(e))) => excluded(Rule::Processing, e.to_string()),
            (Some(m), Some(Ok(ts))) => decide(&ts, t, m, mas, &mvic_mv, x, f, &mut report.metrics),
            (Some(_), None) => excluded(Rule::Processing, "no series"),
        };
        trials.push(report);
    }
    let mut means = Vec::new();
    for m in [Muscle::Biceps, Muscle::Triceps] {
        let ok: Vec<&TrialMetrics> = trials
            .iter()
            .filter(|t| t.muscle == Some(m) && t.decision.is_included())
            .filter_map(|t| t.metrics.as_ref())
            .collect();
        if let (false, Some(mas)) = (ok.is_empty(), s.info.mas(m)) {
            let mean =
                |xs: Vec<f64>| (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64);
            means.push(SubjectMean {
                muscle: m,
                mas,
                n_trials: ok.len(),
                catch_angle_deg: mean(ok.iter().map(|t| t.catch_angle_deg).collect())
                    .unwrap_or(f64::NAN),
                h_nm_per_rad_s: mean(ok.iter().map(|t| t.h_nm_per_rad_s).collect())
                    .unwrap_or(f64::NAN),
                q: mean(ok.iter().filter_map(|t| t.q).collect()),
                n_q_trials: ok.iter().filter(|t| t.q.is_some()).count(),
                q_literal: mean(ok.iter().map(|t| t.q_literal).collect()).unwrap_or(f64::NAN),
            });
        }
    }
    SubjectReport {
        subject: s.info.id.clone(),
        dir: s.dir.clone(),
        condition: s.info.condition,
        clinician: s.info.clinician.clone(),
        mvic_mv,
        trials,
        means,
    }
}

fn decimate(ts: &TrialSeries, emg: &crate::format::EmgStream, f: &Filters) -> SeriesOut {
    let pick = |v: &[f64]| v.iter().step_by(4).copied().collect::<Vec<f64>>();
    let t_s = pick(&ts.t_s);
    let emg_envelope_mv = match process::emg_envelopes(emg, ts.clock_maps[2], f) {
        Ok(env) => [
            crate::align::interpolate(&env.t_s, &env.biceps_mv, &t_s),
            crate::align::interpolate(&env.t_s, &env.triceps_mv, &t_s),
        ],
        Err(_) => [vec![], vec![]],
    };
    SeriesOut {
        emg_envelope_mv,
        t_s,
        elbow_angle_deg: pick(&ts.elbow_angle_deg),
        elbow_velocity_dps: pick(&ts.elbow_velocity_dps),
        torque_clinician_nm: pick(&ts.torque_clinician_nm),
        torque_muscle_nm: pick(&ts.torque_muscle_nm),
    }
}

/// The longest time `env` stays above `threshold`, s.
fn longest_above(t_s: &[f64], env: &[f64], threshold: f64) -> f64 {
    let (mut best, mut start) = (0.0f64, None);
    for (k, v) in env.iter().enumerate() {
        match (start, *v > threshold) {
            (None, true) => start = Some(t_s[k]),
            (Some(t0), false) => {
                best = best.max(t_s[k - 1] - t0);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(t0) = start {
        best = best.max(t_s[t_s.len() - 1] - t0);
    }
    best
}

#[allow(clippy::too_many_arguments)]
fn decide(
    ts: &TrialSeries,
    trial: &crate::format::Trial,
    muscle: Muscle,
    mas: Option<u8>,
    mvic_mv: &[Option<f64>; 2],
    x: &ExtractConfig,
    f: &Filters,
    metrics_out: &mut Option<TrialMetrics>,
) -> Decision {
    let mut metrics = match extract(ts, muscle, mas, x) {
        Ok(m) => m,
        Err(why) => return excluded(Rule::Processing, why),
    };
    // The 70 % MVIC rule on both channels (seed 5.5: 0.7 V_MVC_bi or 0.7 V_MVC_tri).
    let env = match process::emg_envelopes(&trial.emg, ts.clock_maps[2], f) {
        Ok(e) => e,
        Err(e) => return excluded(Rule::Processing, e.to_string()),
    };
    let mut voluntary = None;
    for (i, (m, ch)) in [
        (Muscle::Biceps, &env.biceps_mv),
        (Muscle::Triceps, &env.triceps_mv),
    ]
    .into_iter()
    .enumerate()
    {
        let Some(v_mvc) = mvic_mv[i] else {
            *metrics_out = Some(metrics);
            return excluded(
                Rule::NoMvic,
                format!(
                    "no MVIC trial of the {}: the 70 % MVIC check cannot be applied",
                    m.as_str()
                ),
            );
        };
        let above = longest_above(&env.t_s, ch, x.voluntary_fraction * v_mvc);
        metrics.emg_above_threshold_s[i] = Some(above);
        if above >= x.voluntary_s && voluntary.is_none() {
            voluntary = Some(excluded(
                Rule::VoluntaryContraction,
                format!(
                    "{} sEMG above {:.0} % of MVIC for {above:.2} s (limit {} s): voluntary contraction",
                    m.as_str(),
                    100.0 * x.voluntary_fraction,
                    x.voluntary_s
                ),
            ));
        }
    }
    *metrics_out = Some(metrics);
    if let Some(d) = voluntary {
        return d;
    }
    if metrics.peak_velocity_dps < x.min_peak_velocity_dps {
        return excluded(
            Rule::ClinicianSpeed,
            format!(
                "peak stretch speed {:.0} °/s is below vL = {} °/s: not a fast stretch",
                metrics.peak_velocity_dps, x.min_peak_velocity_dps
            ),
        );
    }
    if metrics.catch_amplitude_nm < x.min_catch_nm {
        return excluded(
            Rule::LittleCatch,
            format!(
                "catch amplitude {:.2} Nm is below {} Nm: no or very little catch",
                metrics.catch_amplitude_nm, x.min_catch_nm
            ),
        );
    }
    Decision::Included
}

/// Catch angle, H and Q of one fast stretch (§4.2B(5)).
pub fn extract(
    ts: &TrialSeries,
    muscle: Muscle,
    mas: Option<u8>,
    x: &ExtractConfig,
) -> Result<TrialMetrics, String> {
    let n = ts.t_s.len();
    if n < 8 {
        return Err("too few samples after alignment".into());
    }
    let sign = match muscle {
        Muscle::Biceps => 1.0,
        Muscle::Triceps => -1.0,
    };
    let stretch_angle = |k: usize| match muscle {
        Muscle::Biceps => ts.elbow_angle_deg[k],
        Muscle::Triceps => x.mirror_sum_deg - ts.elbow_angle_deg[k],
    };
    let v = |k: usize| sign * ts.elbow_velocity_dps[k];
    let tau = |k: usize| sign * ts.torque_muscle_nm[k];
    let ip = (0..n)
        .max_by(|&a, &b| v(a).total_cmp(&v(b)))
        .ok_or("empty series")?;
    let t_pk = ts.t_s[ip];
    let peak_velocity_dps = v(ip);
    let idx = |t: f64| ts.t_s.partition_point(|s| *s < t);
    let (p0, p1) = (idx(t_pk - x.pre_window_s[0]), idx(t_pk - x.pre_window_s[1]));
    if p1 <= p0 || t_pk - ts.t_s[0] < x.pre_window_s[0] {
        return Err(format!(
            "the peak stretch speed comes {:.3} s after the recording starts: no pre-catch window",
            t_pk - ts.t_s[0]
        ));
    }
    let pre = (p0..p1).map(tau).sum::<f64>() / (p1 - p0) as f64;
    // The stretch and its hold last until the limb has been moved back `reversal_deg` from
    // its furthest angle (a catch that stalls the limb may bounce it back a little), less
    // 50 ms: the 15 Hz filters spread the reset's decay (4.7) that far back.
    // A bounce while the catch is still rising (within the catch window) is not the end:
    // the model runs its catch whatever the motion does.
    let mut furthest = f64::MIN;
    let watch_from = idx(t_pk + x.catch_window_s).clamp(ip, n);
    let back = (watch_from..n)
        .find(|&k| {
            furthest = furthest.max(stretch_angle(k));
            stretch_angle(k) < furthest - x.reversal_deg
        })
        .unwrap_or(n);
    let end = if back == n {
        n - 1
    } else {
        idx(ts.t_s[back] - 0.05).saturating_sub(1).max(ip)
    };
    let catch_end = idx(t_pk + x.catch_window_s).max(ip + 1).min(n);
    let ic = (ip..catch_end)
        .max_by(|&a, &b| tau(a).total_cmp(&tau(b)))
        .unwrap_or(ip);
    let catch = tau(ic);
    let amplitude = catch - pre;
    let end = end.max(ic);
    let release = (ic..=end).map(tau).fold(f64::INFINITY, f64::min);
    let h = amplitude / peak_velocity_dps.to_radians();
    // (4.6): the post-catch tone kpost(θ − θpost) + bpost θ̇ on top of the release level.
    let level = mas.map_or(0, |m| usize::from(m.clamp(1, 4) - 1));
    let k_post = x.post_catch_stiffness_nm_per_deg[level];
    let b_post = x.post_catch_damping_nm_per_dps;
    // The release: where the torque has fallen 10 % of the catch amplitude from the catch
    // (none: no release before the stretch ends);
    // its level is the median of τ − kpost(θ − θpost) − bpost θ̇ from 100 to 250 ms later
    // (**[choice]**: after the release edge and the filters have settled, before the stretch
    // ends), or its last value if the stretch ends sooner.
    let drop_start = (ic..=end).find(|&k| tau(k) < catch - 0.1 * amplitude);
    let release_level = drop_start.map(|d| {
        let theta_post = stretch_angle(d);
        let r = |k: usize| tau(k) - k_post * (stretch_angle(k) - theta_post) - b_post * v(k);
        let t_drop = ts.t_s[d];
        let (w0, w1) = (idx(t_drop + 0.10).min(end), idx(t_drop + 0.25).min(end));
        if w1 > w0 {
            let mut rs: Vec<f64> = (w0..w1).map(r).collect();
            let mid = rs.len() / 2;
            *rs.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
        } else {
            r(end)
        }
    });
    let ratio = |r: f64| {
        if amplitude.abs() > 1e-9 {
            (r - pre) / amplitude
        } else {
            f64::NAN
        }
    };
    Ok(TrialMetrics {
        peak_velocity_dps,
        peak_time_s: t_pk,
        catch_angle_deg: stretch_angle(ip),
        catch_elbow_angle_deg: ts.elbow_angle_deg[ip],
        pre_catch_torque_nm: pre,
        catch_torque_nm: catch,
        release_torque_nm: release,
        catch_amplitude_nm: amplitude,
        h_nm_per_rad_s: h,
        q: release_level.map(ratio),
        q_literal: ratio(release),
        emg_above_threshold_s: [None, None],
        release_time_s: drop_start.map(|d| ts.t_s[d]),
    })
}

/// Per MAS level: mean ± SD over the subject × muscle means.
pub fn levels(subjects: &[SubjectReport]) -> Vec<LevelSummary> {
    (1..=4u8)
        .filter_map(|mas| {
            let units: Vec<&SubjectMean> = subjects
                .iter()
                .flat_map(|s| s.means.iter())
                .filter(|m| m.mas == mas)
                .collect();
            let col = |f: fn(&SubjectMean) -> f64| units.iter().map(|u| f(u)).collect::<Vec<_>>();
            Some(LevelSummary {
                mas,
                n_subjects: units.len(),
                n_trials: units.iter().map(|u| u.n_trials).sum(),
                catch_angle_deg: Stat::of(&col(|u| u.catch_angle_deg))?,
                h_nm_per_rad_s: Stat::of(&col(|u| u.h_nm_per_rad_s))?,
                q: Stat::of(&units.iter().filter_map(|u| u.q).collect::<Vec<_>>())?,
                q_literal: Stat::of(&col(|u| u.q_literal))?,
                research: Some(RESEARCH[usize::from(mas - 1)]),
            })
        })
        .collect()
}

/// The per-level table beside the research's, as text.
pub fn level_table(a: &Analysis) -> String {
    let mut out = String::new();
    out.push_str("MAS  n(subj) n(trials) | catch angle deg       | H Nm/(rad/s)      | Q               || research: catch         H             Q\n");
    let pm = |s: &Stat, p: usize| match s.sd {
        Some(sd) => format!("{:.p$} ± {:.p$}", s.mean, sd),
        None => format!("{:.p$}", s.mean),
    };
    for l in &a.levels {
        let r = l.research.unwrap_or(RESEARCH[usize::from(l.mas - 1)]);
        out.push_str(&format!(
            "{:>3}  {:>7} {:>9} | {:<21} | {:<17} | {:<15} || {:>6.1} ± {:<5.1} {:.2} ± {:.2}   {:.2} ± {:.2}\n",
            l.mas,
            l.n_subjects,
            l.n_trials,
            pm(&l.catch_angle_deg, 1),
            pm(&l.h_nm_per_rad_s, 2),
            pm(&l.q, 3),
            r.catch_angle_deg.0,
            r.catch_angle_deg.1,
            r.h.0,
            r.h.1,
            r.q.0,
            r.q.1
        ));
    }
    out
}

/// Every subject's muscle-group means, as text.
pub fn subject_table(a: &Analysis) -> String {
    let mut out = String::from("subject  muscle   MAS  trials  catch°   H      Q\n");
    for s in &a.subjects {
        for m in &s.means {
            out.push_str(&format!(
                "{:<8} {:<8} {:>3}  {:>6}  {:>6.1} {:>6.2} {:>6}\n",
                s.subject,
                m.muscle.as_str(),
                m.mas,
                m.n_trials,
                m.catch_angle_deg,
                m.h_nm_per_rad_s,
                m.q.map_or("-".into(), |q| format!("{q:.3}"))
            ));
        }
    }
    out
}

/// Every trial with its decision, as text.
pub fn trial_table(a: &Analysis) -> String {
    let mut out =
        String::from("subject  trial            MAS  peak°/s  catch°   H      Q      decision\n");
    for s in &a.subjects {
        for t in &s.trials {
            let (pk, ca, h, q) =
                t.metrics
                    .map_or(("-".into(), "-".into(), "-".into(), "-".into()), |m| {
                        (
                            format!("{:.0}", m.peak_velocity_dps),
                            format!("{:.1}", m.catch_angle_deg),
                            format!("{:.2}", m.h_nm_per_rad_s),
                            m.q.map_or("-".into(), |q| format!("{q:.3}")),
                        )
                    });
            let d = match &t.decision {
                Decision::Included => "included".to_string(),
                Decision::Excluded { rule, reason } => format!("excluded ({rule:?}): {reason}"),
            };
            out.push_str(&format!(
                "{:<8} {:<16} {:>3}  {:>7}  {:>6} {:>6} {:>6}  {}\n",
                s.subject,
                t.trial,
                t.mas.map_or("-".into(), |m| m.to_string()),
                pk,
                ca,
                h,
                q,
                d
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::align::ClockMap;

    /// A made-up biceps stretch on the 400 Hz base: speed rising to 200 °/s at 1 s, then
    /// falling; muscle torque 1 Nm before the catch, 7 Nm for 0.3 s, then released to 4 Nm,
    /// held until the limb stops and is moved back.
    fn series() -> TrialSeries {
        let dt = 1.0 / 400.0;
        let n = 1200;
        let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
        let v: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t < 1.0 {
                    200.0 * t
                } else if t < 2.0 {
                    (200.0 - 300.0 * (t - 1.0)).max(0.0)
                } else {
                    -50.0
                }
            })
            .collect();
        let mut angle = vec![45.0];
        for k in 1..n {
            angle.push(angle[k - 1] + v[k - 1] * dt);
        }
        let tau: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t < 1.0 {
                    1.0
                } else if t < 1.3 {
                    7.0
                } else {
                    4.0
                }
            })
            .collect();
        TrialSeries {
            t_s: t,
            elbow_angle_deg: angle,
            elbow_velocity_dps: v,
            forearm_angle_deg: vec![0.0; n],
            forearm_accel_dps2: vec![0.0; n],
            torque_clinician_nm: tau.clone(),
            torque_muscle_nm: tau,
            clock_maps: [ClockMap::IDENTITY; 3],
        }
    }

    fn check(ts: &TrialSeries, muscle: Muscle, x: &ExtractConfig) -> TrialMetrics {
        extract(ts, muscle, Some(1), x).unwrap()
    }

    #[test]
    fn extraction_follows_the_definitions() {
        let x = ExtractConfig {
            post_catch_damping_nm_per_dps: 0.0,
            ..ExtractConfig::default()
        };
        let ts = series();
        let m = check(&ts, Muscle::Biceps, &x);
        let k = 400; // t = 1 s, the peak speed
        assert_eq!(m.peak_time_s, ts.t_s[k]);
        assert_eq!(m.catch_angle_deg, ts.elbow_angle_deg[k]);
        assert!((m.pre_catch_torque_nm - 1.0).abs() < 1e-12);
        assert!((m.catch_torque_nm - 7.0).abs() < 1e-12);
        assert!((m.h_nm_per_rad_s - 6.0 / 200f64.to_radians()).abs() < 0.01);
        assert!((m.q.unwrap() - 0.5).abs() < 1e-9, "{m:?}");
        assert!((m.q_literal - 0.5).abs() < 1e-9);
        // With the post-catch damping, the tone it adds at speed is taken out of the release.
        let m = check(&ts, Muscle::Biceps, &ExtractConfig::default());
        assert!(m.q.unwrap() < 0.5);
        assert!((m.q_literal - 0.5).abs() < 1e-9);
    }

    #[test]
    fn a_triceps_stretch_is_mirrored() {
        let mut ts = series();
        for k in 0..ts.t_s.len() {
            ts.elbow_angle_deg[k] = 195.0 - ts.elbow_angle_deg[k];
            ts.elbow_velocity_dps[k] = -ts.elbow_velocity_dps[k];
            ts.torque_muscle_nm[k] = -ts.torque_muscle_nm[k];
        }
        let x = ExtractConfig::default();
        let (b, t) = (
            check(&series(), Muscle::Biceps, &x),
            check(&ts, Muscle::Triceps, &x),
        );
        assert!((b.catch_angle_deg - t.catch_angle_deg).abs() < 1e-9);
        assert!((b.h_nm_per_rad_s - t.h_nm_per_rad_s).abs() < 1e-9);
        assert_eq!(b.q, t.q);
    }

    #[test]
    fn a_catch_without_release_has_no_q_and_stats_need_two_values() {
        let mut ts = series();
        for v in ts.torque_muscle_nm.iter_mut().skip(520) {
            *v = 7.0; // never released
        }
        let m = check(&ts, Muscle::Biceps, &ExtractConfig::default());
        assert_eq!(m.q, None);
        assert_eq!(Stat::of(&[]), None);
        assert_eq!(
            Stat::of(&[2.0]),
            Some(Stat {
                mean: 2.0,
                sd: None
            })
        );
        let s = Stat::of(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!((s.mean, s.sd), (2.0, Some(1.0)));
    }
}
