//! `/studies/:id/results`: the research's figures from the live analytics endpoints, for one
//! study. Attempts to the first sustained clonus per configuration, with a breakdown selector
//! (job title, experience, assessments per month, degree); the Likert items' means with SD
//! bars per group, the "about right" line, and the Welch test between two groups (t, df, p and
//! a star where it rejects). Each chart is SVG with its numbers as a table and a CSV link
//! (`components/chart.rs`). Below them, the arm classification tests' confusion matrices (15
//! conditions and 5 behaviours) as heat maps (`components/heatmap.rs`), the DTR blind tests'
//! agreement per level as bars, and the learning curves, accuracy session by session for the
//! cohort and each trainee (`components/line_chart.rs`). Every filter and choice lives in the address's query, so a view
//! can be shared: the page reads it, and changing a choice navigates to the new address.

use crate::api::{self, ApiError};
use crate::components::chart::{Bar, BarChart, ChartData, Series, fmt};
use crate::components::confusion::short;
use crate::components::heatmap::{HeatData, HeatMap};
use crate::components::line_chart::{LineChart, LineData, LineSeries, Point};
use crate::components::{ErrorMessage, errors_fallback};
use leptos::ev::SubmitEvent;
use leptos::prelude::*;
use leptos_router::NavigateOptions;
use leptos_router::components::A;
use leptos_router::hooks::{use_navigate, use_params_map, use_query_map};
use leptos_router::params::ParamsMap;
use protocol::ConditionId;
use protocol::api::{
    ANALYTICS_CLASSIFICATION_PATH, ANALYTICS_CLONUS_PATH, ANALYTICS_LEARNING_CURVES_PATH,
    ANALYTICS_LIKERT_PATH, ANALYTICS_REFLEX_PATH, ANALYTICS_TTEST_PATH, AnalyticsQuery,
    BreakdownDimension, ClassificationReportView, ClonusReportView, INSTRUMENTS_PATH,
    InstrumentRow, LearningCurvesView, LikertReportView, MatrixView, ReflexReportView,
    STUDIES_PATH, StudyView, SummaryView, TTestReportView, WelchOutcomeView,
};

/// The page's own query keys beside the analytics filters.
const BREAKDOWN: &str = "breakdown";
const INSTRUMENT: &str = "instrument";
const GROUP_BY: &str = "group_by";
const ALTERNATIVE: &str = "alternative";

/// What `group_by` the Likert chart may take (the API's dimensions) and their labels.
const LIKERT_DIMENSIONS: [(&str, &str); 7] = [
    ("parameter_set", "Parameter set"),
    ("configuration", "Configuration"),
    ("site", "Site"),
    ("job_title", "Job title"),
    ("degree", "Degree"),
    ("experience_years", "Years of experience"),
    ("assessments_per_month", "Assessments per month"),
];

const ALTERNATIVES: [(&str, &str); 3] = [
    ("greater", "one-tailed: a > b"),
    ("less", "one-tailed: a < b"),
    ("two-sided", "two-sided"),
];

fn dimension_label(d: BreakdownDimension) -> &'static str {
    match d {
        BreakdownDimension::JobTitle => "Job title",
        BreakdownDimension::ExperienceYears => "Years of experience",
        BreakdownDimension::AssessmentsPerMonth => "Assessments per month",
        BreakdownDimension::Degree => "Degree",
    }
}

/// A group's value as a person reads it (`physical_therapist` → `physical therapist`).
fn group_label(raw: &str) -> String {
    raw.replace('_', " ")
}

fn configuration_label(raw: &str) -> String {
    let mut c = raw.chars();
    c.next()
        .map(|f| f.to_uppercase().collect::<String>() + c.as_str())
        .unwrap_or_default()
}

/// The analytics filters of the page's address, for `study`.
pub fn filters_of(query: &ParamsMap, study: i64) -> AnalyticsQuery {
    filters_from(|key| query.get(key), study)
}

/// [`filters_of`] over any lookup of the address's query (the router's map decodes through
/// the browser, so the native tests hand in their own).
fn filters_from(get: impl Fn(&str) -> Option<String>, study: i64) -> AnalyticsQuery {
    let mut q = AnalyticsQuery {
        study: Some(study),
        ..Default::default()
    };
    for key in AnalyticsQuery::KEYS {
        if key != "study"
            && let Some(v) = get(key)
        {
            q.set(key, &v);
        }
    }
    q
}

/// The page's address with `filters` and the page's own choices (`extra`, empty ones left out).
pub fn results_href(study: i64, filters: &AnalyticsQuery, extra: &[(&str, String)]) -> String {
    let mut f = filters.clone();
    // The study is the path's; it is not repeated in the query.
    f.study = None;
    let extra: Vec<(&str, String)> = extra
        .iter()
        .filter(|(_, v)| !v.is_empty())
        .map(|(k, v)| (*k, v.clone()))
        .collect();
    let q = f.to_query(&extra);
    if q.is_empty() {
        format!("/studies/{study}/results")
    } else {
        format!("/studies/{study}/results?{q}")
    }
}

