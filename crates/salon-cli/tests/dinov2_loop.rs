//! DINOv2 in the closed loop, through the `salon` binary: `salon demo --backbone dinov2
//! --weights FILE` with a robot profile's `[vision.dinov2]` settings, on the small random model
//! of the parity fixtures (no real weights here), and the vision schedule's latency.
#![cfg(feature = "dinov2")]

mod common;
use common::{salon, temp};

fn ok(args: &[&str]) -> String {
    let out = salon(args);
    assert!(out.status.success(), "salon {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// The number in the demo summary's "Vision: N camera frames described" line.
fn frames_described(summary: &str) -> usize {
    let line =
        summary.lines().find(|l| l.starts_with("Vision: ")).unwrap_or_else(|| panic!("no vision line: {summary}"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn the_demo_sees_with_dinov2_and_its_latency_halves_the_frames() {
    let dir = temp("dinov2-loop");
    // The ATV with the fixture's model: 2 heads (its width, 32, does not name them), at the
    // input size docs/vision.md recommends for ViT-S on a CPU.
    let profile = ok(&["profile", "--sim", "atv"])
        .replace("input_width = 686", "input_width = 322")
        .replace("input_height = 364", "input_height = 238\nnum_heads = 2");
    assert!(profile.contains("input_width = 322") && profile.contains("num_heads = 2"), "{profile}");
    let robot = dir.join("atv_dinov2.toml");
    std::fs::write(&robot, profile).unwrap();
    let weights = common::repo().join("tests/fixtures/dinov2/full_size/model.safetensors");
    let run = |latency: &str| -> String {
        let nav = ok(&["config", "--nav"]).replace("vision_latency_s = 0.0", &format!("vision_latency_s = {latency}"));
        assert!(nav.contains(&format!("vision_latency_s = {latency}")));
        let nav_file = dir.join(format!("nav_{latency}.toml"));
        std::fs::write(&nav_file, nav).unwrap();
        let out = dir.join(format!("out_{latency}"));
        let stdout = ok(&[
            "demo",
            "--robot",
            robot.to_str().unwrap(),
            "--backbone",
            "dinov2",
            "--weights",
            weights.to_str().unwrap(),
            "--nav-config",
            nav_file.to_str().unwrap(),
            "--laps",
            "1",
            "--max-seconds",
            "6",
            "--animation-seconds",
            "0",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(out.join("costmap_005s.png").exists(), "{stdout}");
        std::fs::read_to_string(out.join("summary.md")).unwrap()
    };
    // Without latency: a frame on every second scan of the 10 Hz lidar, 5 a second.
    let at_once = frames_described(&run("0.0"));
    assert!((28..=31).contains(&at_once), "{at_once} frames in 6 s without latency");
    // 0.25 s per frame: a frame taken at a scan is done 2.5 scans later, so the next frame
    // is taken two scans after that: one every 4 scans, half as many.
    let late = frames_described(&run("0.25"));
    assert!((late as i64 * 2 - at_once as i64).abs() <= 2, "{late} frames with 0.25 s latency against {at_once}");
}

/// `salon` with `SALON_SIMD` set (`baseline` hides AVX2 and VNNI from int8 as from the float loops).
fn salon_with_simd(simd: &str, args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_salon"))
        .args(args)
        .env("SALON_SIMD", simd)
        .current_dir(common::repo())
        .output()
        .expect("salon runs")
}

#[test]
fn int8_comes_from_the_profile_or_the_flag_and_is_refused_without_avx2() {
    let dir = temp("dinov2-int8");
    let profile = ok(&["profile", "--sim", "atv"])
        .replace("input_width = 686", "input_width = 322")
        .replace("input_height = 364", "input_height = 238\nnum_heads = 2")
        .replace("precision = \"f32\"", "precision = \"int8\"");
    assert!(profile.contains("precision = \"int8\""), "{profile}");
    let robot = dir.join("atv_int8.toml");
    std::fs::write(&robot, profile).unwrap();
    let weights = common::repo().join("tests/fixtures/dinov2/full_size/model.safetensors");
    let demo = |simd: &str, extra: &[&str]| {
        let out = dir.join(format!("out_{simd}_{}", extra.len()));
        let mut args = vec!["demo", "--robot", robot.to_str().unwrap(), "--backbone", "dinov2"];
        args.extend(["--weights", weights.to_str().unwrap(), "--laps", "1", "--max-seconds", "2"]);
        args.extend(["--animation-seconds", "0", "--out", out.to_str().unwrap()]);
        args.extend(extra);
        salon_with_simd(simd, &args)
    };
    // Without AVX2 (hidden here by SALON_SIMD=baseline): refused, naming the setting.
    let refused = demo("baseline", &[]);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && stderr.contains("dinov2.precision"), "{stderr}");
    assert!(stderr.contains("VNNI"), "{stderr}");
    // `--precision f32` overrides the profile, so the same run goes through.
    let float = demo("baseline", &["--precision", "f32"]);
    assert!(float.status.success(), "{}", String::from_utf8_lossy(&float.stderr));
    // Where the CPU has AVX2, the profile's int8 runs, and the bench says what it used.
    let Some(isa) = salon_vision::int8::int8_isa() else {
        eprintln!("skipped the int8 runs: this CPU has no AVX2 (run-time detection)");
        return;
    };
    let int8 = demo("avx512", &[]);
    assert!(int8.status.success(), "{}", String::from_utf8_lossy(&int8.stderr));
    let args = ["bench", "dinov2", "--json", "--repeats", "1", "--only", "ViT-S/14", "--inputs", "28x28"];
    let bench = ok(&[&args[..], &["--registers", "0", "--precision", "int8"]].concat());
    let line = bench.lines().find(|l| l.starts_with('{')).unwrap();
    assert!(line.contains("\"precision\": \"int8\"") && line.contains(&format!("{} products", isa.name())), "{line}");
}
