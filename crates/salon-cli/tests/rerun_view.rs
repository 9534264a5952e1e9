//! `--rerun FILE.rrd` (feature `rerun`): `salon demo` and `salon replay` write rerun recordings,
//! read back with rerun's own reader (Python `rerun-sdk`, `tools/rerun/rrd_summary.py`): every
//! entity there, one row per map update, at the update's time, images of the camera's and the
//! grid's sizes. Without rerun-sdk the tests say so and pass, except in CI (`CI=true`).
#![cfg(feature = "rerun")]

mod common;

use common::{repo, salon, temp};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

#[derive(serde::Deserialize, Debug)]
struct Entity {
    rows: usize,
    times_s: Vec<f64>,
    images: Vec<[usize; 2]>,
    lengths: Vec<usize>,
}

/// The recording's entities, or None when rerun-sdk is not installed.
fn summary(rrd: &Path) -> Option<BTreeMap<String, Entity>> {
    let out =
        Command::new("python3").arg(repo().join("tools/rerun/rrd_summary.py")).arg(rrd).output().expect("python3 runs");
    if out.status.code() == Some(77) {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI: rerun-sdk is missing (pip install rerun-sdk)");
        eprintln!("NOTICE: rerun-sdk is absent; skipping");
        return None;
    }
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

fn ok(args: &[&str]) -> String {
    let out = salon(args);
    assert!(out.status.success(), "salon {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The map size and camera size of a simulated robot's profile.
fn sizes(robot: &str) -> ([usize; 2], [usize; 2]) {
    let profile: toml::Value = toml::from_str(&ok(&["profile", "--sim", robot])).unwrap();
    let map = &profile["salon"]["map"];
    let cells = (map["length_m"].as_float().unwrap() / map["resolution_m"].as_float().unwrap()).round() as usize;
    let camera = &profile["sim"]["sensors"]["camera"];
    let camera = [camera["width"].as_integer().unwrap() as usize, camera["height"].as_integer().unwrap() as usize];
    ([cells, cells], camera)
}

fn check_every_update(entities: &BTreeMap<String, Entity>, updates: usize, map: [usize; 2], camera: [usize; 2]) {
    let names = ["camera/costmap", "maps/cost", "maps/speed", "world/points", "world/robot"];
    for name in names {
        let e = entities.get(&format!("/{name}")).unwrap_or_else(|| panic!("no {name} in {entities:?}"));
        assert_eq!(e.rows, updates, "{name}");
        assert_eq!(e.times_s.len(), updates, "{name}");
        assert!(e.times_s.windows(2).all(|w| w[0] < w[1]), "{name}: times {:?}", e.times_s);
    }
    // One timeline: every entity logged at the same instants.
    assert_eq!(entities["/maps/cost"].times_s, entities["/camera/costmap"].times_s);
    assert!(entities["/maps/cost"].images.iter().all(|&s| s == map), "{:?}", entities["/maps/cost"].images);
    assert!(entities["/camera/costmap"].images.iter().all(|&s| s == camera));
    assert!(entities["/world/points"].lengths.iter().all(|&n| n > 100), "{:?}", entities["/world/points"].lengths);
}

#[test]
fn the_demo_logs_every_map_update_with_its_planned_path() {
    let dir = temp("rerun-demo");
    let rrd = dir.join("demo.rrd");
    let out = dir.join("out");
    ok(&[
        "demo",
        "--laps",
        "1",
        "--max-seconds",
        "12",
        "--animation-seconds",
        "0",
        "--out",
        out.to_str().unwrap(),
        "--rerun",
        rrd.to_str().unwrap(),
    ]);
    let Some(entities) = summary(&rrd) else { return };
    let (map, camera) = sizes("atv");
    // A map at the first step (1/100 s: the IMU's rate), then one every simulated second (the
    // loop's default map_period_s) up to the 12 s driven.
    let times = &entities["/maps/cost"].times_s;
    assert!(times.len() == 13 && (times[0] - 0.01).abs() < 1e-6, "{times:?}");
    assert!(times[1..].iter().enumerate().all(|(k, t)| (t - (k + 1) as f64).abs() < 1e-6), "{times:?}");
    check_every_update(&entities, 13, map, camera);
    let path = &entities["/world/planned_path"];
    assert_eq!(path.rows, 13);
    assert!(path.lengths.iter().all(|&strips| strips == 1));
}

#[test]
fn the_replay_logs_every_map_update_of_a_recording() {
    let dir = temp("rerun-replay");
    let sim = dir.join("sim");
    ok(&["sim", "--duration", "8", "--out", sim.to_str().unwrap()]);
    let rrd = dir.join("replay.rrd");
    let out = dir.join("out");
    let bag = sim.join("recording.mcap");
    ok(&[
        "replay",
        "--bag",
        bag.to_str().unwrap(),
        "--profile",
        "profiles/atv.toml",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--rerun",
        rrd.to_str().unwrap(),
    ]);
    let Some(entities) = summary(&rrd) else { return };
    let text = std::fs::read_to_string(out.join("summary.md")).unwrap();
    let updates: usize = text.split("Map updates: ").nth(1).and_then(|t| t.split(' ').next()).unwrap().parse().unwrap();
    let (map, camera) = sizes("atv");
    check_every_update(&entities, updates, map, camera);
    assert!(!entities.contains_key("/world/planned_path"), "a replay has no plan");
}