fn bar_of(s: &SummaryView) -> Option<Bar> {
    s.mean.map(|mean| Bar {
        mean,
        sd: s.sd,
        n: s.n,
    })
}

/// The clonus chart: per configuration overall, or per group of `breakdown` with one series
/// per configuration.
pub fn clonus_chart(r: &ClonusReportView, breakdown: Option<BreakdownDimension>) -> ChartData {
    let y_label = "Attempts to first sustained clonus (count)".to_owned();
    let (categories, series, x_label) = match breakdown {
        None => (
            r.configurations
                .iter()
                .map(|c| {
                    (
                        c.configuration.clone(),
                        configuration_label(&c.configuration),
                    )
                })
                .collect::<Vec<_>>(),
            vec![Series {
                key: "all".into(),
                label: "All participants".into(),
                bars: r
                    .configurations
                    .iter()
                    .map(|c| bar_of(&c.attempts_to_first_sustained))
                    .collect(),
            }],
            "Configuration".to_owned(),
        ),
        Some(dim) => {
            let groups_of = |c: &protocol::api::ClonusConfigurationView| {
                c.breakdown
                    .iter()
                    .find(|b| b.dimension == dim)
                    .map(|b| b.groups.clone())
                    .unwrap_or_default()
            };
            let mut names: Vec<String> = r
                .configurations
                .iter()
                .flat_map(|c| groups_of(c).into_iter().map(|g| g.group))
                .collect();
            names.sort();
            names.dedup();
            let series = r
                .configurations
                .iter()
                .map(|c| {
                    let groups = groups_of(c);
                    Series {
                        key: c.configuration.clone(),
                        label: configuration_label(&c.configuration),
                        bars: names
                            .iter()
                            .map(|n| {
                                groups
                                    .iter()
                                    .find(|g| &g.group == n)
                                    .and_then(|g| bar_of(&g.summary))
                            })
                            .collect(),
                    }
                })
                .collect();
            (
                names.iter().map(|n| (n.clone(), group_label(n))).collect(),
                series,
                dimension_label(dim).to_owned(),
            )
        }
    };
    // Attempts are whole numbers: the axis runs to a whole number, at least 5, so its ticks
    // are whole too.
    let top = series
        .iter()
        .flat_map(|s| s.bars.iter().flatten())
        .map(|b| b.mean + b.sd.unwrap_or(0.0))
        .fold(5.0_f64, f64::max)
        .ceil();
    ChartData {
        id: "clonus-chart".into(),
        title: "Attempts to the first sustained clonus (mean ± SD over participants)".into(),
        x_label,
        y_label,
        categories,
        series,
        y_range: Some((0.0, top)),
        reference: None,
        marks: Vec::new(),
    }
}

/// The label of a Likert group: its values along the `group_by` dimensions.
fn likert_group_key(g: &std::collections::BTreeMap<String, String>) -> String {
    if g.is_empty() {
        "all".into()
    } else {
        g.values().cloned().collect::<Vec<_>>().join(" · ")
    }
}

/// Every group of a Likert report, in first-seen order.
pub fn likert_groups(r: &LikertReportView) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for i in &r.items {
        for g in &i.groups {
            let k = likert_group_key(&g.group);
            if !out.contains(&k) {
                out.push(k);
            }
        }
    }
    out
}

/// The Likert chart: items along x, one series per group, the ideal as a line, a star over an
/// item whose test rejects.
pub fn likert_chart(
    r: &LikertReportView,
    scale: (i64, i64),
    tests: &[(String, TTestReportView)],
) -> ChartData {
    let groups = likert_groups(r);
    let series = groups
        .iter()
        .map(|g| Series {
            key: g.clone(),
            label: g.clone(),
            bars: r
                .items
                .iter()
                .map(|i| {
                    i.groups
                        .iter()
                        .find(|x| &likert_group_key(&x.group) == g)
                        .and_then(|x| bar_of(&x.summary))
                })
                .collect(),
        })
        .collect();
    let marks = r
        .items
        .iter()
        .enumerate()
        .filter_map(|(k, i)| {
            tests
                .iter()
                .find(|(item, _)| item == &i.item)
                .and_then(|(_, t)| match &t.result {
                    WelchOutcomeView::Computed(w) if w.reject_null => Some((
                        k,
                        format!(
                            "Welch's t-test rejects H0 at α = {}: p = {}",
                            fmt(w.alpha),
                            fmt(w.p)
                        ),
                    )),
                    _ => None,
                })
        })
        .collect();
    ChartData {
        id: "likert-chart".into(),
        title: "Questionnaire items: mean score ± SD per group".into(),
        x_label: "Item".into(),
        y_label: format!("Score ({}–{} Likert scale)", scale.0, scale.1),
        categories: r
            .items
            .iter()
            .map(|i| (i.item.clone(), i.item.clone()))
            .collect(),
        series,
        y_range: Some((scale.0 as f64, scale.1 as f64)),
        reference: Some((r.ideal as f64, format!("about right ({})", r.ideal))),
        marks,
    }
}

