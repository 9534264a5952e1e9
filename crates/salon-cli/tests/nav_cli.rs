//! The closed loop through the `salon` binary: the demo's pictures and determinism, the
//! benchmark tables, the other robots, and refusals of bad arguments.

mod common;
use common::{salon, temp};
use std::path::Path;

fn ok(args: &[&str]) -> String {
    let out = salon(args);
    assert!(out.status.success(), "salon {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// `(method, lap) → (interventions, undesirable, speed, roughness)` from `laps.csv`.
fn laps(dir: &Path) -> Vec<(String, usize, usize, usize, f64, f64)> {
    let text = std::fs::read_to_string(dir.join("laps.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[1].to_string(),
                f[2].parse().unwrap(),
                f[3].parse().unwrap(),
                f[4].parse().unwrap(),
                f[5].parse().unwrap(),
                f[6].parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn the_demo_tells_its_story_and_gives_the_same_maps_twice() {
    let (a, b) = (temp("demo-a"), temp("demo-b"));
    for dir in [&a, &b] {
        ok(&["demo", "--laps", "1", "--max-seconds", "12", "--out", dir.to_str().unwrap()]);
    }
    for f in [
        "camera_005s.png",
        "costmap_005s.png",
        "speedmap_010s.png",
        "cost_at_2.0mps.png",
        "cost_at_8.0mps.png",
        "path.png",
        "laps.md",
        "summary.md",
    ] {
        assert!(a.join(f).is_file(), "the demo did not write {f}");
    }
    let summary = std::fs::read_to_string(a.join("summary.md")).unwrap();
    assert!(summary.contains("--max-seconds 12"), "{summary}");
    // Same seed and configuration: the same maps, bit for bit (the PNGs encode the values).
    for f in ["costmap_010s.png", "speedmap_010s.png", "cost_at_6.0mps.png"] {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f} differs between runs");
    }
    // The costmap at a higher speed is a different map (the cost GP depends on speed).
    assert_ne!(
        std::fs::read(a.join("cost_at_2.0mps.png")).unwrap(),
        std::fs::read(a.join("cost_at_8.0mps.png")).unwrap()
    );
}

#[test]
fn the_oracle_drives_smoother_than_the_semantic_baseline() {
    let dir = temp("nav-oracle");
    let text = ok(&[
        "bench",
        "nav",
        "--methods",
        "oracle,semantic",
        "--seeds",
        "1",
        "--laps",
        "1",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(text.contains("| oracle | avg roughness |"), "{text}");
    let rows = laps(&dir);
    let lap = |m: &str| {
        rows.iter().find(|r| r.0 == m && r.1 == 1).unwrap_or_else(|| panic!("{m} did not finish lap 1")).clone()
    };
    let (oracle, semantic) = (lap("oracle"), lap("semantic"));
    // The oracle plans on the true roughness: below the tolerated 0.3, and below the baseline's.
    assert!(oracle.5 < 0.3 && oracle.5 < semantic.5, "oracle {} vs semantic {}", oracle.5, semantic.5);
    assert!(oracle.4 > 1.0, "the oracle crawled at {} m/s", oracle.4);
    assert!(dir.join("path_seed1_oracle.png").is_file() && dir.join("table.md").is_file());
}

#[test]
fn the_balanced_buffer_keeps_more_diverse_experience_than_fifo() {
    let text = ok(&["bench", "buffer", "--seconds", "40", "--capacity", "30"]);
    let ratios: Vec<f64> = text
        .lines()
        .filter(|l| l.starts_with("| ") && l.contains("windows"))
        .map(|l| l.trim_end_matches('|').rsplit('|').next().unwrap().trim().parse().unwrap())
        .collect();
    assert_eq!(ratios.len(), 3, "{text}");
    assert!(ratios.iter().filter(|&&r| r > 1.0).count() >= 2, "balanced / FIFO: {ratios:?}\n{text}");
}

#[test]
fn the_cost_ranking_becomes_right_within_seconds() {
    let text = ok(&["bench", "adapt", "--seeds", "1", "--seconds", "20"]);
    let row = text.lines().find(|l| l.starts_with("| 1 |")).unwrap_or_else(|| panic!("{text}"));
    let first = row.split('|').nth(2).unwrap().trim();
    let seconds: f64 = first.trim_end_matches(" s").parse().unwrap_or_else(|_| panic!("never right: {row}"));
    assert!(seconds < 20.0, "{row}");
}

#[test]
fn the_wheelchair_and_the_quadruped_learn_with_the_same_engine() {
    for world in ["urban", "park"] {
        let dir = temp(&format!("demo-{world}"));
        let text =
            ok(&["demo", "--world", world, "--laps", "1", "--max-seconds", "20", "--out", dir.to_str().unwrap()]);
        let rows: usize = text
            .split(" experience rows learned")
            .next()
            .and_then(|s| s.rsplit(' ').next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("{text}"));
        assert!(rows > 5, "{world}: only {rows} experience rows after 20 s");
    }
}

#[test]
fn the_mppi_benchmark_prints_its_three_settings() {
    let text = ok(&["bench", "mppi", "--iterations", "2"]);
    for setting in ["4096 samples × 75 steps | 6 |", "2048 samples × 50 steps | 1 |", "4096 samples × 75 steps | 1 |"]
    {
        assert!(text.contains(setting), "{text}");
    }
}

#[test]
fn bad_arguments_are_refused_with_their_name() {
    let dir = temp("nav-bad");
    let d = dir.to_str().unwrap();
    let out = salon(&["bench", "nav", "--methods", "oracle,teleport", "--out", d]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("teleport"));
    let out = salon(&["bench", "nav", "--seeds", "5..1", "--out", d]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("5..1"));
    let out = salon(&["demo", "--world", "moon", "--out", d]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("moon"));
}
