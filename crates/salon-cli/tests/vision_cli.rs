//! `salon codebook fit` and `salon label` end to end on simulator frames.

mod common;

use common::{salon, temp};
use std::path::Path;

#[test]
fn codebook_from_frames_then_a_click_label() {
    let dir = temp("vision");
    let sim = dir.join("sim");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    assert!(salon(&["sim", "--duration", "3", "--camera-every", "10", "--out", &s(&sim)]).status.success());
    let codebook = dir.join("codebook.bin");
    let o = salon(&["codebook", "fit", "--images", &s(&sim.join("camera")), "--k", "6", "--out", &s(&codebook)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Only pixels hit by lidar points: the simulator's calib.toml maps its scans into its camera.
    let on_points = dir.join("codebook_points.bin");
    let o = salon(&[
        "codebook",
        "fit",
        "--images",
        &s(&sim.join("camera")),
        "--k",
        "6",
        "--points",
        &s(&sim.join("lidar")),
        "--calib",
        &s(&sim.join("calib.toml")),
        "--out",
        &s(&on_points),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = String::from_utf8_lossy(&o.stdout).to_string();
    let hits: usize = report.split_whitespace().next().unwrap().parse().unwrap();
    assert!(hits > 200 && hits < 3 * 4800, "{report}");
    assert_ne!(std::fs::read(&on_points).unwrap(), std::fs::read(&codebook).unwrap());
    let o = salon(&[
        "codebook",
        "fit",
        "--images",
        &s(&sim.join("camera")),
        "--points",
        &s(&sim.join("lidar")),
        "--out",
        &s(&on_points),
    ]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--calib"));
    let labels = dir.join("labels.toml");
    let frame = sim.join("camera/000000.png");
    for (name, pixel) in [("trail", "160,230"), ("sky", "160,5")] {
        let o = salon(&[
            "label",
            "--image",
            &s(&frame),
            "--pixel",
            pixel,
            "--name",
            name,
            "--codebook",
            &s(&codebook),
            "--out",
            &s(&labels),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let file: salon_vision::labels::LabelFile = toml::from_str(&std::fs::read_to_string(&labels).unwrap()).unwrap();
    assert_eq!(file.labels.len(), 2);
    let engine = file.labels[0].backbone.clone();
    let loaded = file.engine_labels(&engine, 6).unwrap();
    assert_eq!(loaded[0].descriptor.len(), 6);
    assert_ne!(loaded[0].descriptor, loaded[1].descriptor, "trail and sky got the same descriptor");
    assert!(file.engine_labels("another-backbone", 6).is_err());

    // Bad input: a pixel outside, a damaged codebook, an unreadable image, an unknown backbone.
    let outside =
        salon(&["label", "--image", &s(&frame), "--pixel", "999,5", "--codebook", &s(&codebook), "--out", &s(&labels)]);
    assert!(!outside.status.success() && String::from_utf8_lossy(&outside.stderr).contains("outside"));
    let bad = dir.join("bad.bin");
    std::fs::write(&bad, b"SALONCB\0garbage").unwrap();
    let o = salon(&["label", "--image", &s(&frame), "--pixel", "1,1", "--codebook", &s(&bad), "--out", &s(&labels)]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("codebook"));
    let junk = dir.join("junk.png");
    std::fs::write(&junk, b"not a png").unwrap();
    let o =
        salon(&["label", "--image", &s(&junk), "--pixel", "1,1", "--codebook", &s(&codebook), "--out", &s(&labels)]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("junk.png"));
    let o = salon(&["codebook", "fit", "--images", &s(&sim.join("camera")), "--backbone", "resnet", "--out", &s(&bad)]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("resnet"));
    // The label file still holds both labels after the failed attempts.
    let file: salon_vision::labels::LabelFile = toml::from_str(&std::fs::read_to_string(&labels).unwrap()).unwrap();
    assert_eq!(file.labels.len(), 2);
}
