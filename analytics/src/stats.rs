//! Descriptive statistics and Welch's two-sample t-test, as pure functions with no SQL and no
//! I/O. Every figure here is checked against SciPy on committed fixtures
//! (`tests/reference/stats_reference.py` → `tests/reference/stats_fixture.json`).
//!
//! Degenerate input has a defined answer, never NaN:
//! - `n = 0`: no mean, no SD, no SE (`null` in JSON);
//! - `n = 1`: the mean, but no SD or SE (the sample SD needs `n − 1 ≥ 1`);
//! - a t-test with a group of fewer than 2 values, or with zero variance in both groups, is
//!   [`WelchOutcome::InsufficientData`] with the reason, not a t of ±∞ or NaN.

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

/// n, mean, sample SD (ddof = 1) and standard error of the mean (SD / √n).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Summary {
    pub n: u64,
    /// Null when `n = 0`.
    pub mean: Option<f64>,
    /// Sample standard deviation (n − 1); null when `n < 2`.
    pub sd: Option<f64>,
    /// Standard error of the mean; null when `n < 2`.
    pub se: Option<f64>,
}

impl Summary {
    pub const EMPTY: Summary = Summary {
        n: 0,
        mean: None,
        sd: None,
        se: None,
    };

    /// Two-pass (mean, then squared deviations) for accuracy on real-valued data.
    pub fn of(values: &[f64]) -> Summary {
        let n = values.len();
        if n == 0 {
            return Summary::EMPTY;
        }
        let nf = n as f64;
        let mean = values.iter().sum::<f64>() / nf;
        if n == 1 {
            return Summary {
                n: 1,
                mean: Some(mean),
                sd: None,
                se: None,
            };
        }
        let ss: f64 = values.iter().map(|v| (v - mean).powi(2)).sum();
        let sd = (ss / (nf - 1.0)).sqrt();
        Summary {
            n: n as u64,
            mean: Some(mean),
            sd: Some(sd),
            se: Some(sd / nf.sqrt()),
        }
    }

    /// From integer sums as SQL aggregates them (`COUNT`, `SUM(x)`, `SUM(x*x)`): exact for
    /// integer scores, because the variance's numerator `n·Σx² − (Σx)²` is computed in
    /// integers before any division.
    pub fn from_integer_sums(n: i64, sum: i64, sum_sq: i64) -> Summary {
        if n <= 0 {
            return Summary::EMPTY;
        }
        let nf = n as f64;
        let mean = sum as f64 / nf;
        if n == 1 {
            return Summary {
                n: 1,
                mean: Some(mean),
                sd: None,
                se: None,
            };
        }
        let numerator = i128::from(n) * i128::from(sum_sq) - i128::from(sum) * i128::from(sum);
        let var = (numerator.max(0) as f64) / (nf * (nf - 1.0));
        let sd = var.sqrt();
        Summary {
            n: n as u64,
            mean: Some(mean),
            sd: Some(sd),
            se: Some(sd / nf.sqrt()),
        }
    }

    /// The sample variance, when defined.
    pub fn variance(&self) -> Option<f64> {
        self.sd.map(|s| s * s)
    }
}

/// Which way the t-test looks (SciPy's `alternative`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "kebab-case")]
pub enum Alternative {
    /// H1: mean(a) ≠ mean(b).
    TwoSided,
    /// H1: mean(a) > mean(b).
    Greater,
    /// H1: mean(a) < mean(b).
    Less,
}

impl Alternative {
    pub fn parse(raw: &str) -> Option<Alternative> {
        match raw {
            "two-sided" => Some(Alternative::TwoSided),
            "greater" => Some(Alternative::Greater),
            "less" => Some(Alternative::Less),
            _ => None,
        }
    }
}

/// Why a t-test could not be computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum InsufficientReason {
    /// A group has no values.
    EmptyGroup,
    /// A group has one value: its sample variance is undefined.
    GroupTooSmall,
    /// Both groups have zero variance: the standard error is 0 and t is undefined.
    ZeroVariance,
}

/// A computed Welch test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct WelchTest {
    pub a: Summary,
    pub b: Summary,
    /// mean(a) − mean(b).
    pub mean_difference: f64,
    pub t: f64,
    /// Welch–Satterthwaite degrees of freedom.
    pub df: f64,
    pub p: f64,
    pub alternative: Alternative,
    pub alpha: f64,
    /// Whether H0 is rejected at `alpha` (`p < alpha`).
    pub reject_null: bool,
}

/// The answer of a t-test: a result, or why there is none.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum WelchOutcome {
    Computed(WelchTest),
    InsufficientData {
        reason: InsufficientReason,
        a: Summary,
        b: Summary,
    },
}

