//! `/cohort`: the instructor's cohort dashboard — a confusion-matrix heat map over the
//! cohort's ended tests, Likert bars with their SD and the "about right" line, clonus
//! attempts to first success, learning curves (agreement per test over time), and a
//! per-student drill-down.
//!
//! Everything is computed here from scoped resources (`/cohorts`, `/sessions`,
//! `/instruments/{id}/summary`, `/curriculum/progress`). [`CohortData`] is the one seam
//! between where the data comes from ([`load_cohort_data`]) and the components below.

use crate::api::{self, ApiError};
use crate::components::confusion::{ConfusionMatrix, confusion};
use crate::components::errors_fallback;
use crate::pages::blind::{answers_for, protocol_label};
use crate::pages::history::short_time;
use leptos::prelude::*;
use protocol::TestProtocol;
use protocol::api::{
    COHORTS_PATH, Cohort, CohortView, INSTRUMENTS_PATH, Instrument, InstrumentRow, ItemSummary,
    PROGRESS_PATH, Progress, SESSIONS_PATH, Session, SessionView, USERS_PATH, UserView,
};
use std::collections::BTreeMap;

/// What the dashboard shows, whatever endpoint it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct CohortData {
    pub cohorts: Vec<CohortView>,
    /// The trainees the reader may see (id → name).
    pub trainees: BTreeMap<i64, String>,
    /// Sessions of those trainees, oldest first.
    pub sessions: Vec<SessionView>,
}

impl CohortData {
    /// Sessions of `who` (a cohort's members, or one student).
    pub fn sessions_of<'a>(&'a self, who: &'a [i64]) -> impl Iterator<Item = &'a SessionView> {
        self.sessions
            .iter()
            .filter(move |s| s.session.trainee_id.is_some_and(|t| who.contains(&t)))
    }
}

/// Reads the dashboard's data from the scoped REST resources.
pub async fn load_cohort_data() -> Result<CohortData, ApiError> {
    let list: Vec<Cohort> = api::get(COHORTS_PATH).await?;
    let mut cohorts = Vec::with_capacity(list.len());
    for c in list {
        cohorts.push(api::get::<CohortView>(format!("{COHORTS_PATH}/{}", c.id)).await?);
    }
    let users: Vec<UserView> = api::get(format!("{USERS_PATH}?role=student&limit=500")).await?;
    // The list carries no items or scores; each test is read whole (practice sessions do not
    // feed the dashboard), one request per test.
    let list: Vec<Session> = api::get(format!("{SESSIONS_PATH}?limit=500")).await?;
    let mut sessions = Vec::new();
    for s in list.into_iter().filter(|s| s.protocol.is_some()) {
        sessions.push(api::get::<SessionView>(format!("{SESSIONS_PATH}/{}", s.id)).await?);
    }
    sessions.sort_by(|a, b| a.started_at.cmp(&b.started_at));
    Ok(CohortData {
        cohorts,
        trainees: users.into_iter().map(|u| (u.id, u.name)).collect(),
        sessions,
    })
}

/// An SVG coordinate.
fn px(v: f64) -> String {
    format!("{v:.1}")
}

/// One learning-curve point: a test's agreement, in the order the tests were taken.
#[derive(Debug, Clone, PartialEq)]
pub struct CurvePoint {
    pub started_at: String,
    pub agreement_pct: f64,
}

/// Per trainee, the agreement of each ended test of `protocol`, oldest first.
pub fn learning_curves<'a>(
    sessions: impl Iterator<Item = &'a SessionView>,
    protocol: TestProtocol,
) -> BTreeMap<i64, Vec<CurvePoint>> {
    let mut curves: BTreeMap<i64, Vec<CurvePoint>> = BTreeMap::new();
    for s in sessions.filter(|s| s.session.protocol == Some(protocol)) {
        if let (Some(r), Some(trainee)) = (&s.results, s.session.trainee_id) {
            curves.entry(trainee).or_default().push(CurvePoint {
                started_at: s.started_at.clone(),
                agreement_pct: r.agreement_pct,
            });
        }
    }
    curves
}

