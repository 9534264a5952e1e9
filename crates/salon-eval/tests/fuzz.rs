//! The fuzzer: it finds a planted panic and saves its input, its seeds from the real data are
//! what they claim to be, and every crash it ever found stays fixed.

use salon_eval::fuzz::{fuzz, target, Target, TARGETS};
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn data() -> Option<PathBuf> {
    let dir = repo().join("../shared/data/real");
    if !dir.exists() {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI: {} is missing", dir.display());
        eprintln!("NOTICE: {} is absent; skipping", dir.display());
        return None;
    }
    Some(dir)
}

#[test]
fn a_planted_panic_is_found_saved_and_reported() {
    // Panics when the input starts with `BOOM`; the seed is two bytes away, and the outcome
    // (how much of `BOOM` the input starts with) is the feedback that leads there.
    let target = Target::new("planted", vec![b"BOAA and more".to_vec()], |b| {
        if b.starts_with(b"BOOM") {
            panic!("planted");
        }
        let matched = b.iter().zip(b"BOOM").take_while(|(x, y)| x == y).count();
        format!("ok {matched}")
    });
    let out = std::env::temp_dir().join(format!("salon-fuzz-planted-{}", std::process::id()));
    let report = fuzz(&target, 200_000, 3, &out).unwrap();
    assert_eq!(report.crashes.len(), 1, "{report:?}");
    let (message, path) = &report.crashes[0];
    assert!(message.contains("planted"), "{message}");
    let saved = std::fs::read(path).unwrap();
    assert!(saved.starts_with(b"BOOM"), "{saved:?}");
    assert!(target.execute(&saved).is_err());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn the_seeds_from_the_real_data_parse() {
    let Some(data) = data() else { return };
    for name in TARGETS {
        let t = target(name, &data).unwrap();
        assert!(!t.seeds.is_empty(), "{name}");
        let outcomes: Vec<String> = t.seeds.iter().map(|s| t.execute(s).unwrap()).collect();
        // Each target's seeds include whole, valid inputs that decode.
        let good = outcomes.iter().filter(|o| o.starts_with("ok") || o.starts_with("decoded")).count();
        assert!(good > 0, "{name}: {outcomes:?}");
        if name == "bag" || name == "mcap" {
            // The small rewritten files hold three messages per topic, all decodable, no error.
            assert!(outcomes.iter().any(|o| o.starts_with("decoded 8 failed [] stop ")), "{name}: {outcomes:?}");
        }
    }
}

#[test]
fn every_crash_found_stays_fixed() {
    let Some(data) = data() else { return };
    let dir = repo().join("crates/salon-eval/tests/fuzz_crashes");
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "bin") {
            continue;
        }
        let name = path.file_name().unwrap().to_string_lossy().split('-').next().unwrap().to_string();
        let t = target(&name, &data).unwrap();
        let input = std::fs::read(&path).unwrap();
        t.execute(&input).unwrap_or_else(|panic| panic!("{}: {panic}", path.display()));
    }
}
