//! `cargo xtask structure [--root DIR] [--check]`: the workspace's shape in figures — lines per
//! crate, the largest files, `pub` items per crate, and the module dependency cycles.
//!
//! A module depends on another when its code names it (`use crate::a::b`, `crate::a::f()`,
//! `super::x`). A parent naming its own children (`mod x; pub use x::Y;`) is how Rust lays out a
//! module and does not count; any other pair of modules that name each other, directly or
//! around a loop, is a cycle. Test modules (`#[cfg(test)] mod …`) and comments are left out:
//! they are not what the crate's code depends on. `--check` fails on a cycle that
//! `xtask/known-cycles.txt` does not list (and on a listed one that is gone), so `cargo xtask
//! test` lets the map only get better.

use anyhow::{Context, bail};
use clap::Args;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Args)]
pub struct StructureArgs {
    /// The workspace to measure (default: this one).
    #[arg(long)]
    pub root: Option<PathBuf>,
    /// Fail when any crate has a module dependency cycle.
    #[arg(long)]
    pub check: bool,
    /// How many of the largest files to list.
    #[arg(long, default_value_t = 10)]
    pub largest: usize,
}

pub fn run(args: &StructureArgs) -> anyhow::Result<()> {
    let root = args.root.clone().unwrap_or_else(crate::workspace_root);
    let report = measure(&root)?;
    print!("{}", report.render(args.largest));
    if args.check {
        let known_path = root.join("xtask").join("known-cycles.txt");
        let known = fs::read_to_string(&known_path).unwrap_or_default();
        check_against_known(&report, &known)
            .with_context(|| format!("checked against {}", known_path.display()))?;
    }
    Ok(())
}

/// A ratchet: every cycle must be listed in `known-cycles.txt` (with the reason it is still
/// there), and every listed cycle must still exist, so the list only ever shrinks.
fn check_against_known(report: &Report, known: &str) -> anyhow::Result<()> {
    let listed: BTreeSet<&str> = known
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect();
    let found: BTreeSet<String> = report
        .crates
        .iter()
        .flat_map(|c| {
            c.cycles
                .iter()
                .map(move |cy| format!("{}: {}", c.name, cy.join(" <-> ")))
        })
        .collect();
    let new: Vec<&String> = found
        .iter()
        .filter(|f| !listed.contains(f.as_str()))
        .collect();
    let gone: Vec<&&str> = listed.iter().filter(|l| !found.contains(**l)).collect();
    if !new.is_empty() {
        bail!(
            "new module dependency cycle(s): {}",
            new.iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    if !gone.is_empty() {
        bail!(
            "listed cycle(s) no longer exist, remove them from the list: {}",
            gone.iter().map(|s| **s).collect::<Vec<_>>().join("; ")
        );
    }
    Ok(())
}

/// The figures of one crate.
#[derive(Debug, Default)]
pub struct CrateFigures {
    pub name: String,
    /// Lines of Rust under the crate's folder (src, tests, benches, build script).
    pub lines: usize,
    /// `pub` items in `src/` (fn, struct, enum, trait, type, const, static, mod, use).
    pub pub_items: usize,
    /// `pub(crate)`, `pub(super)` and `pub(in …)` items in `src/`.
    pub restricted_items: usize,
    /// Each cycle as the modules on it, sorted.
    pub cycles: Vec<Vec<String>>,
}

#[derive(Debug, Default)]
pub struct Report {
    pub crates: Vec<CrateFigures>,
    /// Every Rust file with its line count, largest first.
    pub files: Vec<(String, usize)>,
}

impl Report {
    fn render(&self, largest: usize) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let total: usize = self.crates.iter().map(|c| c.lines).sum();
        let _ = writeln!(s, "lines of Rust per crate (total {total}):");
        for c in &self.crates {
            let _ = writeln!(s, "  {:<10} {:>6}", c.name, c.lines);
        }
        let _ = writeln!(s, "largest {largest} files:");
        for (path, n) in self.files.iter().take(largest) {
            let _ = writeln!(s, "  {n:>6}  {path}");
        }
        let _ = writeln!(
            s,
            "items by visibility in src/ (pub / pub(crate|super|in)):"
        );
        for c in &self.crates {
            let _ = writeln!(
                s,
                "  {:<10} {:>4} / {:>4}",
                c.name, c.pub_items, c.restricted_items
            );
        }
        let cycles: usize = self.crates.iter().map(|c| c.cycles.len()).sum();
        let _ = writeln!(s, "module dependency cycles: {cycles}");
        for c in &self.crates {
            for cycle in &c.cycles {
                let _ = writeln!(s, "  {}: {}", c.name, cycle.join(" <-> "));
            }
        }
        s
    }
}

/// Measures the workspace at `root` (its `Cargo.toml` lists the members).
pub fn measure(root: &Path) -> anyhow::Result<Report> {
    let manifest = fs::read_to_string(root.join("Cargo.toml"))
        .with_context(|| format!("failed to read {}/Cargo.toml", root.display()))?;
    let mut report = Report::default();
    for member in workspace_members(&manifest) {
        let dir = root.join(&member);
        let mut files = Vec::new();
        rust_files(&dir, &mut files);
        files.sort();
        let mut figures = CrateFigures {
            name: member.clone(),
            ..Default::default()
        };
        let mut sources = BTreeMap::new();
        for file in &files {
            let text = fs::read_to_string(file)
                .with_context(|| format!("failed to read {}", file.display()))?;
            let rel = file.strip_prefix(root).unwrap_or(file);
            let n = text.lines().count();
            figures.lines += n;
            report.files.push((rel.display().to_string(), n));
            if let Ok(in_src) = file.strip_prefix(dir.join("src")) {
                let (p, r) = count_visibility(&text);
                figures.pub_items += p;
                figures.restricted_items += r;
                sources.insert(in_src.to_path_buf(), text);
            }
        }
        figures.cycles = cycles(&sources);
        report.crates.push(figures);
    }
    report
        .files
        .sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    Ok(report)
}

/// The `members = [...]` of a workspace manifest.
fn workspace_members(manifest: &str) -> Vec<String> {
    let Some(start) = manifest.find("members") else {
        return Vec::new();
    };
    let rest = &manifest[start..];
    let (Some(open), Some(close)) = (rest.find('['), rest.find(']')) else {
        return Vec::new();
    };
    rest[open + 1..close]
        .split(',')
        .map(|m| m.trim().trim_matches('"').to_string())
        .filter(|m| !m.is_empty())
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if path.is_dir() {
            if !matches!(name.as_ref(), "target" | "dist" | "node_modules")
                && !name.starts_with('.')
            {
                rust_files(&path, out);
            }
        } else if name.ends_with(".rs") {
            out.push(path);
        }
    }
}