#[component]
pub fn StudyResults() -> impl IntoView {
    let params = use_params_map();
    let query = use_query_map();
    let study_id = Memo::new(move |_| params.read().get("id").and_then(|s| s.parse::<i64>().ok()));
    let study = LocalResource::new(move || {
        let id = study_id.get();
        async move {
            match id {
                Some(id) => api::get::<StudyView>(format!("{STUDIES_PATH}/{id}")).await,
                None => Err(ApiError::local("not_found", "No such study.", None)),
            }
        }
    });
    view! {
        <section id="results-page" data-study=move || study_id.get().map(|i| i.to_string())>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading the study…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || study.get().map(|r| r.map(|s| {
                        let id = s.id;
                        let filters = Memo::new(move |_| filters_of(&query.read(), id));
                        view! {
                            <h1 id="results-title">{format!("Results · {}", s.title)}</h1>
                            {s.sample.then(|| view! { <crate::pages::studies::SampleNotice/> })}
                            <p class="muted">
                                {format!("Study {} · {} site(s) · {} consenting participant(s). ", s.code, s.sites, s.participants)}
                                "Only consenting participants, by pseudonym; figures as in “" {crate::pages::RESEARCH_TITLE} "”."
                            </p>
                            <p><A href=format!("/studies/{id}") attr:class="button secondary">"← Study setup"</A></p>
                            <FilterForm study_id=id filters/>
                            <ClonusSection study_id=id filters/>
                            <LikertSection study_id=id filters/>
                            <ClassificationSection study_id=id filters/>
                            <ReflexSection study_id=id filters/>
                            <CurvesSection study_id=id filters/>
                        }
                    }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

/// The page's own choices, read from the address, to keep when the filters change.
fn own_choices(query: &ParamsMap) -> Vec<(&'static str, String)> {
    [BREAKDOWN, INSTRUMENT, GROUP_BY, ALTERNATIVE]
        .into_iter()
        .map(|k| (k, query.get(k).unwrap_or_default()))
        .collect()
}

#[component]
fn FilterForm(study_id: i64, filters: Memo<AnalyticsQuery>) -> impl IntoView {
    let query = use_query_map();
    let navigate = use_navigate();
    let f = filters.get_untracked();
    let site = RwSignal::new(f.site);
    let cohort = RwSignal::new(f.cohort);
    let parameter_set = RwSignal::new(f.parameter_set);
    let from = RwSignal::new(f.from);
    let to = RwSignal::new(f.to);
    let exclude = RwSignal::new(f.exclude);
    let submit = move |ev: SubmitEvent| {
        ev.prevent_default();
        let q = AnalyticsQuery {
            study: None,
            site: site.get_untracked(),
            cohort: cohort.get_untracked(),
            parameter_set: parameter_set.get_untracked(),
            from: from.get_untracked(),
            to: to.get_untracked(),
            exclude: exclude.get_untracked(),
        };
        let href = results_href(study_id, &q, &own_choices(&query.get_untracked()));
        navigate(&href, NavigateOptions::default());
    };
    let field =
        |id: &'static str, label: &'static str, hint: &'static str, value: RwSignal<String>| {
            view! {
                <div>
                    <label for=id>{label}</label>
                    <input id=id type="text" autocomplete="off" bind:value=value placeholder=hint/>
                </div>
            }
        };
    view! {
        <form class="card" id="results-filters" on:submit=submit>
            <h2>"Filters"</h2>
            <div class="form-row">
                {field("filter-site", "Site code", "demo", site)}
                {field("filter-cohort", "Cohort id", "3", cohort)}
                {field("filter-parameter-set", "Parameter set", "ankle-default@1", parameter_set)}
                {field("filter-from", "From (RFC 3339)", "2026-01-01T00:00:00Z", from)}
                {field("filter-to", "To (RFC 3339)", "2026-12-31T00:00:00Z", to)}
                {field("filter-exclude", "Exclude (pseudonyms)", "P-1a2b3c4d, …", exclude)}
            </div>
            <button id="apply-filters" type="submit">"Apply filters"</button>
            <p class="muted">"The address holds the filters and choices: copy it to share this view."</p>
        </form>
    }
}

#[component]
fn ClonusSection(study_id: i64, filters: Memo<AnalyticsQuery>) -> impl IntoView {
    let query = use_query_map();
    let navigate = use_navigate();
    let breakdown = Memo::new(move |_| {
        query
            .read()
            .get(BREAKDOWN)
            .and_then(|b| BreakdownDimension::parse(&b))
    });
    let report = LocalResource::new(move || {
        let q = filters.get();
        api::get::<ClonusReportView>(format!("{ANALYTICS_CLONUS_PATH}?{}", q.to_query(&[])))
    });
    let choose = move |ev: leptos::ev::Event| {
        let value = event_target_value(&ev);
        let mut extra = own_choices(&query.get_untracked());
        for e in &mut extra {
            if e.0 == BREAKDOWN {
                e.1 = value.clone();
            }
        }
        navigate(
            &results_href(study_id, &filters.get_untracked(), &extra),
            NavigateOptions::default(),
        );
    };
    let options = BreakdownDimension::ALL
        .into_iter()
        .map(|d| view! { <option value=d.as_str()>{dimension_label(d)}</option> })
        .collect_view();
    view! {
        <div class="card" id="clonus-results">
            <h2>"Clonus induction"</h2>
            <p class="muted">
                "Each participant's first clonus-induction test: the attempt at which clonus was first "
                "sustained, per configuration. Participants who never sustained it are counted below, not in the means."
            </p>
            <label for="clonus-breakdown">"Break down by"</label>
            <select id="clonus-breakdown" on:change=choose
                prop:value=move || breakdown.get().map(|d| d.as_str()).unwrap_or("")>
                <option value="">"Nothing (overall)"</option>
                {options}
            </select>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading…"</p> }>
                {move || report.get().map(|r| match r {
                    Err(error) => view! { <ErrorMessage error/> }.into_any(),
                    Ok(r) => {
                        let data = clonus_chart(&r, breakdown.get());
                        let rows = r.configurations.iter().map(|c| view! {
                            <tr class="clonus-configuration" data-configuration=c.configuration.clone()
                                data-participants=c.participants.to_string() data-never=c.never_sustained.to_string()>
                                <th scope="row">{configuration_label(&c.configuration)}</th>
                                <td class="num">{c.participants}</td>
                                <td class="num">{c.never_sustained}</td>
                                <td class="num">{c.attempts_to_first_sustained.mean.map(fmt).unwrap_or_else(|| "—".into())}</td>
                                <td class="num">{c.attempts_to_first_sustained.sd.map(fmt).unwrap_or_else(|| "—".into())}</td>
                            </tr>
                        }).collect_view();
                        view! {
                            <div id="clonus-report" data-participants=r.participants.to_string()>
                                <BarChart data csv_name=format!("study-{study_id}-clonus.csv")/>
                                <table id="clonus-participants">
                                    <caption>"Participants per configuration"</caption>
                                    <thead><tr>
                                        <th scope="col">"Configuration"</th><th scope="col">"Tested"</th>
                                        <th scope="col">"Never sustained"</th><th scope="col">"Mean attempts"</th>
                                        <th scope="col">"SD"</th>
                                    </tr></thead>
                                    <tbody>{rows}</tbody>
                                </table>
                            </div>
                        }.into_any()
                    }
                })}
            </Suspense>
        </div>
    }
}

/// The Likert report of `instrument` and, when it has exactly two groups along one dimension,
/// Welch's test per item between them.
async fn load_likert(
    filters: AnalyticsQuery,
    instrument: i64,
    group_by: String,
    alternative: String,
) -> Result<(LikertReportView, Vec<(String, TTestReportView)>), ApiError> {
    let extra = [
        ("instrument", instrument.to_string()),
        ("group_by", group_by.clone()),
    ];
    let report: LikertReportView = api::get(format!(
        "{ANALYTICS_LIKERT_PATH}?{}",
        filters.to_query(&extra)
    ))
    .await?;
    let groups = likert_groups(&report);
    let mut tests = Vec::new();
    if let [a, b] = groups.as_slice() {
        for item in &report.items {
            let q = filters.to_query(&[
                ("instrument", instrument.to_string()),
                ("group_by", group_by.clone()),
                ("item", item.item.clone()),
                ("a", a.clone()),
                ("b", b.clone()),
                ("alternative", alternative.clone()),
            ]);
            let t: TTestReportView = api::get(format!("{ANALYTICS_TTEST_PATH}?{q}")).await?;
            tests.push((item.item.clone(), t));
        }
    }
    Ok((report, tests))
}

#[component]
fn LikertSection(study_id: i64, filters: Memo<AnalyticsQuery>) -> impl IntoView {
    let query = use_query_map();
    let navigate = use_navigate();
    let instruments = LocalResource::new(|| {
        api::get::<Vec<InstrumentRow>>(format!("{INSTRUMENTS_PATH}?limit=500"))
    });
    let group_by = Memo::new(move |_| {
        query
            .read()
            .get(GROUP_BY)
            .filter(|g| LIKERT_DIMENSIONS.iter().any(|(k, _)| k == g))
            .unwrap_or_else(|| "parameter_set".to_owned())
    });
    let alternative = Memo::new(move |_| {
        query
            .read()
            .get(ALTERNATIVE)
            .filter(|a| ALTERNATIVES.iter().any(|(k, _)| k == a))
            .unwrap_or_else(|| "greater".to_owned())
    });
    let chosen = Memo::new(move |_| {
        query
            .read()
            .get(INSTRUMENT)
            .and_then(|i| i.parse::<i64>().ok())
    });
    let set = move |key: &'static str, value: String| {
        let mut extra = own_choices(&query.get_untracked());
        for e in &mut extra {
            if e.0 == key {
                e.1 = value.clone();
            }
        }
        navigate(
            &results_href(study_id, &filters.get_untracked(), &extra),
            NavigateOptions::default(),
        );
    };
    let set_i = set.clone();
    let set_g = set.clone();
    let set_a = set;
    view! {
        <div class="card" id="likert-results">
            <h2>"Questionnaires"</h2>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading questionnaires…"</p> }>
                {move || instruments.get().map(|r| match r {
                    Err(error) => view! { <ErrorMessage error/> }.into_any(),
                    Ok(list) if list.is_empty() => view! { <p id="no-instruments">"No questionnaire yet."</p> }.into_any(),
                    Ok(list) => {
                        let current = chosen.get().and_then(|c| list.iter().find(|i| i.id == c)).or(list.first()).cloned();
                        let Some(current) = current else { return ().into_any() };
                        let scale = (current.scale_min, current.scale_max);
                        let options = list.iter().map(|i| view! {
                            <option value=i.id.to_string()>{format!("{} (v{})", i.title, i.version)}</option>
                        }).collect_view();
                        let set_i = set_i.clone();
                        let set_g = set_g.clone();
                        let set_a = set_a.clone();
                        let instrument = current.id;
                        let data = LocalResource::new(move || {
                            load_likert(filters.get(), instrument, group_by.get(), alternative.get())
                        });
                        view! {
                            <div class="form-row">
                                <div>
                                    <label for="likert-instrument">"Questionnaire"</label>
                                    <select id="likert-instrument" prop:value=instrument.to_string()
                                        on:change=move |ev| set_i(INSTRUMENT, event_target_value(&ev))>{options}</select>
                                </div>
                                <div>
                                    <label for="likert-group-by">"Groups"</label>
                                    <select id="likert-group-by" prop:value=move || group_by.get()
                                        on:change=move |ev| set_g(GROUP_BY, event_target_value(&ev))>
                                        {LIKERT_DIMENSIONS.iter().map(|(k, l)| view! { <option value=*k>{*l}</option> }).collect_view()}
                                    </select>
                                </div>
                                <div>
                                    <label for="likert-alternative">"Welch test"</label>
                                    <select id="likert-alternative" prop:value=move || alternative.get()
                                        on:change=move |ev| set_a(ALTERNATIVE, event_target_value(&ev))>
                                        {ALTERNATIVES.iter().map(|(k, l)| view! { <option value=*k>{*l}</option> }).collect_view()}
                                    </select>
                                </div>
                            </div>
                            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading…"</p> }>
                                {move || data.get().map(|r| match r {
                                    Err(error) => view! { <ErrorMessage error/> }.into_any(),
                                    Ok((report, tests)) if report.items.is_empty() => {
                                        let _ = tests;
                                        view! { <p id="no-likert">"No answers to this questionnaire under these filters."</p> }.into_any()
                                    }
                                    Ok((report, tests)) => {
                                        let chart = likert_chart(&report, scale, &tests);
                                        view! {
                                            <BarChart data=chart csv_name=format!("study-{study_id}-likert-{instrument}.csv")/>
                                            <TTestTable tests/>
                                        }.into_any()
                                    }
                                })}
                            </Suspense>
                        }.into_any()
                    }
                })}
            </Suspense>
        </div>
    }
}

#[component]
fn TTestTable(tests: Vec<(String, TTestReportView)>) -> impl IntoView {
    if tests.is_empty() {
        return view! {
            <p class="muted" id="ttest-none">"Welch's test compares two groups: choose a grouping with exactly two."</p>
        }
        .into_any();
    }
    let first = &tests[0].1;
    let caption = format!(
        "Welch's t-test per item: a = {} vs b = {}",
        first.a, first.b
    );
    let rows = tests
        .iter()
        .map(|(item, t)| match &t.result {
            WelchOutcomeView::Computed(w) => view! {
                <tr class="ttest-row" data-item=item.clone() data-t=fmt(w.t) data-df=fmt(w.df)
                    data-p=fmt(w.p) data-reject=w.reject_null.to_string()>
                    <th scope="row">{item.clone()}</th>
                    <td class="num">{fmt(w.t)}</td>
                    <td class="num">{fmt(w.df)}</td>
                    <td class="num">{fmt(w.p)}</td>
                    <td>{w.alternative.clone()}</td>
                    <td>{if w.reject_null { format!("* rejects H0 at α = {}", fmt(w.alpha)) } else { "does not reject".into() }}</td>
                </tr>
            }
            .into_any(),
            WelchOutcomeView::InsufficientData { reason, .. } => view! {
                <tr class="ttest-row" data-item=item.clone() data-reject="false">
                    <th scope="row">{item.clone()}</th>
                    <td colspan="5">{format!("not computed: {}", group_label(reason))}</td>
                </tr>
            }
            .into_any(),
        })
        .collect_view();
    view! {
        <table id="ttest-table">
            <caption>{caption}</caption>
            <thead><tr>
                <th scope="col">"Item"</th><th scope="col">"t"</th><th scope="col">"df"</th>
                <th scope="col">"p"</th><th scope="col">"Alternative"</th><th scope="col">"Decision"</th>
            </tr></thead>
            <tbody>{rows}</tbody>
        </table>
    }
    .into_any()
}

/// A matrix label as a person reads it: an arm condition with its severity (`lr-2` →
/// `Lead-pipe 2`), a behaviour (`lead_pipe` → `Lead-pipe`), or the no-answer column.
pub fn matrix_label(key: &str) -> String {
    if key == "none_or_other" {
        return "None / other".into();
    }
    match key.parse::<ConditionId>() {
        Ok(ConditionId::Healthy) => "Healthy".into(),
        Ok(ConditionId::LeadPipe(s)) => format!("Lead-pipe {s}"),
        Ok(ConditionId::Cogwheel(s)) => format!("Cogwheel {s}"),
        Ok(ConditionId::SpBiceps(s)) => format!("Biceps sp. {s}"),
        Ok(ConditionId::SpTriceps(s)) => format!("Triceps sp. {s}"),
        Ok(c) => short(c),
        Err(_) => match key {
            "lead_pipe" => "Lead-pipe".into(),
            _ => configuration_label(&group_label(key)),
        },
    }
}

/// A confusion matrix of the API as a heat map's data.
pub fn heat_of(m: &MatrixView, id: &str, title: &str, what: &str) -> HeatData {
    let labelled = |keys: &[String]| keys.iter().map(|k| (k.clone(), matrix_label(k))).collect();
    HeatData {
        id: id.into(),
        title: title.into(),
        row_label: format!("True {what}"),
        col_label: format!("Judged {what}"),
        rows: labelled(&m.rows),
        cols: labelled(&m.columns),
        counts: m.counts.clone(),
    }
}

fn level_label(level: &str) -> String {
    match level.parse::<ConditionId>() {
        Ok(ConditionId::Dtr(s)) => format!("DTR {s}"),
        _ => configuration_label(level),
    }
}

/// The reflex chart: agreement per DTR level and overall, pooled over items and as mean ± SD
/// over participants (the research's "77 % ± 18 %").
pub fn reflex_chart(r: &ReflexReportView) -> ChartData {
    ChartData {
        id: "reflex-chart".into(),
        title: "DTR blind tests: agreement with the level rendered".into(),
        x_label: "DTR level rendered".into(),
        y_label: "Agreement (% of items)".into(),
        categories: r
            .levels
            .iter()
            .map(|l| (l.level.clone(), level_label(&l.level)))
            .collect(),
        series: vec![
            Series {
                key: "pooled".into(),
                label: "Pooled over items".into(),
                bars: r
                    .levels
                    .iter()
                    .map(|l| {
                        l.agreement_pct.map(|mean| Bar {
                            mean,
                            sd: None,
                            n: l.items,
                        })
                    })
                    .collect(),
            },
            Series {
                key: "participants".into(),
                label: "Mean ± SD over participants".into(),
                bars: r
                    .levels
                    .iter()
                    .map(|l| bar_of(&l.over_participants))
                    .collect(),
            },
        ],
        y_range: Some((0.0, 100.0)),
        reference: None,
        marks: Vec::new(),
    }
}

/// The learning curves: accuracy (% of judged items) at each session index, the cohort's mean
/// ± SD over trainees, then one line per trainee; sessions without judgments have no point.
pub fn curves_chart(c: &LearningCurvesView) -> LineData {
    let mut series = vec![LineSeries {
        key: "cohort".into(),
        label: "Cohort (mean ± SD)".into(),
        points: c
            .cohort
            .iter()
            .filter_map(|p| {
                Some(Point {
                    x: p.session_index as f64,
                    y: p.accuracy_pct.mean?,
                    sd: p.accuracy_pct.sd,
                    n: p.accuracy_pct.n,
                })
            })
            .collect(),
        emphasised: true,
    }];
    series.extend(c.per_trainee.iter().map(|t| {
        LineSeries {
            key: t.participant.clone(),
            label: t.participant.clone(),
            points: t
                .sessions
                .iter()
                .filter_map(|s| {
                    Some(Point {
                        x: s.session_index as f64,
                        y: s.accuracy_pct?,
                        sd: None,
                        n: s.judged,
                    })
                })
                .collect(),
            emphasised: false,
        }
    }));
    series.retain(|s| !s.points.is_empty());
    LineData {
        id: "curves-chart".into(),
        title: "Learning curves: accuracy session by session".into(),
        x_label: "Session (n-th of each trainee)".into(),
        y_label: "Accuracy (% of judged items)".into(),
        y_range: (0.0, 100.0),
        series,
    }
}

fn pct(v: Option<f64>) -> String {
    v.map(|v| format!("{} %", fmt(v)))
        .unwrap_or_else(|| "—".into())
}

#[component]
fn ClassificationSection(study_id: i64, filters: Memo<AnalyticsQuery>) -> impl IntoView {
    let report = LocalResource::new(move || {
        let q = filters.get();
        api::get::<ClassificationReportView>(format!(
            "{ANALYTICS_CLASSIFICATION_PATH}?{}",
            q.to_query(&[])
        ))
    });
    view! {
        <div class="card" id="classification-results">
            <h2>"Arm classification tests"</h2>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading…"</p> }>
                {move || report.get().map(|r| match r {
                    Err(error) => view! { <ErrorMessage error/> }.into_any(),
                    Ok(r) if r.items == 0 => view! {
                        <p id="no-classification">"No classification test has ended in this study yet."</p>
                    }.into_any(),
                    Ok(r) => {
                        let conditions = heat_of(&r.conditions, "confusion-15",
                            "Condition rendered × condition judged (items)", "condition");
                        let behaviors = heat_of(&r.behaviors, "confusion-5",
                            "Behaviour rendered × behaviour judged (items)", "behaviour");
                        let rows = r.per_behavior.iter().map(|b| view! {
                            <tr class="behavior-row" data-behavior=b.behavior.clone()>
                                <th scope="row">{matrix_label(&b.behavior)}</th>
                                <td class="num">{b.items}</td>
                                <td class="num">{pct(b.classified_pct)}</td>
                                <td class="num">{pct(b.severity_agreement_pct)}</td>
                            </tr>
                        }).collect_view();
                        let over = r.classified_pct_over_participants;
                        view! {
                            <div id="classification-report" data-items=r.items.to_string()
                                data-participants=r.participants.to_string()>
                                <p>
                                    {format!("{} item(s) of {} participant(s): behaviour classified right in {} ({}), exact condition in {} ({}). Per participant: {} ± {}.",
                                        r.items, r.participants, r.classified, pct(r.classified_pct), r.exact, pct(r.exact_pct),
                                        pct(over.mean), pct(over.sd))}
                                </p>
                                <p class="muted">"Severity: UPDRS for rigidity (lead-pipe, cogwheel), MAS for spasticity. Shade: the cell's share of its row; outlined: the diagonal (right)."</p>
                                <HeatMap data=conditions csv_name=format!("study-{study_id}-confusion-15.csv")/>
                                <HeatMap data=behaviors csv_name=format!("study-{study_id}-confusion-5.csv")/>
                                <table id="per-behavior">
                                    <caption>"Per behaviour"</caption>
                                    <thead><tr>
                                        <th scope="col">"Behaviour"</th><th scope="col">"Items"</th>
                                        <th scope="col">"Classified"</th><th scope="col">"Severity agreed (of classified)"</th>
                                    </tr></thead>
                                    <tbody>{rows}</tbody>
                                </table>
                            </div>
                        }.into_any()
                    }
                })}
            </Suspense>
        </div>
    }
}

#[component]
fn ReflexSection(study_id: i64, filters: Memo<AnalyticsQuery>) -> impl IntoView {
    let report = LocalResource::new(move || {
        let q = filters.get();
        api::get::<ReflexReportView>(format!("{ANALYTICS_REFLEX_PATH}?{}", q.to_query(&[])))
    });
    view! {
        <div class="card" id="reflex-results">
            <h2>"Tendon reflex (DTR) blind tests"</h2>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading…"</p> }>
                {move || report.get().map(|r| match r {
                    Err(error) => view! { <ErrorMessage error/> }.into_any(),
                    Ok(r) if r.levels.iter().all(|l| l.items == 0) => view! {
                        <p id="no-reflex">"No DTR blind test has ended in this study yet."</p>
                    }.into_any(),
                    Ok(r) => {
                        let data = reflex_chart(&r);
                        view! {
                            <div id="reflex-report" data-participants=r.participants.to_string()>
                                <BarChart data csv_name=format!("study-{study_id}-reflex.csv")/>
                            </div>
                        }.into_any()
                    }
                })}
            </Suspense>
        </div>
    }
}

#[component]
fn CurvesSection(study_id: i64, filters: Memo<AnalyticsQuery>) -> impl IntoView {
    let report = LocalResource::new(move || {
        let q = filters.get();
        api::get::<LearningCurvesView>(format!(
            "{ANALYTICS_LEARNING_CURVES_PATH}?{}",
            q.to_query(&[])
        ))
    });
    view! {
        <div class="card" id="curves-results">
            <h2>"Learning curves"</h2>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading…"</p> }>
                {move || report.get().map(|r| match r {
                    Err(error) => view! { <ErrorMessage error/> }.into_any(),
                    Ok(r) => {
                        let data = curves_chart(&r);
                        if data.series.is_empty() {
                            return view! {
                                <p id="no-curves">"No session with judged items in this study yet."</p>
                            }.into_any();
                        }
                        view! {
                            <div id="curves-report" data-trainees=r.trainees.to_string()>
                                <LineChart data csv_name=format!("study-{study_id}-learning-curves.csv")/>
                            </div>
                        }.into_any()
                    }
                })}
            </Suspense>
        </div>
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::api::{ClonusConfigurationView, DimensionBreakdownView, GroupSummaryView};

    fn summary(n: u64, mean: Option<f64>, sd: Option<f64>) -> SummaryView {
        SummaryView {
            n,
            mean,
            sd,
            se: None,
        }
    }

    fn report() -> ClonusReportView {
        let cfg = |name: &str, mean: Option<f64>, groups: Vec<(&str, Option<f64>)>| {
            ClonusConfigurationView {
                configuration: name.into(),
                participants: 2,
                never_sustained: 0,
                attempts_to_first_sustained: summary(2, mean, Some(1.0)),
                breakdown: vec![DimensionBreakdownView {
                    dimension: BreakdownDimension::JobTitle,
                    groups: groups
                        .into_iter()
                        .map(|(g, m)| GroupSummaryView {
                            group: g.into(),
                            participants: 1,
                            summary: summary(1, m, None),
                        })
                        .collect(),
                }],
            }
        };
        ClonusReportView {
            participants: 2,
            configurations: vec![
                cfg(
                    "seated",
                    Some(2.0),
                    vec![("physician", Some(1.0)), ("nurse", Some(3.0))],
                ),
                cfg("supine", None, vec![("physician", None)]),
            ],
        }
    }

    #[test]
    fn the_clonus_chart_is_per_configuration_or_per_group() {
        let overall = clonus_chart(&report(), None);
        assert_eq!(overall.categories.len(), 2);
        assert_eq!(overall.series[0].bars[0].map(|b| b.mean), Some(2.0));
        assert_eq!(
            overall.series[0].bars[1], None,
            "no sustained clonus: no bar"
        );
        let by_job = clonus_chart(&report(), Some(BreakdownDimension::JobTitle));
        let cats: Vec<&str> = by_job.categories.iter().map(|c| c.0.as_str()).collect();
        assert_eq!(cats, ["nurse", "physician"]);
        assert_eq!(by_job.series.len(), 2, "one series per configuration");
        assert_eq!(by_job.series[0].bars[1].map(|b| b.mean), Some(1.0));
        assert_eq!(by_job.series[1].bars[0], None);
    }

    #[test]
    fn the_address_holds_filters_and_choices() {
        let map: std::collections::HashMap<&str, &str> = [
            ("site", "demo"),
            ("exclude", "P-1"),
            ("breakdown", "degree"),
        ]
        .into();
        let f = filters_from(|k| map.get(k).map(|v| v.to_string()), 7);
        assert_eq!(
            (f.study, f.site.as_str(), f.exclude.as_str()),
            (Some(7), "demo", "P-1")
        );
        assert_eq!(
            results_href(
                7,
                &f,
                &[
                    ("breakdown", "degree".into()),
                    ("instrument", String::new())
                ]
            ),
            "/studies/7/results?site=demo&exclude=P-1&breakdown=degree"
        );
        assert_eq!(
            results_href(7, &AnalyticsQuery::default(), &[]),
            "/studies/7/results"
        );
    }

    #[test]
    fn matrices_reflex_and_curves_become_charts() {
        assert_eq!(matrix_label("lr-2"), "Lead-pipe 2");
        assert_eq!(matrix_label("sp-triceps-1"), "Triceps sp. 1");
        assert_eq!(matrix_label("biceps_spasticity"), "Biceps spasticity");
        assert_eq!(matrix_label("lead_pipe"), "Lead-pipe");
        assert_eq!(matrix_label("none_or_other"), "None / other");
        let m = MatrixView {
            rows: vec!["healthy".into()],
            columns: vec!["healthy".into(), "none_or_other".into()],
            counts: vec![vec![2, 1]],
        };
        let h = heat_of(&m, "confusion-15", "T", "condition");
        assert_eq!(h.cols[1], ("none_or_other".into(), "None / other".into()));
        assert_eq!(
            (h.row_label.as_str(), h.col_label.as_str()),
            ("True condition", "Judged condition")
        );

        let level = |name: &str, items: u64, pct: Option<f64>, over: SummaryView| {
            protocol::api::LevelAgreementView {
                level: name.into(),
                items,
                agreed: 0,
                agreement_pct: pct,
                over_participants: over,
            }
        };
        let r = ReflexReportView {
            participants: 1,
            excluded: vec![],
            levels: vec![
                level("dtr-2", 3, Some(66.667), summary(1, Some(66.667), None)),
                level("dtr-3", 0, None, summary(0, None, None)),
            ],
            matrix: m.clone(),
        };
        let c = reflex_chart(&r);
        assert_eq!(c.categories[0].1, "DTR 2");
        assert_eq!(
            c.series[0].bars[0].map(|b| (b.mean, b.n)),
            Some((66.667, 3))
        );
        assert_eq!(c.series[1].bars[1], None, "no items at a level: no bar");

        let point = |i: u64, acc: Option<f64>| protocol::api::CurvePointView {
            session_index: i,
            session_id: format!("s{i}"),
            started_at: String::new(),
            mode: "classification".into(),
            protocol: None,
            attempts: 15,
            judged: if acc.is_some() { 15 } else { 0 },
            correct: 0,
            accuracy_pct: acc,
            sustained: 0,
        };
        let curves = LearningCurvesView {
            trainees: 1,
            per_trainee: vec![protocol::api::TraineeCurveView {
                participant: "P-1".into(),
                sessions: vec![point(1, None), point(2, Some(40.0))],
            }],
            cohort: vec![
                protocol::api::CohortPointView {
                    session_index: 1,
                    trainees: 1,
                    attempts: summary(1, Some(15.0), None),
                    accuracy_pct: summary(0, None, None),
                },
                protocol::api::CohortPointView {
                    session_index: 2,
                    trainees: 1,
                    attempts: summary(1, Some(15.0), None),
                    accuracy_pct: summary(1, Some(40.0), None),
                },
            ],
        };
        let l = curves_chart(&curves);
        let pts: Vec<(&str, f64, f64)> = l
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(move |p| (s.key.as_str(), p.x, p.y)))
            .collect();
        assert_eq!(
            pts,
            [("cohort", 2.0, 40.0), ("P-1", 2.0, 40.0)],
            "a session without judgments has no point"
        );
    }
}
