//! No file of a crate imports another file of the same crate in a circle.
//!
//! Every workspace crate's `src/` is read as a module tree (`lib.rs`, else `main.rs`, the root,
//! `a.rs` or `a/mod.rs` the module `a`, `a/b.rs` the module `a::b`). A file *uses* a module
//! when its code (comments and string literals stripped; `mod` declarations are not uses)
//! names a path into it: `crate::a::…`, `super::…`, `self::…`, or a child module by name.
//! The test fails on any strongly connected set of more than one file, naming them.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The code of a Rust file without comments, string or char literals.
fn code_of(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'/' if b.get(i + 1) == Some(&b'/') => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'/' if b.get(i + 1) == Some(&b'*') => {
                i += 2;
                while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                    i += 1;
                }
                i += 2;
            }
            b'r' if matches!(b.get(i + 1), Some(b'"' | b'#'))
                && !out.ends_with(|c: char| c.is_alphanumeric() || c == '_') =>
            {
                // A raw string: r"…", r#"…"#.
                let mut j = i + 1;
                let mut hashes = 0;
                while b.get(j) == Some(&b'#') {
                    hashes += 1;
                    j += 1;
                }
                if b.get(j) != Some(&b'"') {
                    out.push('r');
                    i += 1;
                    continue;
                }
                j += 1;
                loop {
                    if j >= b.len() {
                        break;
                    }
                    if b[j] == b'"'
                        && b[j + 1..]
                            .iter()
                            .take(hashes)
                            .filter(|&&c| c == b'#')
                            .count()
                            == hashes
                    {
                        j += 1 + hashes;
                        break;
                    }
                    j += 1;
                }
                out.push_str("\"\"");
                i = j;
            }
            b'"' => {
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    if b[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
                i += 1;
                out.push_str("\"\"");
            }
            b'\'' if b.get(i + 2) == Some(&b'\'') || (b.get(i + 1) == Some(&b'\\')) => {
                // A char literal ('x', '\n', '\''); lifetimes ('a) are left alone.
                let mut j = i + 1;
                if b[j] == b'\\' {
                    j += 1;
                }
                j += 1;
                while j < b.len() && b[j] != b'\'' {
                    j += 1;
                }
                i = j + 1;
                out.push_str("' '");
            }
            _ => {
                let ch = text[i..].chars().next().expect("a char");
                out.push(ch);
                i += ch.len_utf8();
            }
        }
    }
    out
}

/// The crate's modules: path (`a::b`) → file.
fn modules(src: &Path) -> BTreeMap<String, PathBuf> {
    fn walk(dir: &Path, prefix: &str, out: &mut BTreeMap<String, PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            let name = p
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("")
                .to_owned();
            let join = |n: &str| {
                if prefix.is_empty() {
                    n.to_owned()
                } else {
                    format!("{prefix}::{n}")
                }
            };
            if p.is_dir() {
                if name != "bin" {
                    walk(&p, &join(&name), out);
                }
            } else if p.extension().is_some_and(|x| x == "rs") {
                match name.as_str() {
                    // A crate with a library and a binary: `main.rs` is a crate of its own
                    // (it sees the library as an external crate), so the library is read.
                    "main" if prefix.is_empty() && dir.join("lib.rs").is_file() => {}
                    "lib" | "main" if prefix.is_empty() => {
                        out.insert(String::new(), p);
                    }
                    "mod" => {
                        out.insert(prefix.to_owned(), p);
                    }
                    _ => {
                        out.insert(join(&name), p);
                    }
                }
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(src, "", &mut out);
    out
}

/// The paths named in `code`: each `a::b::c` run of identifiers.
fn paths(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let chars: Vec<char> = code.chars().collect();
    let mut i = 0;
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    while i < chars.len() {
        if ident(chars[i]) && (i == 0 || !(ident(chars[i - 1]) || chars[i - 1] == ':')) {
            let mut segs = Vec::new();
            let mut j = i;
            loop {
                let start = j;
                while j < chars.len() && ident(chars[j]) {
                    j += 1;
                }
                segs.push(chars[start..j].iter().collect::<String>());
                // `::` then another identifier, or `::{` (a use list: its items are read
                // as paths relative to this prefix below).
                if j + 2 < chars.len() && chars[j] == ':' && chars[j + 1] == ':' {
                    if ident(chars[j + 2]) {
                        j += 2;
                        continue;
                    }
                    if chars[j + 2] == '{' {
                        // Each item of the list, as prefix::item.
                        let mut k = j + 3;
                        let mut depth = 1;
                        let mut item = String::new();
                        while k < chars.len() && depth > 0 {
                            match chars[k] {
                                '{' => depth += 1,
                                '}' => depth -= 1,
                                _ => {}
                            }
                            if depth == 1 && (chars[k] == ',' || chars[k] == '}') || depth == 0 {
                                let first = item.trim().split("::").next().unwrap_or("").to_owned();
                                if !first.is_empty() && first.chars().all(ident) {
                                    let mut p = segs.clone();
                                    p.push(first);
                                    out.push(p);
                                }
                                item.clear();
                            } else if depth == 1 {
                                item.push(chars[k]);
                            }
                            k += 1;
                        }
                    }
                }
                break;
            }
            if segs.len() > 1 {
                out.push(segs);
            }
            i = j.max(i + 1);
        } else {
            i += 1;
        }
    }
    out
}

/// The module a path from `from` names, if it is one of `known` (the longest match).
fn resolve(from: &str, path: &[String], known: &BTreeSet<String>) -> Option<String> {
    let parent = |m: &str| {
        m.rsplit_once("::")
            .map_or(String::new(), |(p, _)| p.to_owned())
    };
    let (mut base, rest) = match path[0].as_str() {
        "crate" => (String::new(), &path[1..]),
        "super" => (parent(from), &path[1..]),
        "self" => (from.to_owned(), &path[1..]),
        _ => (from.to_owned(), path),
    };
    let mut rest = rest;
    while rest.first().is_some_and(|s| s == "super") {
        base = parent(&base);
        rest = &rest[1..];
    }
    let relative_child = !matches!(path[0].as_str(), "crate" | "super" | "self");
    let mut found = None;
    let mut cur = base.clone();
    for seg in rest {
        let next = if cur.is_empty() {
            seg.clone()
        } else {
            format!("{cur}::{seg}")
        };
        if known.contains(&next) {
            found = Some(next.clone());
            cur = next;
        } else {
            break;
        }
    }
    if relative_child && found.is_none() {
        return None;
    }
    Some(found.unwrap_or(base))
}

/// The strongly connected sets of more than one module (Tarjan).
fn cycles(edges: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    struct T<'a> {
        edges: &'a BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on: BTreeSet<&'a str>,
        next: usize,
        out: Vec<Vec<String>>,
    }
    fn visit<'a>(t: &mut T<'a>, v: &'a str) {
        t.index.insert(v, t.next);
        t.low.insert(v, t.next);
        t.next += 1;
        t.stack.push(v);
        t.on.insert(v);
        if let Some(ws) = t.edges.get(v) {
            for w in ws {
                let w = w.as_str();
                if !t.index.contains_key(w) {
                    visit(t, w);
                    let lw = t.low[w];
                    let lv = t.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(lw);
                } else if t.on.contains(w) {
                    let iw = t.index[w];
                    let lv = t.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(iw);
                }
            }
        }
        if t.low[v] == t.index[v] {
            let mut set = Vec::new();
            while let Some(w) = t.stack.pop() {
                t.on.remove(w);
                set.push(w.to_owned());
                if w == v {
                    break;
                }
            }
            if set.len() > 1 {
                set.sort();
                t.out.push(set);
            }
        }
    }
    let mut t = T {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in edges.keys() {
        if !t.index.contains_key(v.as_str()) {
            visit(&mut t, v);
        }
    }
    t.out
}

/// Each module's uses of the crate's other modules.
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mods = modules(src);
    let known: BTreeSet<String> = mods.keys().cloned().collect();
    let mut edges = BTreeMap::new();
    for (m, file) in &mods {
        let code = code_of(&std::fs::read_to_string(file).expect("a readable source file"));
        let mut uses = BTreeSet::new();
        for p in paths(&code) {
            if let Some(target) = resolve(m, &p, &known)
                && &target != m
            {
                uses.insert(target);
            }
        }
        edges.insert(m.clone(), uses);
    }
    edges
}

