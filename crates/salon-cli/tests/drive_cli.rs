//! `salon drive`: the whole pipeline on the simulator learns, from its own driving, that rough
//! gravel costs more than the trail.

mod common;

use common::{salon, temp};

/// Mean learned cost of a class from the summary table.
fn cost(summary: &str, class: &str) -> Option<f64> {
    let line = summary.lines().find(|l| l.starts_with(&format!("| {class} |")))?;
    line.split('|').nth(3)?.trim().parse().ok()
}

#[test]
fn driving_the_figure_eight_teaches_the_costmap_what_is_rough() {
    let out = temp("drive");
    let o = salon(&[
        "drive",
        "--world",
        "offroad",
        "--seed",
        "0",
        "--duration",
        "40",
        "--maps-every",
        "20",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    eprintln!("{summary}");
    let rows: usize = summary
        .lines()
        .find(|l| l.contains("experience rows"))
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(rows > 100, "only {rows} experience rows");
    let (trail, gravel) = (cost(&summary, "trail").unwrap(), cost(&summary, "rough_gravel").unwrap());
    assert!(gravel > trail + 0.2, "rough gravel {gravel} vs trail {trail}");
    for f in ["costmap_020s.png", "speedmap_040s.png"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}
