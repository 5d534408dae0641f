//! `/audit` (administrators): the audit log, newest first, a page at a time; who did it is
//! shown by e-mail where the reader can see that user. The page number is in the address
//! (`?page=2`), so a view can be shared.

use crate::api::{self, ApiError};
use crate::components::errors_fallback;
use leptos::prelude::*;
use leptos_router::components::A;
use leptos_router::hooks::use_query_map;
use protocol::api::{AUDIT_PATH, AuditEntryView, USERS_PATH, UserView};
use std::collections::BTreeMap;

pub const PAGE_ROWS: i64 = 50;

/// `at_ms` as the browser's ISO time (UTC), to the second.
fn when(at_ms: i64) -> String {
    let d = js_sys::Date::new(&wasm_bindgen::JsValue::from_f64(at_ms as f64));
    let iso: String = d.to_iso_string().into();
    iso.get(..19).map(|s| s.replace('T', " ")).unwrap_or(iso) + " UTC"
}

/// The details of a row in one line: what it was before → after, whichever exist.
pub fn details(e: &AuditEntryView) -> String {
    match (&e.before_json, &e.after_json) {
        (Some(b), Some(a)) => format!("{b} → {a}"),
        (None, Some(a)) => a.clone(),
        (Some(b), None) => format!("was {b}"),
        (None, None) => String::new(),
    }
}

/// The page number from the address: 1 unless a positive number is given.
pub fn page_of(q: Option<String>) -> i64 {
    q.and_then(|p| p.parse::<i64>().ok())
        .filter(|p| *p >= 1)
        .unwrap_or(1)
}

async fn load(page: i64) -> Result<(Vec<AuditEntryView>, BTreeMap<i64, String>), ApiError> {
    let offset = (page - 1) * PAGE_ROWS;
    let rows = api::get(format!("{AUDIT_PATH}?limit={PAGE_ROWS}&offset={offset}")).await?;
    let users: Vec<UserView> = api::get(format!("{USERS_PATH}?limit=500")).await?;
    Ok((rows, users.into_iter().map(|u| (u.id, u.email)).collect()))
}

#[component]
pub fn Audit() -> impl IntoView {
    let query = use_query_map();
    let page = Memo::new(move |_| page_of(query.read().get("page")));
    let data = LocalResource::new(move || load(page.get()));
    view! {
        <section id="audit-page" aria-labelledby="audit-title">
            <h1 id="audit-title">"Audit log"</h1>
            <p class="muted">
                "Every login, failed login, logout, account change, export and device command, newest first. "
                "The log is append-only and chained; " <code>"server audit verify"</code> " checks it."
            </p>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading the log…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || data.get().map(|r| r.map(|(rows, users)| {
                        let p = page.get_untracked();
                        let full = rows.len() as i64 == PAGE_ROWS;
                        view! {
                            <AuditTable rows users page=p/>
                            <nav class="pager" aria-label="Audit pages">
                                {(p > 1).then(|| view! {
                                    <A href=format!("/audit?page={}", p - 1) attr:id="newer" attr:class="button secondary">"← Newer"</A>
                                })}
                                <span id="audit-page-number">"Page " {p}</span>
                                {full.then(|| view! {
                                    <A href=format!("/audit?page={}", p + 1) attr:id="older" attr:class="button secondary">"Older →"</A>
                                })}
                            </nav>
                        }
                    }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

#[component]
fn AuditTable(rows: Vec<AuditEntryView>, users: BTreeMap<i64, String>, page: i64) -> impl IntoView {
    if rows.is_empty() {
        return view! { <p id="audit-empty">"No entries on this page."</p> }.into_any();
    }
    let body = rows
        .into_iter()
        .map(|e| {
            let actor = match e.actor_id {
                None => "—".to_string(),
                Some(id) => users
                    .get(&id)
                    .cloned()
                    .unwrap_or_else(|| format!("user {id}")),
            };
            let detail = details(&e);
            view! {
                <tr class="audit-row" data-id=e.id data-action=e.action.clone()
                    data-entity=e.entity.clone() data-entity-id=e.entity_id.clone()
                    data-actor=e.actor_id.map(|a| a.to_string()).unwrap_or_default()>
                    <td class="nowrap">{when(e.at_ms)}</td>
                    <td>{actor}</td>
                    <td><code>{e.action.clone()}</code></td>
                    <td>{e.entity.clone()} " " <code>{e.entity_id.clone()}</code></td>
                    <td class="details">{detail}</td>
                </tr>
            }
        })
        .collect_view();
    view! {
        <div class="table-scroll">
            <table id="audit" class="data" data-page=page>
                <caption>"Audit entries, newest first"</caption>
                <thead>
                    <tr>
                        <th scope="col">"When"</th>
                        <th scope="col">"Who"</th>
                        <th scope="col">"Action"</th>
                        <th scope="col">"On"</th>
                        <th scope="col">"Details"</th>
                    </tr>
                </thead>
                <tbody>{body}</tbody>
            </table>
        </div>
    }
    .into_any()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_comes_from_the_address_and_is_at_least_one() {
        assert_eq!(page_of(None), 1);
        assert_eq!(page_of(Some("3".into())), 3);
        assert_eq!(page_of(Some("0".into())), 1);
        assert_eq!(page_of(Some("x".into())), 1);
    }

    #[test]
    fn details_read_before_and_after() {
        let e = AuditEntryView {
            id: 1,
            at_ms: 0,
            actor_id: None,
            action: "change_account".into(),
            entity: "user".into(),
            entity_id: "4".into(),
            before_json: Some("{\"disabled\":false}".into()),
            after_json: Some("{\"disabled\":true}".into()),
        };
        assert_eq!(details(&e), "{\"disabled\":false} → {\"disabled\":true}");
    }
}