const ITEM_KEYWORDS: [&str; 12] = [
    "fn ",
    "async fn ",
    "const fn ",
    "unsafe fn ",
    "struct ",
    "enum ",
    "trait ",
    "type ",
    "const ",
    "static ",
    "mod ",
    "use ",
];

/// Counts item declarations by visibility: (`pub`, restricted `pub(…)`). Fields and enum
/// variants are not items; a `pub` field still counts under its struct.
fn count_visibility(text: &str) -> (usize, usize) {
    let (mut public, mut restricted) = (0, 0);
    for line in code_lines(text) {
        let t = line.trim_start();
        if let Some(rest) = t.strip_prefix("pub ") {
            if ITEM_KEYWORDS.iter().any(|k| rest.starts_with(k)) {
                public += 1;
            }
        } else if t.starts_with("pub(") {
            let rest = t.split_once(')').map_or("", |(_, r)| r.trim_start());
            if ITEM_KEYWORDS.iter().any(|k| rest.starts_with(k)) {
                restricted += 1;
            }
        }
    }
    (public, restricted)
}

/// The lines of a file that are code: comments dropped, and everything from the first
/// `#[cfg(test)]` module on (unit tests sit at a file's end in this workspace).
fn code_lines(text: &str) -> impl Iterator<Item = &str> {
    let mut in_tests = false;
    let mut previous_was_cfg_test = false;
    text.lines().filter_map(move |line| {
        let t = line.trim_start();
        if previous_was_cfg_test && t.starts_with("mod ") {
            in_tests = true;
        }
        previous_was_cfg_test = t.starts_with("#[cfg(test)]");
        if in_tests || t.starts_with("//") {
            return None;
        }
        Some(line.split("//").next().unwrap_or(line))
    })
}