#[component]
pub fn CohortDashboard() -> impl IntoView {
    let data = LocalResource::new(load_cohort_data);
    view! {
        <section id="cohort-page">
            <h1>"Cohort dashboard"</h1>
            <Suspense fallback=|| view! { <p class="loading" aria-busy="true">"Loading the cohort…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || data.get().map(|r| r.map(|data| view! { <Dashboard data/> }))}
                </ErrorBoundary>
            </Suspense>
        </section>
    }
}

#[component]
fn Dashboard(data: CohortData) -> impl IntoView {
    let data = StoredValue::new(data);
    let cohort = RwSignal::new(
        data.with_value(|d| d.cohorts.first().map(|c| c.cohort.id.to_string()))
            .unwrap_or_default(),
    );
    let student = RwSignal::new(String::new());
    let protocol = RwSignal::new(TestProtocol::ArmClassification);
    // The trainees in view: the chosen student, else the chosen cohort's members.
    let who = Memo::new(move |_| {
        if let Ok(id) = student.get().parse::<i64>() {
            return vec![id];
        }
        let c = cohort.get();
        data.with_value(|d| {
            d.cohorts
                .iter()
                .find(|x| x.cohort.id.to_string() == c)
                .map(|x| x.member_ids.clone())
                .unwrap_or_default()
        })
    });
    let name_of = move |id: i64| {
        data.with_value(|d| d.trainees.get(&id).cloned())
            .unwrap_or_else(|| format!("trainee {id}"))
    };

    let matrix = move || {
        let p = protocol.get();
        let answers = answers_for(Some(p));
        data.with_value(|d| {
            let who = who.get();
            let items: Vec<(String, Option<String>)> = d
                .sessions_of(&who)
                .filter(|s| s.session.protocol == Some(p) && !s.is_open())
                .flat_map(|s| s.items.iter())
                .filter_map(|i| Some((i.condition.clone()?, i.judgment.clone())))
                .collect();
            confusion(
                items.iter().map(|(c, j)| (c.as_str(), j.as_deref())),
                &answers,
            )
        })
    };
    let clonus_rows = move || {
        data.with_value(|d| {
            d.sessions_of(&who.get())
                .filter(|s| s.session.protocol == Some(TestProtocol::ClonusInduction))
                .filter_map(|s| Some((s, s.session.trainee_id?)))
                .flat_map(|(s, trainee)| {
                    s.clonus
                        .clone()
                        .unwrap_or_default()
                        .into_iter()
                        .map(move |c| (trainee, s.started_at.clone(), c))
                })
                .collect::<Vec<_>>()
        })
    };
    let curves = move || {
        let p = protocol.get();
        data.with_value(|d| learning_curves(d.sessions_of(&who.get()), p))
    };

    view! {
        <form class="row filters" on:submit=|ev| ev.prevent_default()>
            <div>
                <label for="cohort-select">"Cohort"</label>
                <select id="cohort-select" prop:value=move || cohort.get()
                    on:change=move |ev| { cohort.set(event_target_value(&ev)); student.set(String::new()); }>
                    {data.with_value(|d| d.cohorts.iter().map(|c| view! {
                        <option value=c.cohort.id.to_string()>{format!("{} ({} {})", c.cohort.name, c.cohort.members, if c.cohort.members == 1 { "member" } else { "members" })}</option>
                    }).collect_view())}
                </select>
            </div>
            <div>
                <label for="cohort-student">"Student"</label>
                <select id="cohort-student" prop:value=move || student.get()
                    on:change=move |ev| student.set(event_target_value(&ev))>
                    <option value="">"Whole cohort"</option>
                    {move || {
                        let c = cohort.get();
                        let ids = data
                            .with_value(|d| d.cohorts.iter().find(|x| x.cohort.id.to_string() == c).map(|x| x.member_ids.clone()))
                            .unwrap_or_default();
                        ids.into_iter().map(|id| view! {
                            <option value=id.to_string()>{name_of(id)}</option>
                        }).collect_view()
                    }}
                </select>
            </div>
            <div>
                <label for="cohort-protocol">"Test"</label>
                <select id="cohort-protocol" prop:value=move || protocol.get().as_str()
                    on:change=move |ev| {
                        if let Ok(p) = event_target_value(&ev).parse() {
                            protocol.set(p);
                        }
                    }>
                    <option value="arm-classification">"Arm classification"</option>
                    <option value="dtr-blind">"Achilles reflex (blind)"</option>
                </select>
            </div>
        </form>
        {move || data.with_value(|d| d.cohorts.is_empty()).then(|| view! {
            <p class="notice" id="no-cohorts">"You do not instruct a cohort yet."</p>
        })}

        <div class="dash-grid">
            <div class="card" id="cohort-confusion">
                <h2>"Confusion matrix"</h2>
                {move || view! { <ConfusionMatrix matrix=matrix()/> }}
            </div>
            <div class="card" id="cohort-curves">
                <h2>"Learning curves"</h2>
                <p class="muted">{move || format!("{}: agreement (%) per test, oldest first", protocol_label(Some(protocol.get())))}</p>
                {move || view! { <LearningCurves curves=curves() names=data.with_value(|d| d.trainees.clone())/> }}
            </div>
            <div class="card" id="cohort-clonus">
                <h2>"Clonus induction: attempts to first success"</h2>
                {move || {
                    let rows = clonus_rows();
                    if rows.is_empty() {
                        return view! { <p class="muted">"No clonus induction sessions yet."</p> }.into_any();
                    }
                    view! {
                        <table>
                            <thead><tr><th scope="col">"Student"</th><th scope="col">"Session"</th><th scope="col">"Configuration"</th>
                                <th scope="col">"Attempts"</th><th scope="col">"Sustained"</th><th scope="col">"First success at attempt"</th></tr></thead>
                            <tbody>{rows.into_iter().map(|(t, at, c)| view! {
                                <tr>
                                    <td>{name_of(t)}</td><td>{short_time(&at)}</td><td>{c.configuration.as_str()}</td>
                                    <td>{c.attempts}</td><td>{c.sustained}</td>
                                    <td>{c.attempts_to_first_success.map(|n| n.to_string()).unwrap_or_else(|| "—".into())}</td>
                                </tr>
                            }).collect_view()}</tbody>
                        </table>
                    }.into_any()
                }}
            </div>
            <div class="card" id="cohort-likert">
                <h2>"Questionnaires"</h2>
                <LikertSummary/>
            </div>
            {move || student.get().parse::<i64>().ok().map(|id| view! { <StudentDrillDown id name=name_of(id)/> })}
        </div>
    }
}

#[component]
fn LearningCurves(
    curves: BTreeMap<i64, Vec<CurvePoint>>,
    names: BTreeMap<i64, String>,
) -> impl IntoView {
    let name_of = |id: i64| {
        names
            .get(&id)
            .cloned()
            .unwrap_or_else(|| format!("trainee {id}"))
    };
    if curves.is_empty() {
        return view! { <p class="muted" id="no-curves">"No ended tests yet."</p> }.into_any();
    }
    const W: f64 = 320.0;
    const H: f64 = 140.0;
    const PAD: f64 = 24.0;
    let longest = curves.values().map(Vec::len).max().unwrap_or(1).max(2);
    let x = move |i: usize| PAD + (W - 2.0 * PAD) * i as f64 / (longest - 1) as f64;
    let y = |pct: f64| H - PAD - (H - 2.0 * PAD) * pct.clamp(0.0, 100.0) / 100.0;
    let colors = ["#1f5fbf", "#b3261e", "#1e7a3c", "#d98c00", "#6a3d9a"];
    let lines = curves
        .iter()
        .enumerate()
        .map(|(k, (trainee, pts))| {
            let color = colors[k % colors.len()];
            let points = pts
                .iter()
                .enumerate()
                .map(|(i, p)| format!("{:.1},{:.1}", x(i), y(p.agreement_pct)))
                .collect::<Vec<_>>()
                .join(" ");
            let dots = pts
                .iter()
                .enumerate()
                .map(|(i, p)| view! {
                    <circle cx=format!("{:.1}", x(i)) cy=format!("{:.1}", y(p.agreement_pct)) r="3" fill=color>
                        <title>{format!("{}: {:.0}% ({})", name_of(*trainee), p.agreement_pct, short_time(&p.started_at))}</title>
                    </circle>
                })
                .collect_view();
            view! {
                <g class="curve" data-trainee=*trainee data-points=pts.len()>
                    <polyline points=points fill="none" stroke=color stroke-width="2"/>
                    {dots}
                </g>
            }
        })
        .collect_view();
    let legend = curves
        .keys()
        .enumerate()
        .map(|(k, t)| view! { <li><span class="swatch" style=format!("background:{}", colors[k % colors.len()])></span>{name_of(*t)}</li> })
        .collect_view();
    view! {
        <svg viewBox=format!("0 0 {W} {H}") class="chart" role="img" aria-label="Agreement per test over time, one line per student">
            <line x1=px(PAD) y1=px(y(0.0)) x2=px(W - PAD) y2=px(y(0.0)) stroke="#999"/>
            <line x1=px(PAD) y1=px(y(100.0)) x2=px(W - PAD) y2=px(y(100.0)) stroke="#ddd"/>
            <text x="2" y=px(y(100.0) + 4.0) font-size="10">"100%"</text>
            <text x="2" y=px(y(0.0) + 4.0) font-size="10">"0%"</text>
            {lines}
        </svg>
        <ul class="legend">{legend}</ul>
    }
    .into_any()
}

/// Mean and SD per item of a questionnaire as horizontal bars on the scale, with the
/// "about right" (or neutral) point marked.
#[component]
fn LikertSummary() -> impl IntoView {
    let list = LocalResource::new(|| api::get::<Vec<InstrumentRow>>(INSTRUMENTS_PATH));
    let chosen = RwSignal::new(1i64);
    let detail = LocalResource::new(move || {
        let id = chosen.get();
        async move {
            let i = api::get::<Instrument>(format!("{INSTRUMENTS_PATH}/{id}")).await?;
            let s =
                api::get::<Vec<ItemSummary>>(format!("{INSTRUMENTS_PATH}/{id}/summary")).await?;
            Ok::<_, ApiError>((i, s))
        }
    });
    view! {
        <label for="likert-instrument">"Questionnaire"</label>
        <select id="likert-instrument" on:change=move |ev| {
            if let Ok(id) = event_target_value(&ev).parse() { chosen.set(id) }
        }>
            {move || list.get().and_then(|r| r.ok()).unwrap_or_default().into_iter().map(|i| view! {
                <option value=i.id.to_string() selected={i.id == chosen.get_untracked()}>{i.title}</option>
            }).collect_view()}
        </select>
        <p class="muted">"Over every response you may see (not only this cohort's)."</p>
        <Transition fallback=|| view! { <p class="loading" aria-busy="true">"Loading…"</p> }>
            <ErrorBoundary fallback=errors_fallback>
                {move || detail.get().map(|r| r.map(|(i, s)| view! { <LikertBars instrument=i summary=s/> }))}
            </ErrorBoundary>
        </Transition>
    }
}

#[component]
fn LikertBars(instrument: Instrument, summary: Vec<ItemSummary>) -> impl IntoView {
    let (lo, hi) = (
        instrument.instrument.scale_min as f64,
        instrument.instrument.scale_max as f64,
    );
    let mid = instrument
        .scale_labels
        .iter()
        .find(|l| {
            let t = l.label.to_lowercase();
            t == "about right" || t == "neutral"
        })
        .map(|l| l.value as f64)
        .unwrap_or((lo + hi) / 2.0);
    let mid_label = instrument
        .scale_labels
        .iter()
        .find(|l| l.value as f64 == mid)
        .map(|l| l.label.clone())
        .unwrap_or_else(|| "midpoint".into());
    const W: f64 = 320.0;
    const ROW: f64 = 22.0;
    const LEFT: f64 = 10.0;
    let span = (hi - lo).max(1.0);
    let x = move |v: f64| LEFT + (W - 2.0 * LEFT) * (v.clamp(lo, hi) - lo) / span;
    let mut items = instrument.items.clone();
    items.sort_by_key(|i| i.position);
    let h = ROW * items.len() as f64 + 20.0;
    let rows = items
        .iter()
        .enumerate()
        .map(|(k, item)| {
            let s = summary.iter().find(|s| s.item == item.code);
            let y0 = 4.0 + ROW * k as f64;
            let n = s.map(|s| s.n).unwrap_or(0);
            let bar = s.and_then(|s| Some((s.mean?, s.sd.unwrap_or(0.0)))).map(|(m, sd)| view! {
                <rect x=px(x(lo)) y=px(y0 + 4.0) width=px((x(m) - x(lo)).max(1.0)) height=px(ROW - 10.0) fill="#1f5fbf" opacity="0.75">
                    <title>{format!("{}: mean {m:.2}, SD {sd:.2}, n = {n}", item.prompt)}</title>
                </rect>
                <line x1=px(x(m - sd)) x2=px(x(m + sd)) y1=px(y0 + ROW / 2.0 - 1.0) y2=px(y0 + ROW / 2.0 - 1.0) stroke="#111" stroke-width="1.5"/>
                <line x1=px(x(m - sd)) x2=px(x(m - sd)) y1=px(y0 + 6.0) y2=px(y0 + ROW - 8.0) stroke="#111"/>
                <line x1=px(x(m + sd)) x2=px(x(m + sd)) y1=px(y0 + 6.0) y2=px(y0 + ROW - 8.0) stroke="#111"/>
            });
            view! {
                <g class="likert-bar" data-item=item.code.clone() data-n=n
                    data-mean=s.and_then(|s| s.mean).map(|m| format!("{m:.3}")).unwrap_or_default()
                    data-sd=s.and_then(|s| s.sd).map(|m| format!("{m:.3}")).unwrap_or_default()>
                    {bar}
                </g>
            }
        })
        .collect_view();
    let labels = items
        .iter()
        .map(|i| {
            let s = summary.iter().find(|s| s.item == i.code);
            view! {
                <li>
                    {i.prompt.clone()} ": "
                    {match s.and_then(|s| s.mean) {
                        Some(m) => format!("mean {m:.2}, SD {:.2}, n = {}", s.and_then(|s| s.sd).unwrap_or(0.0), s.map(|s| s.n).unwrap_or(0)),
                        None => "no answers yet".into(),
                    }}
                </li>
            }
        })
        .collect_view();
    view! {
        <svg viewBox=format!("0 0 {W} {h}") class="chart" role="img"
            aria-label=format!("Mean and SD per item; the dashed line is “{mid_label}”")>
            {rows}
            <line x1=px(x(mid)) x2=px(x(mid)) y1="0" y2=px(h - 16.0) stroke="#d98c00" stroke-dasharray="4 3" stroke-width="2"/>
            <text x=px(x(mid)) y=px(h - 4.0) font-size="10" text-anchor="middle">{mid_label.clone()}</text>
            <text x=px(x(lo)) y=px(h - 4.0) font-size="10">{lo.to_string()}</text>
            <text x=px(x(hi)) y=px(h - 4.0) font-size="10" text-anchor="end">{hi.to_string()}</text>
        </svg>
        <ol class="likert-legend">{labels}</ol>
    }
}

#[component]
fn StudentDrillDown(id: i64, name: String) -> impl IntoView {
    let progress =
        LocalResource::new(move || api::get::<Vec<Progress>>(format!("{PROGRESS_PATH}?user={id}")));
    view! {
        <div class="card" id="cohort-student-detail" data-trainee=id>
            <h2>{name} ": curriculum progress"</h2>
            <Transition fallback=|| view! { <p class="loading" aria-busy="true">"Loading…"</p> }>
                <ErrorBoundary fallback=errors_fallback>
                    {move || progress.get().map(|r| r.map(|rows| view! {
                        <table>
                            <thead><tr><th scope="col">"Module"</th><th scope="col">"Criterion"</th><th scope="col">"Value"</th><th scope="col">"Threshold"</th><th scope="col">"Met"</th></tr></thead>
                            <tbody>{rows.into_iter().map(|p| view! {
                                <tr data-met=p.met.to_string()>
                                    <td>{p.module}</td><td>{p.criterion}</td>
                                    <td>{format!("{:.1}", p.value)}</td><td>{format!("{:.1}", p.threshold)}</td>
                                    <td>{if p.met { "yes" } else { "not yet" }}</td>
                                </tr>
                            }).collect_view()}</tbody>
                        </table>
                    }))}
                </ErrorBoundary>
            </Transition>
        </div>
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::SessionMode;
    use protocol::api::{SessionStatus, TestResults};

    fn ended(trainee: i64, at: &str, protocol: TestProtocol, pct: f64) -> SessionView {
        SessionView {
            session: Session {
                id: at.into(),
                site_id: 1,
                site: "demo".into(),
                trainee_id: Some(trainee),
                participant: None,
                instructor_id: None,
                device_id: Some(1),
                device: Some("arm-1".into()),
                study_id: None,
                mode: SessionMode::Classification,
                configuration: None,
                protocol: Some(protocol),
                parameter_set: None,
                status: SessionStatus::Ended,
                started_at_ms: 0,
                ended_at_ms: Some(1),
            },
            started_at: at.into(),
            items: vec![],
            results: Some(TestResults {
                items: 15,
                judged: 15,
                correct: 0,
                agreement_pct: pct,
                confusion: Default::default(),
                behavior_classified_pct: Default::default(),
            }),
            clonus: None,
        }
    }

    #[test]
    fn curves_follow_each_trainee_in_order() {
        let s = [
            ended(1, "a", TestProtocol::ArmClassification, 40.0),
            ended(2, "b", TestProtocol::ArmClassification, 60.0),
            ended(1, "c", TestProtocol::ArmClassification, 80.0),
            ended(1, "d", TestProtocol::DtrBlind, 10.0),
        ];
        let c = learning_curves(s.iter(), TestProtocol::ArmClassification);
        let pct = |t: i64| c[&t].iter().map(|p| p.agreement_pct).collect::<Vec<_>>();
        assert_eq!(pct(1), [40.0, 80.0]);
        assert_eq!(pct(2), [60.0]);
    }
}
