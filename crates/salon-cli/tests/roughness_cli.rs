//! `salon roughness` end to end: real BorealTC data, fitting, and bad input.

mod common;

use common::{repo, salon};
use std::path::PathBuf;

fn roughness_values(csv: &str) -> Vec<f64> {
    csv.lines().skip(1).map(|l| l.split(',').nth(1).unwrap().parse().unwrap()).collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn borealtc_terrain_medians_are_ordered_by_roughness() {
    let root = repo().join("../shared/data/real/imu_terrain/borealtc");
    if !root.exists() {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI: {} is missing", root.display());
        eprintln!("NOTICE: {} is absent; skipping the BorealTC roughness test", root.display());
        return;
    }
    let mut medians = vec![];
    for class in ["ICE", "FLOORING", "ASPHALT", "SANDY_LOAM", "SNOW"] {
        let mut all = vec![];
        let mut files: Vec<PathBuf> = std::fs::read_dir(root.join(class))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("imu_"))
            .collect();
        files.sort();
        assert!(!files.is_empty(), "no IMU runs for {class}");
        for f in files {
            let out = salon(&[
                "roughness",
                "--imu",
                f.to_str().unwrap(),
                "--config",
                "profiles/roughness/husky_borealtc.toml",
            ]);
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            all.extend(roughness_values(&String::from_utf8(out.stdout).unwrap()));
        }
        medians.push((class, median(all)));
    }
    eprintln!("BorealTC median roughness: {medians:?}");
    let m = |c: &str| medians.iter().find(|(n, _)| *n == c).unwrap().1;
    assert!(m("ICE") < m("ASPHALT") && m("FLOORING") < m("ASPHALT"), "{medians:?}");
    assert!(m("ASPHALT") < m("SANDY_LOAM"), "{medians:?}");
    assert!(m("SANDY_LOAM") < m("SNOW"), "{medians:?}");
}

#[test]
fn fit_lowers_the_error_and_prints_a_loadable_configuration() {
    let out = salon(&[
        "roughness",
        "fit",
        "--imu",
        "samples/imu/borealtc_ice_asphalt_snow.csv",
        "--labels",
        "samples/imu/borealtc_ice_asphalt_snow_labels.csv",
        "--config",
        "profiles/roughness/husky_borealtc.toml",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let line = text.lines().find(|l| l.contains("summed L1 error")).expect("error line");
    let numbers: Vec<f64> =
        line.split(|c: char| !(c.is_ascii_digit() || c == '.')).filter_map(|w| w.parse().ok()).collect();
    let (fitted, start) = (numbers[1], numbers[numbers.len() - 1]);
    assert!(fitted < start, "fitted {fitted} not below starting {start}: {line}");
    // The printed parameters load back and give that error again when used.
    let dir = std::env::temp_dir().join(format!("salon-fit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("fitted.toml");
    std::fs::write(&cfg, &text).unwrap();
    let again =
        salon(&["roughness", "--imu", "samples/imu/borealtc_ice_asphalt_snow.csv", "--config", cfg.to_str().unwrap()]);
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    let series = String::from_utf8(again.stdout).unwrap();
    let by_time: Vec<(f64, f64)> = series
        .lines()
        .skip(1)
        .map(|l| {
            let mut it = l.split(',');
            (it.next().unwrap().parse().unwrap(), it.next().unwrap().parse().unwrap())
        })
        .collect();
    let labels = std::fs::read_to_string(repo().join("samples/imu/borealtc_ice_asphalt_snow_labels.csv")).unwrap();
    let mut total = 0.0;
    for l in labels.lines().skip(1) {
        let mut it = l.split(',');
        let (t, v): (f64, f64) = (it.next().unwrap().parse().unwrap(), it.next().unwrap().parse().unwrap());
        let r = by_time.iter().find(|(s, _)| (s - t).abs() < 1e-6).unwrap_or_else(|| panic!("no window ends at {t}")).1;
        total += (r - v).abs();
    }
    assert!((total - fitted).abs() < 1e-3 * fitted.max(1.0), "recomputed error {total} vs reported {fitted}");
}

#[test]
fn bad_input_gets_a_clear_error() {
    let out = salon(&["roughness", "--imu", "no/such/file.csv"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/file.csv"));

    let dir = std::env::temp_dir().join(format!("salon-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("typo.toml");
    std::fs::write(&cfg, "[roughness]\nwindow_s = 1.0\nhopp_s = 0.1\n").unwrap();
    let out =
        salon(&["roughness", "--imu", "samples/imu/borealtc_snow_00_first30s.csv", "--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success() && err.contains("hopp_s") && err.contains("line 3"), "{err}");

    let short = dir.join("short.csv");
    std::fs::write(&short, "time,az\n0.00,9.8\n0.01,9.8\n").unwrap();
    let out =
        salon(&["roughness", "--imu", short.to_str().unwrap(), "--config", "profiles/roughness/husky_borealtc.toml"]);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success() && err.contains("need at least"), "{err}");
}
