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

/// The command stays a shell: past this many lines, code that a test or a binding could reuse
/// is living in the binary (docs/design.md, floor 5).
const CLI_MAX_LINES: usize = 1500;

#[test]
fn the_command_line_stays_under_its_line_budget() {
    let mut files = vec![];
    sources(&repo().join("crates/salon-cli/src"), &mut files);
    let lines: usize = files.iter().map(|f| std::fs::read_to_string(f).unwrap().lines().count()).sum();
    assert!(
        lines < CLI_MAX_LINES,
        "crates/salon-cli/src holds {lines} lines, the budget {CLI_MAX_LINES}: move code to a library"
    );
}

/// Every name defined in the workspace's sources (functions, types, traits, macros, constants,
/// modules, enum variants), for checking what the docs name.
fn defined_names() -> std::collections::BTreeSet<String> {
    let mut files = vec![];
    for (_, dir) in crates() {
        sources(&dir.join("src"), &mut files);
    }
    let mut names = std::collections::BTreeSet::new();
    let keywords = ["fn", "struct", "enum", "trait", "type", "const", "mod", "macro_rules!"];
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let words: Vec<&str> =
            text.split(|c: char| !(c.is_alphanumeric() || c == '_' || c == '!')).filter(|w| !w.is_empty()).collect();
        for pair in words.windows(2) {
            if keywords.contains(&pair[0]) {
                names.insert(pair[1].trim_end_matches('!').to_string());
            }
        }
        // Enum variants and struct fields: `Name,` `Name {` `Name(` at the start of a line.
        for line in text.lines() {
            let t = line.trim_start().trim_start_matches("pub ");
            let word: String = t.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
            if !word.is_empty() && t[word.len()..].starts_with([',', ' ', '(', ':']) {
                names.insert(word);
            }
        }
    }
    names
}

#[test]
fn the_design_notes_change_table_names_only_what_exists() {
    let doc = std::fs::read_to_string(repo().join("docs/design.md")).unwrap();
    let start = doc.find("## Where to make a change").expect("docs/design.md has its change table");
    let end = start + doc[start..].find("\n## ").unwrap_or(doc.len() - start);
    let names = defined_names();
    let mut checked = 0;
    for row in doc[start..end].lines().filter(|l| l.starts_with("| a ")) {
        for token in row.split('`').skip(1).step_by(2) {
            if token.starts_with("crates/") || token.starts_with("profiles/") {
                // A path; `<name>` stands for the new file, whose folder must exist.
                let path = match token.find('<') {
                    Some(at) => repo().join(&token[..at]),
                    None => repo().join(token),
                };
                assert!(path.exists(), "docs/design.md names {token}, which does not exist");
                checked += 1;
            } else if token.chars().all(|c| c.is_alphanumeric() || c == '_' || c == ':' || c == '!')
                && token.chars().next().is_some_and(|c| c.is_ascii_uppercase() || c.is_ascii_lowercase())
            {
                // A symbol, or `Type::member`: each part defined somewhere.
                for part in token.trim_end_matches('!').split("::") {
                    assert!(names.contains(part), "docs/design.md names `{token}`: no `{part}` is defined");
                }
                checked += 1;
            }
        }
    }
    assert!(checked >= 30, "only {checked} names checked: has the table's form changed?");
}
