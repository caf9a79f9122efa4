//! The top-level modules of `src/` form layers that are imported one way only: a module uses
//! modules of lower layers and never one of its own layer or above (docs/design.md, "Module
//! map"). The test reads every file under `src/`, finds the paths that name another top-level
//! module (`crate::m`, `$crate::m`, and `super::` chains that climb out of their module), builds
//! the module graph and checks it against [`LAYERS`].
//!
//! What counts: all code, test code (`#[cfg(test)]`) included, since a test that reaches up
//! couples its module to what is above it just as well. Comments (doc comments too) and string
//! literals do not count: a lower module may name a higher one in prose.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The layers, lowest first; the modules of one layer do not use each other. The same list is
/// written out in docs/design.md ("Layers, lowest first").
const LAYERS: &[&[&str]] = &[
    &["linalg", "numbers", "io", "progress"],
    &["absint"],
    &["spec"],
    &["dynamics"],
    &["policy"],
    &["sim"],
    &["env"],
    &["rollout", "video"],
    &["benchmark"],
    &["verify"],
    &["learn"],
    &["jobs"],
    &["sweep"],
    &["cli"],
];

fn src_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// `text` with comments and the contents of string and character literals blanked out (each
/// replaced by spaces, newlines kept), so that only code remains.
fn code_only(text: &str) -> String {
    let c: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let blank = |out: &mut String, ch: char| out.push(if ch == '\n' { '\n' } else { ' ' });
    let ident = |ch: char| ch.is_alphanumeric() || ch == '_';
    let mut i = 0;
    while i < c.len() {
        let next = c.get(i + 1).copied();
        if c[i] == '/' && next == Some('/') {
            while i < c.len() && c[i] != '\n' {
                blank(&mut out, c[i]);
                i += 1;
            }
        } else if c[i] == '/' && next == Some('*') {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                    depth += 1;
                    out.push_str("  ");
                    i += 2;
                } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    out.push_str("  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    blank(&mut out, c[i]);
                    i += 1;
                }
            }
        } else if c[i] == 'r'
            && (i == 0 || !ident(c[i - 1]) || (c[i - 1] == 'b' && (i < 2 || !ident(c[i - 2]))))
            && matches!(next, Some('"') | Some('#'))
        {
            // A raw string r"..." or r#"..."# (also br"..."); `r#ident` is a raw identifier.
            let mut j = i + 1;
            while c.get(j) == Some(&'#') {
                j += 1;
            }
            if c.get(j) != Some(&'"') {
                out.push(c[i]);
                i += 1;
                continue;
            }
            let hashes = j - i - 1;
            out.push_str(&" ".repeat(j + 1 - i));
            i = j + 1;
            loop {
                if i >= c.len() {
                    break;
                }
                if c[i] == '"' && (0..hashes).all(|h| c.get(i + 1 + h) == Some(&'#')) {
                    out.push_str(&" ".repeat(hashes + 1));
                    i += hashes + 1;
                    break;
                }
                blank(&mut out, c[i]);
                i += 1;
            }
        } else if c[i] == '"' {
            out.push(' ');
            i += 1;
            while i < c.len() && c[i] != '"' {
                if c[i] == '\\' {
                    blank(&mut out, c[i]);
                    i += 1;
                }
                if i < c.len() {
                    blank(&mut out, c[i]);
                    i += 1;
                }
            }
            out.push(' ');
            i += 1;
        } else if c[i] == '\'' {
            // A character literal ('x', '\n', '\u{..}'), else a lifetime or a label.
            let end = if next == Some('\\') {
                (i + 3..c.len()).find(|&j| c[j] == '\'')
            } else if c.get(i + 2) == Some(&'\'') {
                Some(i + 2)
            } else {
                None
            };
            match end {
                Some(e) => {
                    out.push_str(&" ".repeat(e + 1 - i));
                    i = e + 1;
                }
                None => {
                    out.push('\'');
                    i += 1;
                }
            }
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

/// The module path of a file under `src/`: `verify/closed_loop.rs` is `[verify, closed_loop]`,
/// `verify/mod.rs` is `[verify]`.
fn module_path(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" {
        parts.push(stem.to_string());
    }
    parts
}

