//! `salon node` and `salon replay --publish` in two processes on loopback, over DDS (cargo
//! feature `ros2`; `cargo test --release -p salon-cli --features ros2 --test ros2_loopback`):
//! the node's maps are those `salon replay` makes of the same recording, byte for byte.
//!
//! Camera frames are larger than Linux's default socket receive buffer (212 KiB), and a
//! best-effort reader loses a frame when a burst overflows it, as with any DDS. The test needs
//! `sysctl -w net.core.rmem_default=4194304` (CI sets it); without it, it says so and skips,
//! except in CI, where it fails.
#![cfg(feature = "ros2")]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const RMEM: &str = "/proc/sys/net/core/rmem_default";
/// Receive buffers this large hold several camera frames.
const RMEM_BYTES: u64 = 4 << 20;

/// The tests take turns: two nodes and two players at once on 2 cores lose best-effort samples
/// (frames arrive too late for the reorder window), and the maps then differ.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn salon(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_salon")).args(args).output().unwrap();
    assert!(out.status.success(), "salon {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// Whether sockets get receive buffers large enough for camera frames.
fn big_receive_buffers() -> bool {
    let now: u64 = std::fs::read_to_string(RMEM).ok().and_then(|s| s.trim().parse().ok()).unwrap_or(0);
    now >= RMEM_BYTES
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `salon node` with `profile` in one process, `salon replay --publish` of `bag` in another, on
/// a fresh DDS domain (tests running beside it do not hear each other); the node's summary.
fn live_run(profile: &Path, bag: &Path, out: &Path) -> String {
    static RUNS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let run = RUNS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let domain = (100 + (std::process::id() * 2 + run) % 100).to_string();
    let node = Command::new(env!("CARGO_BIN_EXE_salon"))
        .args(["node", "--profile", path(profile), "--domain", &domain, "--until-idle", "4"])
        .args(["--report-every", "0", "--out", path(out)])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let played = salon(&["replay", "--publish", "--bag", path(bag), "--domain", &domain, "--discovery-wait", "4"]);
    let said = String::from_utf8_lossy(&played.stdout).to_string();
    assert!(said.contains("/camera/image: 100"), "{said}");
    let node = node.wait_with_output().unwrap();
    assert!(node.status.success(), "salon node: {}", String::from_utf8_lossy(&node.stderr));
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("| `/camera/image` | sensor_msgs/Image | 100 | 100 |"), "{summary}");
    assert!(summary.contains("## Live"), "{summary}");
    summary
}

#[test]
fn the_live_node_makes_the_maps_replay_makes_of_the_same_recording() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    if !big_receive_buffers() {
        let why = format!(
            "{RMEM} is under {RMEM_BYTES}: camera frames would be lost (sysctl -w net.core.rmem_default={RMEM_BYTES})"
        );
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("{why}");
        }
        eprintln!("NOTICE: skipped: {why}");
        return;
    }
    let dir = std::env::temp_dir().join(format!("salon-ros2-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // A simulated recording, a codebook fitted on its frames, and the ATV's profile using it
    // (a live node cannot fit one on a recording).
    let rec = dir.join("rec");
    salon(&["sim", "--duration", "10", "--seed", "4", "--camera-every", "10", "--out", path(&rec)]);
    let codebook = dir.join("codebook.bin");
    salon(&["codebook", "fit", "--images", path(&rec.join("camera")), "--k", "8", "--out", path(&codebook)]);
    let atv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../profiles/atv.toml");
    let mut profile: toml::Table = toml::from_str(&std::fs::read_to_string(atv).unwrap()).unwrap();
    profile["vision"].as_table_mut().unwrap().insert("codebook_file".into(), path(&codebook).into());
    let profile_path = dir.join("atv.toml");
    std::fs::write(&profile_path, toml::to_string(&profile).unwrap()).unwrap();
    let bag = rec.join("recording.mcap");

    salon(&[
        "replay",
        "--bag",
        path(&bag),
        "--profile",
        path(&profile_path),
        "--out",
        path(&dir.join("replay")),
        "--quiet",
    ]);

    let replayed = std::fs::read(dir.join("replay/maps.mcap")).unwrap();

    // The same with the profile's intrinsics, and without them: then the node waits for the
    // recording's sensor_msgs/CameraInfo and takes them from it.
    let mut uncalibrated = profile.clone();
    uncalibrated["calibration"].as_table_mut().unwrap().remove("camera");
    let uncalibrated_path = dir.join("atv_no_intrinsics.toml");
    std::fs::write(&uncalibrated_path, toml::to_string(&uncalibrated).unwrap()).unwrap();
    for (run, profile) in [("calibrated", &profile_path), ("from_camera_info", &uncalibrated_path)] {
        let out = dir.join(run);
        let summary = live_run(profile, &bag, &out);
        let live = std::fs::read(out.join("maps.mcap")).unwrap();
        assert!(live.len() > 10_000, "{run}: {} bytes of maps", live.len());
        assert!(live == replayed, "{run}: the node's maps differ from the replay's\n{summary}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A ROS 1 bag played onto DDS (its messages re-encoded as ROS 2 CDR) reaches a node as the
/// ROS 2 recording of the same bag would: the real Husky bag, every IMU and odometry message.
#[test]
fn a_ros1_bag_is_played_as_ros2_and_the_node_takes_every_message() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real");
    let bag = data.join("rosbag1/robot_localization/husky_outdoor_gps_test1.bag");
    let why = if !big_receive_buffers() {
        Some(format!("{RMEM} is under {RMEM_BYTES} (sysctl -w net.core.rmem_default={RMEM_BYTES})"))
    } else if !bag.exists() {
        Some(format!("{} is missing", bag.display()))
    } else {
        None
    };
    if let Some(why) = why {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "{why}");
        eprintln!("NOTICE: skipped: {why}");
        return;
    }
    let out = std::env::temp_dir().join(format!("salon-ros1-play-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let husky = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../profiles/husky.toml");
    let domain = (200 + std::process::id() % 30).to_string();
    let node = Command::new(env!("CARGO_BIN_EXE_salon"))
        .args(["node", "--profile", path(&husky), "--domain", &domain, "--until-idle", "4"])
        .args(["--report-every", "0", "--out", path(&out)])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // 395 s of recording at 20 times its pace.
    let played = salon(&[
        "replay",
        "--publish",
        "--bag",
        path(&bag),
        "--domain",
        &domain,
        "--discovery-wait",
        "4",
        "--rate",
        "20",
    ]);
    let said = String::from_utf8_lossy(&played.stdout).to_string();
    for line in ["/imu/data: 11865", "/husky_velocity_controller/odom: 3952", "/fix: 989"] {
        assert!(said.contains(line), "{line} not in: {said}");
    }
    let node = node.wait_with_output().unwrap();
    assert!(node.status.success(), "salon node: {}", String::from_utf8_lossy(&node.stderr));
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("| `/imu/data` | sensor_msgs/Imu | 11865 | 11865 |"), "{summary}");
    assert!(summary.contains("| `/husky_velocity_controller/odom` | nav_msgs/Odometry | 3952 |"), "{summary}");
    let _ = std::fs::remove_dir_all(&out);
}
