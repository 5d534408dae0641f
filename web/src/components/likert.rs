//! A Likert matrix in the REDCap manner: one row per item, one column per scale point, radio
//! buttons in the cells, required items marked; [`missing_required`] says what blocks
//! submission.

use leptos::prelude::*;
use protocol::api::{Answer, Instrument, InstrumentItem};
use std::collections::BTreeMap;

/// Chosen score per item code.
pub type Answers = BTreeMap<String, i64>;

/// The required items without an answer, in the questionnaire's order.
pub fn missing_required<'a>(
    items: &'a [InstrumentItem],
    answers: &Answers,
) -> Vec<&'a InstrumentItem> {
    let mut missing: Vec<_> = items
        .iter()
        .filter(|i| i.required && !answers.contains_key(&i.code))
        .collect();
    missing.sort_by_key(|i| i.position);
    missing
}

/// The answers to send, in the questionnaire's order (unanswered optional items left out).
pub fn answers_in_order(items: &[InstrumentItem], answers: &Answers) -> Vec<Answer> {
    let mut ordered: Vec<&InstrumentItem> = items.iter().collect();
    ordered.sort_by_key(|i| i.position);
    ordered
        .into_iter()
        .filter_map(|i| {
            answers.get(&i.code).map(|score| Answer {
                item: i.code.clone(),
                score: *score,
            })
        })
        .collect()
}

/// The sentence that tells the respondent what is still missing.
pub fn missing_message(missing: &[&InstrumentItem]) -> Option<String> {
    let first = missing.first()?;
    let more = match missing.len() {
        1 => String::new(),
        2 => " and 1 more required item".into(),
        n => format!(" and {} more required items", n - 1),
    };
    Some(format!(
        "Answer item {} (“{}”){more} before submitting.",
        first.position, first.prompt
    ))
}

/// The scale's columns: each value with its label (the number alone where none is given).
pub fn scale_columns(instrument: &Instrument) -> Vec<(i64, String)> {
    let row = &instrument.instrument;
    (row.scale_min..=row.scale_max)
        .map(|v| {
            let label = instrument
                .scale_labels
                .iter()
                .find(|l| l.value == v)
                .map(|l| l.label.clone())
                .unwrap_or_else(|| v.to_string());
            (v, label)
        })
        .collect()
}

#[component]
pub fn LikertMatrix(
    instrument: Instrument,
    answers: RwSignal<Answers>,
    /// Codes of the required items the last submit attempt found empty.
    missing: RwSignal<Vec<String>>,
) -> impl IntoView {
    let columns = scale_columns(&instrument);
    let mut items = instrument.items.clone();
    items.sort_by_key(|i| i.position);
    let header = columns
        .iter()
        .map(|(v, label)| view! { <th scope="col" data-value=*v>{label.clone()}</th> })
        .collect_view();
    let rows = items
        .into_iter()
        .map(|item| {
            let code = item.code.clone();
            let is_missing = {
                let code = StoredValue::new(code.clone());
                move || code.with_value(|c| missing.get().contains(c))
            };
            let cells = columns
                .iter()
                .map(|(value, label)| {
                    let value = *value;
                    let code_checked = code.clone();
                    let code_change = code.clone();
                    let id = format!("q-{}-{value}", item.code);
                    view! {
                        <td>
                            <input
                                type="radio"
                                id=id
                                name=format!("item-{}", item.code)
                                value=value
                                aria-label=format!("{}: {label}", item.prompt)
                                prop:checked=move || answers.with(|a| a.get(&code_checked) == Some(&value))
                                on:change=move |_| {
                                    answers.update(|a| {
                                        a.insert(code_change.clone(), value);
                                    });
                                    missing.update(|m| m.retain(|c| *c != code_change));
                                }
                            />
                        </td>
                    }
                })
                .collect_view();
            view! {
                <tr
                    data-item=item.code.clone()
                    data-required=item.required.to_string()
                    data-missing=move || is_missing().to_string()
                    role="radiogroup"
                    aria-required=item.required.to_string()
                    aria-invalid=move || is_missing().to_string()
                >
                    <th scope="row">
                        <span class="item-position">{item.position} ". "</span>
                        {item.prompt.clone()}
                        {item.required.then(|| view! {
                            <span class="required-mark" aria-label="required" title="required">"*"</span>
                        })}
                    </th>
                    {cells}
                </tr>
            }
        })
        .collect_view();
    view! {
        <div class="table-scroll">
            <table class="likert" id="likert">
                <caption>{instrument.instrument.title.clone()} " — items marked * are required"</caption>
                <thead>
                    <tr><th scope="col">"Item"</th>{header}</tr>
                </thead>
                <tbody>{rows}</tbody>
            </table>
        </div>
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(position: i64, code: &str, required: bool) -> InstrumentItem {
        InstrumentItem {
            id: position,
            position,
            code: code.into(),
            prompt: format!("Prompt {code}"),
            item_group: None,
            required,
        }
    }

    fn check(
        items: &[InstrumentItem],
        given: &[(&str, i64)],
        missing: &[&str],
        message: Option<&str>,
    ) {
        let answers: Answers = given.iter().map(|(c, s)| (c.to_string(), *s)).collect();
        let m = missing_required(items, &answers);
        assert_eq!(
            m.iter().map(|i| i.code.as_str()).collect::<Vec<_>>(),
            missing
        );
        assert_eq!(missing_message(&m).as_deref(), message);
    }

    #[test]
    fn required_items_without_an_answer_block_submission() {
        let items = [item(2, "b", true), item(1, "a", true), item(3, "c", false)];
        check(&items, &[("a", 3), ("b", 4)], &[], None);
        check(
            &items,
            &[("a", 3)],
            &["b"],
            Some("Answer item 2 (“Prompt b”) before submitting."),
        );
        check(
            &items,
            &[("c", 1)],
            &["a", "b"],
            Some("Answer item 1 (“Prompt a”) and 1 more required item before submitting."),
        );
    }

    #[test]
    fn answers_go_out_in_item_order_without_gaps() {
        let items = [item(2, "b", true), item(1, "a", true), item(3, "c", false)];
        let answers: Answers = [("b".to_string(), 5), ("a".to_string(), 1)].into();
        let sent = answers_in_order(&items, &answers);
        assert_eq!(
            sent,
            [
                Answer {
                    item: "a".into(),
                    score: 1
                },
                Answer {
                    item: "b".into(),
                    score: 5
                }
            ]
        );
    }
}