fn workspace_crates() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root");
    let mut out: Vec<PathBuf> = std::fs::read_dir(root)
        .expect("the workspace root")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("Cargo.toml").is_file() && p.join("src").is_dir())
        .collect();
    out.sort();
    out
}

#[test]
fn no_file_of_a_crate_imports_another_file_of_the_same_crate_in_a_circle() {
    let crates = workspace_crates();
    assert!(crates.len() >= 15, "found only {crates:?}");
    let mut found = Vec::new();
    let mut modules_seen = 0;
    for c in &crates {
        let graph = module_graph(&c.join("src"));
        modules_seen += graph.len();
        for set in cycles(&graph) {
            let uses: Vec<String> = set
                .iter()
                .map(|m| {
                    let inside: Vec<&str> = graph[m]
                        .iter()
                        .filter(|t| set.contains(t))
                        .map(String::as_str)
                        .collect();
                    format!("{m:?} uses {inside:?}")
                })
                .collect();
            found.push(format!("{}: {}", c.display(), uses.join("; ")));
        }
    }
    assert!(modules_seen > 100, "read only {modules_seen} modules");
    assert!(
        found.is_empty(),
        "modules that import each other:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_checker_finds_a_planted_circle_and_ignores_comments_and_strings() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    std::fs::create_dir(src.join("m")).unwrap();
    std::fs::write(src.join("lib.rs"), "pub mod a;\npub mod b;\npub mod m;\n").unwrap();
    std::fs::write(src.join("a.rs"), "use crate::b::B;\npub struct A;\n").unwrap();
    std::fs::write(
        src.join("b.rs"),
        "//! See [`crate::a::A`].\npub struct B;\nconst S: &str = \"crate::a::A\";\n",
    )
    .unwrap();
    std::fs::write(
        src.join("m/mod.rs"),
        "pub mod c;\nfn f() -> c::C { c::C }\n",
    )
    .unwrap();
    std::fs::write(src.join("m/c.rs"), "use super::{f, X};\npub struct C;\n").unwrap();
    let g = module_graph(src);
    assert_eq!(g["a"], BTreeSet::from(["b".to_owned()]));
    assert!(g["b"].is_empty(), "{:?}", g["b"]);
    assert_eq!(cycles(&g), vec![vec!["m".to_owned(), "m::c".to_owned()]]);
    // The doc link and the string made no edge; a real use back from b makes the circle.
    std::fs::write(src.join("b.rs"), "pub struct B(crate::a::A);\n").unwrap();
    let g = module_graph(src);
    assert_eq!(cycles(&g).len(), 2, "{g:?}");
}
