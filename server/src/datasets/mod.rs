//! Recording datasets (pvrm, issue 20): an uploaded zip read under [`zip_guard`], parsed by
//! `pvrm::Dataset::from_files`, analysed in a blocking task under a time limit ([`job`]),
//! and the analysis turned into the REST tables of `protocol::api` ([`tables`]).

pub mod job;
pub mod zip_guard;

use protocol::api::{
    DatasetLevelRow, DatasetResult, DatasetSubjectRow, DatasetTrialRow, DatasetTrialSeries, MeanSd,
};
use std::time::Duration;

/// The largest upload accepted (the zip itself); the body-limit layer refuses more.
pub const MAX_UPLOAD_BYTES: usize = 256 << 20;

/// Bounds on an upload's contents and its analysis's time (`Settings`: the expanded total
/// and the time limit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DatasetLimits {
    pub zip: zip_guard::ZipLimits,
    pub time_limit: Duration,
}

/// The library's bounds on a parsed dataset: what the zip guard let through, less room.
pub fn pvrm_limits(zip: &zip_guard::ZipLimits) -> pvrm::Limits {
    pvrm::Limits {
        max_file_bytes: zip.max_entry_bytes,
        max_total_bytes: zip.max_total_bytes,
        ..pvrm::Limits::default()
    }
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn mean_sd(s: &pvrm::Stat) -> MeanSd {
    MeanSd {
        mean: finite(s.mean),
        sd: s.sd.and_then(finite),
    }
}

fn pair((mean, sd): (f64, f64)) -> MeanSd {
    MeanSd {
        mean: Some(mean),
        sd: Some(sd),
    }
}

fn word<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_value(v)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

/// What an analysis is stored as: the tables, each stretch trial's series (by its `n`), and
/// the `{dataset_sha256, levels}` a parameter set is made from.
pub struct Tables {
    pub result: DatasetResult,
    pub series: Vec<DatasetTrialSeries>,
    pub levels_json: serde_json::Value,
}

/// The analysis as the API's tables.
pub fn tables(a: &pvrm::Analysis) -> Tables {
    let mut trials = vec![];
    let mut series = vec![];
    let mut subjects = vec![];
    for s in &a.subjects {
        for t in &s.trials {
            let n = trials.len();
            let (rule, reason) = match &t.decision {
                pvrm::Decision::Included => (None, None),
                pvrm::Decision::Excluded { rule, reason } => {
                    (Some(word(rule)), Some(reason.clone()))
                }
            };
            let m = t.metrics.as_ref();
            if let Some(ts) = &t.series {
                let emg = t
                    .muscle
                    .map(|mu| &ts.emg_envelope_mv[usize::from(mu == pvrm::Muscle::Triceps)])
                    .filter(|e| e.len() == ts.t_s.len())
                    .cloned();
                series.push(DatasetTrialSeries {
                    n,
                    subject: s.subject.clone(),
                    trial: t.trial.clone(),
                    t_s: ts.t_s.clone(),
                    elbow_angle_deg: ts.elbow_angle_deg.clone(),
                    elbow_velocity_dps: ts.elbow_velocity_dps.clone(),
                    torque_muscle_nm: ts.torque_muscle_nm.clone(),
                    emg_envelope_mv: emg,
                    catch_time_s: m.map(|m| m.peak_time_s),
                    release_time_s: m.and_then(|m| m.release_time_s),
                });
            }
            trials.push(DatasetTrialRow {
                n,
                subject: s.subject.clone(),
                trial: t.trial.clone(),
                muscle: t.muscle.map(|m| m.as_str().to_owned()),
                mas: t.mas,
                included: t.decision.is_included(),
                rule,
                reason,
                peak_velocity_dps: m.and_then(|m| finite(m.peak_velocity_dps)),
                catch_angle_deg: m.and_then(|m| finite(m.catch_angle_deg)),
                h_nm_per_rad_s: m.and_then(|m| finite(m.h_nm_per_rad_s)),
                q: m.and_then(|m| m.q).and_then(finite),
                has_series: t.series.is_some(),
            });
        }
        for mean in &s.means {
            subjects.push(DatasetSubjectRow {
                subject: s.subject.clone(),
                muscle: mean.muscle.as_str().to_owned(),
                mas: mean.mas,
                n_trials: mean.n_trials,
                catch_angle_deg: finite(mean.catch_angle_deg),
                h_nm_per_rad_s: finite(mean.h_nm_per_rad_s),
                q: mean.q.and_then(finite),
            });
        }
    }
    let levels = a
        .levels
        .iter()
        .map(|l| DatasetLevelRow {
            mas: l.mas,
            n_subjects: l.n_subjects,
            n_trials: l.n_trials,
            catch_angle_deg: mean_sd(&l.catch_angle_deg),
            h_nm_per_rad_s: mean_sd(&l.h_nm_per_rad_s),
            q: mean_sd(&l.q),
            research_catch_angle_deg: l.research.map(|r| pair(r.catch_angle_deg)),
            research_h: l.research.map(|r| pair(r.h)),
            research_q: l.research.map(|r| pair(r.q)),
        })
        .collect();
    Tables {
        result: DatasetResult {
            trials,
            subjects,
            levels,
        },
        series,
        levels_json: serde_json::json!({
            "dataset_sha256": a.dataset_sha256,
            "levels": a.levels,
        }),
    }
}