/// The top-level modules that the code of one file names, with the first line naming each.
/// `super::` chains are resolved against the file's module path and the inline `mod x { .. }`
/// blocks around them.
fn uses(code: &str, file_module: &[String]) -> BTreeMap<String, usize> {
    let tokens = tokenize(code);
    let mut found = BTreeMap::new();
    // Inline modules open at a brace depth; the stack holds (name, depth inside).
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut depth = 0usize;
    let mut pending_mod: Option<String> = None;
    let mut i = 0;
    while i < tokens.len() {
        let (tok, line) = (&tokens[i].0, tokens[i].1);
        match tok.as_str() {
            "{" => {
                depth += 1;
                if let Some(name) = pending_mod.take() {
                    inline.push((name, depth));
                }
            }
            "}" => {
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
                depth = depth.saturating_sub(1);
            }
            ";" => pending_mod = None,
            "mod" if tokens.get(i + 1).is_some_and(|t| is_ident(&t.0)) => {
                pending_mod = Some(tokens[i + 1].0.clone());
            }
            _ => {}
        }
        let sep = |k: usize| tokens.get(k).is_some_and(|t| t.0 == "::");
        let preceded_by_sep = i > 0 && tokens[i - 1].0 == "::";
        if !preceded_by_sep && (tok == "crate" || tok == "$crate") && sep(i + 1) {
            if let Some(m) = tokens.get(i + 2).filter(|t| is_ident(&t.0)) {
                found.entry(m.0.clone()).or_insert(line);
            }
        } else if !preceded_by_sep && tok == "super" {
            let mut here: Vec<String> = file_module.to_vec();
            here.extend(inline.iter().map(|(n, _)| n.clone()));
            let mut k = i;
            while tokens.get(k).is_some_and(|t| t.0 == "super") && sep(k + 1) {
                here.pop();
                k += 2;
            }
            if k > i && here.is_empty() {
                if let Some(m) = tokens.get(k).filter(|t| is_ident(&t.0)) {
                    found.entry(m.0.clone()).or_insert(line);
                }
            }
            i = k.max(i + 1);
            continue;
        }
        i += 1;
    }
    found
}

fn is_ident(t: &str) -> bool {
    t.chars()
        .next()
        .is_some_and(|c| c.is_alphabetic() || c == '_')
}

/// Identifiers (with `$crate`), `::` and single punctuation characters, with their line numbers.
fn tokenize(code: &str) -> Vec<(String, usize)> {
    let c: Vec<char> = code.chars().collect();
    let mut out = Vec::new();
    let (mut i, mut line) = (0, 1);
    while i < c.len() {
        if c[i] == '\n' {
            line += 1;
            i += 1;
        } else if c[i].is_whitespace() {
            i += 1;
        } else if c[i].is_alphanumeric() || c[i] == '_' || c[i] == '$' {
            let start = i;
            i += 1;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            out.push((c[start..i].iter().collect(), line));
        } else if c[i] == ':' && c.get(i + 1) == Some(&':') {
            out.push(("::".to_string(), line));
            i += 2;
        } else {
            out.push((c[i].to_string(), line));
            i += 1;
        }
    }
    out
}

/// One use of a top-level module by another: `(from, to)` with the first place it occurs.
struct Edge {
    from: String,
    to: String,
    at: String,
}

fn module_graph() -> Vec<Edge> {
    let src = src_dir();
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut edges: BTreeMap<(String, String), String> = BTreeMap::new();
    for file in files {
        let rel = file.strip_prefix(&src).unwrap().to_path_buf();
        // The crate root and the binary declare and use the modules; they are no layer.
        if rel == Path::new("lib.rs") || rel == Path::new("main.rs") {
            continue;
        }
        let module = module_path(&rel);
        let text = std::fs::read_to_string(&file).unwrap();
        for (to, line) in uses(&code_only(&text), &module) {
            if to != module[0] {
                edges
                    .entry((module[0].clone(), to))
                    .or_insert_with(|| format!("src/{}:{line}", rel.display()));
            }
        }
    }
    edges
        .into_iter()
        .map(|((from, to), at)| Edge { from, to, at })
        .collect()
}

/// The top-level modules that `src/lib.rs` declares.
fn declared_modules() -> BTreeSet<String> {
    let lib = std::fs::read_to_string(src_dir().join("lib.rs")).unwrap();
    let tokens = tokenize(&code_only(&lib));
    tokens
        .windows(3)
        .filter(|w| w[0].0 == "mod" && w[2].0 == ";")
        .map(|w| w[1].0.clone())
        .collect()
}

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

