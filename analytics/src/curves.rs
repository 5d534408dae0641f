//! Learning curves: per trainee, attempts and accuracy session by session; per cohort, the
//! same at each session index (1st, 2nd, … session of every trainee), mean ± SD over
//! trainees.

use super::stats::{Summary, percent};
use serde::Serialize;
use std::collections::BTreeMap;

/// One session of one trainee, as SQL counts it.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionPoint {
    pub participant: String,
    pub session_id: String,
    pub started_at: String,
    pub mode: String,
    pub protocol: Option<String>,
    /// Trials in the session.
    pub attempts: u64,
    /// Trials with a judgment, and of them those equal to the condition.
    pub judged: u64,
    pub correct: u64,
    /// Trials with sustained clonus.
    pub sustained: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CurvePoint {
    /// 1-based: the trainee's n-th session.
    pub session_index: u64,
    pub session_id: String,
    pub started_at: String,
    pub mode: String,
    pub protocol: Option<String>,
    pub attempts: u64,
    pub judged: u64,
    pub correct: u64,
    /// `correct / judged` in percent; null when nothing was judged.
    pub accuracy_pct: Option<f64>,
    pub sustained: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TraineeCurve {
    pub participant: String,
    pub sessions: Vec<CurvePoint>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CohortPoint {
    pub session_index: u64,
    /// Trainees with an n-th session.
    pub trainees: u64,
    pub attempts: Summary,
    /// Over trainees whose n-th session had judgments.
    pub accuracy_pct: Summary,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LearningCurves {
    pub trainees: u64,
    /// Empty with `per_trainee=false`.
    pub per_trainee: Vec<TraineeCurve>,
    pub cohort: Vec<CohortPoint>,
}

/// `points` in order per trainee (the SQL orders by trainee, then start time).
pub fn curves(points: Vec<SessionPoint>, per_trainee: bool) -> LearningCurves {
    let mut by_trainee: Vec<TraineeCurve> = Vec::new();
    for p in points {
        if by_trainee
            .last()
            .is_none_or(|c| c.participant != p.participant)
        {
            by_trainee.push(TraineeCurve {
                participant: p.participant.clone(),
                sessions: Vec::new(),
            });
        }
        let Some(curve) = by_trainee.last_mut() else {
            continue;
        };
        curve.sessions.push(CurvePoint {
            session_index: curve.sessions.len() as u64 + 1,
            session_id: p.session_id,
            started_at: p.started_at,
            mode: p.mode,
            protocol: p.protocol,
            attempts: p.attempts,
            judged: p.judged,
            correct: p.correct,
            accuracy_pct: percent(p.correct, p.judged),
            sustained: p.sustained,
        });
    }
    let mut at: BTreeMap<u64, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for c in &by_trainee {
        for s in &c.sessions {
            let e = at.entry(s.session_index).or_default();
            e.0.push(s.attempts as f64);
            if let Some(a) = s.accuracy_pct {
                e.1.push(a);
            }
        }
    }
    let cohort = at
        .into_iter()
        .map(|(session_index, (attempts, accuracy))| CohortPoint {
            session_index,
            trainees: attempts.len() as u64,
            attempts: Summary::of(&attempts),
            accuracy_pct: Summary::of(&accuracy),
        })
        .collect();
    LearningCurves {
        trainees: by_trainee.len() as u64,
        per_trainee: if per_trainee { by_trainee } else { Vec::new() },
        cohort,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(who: &str, attempts: u64, judged: u64, correct: u64) -> SessionPoint {
        SessionPoint {
            participant: who.into(),
            session_id: format!("{who}-{attempts}"),
            started_at: String::new(),
            mode: "practice".into(),
            protocol: None,
            attempts,
            judged,
            correct,
            sustained: 0,
        }
    }

    #[test]
    fn per_trainee_and_cohort_points() {
        let c = curves(
            vec![pt("a", 10, 0, 0), pt("a", 15, 15, 12), pt("b", 20, 10, 5)],
            true,
        );
        assert_eq!(c.trainees, 2);
        assert_eq!(c.per_trainee[0].sessions[1].session_index, 2);
        assert_eq!(c.per_trainee[0].sessions[1].accuracy_pct, Some(80.0));
        assert_eq!(c.per_trainee[0].sessions[0].accuracy_pct, None);
        assert_eq!(c.cohort[0].trainees, 2);
        assert_eq!(c.cohort[0].attempts.mean, Some(15.0));
        assert_eq!(c.cohort[0].accuracy_pct.n, 1);
        assert_eq!(c.cohort[1].trainees, 1);
        assert!(curves(vec![], false).cohort.is_empty());
        // The web reads the answer through `protocol`'s view: a renamed field fails here.
        let v: protocol::api::LearningCurvesView =
            serde_json::from_value(serde_json::to_value(&c).unwrap()).unwrap();
        assert_eq!(v.per_trainee[0].sessions[1].accuracy_pct, Some(80.0));
        assert_eq!(v.cohort[0].attempts.mean, Some(15.0));
    }
}