/// A file's module path inside its crate: `lib.rs` → `[]`, `a.rs`/`a/mod.rs` → `[a]`.
fn module_of(path: &Path) -> Vec<String> {
    let mut parts: Vec<String> = path
        .iter()
        .map(|c| c.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if parts.is_empty() && matches!(stem, "lib" | "main") {
        return Vec::new();
    }
    if stem != "mod" {
        parts.push(stem.to_string());
    }
    parts
}

/// Every module path a file's code names, resolved against the file's own module.
fn references(text: &str, here: &[String]) -> BTreeSet<Vec<String>> {
    let code: String = code_lines(text).collect::<Vec<_>>().join("\n");
    let mut out = BTreeSet::new();
    let mut previous: Option<char> = None;
    for (i, ch) in code.char_indices() {
        let at_word_start = !previous.is_some_and(|p| p.is_alphanumeric() || p == '_');
        previous = Some(ch);
        if !at_word_start {
            continue;
        }
        for (prefix, base) in [
            ("crate::", Vec::new()),
            // `a/b.rs` and `a/b/mod.rs` are both module `a::b`, whose `super` is `a`.
            ("super::", here[..here.len().saturating_sub(1)].to_vec()),
            ("self::", here.to_vec()),
        ] {
            if code[i..].starts_with(prefix) {
                let mut paths = Vec::new();
                use_tree(&code[i + prefix.len()..], &mut Vec::new(), &mut paths);
                for p in paths {
                    let mut full = base.clone();
                    full.extend(p);
                    out.insert(full);
                }
            }
        }
    }
    out
}

/// Reads a path or a use-tree (`a::b::{c, d::e}`) at the start of `s`, pushing each full path.
fn use_tree(s: &str, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    let s = s.trim_start();
    if let Some(inner) = s.strip_prefix('{') {
        let mut depth = 0usize;
        let mut start = 0;
        for (k, ch) in inner.char_indices() {
            match ch {
                '{' => depth += 1,
                '}' if depth == 0 => {
                    let item = &inner[start..k];
                    if !item.trim().is_empty() {
                        use_tree(item, &mut prefix.clone(), out);
                    }
                    return;
                }
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    use_tree(&inner[start..k], &mut prefix.clone(), out);
                    start = k + 1;
                }
                _ => {}
            }
        }
        return;
    }
    let ident: String = s
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect();
    if ident.is_empty() {
        if !prefix.is_empty() {
            out.push(prefix.clone());
        }
        return;
    }
    if ident != "self" {
        prefix.push(ident.clone());
    }
    let rest = &s[ident.len()..];
    match rest.strip_prefix("::") {
        Some(more) => use_tree(more, prefix, out),
        None => out.push(prefix.clone()),
    }
}

/// The cycles of a crate's module graph (strongly connected components of more than one
/// module), from its `src/` files keyed by their path below `src/`.
fn cycles(sources: &BTreeMap<PathBuf, String>) -> Vec<Vec<String>> {
    let modules: BTreeSet<Vec<String>> = sources.keys().map(|p| module_of(p)).collect();
    let mut edges: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = BTreeMap::new();
    for (path, text) in sources {
        let here = module_of(path);
        for reference in references(text, &here) {
            // The longest known module that the path starts with.
            let target = (0..=reference.len())
                .rev()
                .map(|n| reference[..n].to_vec())
                .find(|m| modules.contains(m));
            let Some(target) = target else { continue };
            if target == here || target.starts_with(&here) {
                continue;
            }
            edges.entry(here.clone()).or_default().insert(target);
        }
    }
    // The same graph between rooms (a crate's top-level modules): `db` ↔ `api` is a cycle
    // even when no single file of one names a file that names it back.
    let room = |m: &Vec<String>| m.first().map(|r| vec![r.clone()]).unwrap_or_default();
    let rooms: BTreeSet<Vec<String>> = modules.iter().map(room).collect();
    let mut room_edges: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = BTreeMap::new();
    for (from, targets) in &edges {
        for to in targets {
            let (a, b) = (room(from), room(to));
            if a != b && !a.is_empty() && !b.is_empty() {
                room_edges.entry(a).or_default().insert(b);
            }
        }
    }
    let mut found = strongly_connected(&modules, &edges);
    for c in strongly_connected(&rooms, &room_edges) {
        let covered = found
            .iter()
            .any(|f| f.len() > 1 && c.iter().all(|r| f.iter().any(|m| m.starts_with(r))));
        if !covered {
            found.push(c);
        }
    }
    found
        .into_iter()
        .filter(|c| c.len() > 1)
        .map(|c| {
            let mut names: Vec<String> = c
                .iter()
                .map(|m| {
                    if m.is_empty() {
                        "(crate root)".to_string()
                    } else {
                        m.join("::")
                    }
                })
                .collect();
            names.sort();
            names
        })
        .collect()
}

