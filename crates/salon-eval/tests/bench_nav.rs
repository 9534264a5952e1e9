//! `salon bench nav` as an experiment costs minutes, not an hour: trained rivals come back from
//! the cache bit for bit, and runs driven at once give the same `laps.csv` as runs driven one
//! after another.

use salon_eval::bench_nav::{run, NavBenchArgs};
use salon_eval::methods::Method;
use salon_vision::spec::BackboneSpec;
use std::path::{Path, PathBuf};

fn bench(out: &Path, cache: Option<PathBuf>, jobs: usize, nav_config: Option<&Path>) -> String {
    run(NavBenchArgs {
        world: "offroad",
        robot: None,
        seeds: vec![3],
        laps: 1,
        methods: vec![Method::Geometry, Method::Oracle],
        offline_worlds: 1,
        offline_seconds: 20.0,
        r_max: vec![0.2],
        nav_config,
        backbone: &BackboneSpec::default(),
        out,
        cache_dir: cache,
        jobs,
    })
    .unwrap();
    std::fs::read_to_string(out.join("laps.csv")).unwrap()
}

#[test]
fn cached_rivals_and_parallel_runs_give_the_serial_runs_laps_bit_for_bit() {
    let root = std::env::temp_dir().join(format!("salon-bench-nav-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let cache = root.join("cache");
    // Serial, nothing cached: the reference.
    let serial = bench(&root.join("serial"), None, 1, None);
    // Two at once, training and saving; then two at once, reading the training back.
    let trained = bench(&root.join("trained"), Some(cache.clone()), 2, None);
    let rivals_file = std::fs::read_dir(&cache)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.file_name().unwrap().to_string_lossy().starts_with("rivals-"));
    let rivals_file = rivals_file.expect("the rivals' training was cached");
    let saved_at = std::fs::metadata(&rivals_file).unwrap().modified().unwrap();
    let reused = bench(&root.join("reused"), Some(cache.clone()), 2, None);
    assert_eq!(std::fs::metadata(&rivals_file).unwrap().modified().unwrap(), saved_at, "the cache was rewritten");
    assert_eq!(serial.lines().count(), 3, "{serial}");
    assert!(serial.lines().nth(1).unwrap().starts_with("3,geometry,0.2,1,"), "{serial}");
    assert!(serial.lines().nth(2).unwrap().starts_with("3,oracle,0.2,1,"), "{serial}");
    assert_eq!(trained, serial);
    assert_eq!(reused, serial);
    // A setting the training reads is part of the key: another entry, trained afresh.
    let other = root.join("other.toml");
    std::fs::write(&other, "[training]\nframe_every_s = 3.0\n").unwrap();
    bench(&root.join("other"), Some(cache.clone()), 2, Some(&other));
    let rivals_entries = std::fs::read_dir(&cache)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with("rivals-"))
        .count();
    assert_eq!(rivals_entries, 2);
    // One the training does not read (the judge) is not: no new entry.
    let judge = root.join("judge.toml");
    std::fs::write(&judge, "[judge]\nrule = \"sweep\"\n").unwrap();
    let swept = bench(&root.join("judge"), Some(cache.clone()), 2, Some(&judge));
    assert_eq!(std::fs::read_dir(&cache).unwrap().count(), 2, "no offline entry, two rivals entries");
    // The table says which rule judged it and which floor every method had.
    let table = std::fs::read_to_string(root.join("judge").join("table.md")).unwrap();
    assert!(table.contains("swept 1 s along the current arc") && table.contains("speed floor of 1 m/s"), "{table}");
    assert_eq!(swept.lines().count(), 3);
    std::fs::remove_dir_all(&root).unwrap();
}
