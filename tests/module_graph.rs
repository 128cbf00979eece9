//! The crate's import graph has no cycle, between files nor between the top-level
//! modules that are its layers: no file of `src/` names a path into a file that names a
//! path back into it, and no top-level module (`agents`, `run_folder`, `experiments`, ...)
//! has a file that names a path into another whose files name a path back. An edge
//! `A -> B` is any `crate::`, `super::` or `self::` path in `A` (test modules excluded)
//! that resolves into `B`'s module, or a relative `use child::...` of a module file; the
//! parent-child relation alone is no edge.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

type Module = Vec<String>;

/// Every module file of `src/`, by module path (`agents/run/trainer.rs` is
/// `["agents", "run", "trainer"]`, `agents/mod.rs` is `["agents"]`, `lib.rs` is `[]`).
fn modules(root: &Path) -> BTreeMap<Module, PathBuf> {
    fn walk(dir: &Path, root: &Path, out: &mut BTreeMap<Module, PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, root, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(root).unwrap().with_extension("");
                let mut parts: Module = rel
                    .iter()
                    .map(|p| p.to_string_lossy().into_owned())
                    .collect();
                if matches!(
                    parts.last().map(String::as_str),
                    Some("mod" | "lib" | "main")
                ) {
                    parts.pop();
                }
                if rel != Path::new("main") {
                    out.insert(parts, path);
                }
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(root, root, &mut out);
    out
}

/// The source without comments and without its `#[cfg(test)] mod tests`.
fn code(text: &str) -> String {
    let body = text
        .split("#[cfg(test)]\nmod tests")
        .next()
        .unwrap_or_default();
    body.lines()
        .map(|l| match l.find("//") {
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The longest module prefix of `path` (segments after `crate`, `super` or `self`) that
/// is a file.
fn resolve(current: &Module, path: &[&str], files: &BTreeMap<Module, PathBuf>) -> Option<Module> {
    let mut base: Module;
    let mut rest = path;
    match *rest.first()? {
        "crate" => {
            base = Vec::new();
            rest = &rest[1..];
        }
        "self" => {
            base = current.clone();
            rest = &rest[1..];
        }
        "super" => {
            base = current.clone();
            while rest.first() == Some(&"super") {
                base.pop();
                rest = &rest[1..];
            }
        }
        _ => return None,
    }
    let mut best = None;
    for seg in std::iter::once(None).chain(rest.iter().map(Some)) {
        if let Some(s) = seg {
            base.push(s.to_string());
        }
        if files.contains_key(&base) {
            best = Some(base.clone());
        }
    }
    best
}

/// The paths a file names: `a::b::c` chains starting at `crate`, `super` or `self`, the
/// first item of each `{...}` group after such a prefix, and `use child::` of a module.
fn named_paths(src: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let chars: Vec<char> = src.chars().collect();
    let ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
    let mut i = 0;
    while i < chars.len() {
        if ident(chars[i]) && (i == 0 || !ident(chars[i - 1]) && chars[i - 1] != ':') {
            let mut segs: Vec<String> = Vec::new();
            let mut j = i;
            loop {
                let start = j;
                while j < chars.len() && ident(chars[j]) {
                    j += 1;
                }
                segs.push(chars[start..j].iter().collect());
                if j + 2 < chars.len() && chars[j] == ':' && chars[j + 1] == ':' {
                    j += 2;
                    if chars[j] == '{' {
                        // The first segment of every item of the group.
                        let end = (j..chars.len()).find(|&k| chars[k] == '}').unwrap_or(j);
                        let group: String = chars[j + 1..end].iter().collect();
                        for item in group.split(',') {
                            let first = item.trim().split("::").next().unwrap_or("");
                            let first = first.split_whitespace().next().unwrap_or("");
                            if !first.is_empty() && first != "self" {
                                let mut p = segs.clone();
                                p.push(first.to_string());
                                out.push(p);
                            }
                        }
                        j = end;
                        break;
                    }
                    if !ident(chars[j]) {
                        break;
                    }
                } else {
                    break;
                }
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

fn graph(root: &Path) -> BTreeMap<Module, BTreeSet<Module>> {
    let files = modules(root);
    let mut edges: BTreeMap<Module, BTreeSet<Module>> = BTreeMap::new();
    for (module, path) in &files {
        let src = code(&std::fs::read_to_string(path).unwrap());
        for p in named_paths(&src) {
            let mut p: Vec<&str> = p.iter().map(String::as_str).collect();
            if !matches!(p[0], "crate" | "super" | "self") {
                // A relative path counts where it starts at a child module (`use child::x`).
                let mut child = module.clone();
                child.push(p[0].to_string());
                if !files.contains_key(&child) {
                    continue;
                }
                p.insert(0, "self");
            }
            if let Some(target) = resolve(module, &p, &files) {
                if &target != module {
                    edges.entry(module.clone()).or_default().insert(target);
                }
            }
        }
    }
    edges
}

/// The cycles of `edges`, each as the modules of one strongly connected component.
fn cycles(edges: &BTreeMap<Module, BTreeSet<Module>>) -> Vec<Vec<Module>> {
    // Kosaraju: finishing order on the graph, then components on the reversed graph.
    let nodes: BTreeSet<&Module> = edges
        .iter()
        .flat_map(|(a, bs)| std::iter::once(a).chain(bs))
        .collect();
    let mut seen = BTreeSet::new();
    let mut order = Vec::new();
    fn visit<'a>(
        v: &'a Module,
        edges: &'a BTreeMap<Module, BTreeSet<Module>>,
        seen: &mut BTreeSet<&'a Module>,
        order: &mut Vec<&'a Module>,
    ) {
        if !seen.insert(v) {
            return;
        }
        for w in edges.get(v).into_iter().flatten() {
            visit(w, edges, seen, order);
        }
        order.push(v);
    }
    for v in &nodes {
        visit(v, edges, &mut seen, &mut order);
    }
    let mut reversed: BTreeMap<Module, BTreeSet<Module>> = BTreeMap::new();
    for (a, bs) in edges {
        for b in bs {
            reversed.entry(b.clone()).or_default().insert(a.clone());
        }
    }
    let mut assigned = BTreeSet::new();
    let mut out = Vec::new();
    for v in order.into_iter().rev() {
        let mut component = Vec::new();
        let mut stack = vec![v.clone()];
        while let Some(x) = stack.pop() {
            if !assigned.insert(x.clone()) {
                continue;
            }
            for w in reversed.get(&x).into_iter().flatten() {
                stack.push(w.clone());
            }
            component.push(x);
        }
        if component.len() > 1 {
            out.push(component);
        }
    }
    out
}

/// The file graph seen from the crate root: an edge between two top-level modules
/// wherever a file of one names a path into the other. The crate root itself, which
/// declares every module, is left out.
fn top_level(edges: &BTreeMap<Module, BTreeSet<Module>>) -> BTreeMap<Module, BTreeSet<Module>> {
    let mut out: BTreeMap<Module, BTreeSet<Module>> = BTreeMap::new();
    for (a, bs) in edges {
        for b in bs {
            if let (Some(ta), Some(tb)) = (a.first(), b.first()) {
                if ta != tb {
                    out.entry(vec![ta.clone()])
                        .or_default()
                        .insert(vec![tb.clone()]);
                }
            }
        }
    }
    out
}

/// Each cycle as `a <-> b <-> ...`, the crate root as `lib`.
fn describe(found: &[Vec<Module>]) -> Vec<String> {
    found
        .iter()
        .map(|c| {
            c.iter()
                .map(|m| {
                    if m.is_empty() {
                        "lib".into()
                    } else {
                        m.join("/")
                    }
                })
                .collect::<Vec<_>>()
                .join(" <-> ")
        })
        .collect()
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn no_file_imports_a_file_that_imports_it_back() {
    let names = describe(&cycles(&graph(&src())));
    assert!(names.is_empty(), "import cycles: {names:#?}");
}

#[test]
fn no_top_level_module_imports_one_that_imports_it_back() {
    let names = describe(&cycles(&top_level(&graph(&src()))));
    assert!(
        names.is_empty(),
        "cycles between top-level modules: {names:#?}"
    );
}

#[test]
fn the_checker_finds_a_cycle_between_top_level_modules_that_no_file_closes() {
    // `a/x.rs` names `b`, `b/y.rs` names `a`'s own file: no file imports one that imports
    // it back, but the two layers do.
    let root = std::env::temp_dir().join(format!("opac-module-layers-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(root.join("a")).unwrap();
    std::fs::create_dir_all(root.join("b")).unwrap();
    std::fs::write(root.join("lib.rs"), "pub mod a;\npub mod b;\npub mod c;\n").unwrap();
    std::fs::write(root.join("a/mod.rs"), "pub mod x;\npub struct A;\n").unwrap();
    std::fs::write(root.join("a/x.rs"), "use crate::b::y::Y;\n").unwrap();
    std::fs::write(root.join("b/mod.rs"), "pub mod y;\n").unwrap();
    std::fs::write(root.join("b/y.rs"), "use crate::a::A;\npub struct Y;\n").unwrap();
    std::fs::write(root.join("c.rs"), "use crate::a::A;\n").unwrap();
    let files = graph(&root);
    let layers = cycles(&top_level(&files));
    let file_cycles = cycles(&files);
    std::fs::remove_dir_all(&root).unwrap();
    assert!(file_cycles.is_empty(), "{file_cycles:?}");
    assert_eq!(describe(&layers).len(), 1, "{layers:?}");
    let mut c = layers[0].clone();
    c.sort();
    assert_eq!(c, vec![vec!["a".to_string()], vec!["b".to_string()]]);
}

#[test]
fn the_checker_finds_a_cycle_between_two_siblings() {
    // Two files of a scratch crate that import each other, and a third outside the cycle.
    let root = std::env::temp_dir().join(format!("opac-module-graph-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(root.join("a")).unwrap();
    std::fs::write(root.join("lib.rs"), "pub mod a;\npub mod c;\n").unwrap();
    std::fs::write(root.join("a/mod.rs"), "pub mod x;\npub mod y;\n").unwrap();
    std::fs::write(root.join("a/x.rs"), "use super::y::Y;\npub struct X;\n").unwrap();
    std::fs::write(
        root.join("a/y.rs"),
        "use crate::a::{x::X, self};\npub struct Y;\n",
    )
    .unwrap();
    std::fs::write(root.join("c.rs"), "use crate::a::x::X;\n").unwrap();
    let found = cycles(&graph(&root));
    std::fs::remove_dir_all(&root).unwrap();
    assert_eq!(found.len(), 1, "{found:?}");
    let mut c = found[0].clone();
    c.sort();
    assert_eq!(
        c,
        vec![
            vec!["a".to_string(), "x".to_string()],
            vec!["a".to_string(), "y".to_string()]
        ]
    );
}
