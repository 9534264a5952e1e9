//! The workspace's habits, checked: no crate depends on one on its own floor or above in
//! `docs/design.md`'s layering, every crate is on a floor, and every crate without `unsafe`
//! forbids it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `crate name → floor` from the ```layers block of docs/design.md (`N: crate crate …`).
fn floors() -> BTreeMap<String, usize> {
    let doc = std::fs::read_to_string(repo().join("docs/design.md")).unwrap();
    let start = doc.find("```layers\n").expect("docs/design.md has a ```layers block") + 10;
    let end = start + doc[start..].find("```").unwrap();
    let mut floors = BTreeMap::new();
    for line in doc[start..end].lines().filter(|l| !l.trim().is_empty()) {
        let (floor, crates) = line.split_once(':').unwrap_or_else(|| panic!("`{line}` is not `N: crates`"));
        let floor: usize = floor.trim().parse().unwrap();
        for name in crates.split_whitespace() {
            assert!(floors.insert(name.to_string(), floor).is_none(), "{name} is on two floors");
        }
    }
    floors
}

/// The workspace's crates: (name, folder).
fn crates() -> Vec<(String, PathBuf)> {
    let manifest: toml::Value = toml::from_str(&std::fs::read_to_string(repo().join("Cargo.toml")).unwrap()).unwrap();
    manifest["workspace"]["members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            let dir = repo().join(m.as_str().unwrap());
            let own: toml::Value = toml::from_str(&std::fs::read_to_string(dir.join("Cargo.toml")).unwrap()).unwrap();
            (own["package"]["name"].as_str().unwrap().to_string(), dir)
        })
        .collect()
}

#[test]
fn no_crate_depends_on_its_own_floor_or_one_above() {
    let floors = floors();
    let crates = crates();
    assert!(crates.len() >= 8, "{crates:?}");
    for (name, dir) in &crates {
        let floor = *floors.get(name).unwrap_or_else(|| panic!("{name} is on no floor of docs/design.md"));
        let own: toml::Value = toml::from_str(&std::fs::read_to_string(dir.join("Cargo.toml")).unwrap()).unwrap();
        // Normal dependencies only: tests may reach sideways for fixtures.
        let Some(deps) = own.get("dependencies").and_then(|d| d.as_table()) else { continue };
        for dep in deps.keys().filter(|d| floors.contains_key(d.as_str())) {
            assert!(
                floors[dep] < floor,
                "{name} (floor {floor}) depends on {dep} (floor {}): an arrow up or sideways",
                floors[dep]
            );
        }
    }
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn every_crate_without_unsafe_forbids_it() {
    for (name, dir) in crates() {
        let mut files = vec![];
        sources(&dir.join("src"), &mut files);
        let has_unsafe = files.iter().any(|f| {
            std::fs::read_to_string(f).unwrap().lines().any(|l| {
                let code = l.split("//").next().unwrap_or("");
                code.contains("unsafe ") || code.contains("unsafe{")
            })
        });
        let root = ["src/lib.rs", "src/main.rs"].iter().map(|r| dir.join(r)).find(|p| p.exists()).unwrap();
        let text = std::fs::read_to_string(&root).unwrap();
        if has_unsafe {
            assert!(text.contains("#![deny(unsafe_code)]"), "{name} has unsafe code: deny it everywhere else");
        } else {
            assert!(text.contains("#![forbid(unsafe_code)]"), "{name} has no unsafe code: forbid it in {root:?}");
        }
    }
}
