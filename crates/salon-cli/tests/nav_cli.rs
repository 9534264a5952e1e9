//! The closed loop through the `salon` binary: the demo's pictures and determinism, the MPPI
//! benchmark's table, and refusals of bad arguments. The experiments themselves are tested
//! in-process in salon-eval.

mod common;
use common::{salon, temp};

fn ok(args: &[&str]) -> String {
    let out = salon(args);
    assert!(out.status.success(), "salon {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn the_demo_tells_its_story_and_gives_the_same_maps_twice() {
    let (a, b) = (temp("demo-a"), temp("demo-b"));
    for dir in [&a, &b] {
        ok(&["demo", "--laps", "1", "--max-seconds", "12", "--out", dir.to_str().unwrap()]);
    }
    for f in [
        "camera_005s.png",
        "camera_costmap_005s.png",
        "costmap_005s.png",
        "first_minute.gif",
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
    for f in
        ["costmap_010s.png", "speedmap_010s.png", "cost_at_6.0mps.png", "camera_costmap_010s.png", "first_minute.gif"]
    {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f} differs between runs");
    }
    // The costmap at a higher speed is a different map (the cost GP depends on speed).
    assert_ne!(
        std::fs::read(a.join("cost_at_2.0mps.png")).unwrap(),
        std::fs::read(a.join("cost_at_8.0mps.png")).unwrap()
    );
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
    let out = salon(&["demo", "--animation-every", "0", "--out", d]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--animation-every"));
    let out = salon(&["bench", "nav", "--seeds", "5..1", "--out", d]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("5..1"));
    let out = salon(&["demo", "--world", "moon", "--out", d]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("moon"));
}

/// `salon config | head`: the reader goes away before the output is written; the command ends
/// quietly instead of panicking.
#[test]
fn a_closed_pipe_ends_the_output_without_a_panic() {
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_salon"))
        .arg("config")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("salon runs");
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && !stderr.contains("panicked"), "{:?}: {stderr}", out.status);
}

/// A person's click on a frame of a prior run: `salon sim` writes the frame and its class ids,
/// the demo clicks a tree pixel of it. A pixel outside the frame is refused before driving.
#[test]
fn the_demo_takes_a_click_on_a_prior_runs_frame() {
    let prior = temp("demo-click-prior");
    ok(&[
        "sim",
        "--seed",
        "7",
        "--duration",
        "6",
        "--camera-every",
        "10",
        "--classes",
        "--out",
        prior.to_str().unwrap(),
    ]);
    let meta: toml::Value = std::fs::read_to_string(prior.join("meta.toml")).unwrap().parse().unwrap();
    let tree = meta["classes"].as_array().unwrap().iter().position(|c| c.as_str() == Some("tree")).unwrap() as u8;
    // The first written frame that shows a tree, and a tree pixel in it.
    let (frame, pixel) = (0..6)
        .find_map(|k| {
            let name = format!("{:06}", k * 10);
            let bytes = std::fs::read(prior.join(format!("classes/{name}.png"))).ok()?;
            let mut reader = png::Decoder::new(bytes.as_slice()).read_info().unwrap();
            let mut ids = vec![0; reader.output_buffer_size()];
            let width = reader.next_frame(&mut ids).unwrap().width as usize;
            let at = ids.iter().position(|&c| c == tree)?;
            Some((prior.join(format!("camera/{name}.png")), format!("{},{}", at % width, at / width)))
        })
        .expect("no tree in the prior run's frames");
    let out = temp("demo-click");
    let (f, o) = (frame.to_str().unwrap(), out.to_str().unwrap());
    let text = ok(&["demo", "--laps", "1", "--max-seconds", "4", "--click-image", f, "--pixel", &pixel, "--out", o]);
    assert!(out.join("summary.md").is_file(), "{text}");
    let refused = salon(&["demo", "--max-seconds", "4", "--click-image", f, "--pixel", "5000,3", "--out", o]);
    assert!(!refused.status.success() && String::from_utf8_lossy(&refused.stderr).contains("outside"));
    let refused = salon(&["demo", "--click-image", f, "--pixel", "12", "--out", o]);
    assert!(!refused.status.success() && String::from_utf8_lossy(&refused.stderr).contains("X,Y"));
}