/// Welch's unequal-variance two-sample t-test on two samples, as
/// `scipy.stats.ttest_ind(a, b, equal_var=False, alternative=…)`. The analyses aggregate in
/// SQL and call [`welch_from_summaries`]; this form is the one the SciPy fixture checks.
#[cfg(test)]
pub fn welch_t_test(a: &[f64], b: &[f64], alternative: Alternative, alpha: f64) -> WelchOutcome {
    welch_from_summaries(Summary::of(a), Summary::of(b), alternative, alpha)
}

/// The same test from each group's n, mean and SD (what SQL aggregates give).
pub fn welch_from_summaries(
    a: Summary,
    b: Summary,
    alternative: Alternative,
    alpha: f64,
) -> WelchOutcome {
    let insufficient = |reason| WelchOutcome::InsufficientData { reason, a, b };
    if a.n == 0 || b.n == 0 {
        return insufficient(InsufficientReason::EmptyGroup);
    }
    let (Some(ma), Some(mb), Some(va), Some(vb)) = (a.mean, b.mean, a.variance(), b.variance())
    else {
        return insufficient(InsufficientReason::GroupTooSmall);
    };
    let (na, nb) = (a.n as f64, b.n as f64);
    let (qa, qb) = (va / na, vb / nb);
    let se2 = qa + qb;
    if se2 <= 0.0 {
        return insufficient(InsufficientReason::ZeroVariance);
    }
    let t = (ma - mb) / se2.sqrt();
    // (Welch–Satterthwaite) ν = (qa + qb)² / (qa²/(na−1) + qb²/(nb−1)).
    let df = se2 * se2 / (qa * qa / (na - 1.0) + qb * qb / (nb - 1.0));
    let p = match StudentsT::new(0.0, 1.0, df) {
        // The upper tail as the lower tail of −t, which keeps small p-values accurate.
        Ok(dist) => match alternative {
            Alternative::TwoSided => (2.0 * dist.cdf(-t.abs())).min(1.0),
            Alternative::Greater => dist.cdf(-t),
            Alternative::Less => dist.cdf(t),
        },
        // df > 0 whenever se2 > 0 and both n ≥ 2, so this is unreachable in practice.
        Err(_) => return insufficient(InsufficientReason::ZeroVariance),
    };
    WelchOutcome::Computed(WelchTest {
        a,
        b,
        mean_difference: ma - mb,
        t,
        df,
        p,
        alternative,
        alpha,
        reject_null: p < alpha,
    })
}

/// Agreement in percent, with 0 of 0 defined as `None` rather than NaN.
pub fn percent(part: u64, whole: u64) -> Option<f64> {
    (whole > 0).then(|| 100.0 * part as f64 / whole as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn degenerate_summaries_have_defined_answers() {
        assert_eq!(Summary::of(&[]), Summary::EMPTY);
        let one = Summary::of(&[4.0]);
        assert_eq!(
            (one.n, one.mean, one.sd, one.se),
            (1, Some(4.0), None, None)
        );
        let flat = Summary::of(&[2.0, 2.0, 2.0]);
        assert_eq!((flat.sd, flat.se), (Some(0.0), Some(0.0)));
        assert_eq!(Summary::from_integer_sums(0, 0, 0), Summary::EMPTY);
        assert_eq!(Summary::from_integer_sums(1, 3, 9).sd, None);
    }

    #[test]
    fn integer_sums_agree_with_two_pass() {
        let xs = [1.0, 5.0, 3.0, 3.0, 4.0, 2.0, 5.0];
        let sum = xs.iter().sum::<f64>() as i64;
        let sq = xs.iter().map(|x| x * x).sum::<f64>() as i64;
        let a = Summary::of(&xs);
        let b = Summary::from_integer_sums(xs.len() as i64, sum, sq);
        assert!((a.sd.unwrap() - b.sd.unwrap()).abs() < 1e-12);
        assert!((a.mean.unwrap() - b.mean.unwrap()).abs() < 1e-12);
    }

    #[test]
    fn welch_refuses_what_it_cannot_compute() {
        let r = |a: &[f64], b: &[f64]| match welch_t_test(a, b, Alternative::TwoSided, 0.05) {
            WelchOutcome::InsufficientData { reason, .. } => Some(reason),
            WelchOutcome::Computed(_) => None,
        };
        assert_eq!(r(&[], &[1.0, 2.0]), Some(InsufficientReason::EmptyGroup));
        assert_eq!(
            r(&[1.0], &[1.0, 2.0]),
            Some(InsufficientReason::GroupTooSmall)
        );
        assert_eq!(
            r(&[3.0, 3.0], &[4.0, 4.0, 4.0]),
            Some(InsufficientReason::ZeroVariance)
        );
        assert_eq!(r(&[3.0, 3.0], &[4.0, 5.0]), None);
    }
}
