//! Likert questionnaires per item (seed ch. 2–4): n, mean, SD, standard error, the
//! distribution over the scale, and the distance from the ideal ("about right" = 3), per
//! group. Works on sums (`n`, `Σx`, `Σx²`, `Σ|x − ideal|`, counts per score) so that the
//! database aggregates and groups that bin together (years of experience 3 and 4 are both
//! `0-5`) merge exactly.

use super::breakdown::{assessments_bin, experience_bin};
use super::stats::Summary;
use serde::Serialize;
use std::collections::BTreeMap;

/// Additive sums of one item's answers in one group.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sums {
    pub n: i64,
    pub sum: i64,
    pub sum_sq: i64,
    /// Σ |score − ideal|.
    pub abs_dev_sum: i64,
    /// Answers with score 1..=5.
    pub counts: [i64; 5],
}

impl Sums {
    /// The sums of raw scores; the analyses get theirs from SQL, the SciPy checks from this.
    #[cfg(test)]
    pub fn of(scores: &[i64], ideal: i64) -> Sums {
        let mut s = Sums::default();
        for &x in scores {
            s.add(&Sums {
                n: 1,
                sum: x,
                sum_sq: x * x,
                abs_dev_sum: (x - ideal).abs(),
                counts: std::array::from_fn(|i| i64::from(x == i as i64 + 1)),
            });
        }
        s
    }

    pub fn add(&mut self, o: &Sums) {
        self.n += o.n;
        self.sum += o.sum;
        self.sum_sq += o.sum_sq;
        self.abs_dev_sum += o.abs_dev_sum;
        for (a, b) in self.counts.iter_mut().zip(o.counts) {
            *a += b;
        }
    }

    pub fn summary(&self) -> Summary {
        Summary::from_integer_sums(self.n, self.sum, self.sum_sq)
    }
}

/// One item in one group.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ItemStats {
    /// The group's values per `group_by` dimension (empty without `group_by`).
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub group: BTreeMap<String, String>,
    #[serde(flatten)]
    pub summary: Summary,
    /// Answers per score: `distribution[0]` is the count of 1s, … `[4]` of 5s.
    pub distribution: [i64; 5],
    /// mean − ideal (negative: below "about right"); null with no answers.
    pub mean_minus_ideal: Option<f64>,
    /// mean of |score − ideal|; null with no answers.
    pub mean_abs_distance_from_ideal: Option<f64>,
}

impl ItemStats {
    pub fn new(group: BTreeMap<String, String>, s: &Sums, ideal: i64) -> ItemStats {
        let summary = s.summary();
        ItemStats {
            group,
            summary,
            distribution: s.counts,
            mean_minus_ideal: summary.mean.map(|m| m - ideal as f64),
            mean_abs_distance_from_ideal: (s.n > 0).then(|| s.abs_dev_sum as f64 / s.n as f64),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ItemReport {
    pub item: String,
    pub item_group: Option<String>,
    pub groups: Vec<ItemStats>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LikertReport {
    pub instrument: i64,
    /// The "about right" score the distances are measured from.
    pub ideal: i64,
    pub group_by: Vec<String>,
    pub items: Vec<ItemReport>,
}

/// A raw group value of a dimension as the reader sees it (numbers binned).
pub fn bin_value(dimension: &str, raw: &str) -> String {
    let num = raw.parse::<f64>().ok();
    match (dimension, num) {
        ("experience_years", Some(v)) => experience_bin(v).to_owned(),
        ("assessments_per_month", Some(v)) => assessments_bin(v).to_owned(),
        _ => raw.to_owned(),
    }
}

/// One row as SQL gives it: item, raw group values (one per dimension), sums.
pub struct RawRow {
    pub item: String,
    pub item_group: Option<String>,
    pub raw_group: Vec<String>,
    pub sums: Sums,
}

/// Merges rows whose binned groups coincide; items keep their order of first appearance.
pub fn merge(rows: Vec<RawRow>, group_by: &[&str], ideal: i64) -> Vec<ItemReport> {
    let mut order: Vec<(String, Option<String>)> = Vec::new();
    let mut acc: BTreeMap<String, BTreeMap<BTreeMap<String, String>, Sums>> = BTreeMap::new();
    for r in rows {
        if !acc.contains_key(&r.item) {
            order.push((r.item.clone(), r.item_group.clone()));
        }
        let key: BTreeMap<String, String> = group_by
            .iter()
            .zip(&r.raw_group)
            .map(|(d, v)| ((*d).to_owned(), bin_value(d, v)))
            .collect();
        acc.entry(r.item)
            .or_default()
            .entry(key)
            .or_default()
            .add(&r.sums);
    }
    order
        .into_iter()
        .map(|(item, item_group)| {
            let groups = acc
                .remove(&item)
                .unwrap_or_default()
                .into_iter()
                .map(|(g, s)| ItemStats::new(g, &s, ideal))
                .collect();
            ItemReport {
                item,
                item_group,
                groups,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_merge_exactly() {
        let row = |years: &str, scores: &[i64]| RawRow {
            item: "q".into(),
            item_group: None,
            raw_group: vec![years.into()],
            sums: Sums::of(scores, 3),
        };
        let merged = merge(
            vec![row("3", &[1, 2]), row("4", &[5]), row("7", &[3, 3])],
            &["experience_years"],
            3,
        );
        assert_eq!(merged.len(), 1);
        let g = &merged[0].groups;
        assert_eq!(g.len(), 2);
        assert_eq!(g[0].group["experience_years"], "0-5");
        assert_eq!(g[0].summary.n, 3);
        assert_eq!(g[0].distribution, [1, 1, 0, 0, 1]);
        assert!((g[0].summary.mean.unwrap() - 8.0 / 3.0).abs() < 1e-12);
        // |1 − 3| + |2 − 3| + |5 − 3| = 5.
        assert_eq!(g[0].mean_abs_distance_from_ideal, Some(5.0 / 3.0));
        assert_eq!(g[1].summary.sd, Some(0.0));
        assert_eq!(g[1].mean_minus_ideal, Some(0.0));
    }
}
