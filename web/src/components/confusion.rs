//! The confusion matrix of a blind or classification test: true condition by row, judgment
//! by column, drawn as a heat map.

use leptos::prelude::*;
use protocol::ConditionId;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Confusion {
    /// Row and column labels: the conditions that occur as truth or judgment, in the
    /// protocol's order.
    pub conditions: Vec<ConditionId>,
    /// `counts[truth][judgment]`.
    pub counts: Vec<Vec<u32>>,
    /// Judged items.
    pub total: u32,
    pub correct: u32,
    /// Items without a (readable) judgment.
    pub unjudged: u32,
}

/// Counts `(truth, judgment)` pairs over `order` (the conditions the test could show); ids
/// that do not parse or fall outside `order` count as unjudged.
pub fn confusion<'a>(
    pairs: impl IntoIterator<Item = (&'a str, Option<&'a str>)>,
    order: &[ConditionId],
) -> Confusion {
    let n = order.len();
    let mut counts = vec![vec![0u32; n]; n];
    let (mut total, mut correct, mut unjudged) = (0, 0, 0);
    let index = |s: &str| {
        s.parse::<ConditionId>()
            .ok()
            .and_then(|c| order.iter().position(|o| *o == c))
    };
    for (truth, judgment) in pairs {
        match (index(truth), judgment.and_then(index)) {
            (Some(t), Some(j)) => {
                counts[t][j] += 1;
                total += 1;
                if t == j {
                    correct += 1;
                }
            }
            _ => unjudged += 1,
        }
    }
    Confusion {
        conditions: order.to_vec(),
        counts,
        total,
        correct,
        unjudged,
    }
}

/// Short column heading for a condition (`LR 2`, `MAS 3 biceps`, ...).
pub fn short(c: ConditionId) -> String {
    match c {
        ConditionId::Healthy => "Healthy".into(),
        ConditionId::LeadPipe(s) => format!("LR {s}"),
        ConditionId::Cogwheel(s) => format!("CR {s}"),
        ConditionId::SpBiceps(s) => format!("Bi {s}"),
        ConditionId::SpTriceps(s) => format!("Tri {s}"),
        ConditionId::Clonus => "Clonus".into(),
        ConditionId::Dtr(s) => format!("DTR {s}"),
    }
}

#[component]
pub fn ConfusionMatrix(matrix: Confusion) -> impl IntoView {
    let max = matrix
        .counts
        .iter()
        .flatten()
        .copied()
        .max()
        .unwrap_or(0)
        .max(1);
    let header = matrix
        .conditions
        .iter()
        .map(|c| view! { <th scope="col" title=c.label()>{short(*c)}</th> })
        .collect_view();
    let rows = matrix
        .conditions
        .iter()
        .zip(&matrix.counts)
        .map(|(truth, row)| {
            let cells = matrix
                .conditions
                .iter()
                .zip(row)
                .map(|(judged, n)| {
                    let alpha = f64::from(*n) / f64::from(max);
                    let hue = if truth == judged { "30, 122, 60" } else { "179, 38, 30" };
                    let style = format!("background: rgba({hue}, {:.2})", 0.08 + 0.8 * alpha);
                    let style = if *n == 0 { String::new() } else { style };
                    view! {
                        <td data-truth=truth.to_string() data-judgment=judged.to_string() data-count=*n style=style>
                            {(*n > 0).then_some(*n)}
                        </td>
                    }
                })
                .collect_view();
            view! { <tr><th scope="row" title=truth.label()>{short(*truth)}</th>{cells}</tr> }
        })
        .collect_view();
    view! {
        <div class="table-scroll">
            <table class="heat" id="confusion" data-total=matrix.total data-correct=matrix.correct
                data-unjudged=matrix.unjudged>
                <caption>
                    "Rows: the condition rendered; columns: the judgment. "
                    {matrix.correct} " of " {matrix.total} " correct"
                    {(matrix.unjudged > 0).then(|| format!(", {} not judged", matrix.unjudged))}
                </caption>
                <thead><tr><th scope="col">"Truth \\ judged"</th>{header}</tr></thead>
                <tbody>{rows}</tbody>
            </table>
        </div>
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_count_by_truth_and_judgment() {
        let order = [
            ConditionId::Healthy,
            ConditionId::LeadPipe(1),
            ConditionId::Cogwheel(1),
        ];
        let m = confusion(
            [
                ("healthy", Some("healthy")),
                ("lr-1", Some("cr-1")),
                ("lr-1", Some("lr-1")),
                ("cr-1", None),
                ("cr-1", Some("dtr-2")),
            ],
            &order,
        );
        assert_eq!(m.counts, [[1, 0, 0], [0, 1, 1], [0, 0, 0]]);
        assert_eq!((m.total, m.correct, m.unjudged), (3, 2, 2));
    }
}