/// Tarjan's algorithm, iterative enough for a crate's few hundred modules.
fn strongly_connected(
    nodes: &BTreeSet<Vec<String>>,
    edges: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
) -> Vec<Vec<Vec<String>>> {
    struct State<'a> {
        edges: &'a BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        index: BTreeMap<&'a Vec<String>, usize>,
        low: BTreeMap<&'a Vec<String>, usize>,
        stack: Vec<&'a Vec<String>>,
        on_stack: BTreeSet<&'a Vec<String>>,
        next: usize,
        out: Vec<Vec<Vec<String>>>,
    }
    fn visit<'a>(s: &mut State<'a>, v: &'a Vec<String>) {
        s.index.insert(v, s.next);
        s.low.insert(v, s.next);
        s.next += 1;
        s.stack.push(v);
        s.on_stack.insert(v);
        if let Some(targets) = s.edges.get(v) {
            for w in targets {
                if !s.index.contains_key(w) {
                    visit(s, w);
                    let lw = s.low[w];
                    let lv = s.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(lw);
                } else if s.on_stack.contains(w) {
                    let iw = s.index[w];
                    let lv = s.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(iw);
                }
            }
        }
        if s.low[v] == s.index[v] {
            let mut component = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                component.push(w.clone());
                if w == v {
                    break;
                }
            }
            s.out.push(component);
        }
    }
    let mut s = State {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in nodes {
        if !s.index.contains_key(v) {
            visit(&mut s, v);
        }
    }
    s.out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(files: &[(&str, &str)], expected: &[&[&str]]) {
        let sources = files
            .iter()
            .map(|(p, t)| (PathBuf::from(p), t.to_string()))
            .collect();
        let got = cycles(&sources);
        let expected: Vec<Vec<String>> = expected
            .iter()
            .map(|c| c.iter().map(|s| s.to_string()).collect())
            .collect();
        assert_eq!(got, expected);
    }

    #[test]
    fn siblings_naming_each_other_are_a_cycle() {
        check(
            &[
                ("lib.rs", "mod a;\nmod b;\n"),
                ("a.rs", "use crate::b::Thing;\n"),
                ("b.rs", "pub fn f() { crate::a::g() }\n"),
            ],
            &[&["a", "b"]],
        );
    }

    #[test]
    fn rooms_naming_each_other_through_different_files_are_a_cycle() {
        check(
            &[
                ("lib.rs", "mod api;\nmod db;\n"),
                ("api/mod.rs", "mod error;\nmod users;\n"),
                ("api/users.rs", "use crate::db::users::find;\n"),
                ("api/error.rs", "pub struct ApiError;\n"),
                ("db/mod.rs", "pub mod users;\n"),
                (
                    "db/users.rs",
                    "impl From<E> for crate::api::error::ApiError {}\n",
                ),
            ],
            &[&["api", "db"]],
        );
    }

    #[test]
    fn a_loop_through_super_and_use_groups_is_found() {
        check(
            &[
                ("lib.rs", "pub mod rt;\n"),
                (
                    "rt/mod.rs",
                    "mod engine;\nmod autopilot;\npub use engine::Engine;\n",
                ),
                ("rt/engine.rs", "use super::autopilot::Autopilot;\n"),
                ("rt/autopilot.rs", "use crate::{rt::{engine::Engine}, x};\n"),
            ],
            &[&["rt::autopilot", "rt::engine"]],
        );
    }

    #[test]
    fn parents_children_tests_and_comments_do_not_count() {
        check(
            &[
                ("lib.rs", "mod a;\nmod b;\npub use a::X;\n"),
                (
                    "a.rs",
                    "use crate::b::Y;\n// crate::b is fine to mention: crate::a\n",
                ),
                (
                    "b.rs",
                    "pub struct Y;\n#[cfg(test)]\nmod tests {\n    use crate::a::X;\n}\n",
                ),
                ("a/inner.rs", "use super::X;\n"),
            ],
            &[],
        );
    }

    #[test]
    fn visibility_counts_items_not_fields() {
        let text = "pub struct S {\n    pub field: u8,\n}\npub(crate) fn f() {}\n\
                    pub(super) enum E {}\npub use x::Y;\n// pub fn commented() {}\n";
        assert_eq!(count_visibility(text), (2, 2));
    }

    #[test]
    fn the_known_list_only_shrinks() {
        let report = Report {
            crates: vec![CrateFigures {
                name: "server".into(),
                cycles: vec![vec!["api".into(), "db".into()]],
                ..Default::default()
            }],
            files: Vec::new(),
        };
        assert!(check_against_known(&report, "# why\nserver: api <-> db\n").is_ok());
        let new = check_against_known(&report, "").unwrap_err().to_string();
        assert!(new.contains("new module dependency cycle"), "{new}");
        let gone = check_against_known(&report, "server: api <-> db\nweb: a <-> b\n")
            .unwrap_err()
            .to_string();
        assert!(gone.contains("web: a <-> b"), "{gone}");
    }

    #[test]
    fn members_come_from_the_manifest() {
        let m = "[workspace]\nresolver = \"3\"\nmembers = [\"protocol\", \"gateway\",\n \"web\"]\n";
        assert_eq!(workspace_members(m), ["protocol", "gateway", "web"]);
    }
}