/// Edges that do not go strictly down the layer list.
fn upward(edges: &[Edge]) -> Vec<String> {
    edges
        .iter()
        .filter(|e| match (layer_of(&e.from), layer_of(&e.to)) {
            (Some(a), Some(b)) => b >= a,
            _ => true,
        })
        .map(|e| format!("{} -> {} (first at {})", e.from, e.to, e.at))
        .collect()
}

/// A cycle in the graph, if any, as the list of its modules.
fn find_cycle(edges: &[Edge]) -> Option<Vec<String>> {
    let mut adj: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for e in edges {
        adj.entry(&e.from).or_default().push(&e.to);
    }
    // Depth-first search with colours: 1 = on the stack, 2 = done.
    fn visit<'a>(
        n: &'a str,
        adj: &BTreeMap<&'a str, Vec<&'a str>>,
        colour: &mut BTreeMap<&'a str, u8>,
        stack: &mut Vec<&'a str>,
    ) -> Option<Vec<String>> {
        colour.insert(n, 1);
        stack.push(n);
        for &m in adj.get(n).map_or(&[][..], |v| &v[..]) {
            match colour.get(m) {
                Some(1) => {
                    let start = stack.iter().position(|&s| s == m).unwrap();
                    let mut cycle: Vec<String> =
                        stack[start..].iter().map(|s| s.to_string()).collect();
                    cycle.push(m.to_string());
                    return Some(cycle);
                }
                Some(_) => {}
                None => {
                    if let Some(c) = visit(m, adj, colour, stack) {
                        return Some(c);
                    }
                }
            }
        }
        stack.pop();
        colour.insert(n, 2);
        None
    }
    let mut colour = BTreeMap::new();
    for &n in adj.keys() {
        if !colour.contains_key(n) {
            if let Some(c) = visit(n, &adj, &mut colour, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

#[test]
fn every_module_of_the_crate_has_exactly_one_layer() {
    let declared = declared_modules();
    let listed: Vec<&str> = LAYERS.iter().flat_map(|l| l.iter().copied()).collect();
    let listed_set: BTreeSet<String> = listed.iter().map(|s| s.to_string()).collect();
    assert_eq!(listed.len(), listed_set.len(), "a module is listed twice");
    assert_eq!(
        declared, listed_set,
        "src/lib.rs declares these modules; LAYERS must list the same"
    );
}

#[test]
fn top_level_modules_import_only_modules_of_lower_layers() {
    let edges = module_graph();
    assert!(!edges.is_empty(), "the scan found no module uses at all");
    let bad = upward(&edges);
    assert!(
        bad.is_empty(),
        "imports that go up or sideways in the layer list:\n{}",
        bad.join("\n")
    );
}

#[test]
fn the_top_level_module_graph_has_no_cycle() {
    let edges = module_graph();
    if let Some(cycle) = find_cycle(&edges) {
        panic!("modules that import each other: {}", cycle.join(" -> "));
    }
}

#[test]
fn the_scanner_sees_code_and_not_comments_or_strings() {
    let code = code_only(
        "use crate::a::X; // crate::b\n/* crate::c /* crate::d */ */ let s = \"crate::e\";\n\
         let r = r#\"crate::f\"#; let c = '\"'; fn g<'a>(x: &'a crate::h::T) {}\n",
    );
    let found = uses(&code, &["m".to_string(), "n".to_string()]);
    let names: Vec<&str> = found.keys().map(String::as_str).collect();
    assert_eq!(names, ["a", "h"]);
    // `super` climbs out of `m::n` and of an inline module.
    let code = code_only("use super::x::Y;\nmod tests { use super::super::super::z::W; }\n");
    let found = uses(&code, &["m".to_string(), "n".to_string()]);
    assert_eq!(found.keys().map(String::as_str).collect::<Vec<_>>(), ["z"]);
    assert_eq!(found["z"], 2);
}

#[test]
fn an_upward_edge_and_a_cycle_are_found() {
    let edge = |from: &str, to: &str| Edge {
        from: from.into(),
        to: to.into(),
        at: String::new(),
    };
    let edges = [edge("verify", "policy"), edge("policy", "verify")];
    assert_eq!(upward(&edges).len(), 1);
    assert!(upward(&edges)[0].starts_with("policy -> verify"));
    let cycle = find_cycle(&edges).unwrap();
    assert_eq!(cycle.first(), cycle.last());
    assert!(find_cycle(&edges[..1]).is_none());
}
