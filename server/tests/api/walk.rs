//! Every GET operation of the server's own OpenAPI document, called with the path parameters
//! a fixture supplies, each answer flattened into fields (`leaf path → value`): the walk the
//! leak test and the pseudonym test run, so an endpoint added to the document is covered
//! without naming it here.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};

/// One request of the walk: the document's template and the URL called.
#[derive(Debug, Clone)]
pub struct Call {
    pub template: String,
    pub url: String,
}

/// Values for parameters, keyed `segment/name` (the path segment before `{name}`, e.g.
/// `sessions/id`) for path parameters and `?name` for query parameters.
#[derive(Debug, Default)]
pub struct Values(pub BTreeMap<String, Vec<String>>);

impl Values {
    pub fn set(&mut self, key: &str, values: &[&str]) {
        self.0.insert(
            key.to_owned(),
            values.iter().map(|s| (*s).to_owned()).collect(),
        );
    }
}

fn resolve<'a>(doc: &'a Value, node: &'a Value) -> &'a Value {
    match node.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let name = r.rsplit('/').next().unwrap_or_default();
            &doc["components"]["schemas"][name]
        }
        None => node,
    }
}

/// The values a parameter's schema allows (`enum`), else the backticked words of its
/// description (how `file` lists its files).
fn listed_values(doc: &Value, param: &Value) -> Vec<String> {
    let schema = resolve(doc, &param["schema"]);
    let from_enum: Vec<String> = schema["enum"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|v| v.as_str().map(str::to_owned))
        .collect();
    if !from_enum.is_empty() {
        return from_enum;
    }
    param["description"]
        .as_str()
        .unwrap_or_default()
        .split('`')
        .skip(1)
        .step_by(2)
        .filter(|w| !w.contains(' ') && !w.contains('='))
        .map(str::to_owned)
        .collect()
}

/// The GET calls of the document: each path parameter takes every value it lists or the
/// fixture gives; each query parameter the fixture gives a value for adds one call per
/// value beside the call without it. Panics on a path parameter nobody can fill, so a new
/// endpoint cannot be skipped silently.
pub fn calls(doc: &Value, values: &Values) -> Vec<Call> {
    let mut out = Vec::new();
    let paths = doc["paths"].as_object().expect("the document has paths");
    for (template, item) in paths {
        let Some(op) = item.get("get") else { continue };
        let params: Vec<&Value> = op["parameters"].as_array().into_iter().flatten().collect();
        let mut urls = vec![template.clone()];
        for p in params.iter().filter(|p| p["in"] == "path") {
            let name = p["name"].as_str().unwrap();
            let placeholder = format!("{{{name}}}");
            let before = template
                .split(&placeholder)
                .next()
                .unwrap()
                .trim_end_matches('/')
                .rsplit('/')
                .next()
                .unwrap()
                .to_owned();
            let key = format!("{before}/{name}");
            let mut vals = values.0.get(&key).cloned().unwrap_or_default();
            if vals.is_empty() {
                vals = listed_values(doc, p);
            }
            assert!(
                !vals.is_empty(),
                "no value for the path parameter `{key}` of {template}: add it to the fixture"
            );
            urls = urls
                .iter()
                .flat_map(|u| vals.iter().map(|v| u.replace(&placeholder, v)))
                .collect();
        }
        for base in urls {
            out.push(Call {
                template: template.clone(),
                url: base.clone(),
            });
            for p in params.iter().filter(|p| p["in"] == "query") {
                let name = p["name"].as_str().unwrap();
                for v in values.0.get(&format!("?{name}")).into_iter().flatten() {
                    out.push(Call {
                        template: template.clone(),
                        url: format!("{base}?{name}={v}"),
                    });
                }
            }
        }
    }
    out
}

/// A response as fields: `status`, then each JSON leaf by its path (`[3].items[0].judgment`),
/// or each CSV cell by row and column (`[3].judgment`), or the whole body for anything else.
pub fn fields(status: u16, content_type: &str, body: &[u8]) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    out.insert("status".to_owned(), status.to_string());
    if content_type.starts_with("text/csv") {
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(true)
            .from_reader(body);
        let header: Vec<String> = reader
            .headers()
            .map(|h| h.iter().map(str::to_owned).collect())
            .unwrap_or_default();
        for (i, row) in reader.records().enumerate() {
            let row = row.expect("a CSV export parses");
            for (j, cell) in row.iter().enumerate() {
                let col = header.get(j).cloned().unwrap_or_else(|| j.to_string());
                out.insert(format!("[{i}].{col}"), cell.to_owned());
            }
        }
    } else if let Ok(v) = serde_json::from_slice::<Value>(body) {
        flatten("", &v, &mut out);
    } else {
        out.insert(
            "body".to_owned(),
            String::from_utf8_lossy(body).into_owned(),
        );
    }
    out
}

fn flatten(prefix: &str, v: &Value, out: &mut BTreeMap<String, String>) {
    match v {
        Value::Object(m) => {
            if m.is_empty() {
                out.insert(prefix.to_owned(), "{}".into());
            }
            for (k, v) in m {
                flatten(&format!("{prefix}.{k}"), v, out);
            }
        }
        Value::Array(a) => {
            if a.is_empty() {
                out.insert(prefix.to_owned(), "[]".into());
            }
            for (i, v) in a.iter().enumerate() {
                flatten(&format!("{prefix}[{i}]"), v, out);
            }
        }
        Value::String(s) => {
            out.insert(prefix.to_owned(), s.clone());
        }
        other => {
            out.insert(prefix.to_owned(), other.to_string());
        }
    }
}

/// The field's own name, without indices (`[0].items[3].judgment` → `judgment`).
pub fn leaf_name(path: &str) -> &str {
    let last = path.rsplit('.').next().unwrap_or(path);
    last.split('[').next().unwrap_or(last)
}

/// Each call's fields, as `client` reads them.
pub async fn snapshot(
    client: &crate::helpers::TestClient,
    calls: &[Call],
) -> Vec<(Call, BTreeMap<String, String>)> {
    let mut out = Vec::with_capacity(calls.len());
    for c in calls {
        let r = client.get(&c.url).await;
        let status = r.status().as_u16();
        let ct = r
            .headers()
            .get(reqwest::header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_owned();
        let body = r.bytes().await.expect("a body");
        out.push((c.clone(), fields(status, &ct, &body)));
    }
    out
}

/// How many distinct templates answered 200 and how many fields all answers held.
pub fn coverage(snap: &[(Call, BTreeMap<String, String>)]) -> (usize, usize, usize) {
    let templates: BTreeSet<&str> = snap.iter().map(|(c, _)| c.template.as_str()).collect();
    let ok: BTreeSet<&str> = snap
        .iter()
        .filter(|(_, f)| f["status"] == "200")
        .map(|(c, _)| c.template.as_str())
        .collect();
    let fields = snap.iter().map(|(_, f)| f.len()).sum();
    (templates.len(), ok.len(), fields)
}
