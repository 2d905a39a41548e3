//! No module circles: within each crate, no top-level module reaches itself through the
//! `crate::` imports of its non-test code. The circles still to be taken apart are listed
//! by name; a new one fails, and so does a listed one that is gone (strike it off).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Circles that remain, each as its modules sorted, per crate source folder.
const KNOWN: &[(&str, &[&str])] = &[
    ("crates/medirl-core/src", &["cpu", "nn"]),
    ("crates/medirl-core/src", &["cpu", "train"]),
    ("crates/medirl-core/src", &["cpu", "nn", "train"]),
    ("crates/medirl-gpu/src", &["backend", "mdp"]),
    ("crates/medirl-gpu/src", &["backend", "nn"]),
    ("crates/medirl-gpu/src", &["backend", "mdp", "nn"]),
];

const CRATES: &[&str] = &[
    "crates/medirl-data/src",
    "crates/medirl-sim/src",
    "crates/medirl-core/src",
    "crates/medirl-gpu/src",
    "crates/medirl",
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Top-level module → the top-level modules its non-test code names through `crate::`.
fn edges(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in files {
        let relative = file.strip_prefix(src).unwrap();
        let top = relative
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_string();
        if top == "lib" || top == "main" {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap();
        // Unit tests sit at the end of their file; test code may reach anywhere.
        let code = text.split("#[cfg(test)]").next().unwrap();
        let targets = edges.entry(top.clone()).or_default();
        for line in code.lines() {
            let line = line.split("//").next().unwrap();
            for (i, _) in line.match_indices("crate::") {
                let name: String = line[i + "crate::".len()..]
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                let before = line[..i].chars().last();
                let whole_word = before.is_none_or(|c| !(c.is_alphanumeric() || c == '_'));
                if whole_word && !name.is_empty() && name != top {
                    targets.insert(name);
                }
            }
        }
    }
    edges
}

/// Every circle, as its set of modules.
fn circles(edges: &BTreeMap<String, BTreeSet<String>>) -> BTreeSet<Vec<String>> {
    fn walk(
        edges: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        found: &mut BTreeSet<Vec<String>>,
    ) {
        let last = path.last().unwrap().clone();
        for next in edges.get(&last).into_iter().flatten() {
            if let Some(i) = path.iter().position(|m| m == next) {
                let mut circle: Vec<String> = path[i..].to_vec();
                circle.sort();
                circle.dedup();
                found.insert(circle);
            } else if path.len() < 8 {
                path.push(next.clone());
                walk(edges, path, found);
                path.pop();
            }
        }
    }
    let mut found = BTreeSet::new();
    for start in edges.keys() {
        walk(edges, &mut vec![start.clone()], &mut found);
    }
    found
}

#[test]
fn no_new_module_circles() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut unexpected = Vec::new();
    let mut gone = Vec::new();
    for src in CRATES {
        let found = circles(&edges(&root.join(src)));
        let known: BTreeSet<Vec<String>> = KNOWN
            .iter()
            .filter(|(s, _)| s == src)
            .map(|(_, c)| c.iter().map(|m| m.to_string()).collect())
            .collect();
        unexpected.extend(found.difference(&known).map(|c| format!("{src}: {c:?}")));
        gone.extend(known.difference(&found).map(|c| format!("{src}: {c:?}")));
    }
    assert!(
        unexpected.is_empty(),
        "module circles (a top-level module reaching itself through crate:: imports): {unexpected:?}"
    );
    assert!(
        gone.is_empty(),
        "these listed circles are gone; strike them off KNOWN: {gone:?}"
    );
}

#[test]
fn the_checker_finds_a_circle() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("lib.rs"),
        "pub mod a; pub mod b; pub mod c;",
    )
    .unwrap();
    std::fs::write(dir.path().join("a.rs"), "use crate::b::X;").unwrap();
    std::fs::create_dir(dir.path().join("b")).unwrap();
    std::fs::write(dir.path().join("b/mod.rs"), "pub mod inner;").unwrap();
    std::fs::write(
        dir.path().join("b/inner.rs"),
        "use crate::a::Y; // crate::c",
    )
    .unwrap();
    std::fs::write(
        dir.path().join("c.rs"),
        "use crate::a::Z;\n#[cfg(test)]\nmod t { use crate::c::W; }",
    )
    .unwrap();
    let found = circles(&edges(dir.path()));
    let want: BTreeSet<Vec<String>> = [vec!["a".to_string(), "b".to_string()]].into();
    assert_eq!(found, want);
}
