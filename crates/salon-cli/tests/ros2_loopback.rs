//! `salon node` and `salon replay --publish` in two processes on loopback, over DDS (cargo
//! feature `ros2`; `cargo test --release -p salon-cli --features ros2 --test ros2_loopback`):
//! the node's maps are those `salon replay` makes of the same recording, byte for byte; and the
//! same against eProsima Fast DDS (`tools/ros2/fastdds_peer.cpp`).
//!
//! Camera frames are larger than Linux's default socket receive buffer (212 KiB), and a
//! best-effort reader loses a frame when a burst overflows it, as with any DDS. The node asks
//! for 16 MiB per socket (`node.receive_buffer_mb`); the kernel grants at most
//! `net.core.rmem_max`. The tests need `sysctl -w net.core.rmem_max=16777216` (CI sets it);
//! without it, they say so and skip, except in CI, where they fail.
#![cfg(feature = "ros2")]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const RMEM: &str = "/proc/sys/net/core/rmem_max";
/// What the node asks for: receive buffers this large hold several 1280 × 720 frames.
const RMEM_BYTES: u64 = 16 << 20;

/// The tests take turns: two nodes and two players at once on 2 cores lose best-effort samples
/// (frames arrive too late for the reorder window), and the maps then differ.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn salon(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_salon")).args(args).output().unwrap();
    assert!(out.status.success(), "salon {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// Why sockets would not get receive buffers large enough for camera frames, if so.
fn small_receive_buffers() -> Option<String> {
    let now: u64 = std::fs::read_to_string(RMEM).ok().and_then(|s| s.trim().parse().ok()).unwrap_or(0);
    (now < RMEM_BYTES).then(|| {
        format!("{RMEM} is under {RMEM_BYTES}: camera frames would be lost (sysctl -w net.core.rmem_max={RMEM_BYTES})")
    })
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `salon node` with `profile` on `domain` in its own process, until 4 s without a message
/// (unless `extra` sets `--until-idle`), writing into `out`; its stderr kept for the test.
fn spawn_node(profile: &Path, domain: &str, out: &Path, extra: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_salon"))
        .args(["node", "--profile", path(profile), "--domain", domain, "--report-every", "0"])
        .args(["--out", path(out)])
        .args(if extra.contains(&"--until-idle") { &[][..] } else { &["--until-idle", "4"][..] })
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// `salon node` with `profile` in one process, `salon replay --publish` of `bag` in another, on
/// a fresh DDS domain (tests running beside it do not hear each other); the node's summary.
fn live_run(profile: &Path, bag: &Path, out: &Path) -> String {
    static RUNS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let run = RUNS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let domain = (100 + (std::process::id() * 2 + run) % 100).to_string();
    let node = spawn_node(profile, &domain, out, &[]);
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

/// A simulated recording, a codebook fitted on its frames, the ATV's profile using it (a live
/// node cannot fit one on a recording), and the maps `salon replay` makes of it.
struct Simulated {
    bag: PathBuf,
    profile: toml::Table,
    profile_path: PathBuf,
    replayed: Vec<u8>,
}

fn simulated(dir: &Path) -> Simulated {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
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
    let replay = dir.join("replay");
    salon(&["replay", "--bag", path(&bag), "--profile", path(&profile_path), "--out", path(&replay), "--quiet"]);
    let replayed = std::fs::read(replay.join("maps.mcap")).unwrap();
    Simulated { bag, profile, profile_path, replayed }
}

/// Skips (a notice) or, in CI, fails, when `why` is some reason the test cannot run here.
fn cannot_run(why: Option<String>) -> bool {
    let Some(why) = why else { return false };
    assert!(std::env::var("CI").as_deref() != Ok("true"), "{why}");
    eprintln!("NOTICE: skipped: {why}");
    true
}

#[test]
fn the_live_node_makes_the_maps_replay_makes_of_the_same_recording() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    if cannot_run(small_receive_buffers()) {
        return;
    }
    let dir = std::env::temp_dir().join(format!("salon-ros2-{}", std::process::id()));
    let Simulated { bag, profile, profile_path, replayed } = simulated(&dir);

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
    let missing = (!bag.exists()).then(|| format!("{} is missing", bag.display()));
    if cannot_run(small_receive_buffers().or(missing)) {
        return;
    }
    let out = std::env::temp_dir().join(format!("salon-ros1-play-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let husky = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../profiles/husky.toml");
    let domain = (200 + std::process::id() % 30).to_string();
    let node = spawn_node(&husky, &domain, &out, &[]);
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

/// The Fast DDS peer (`tools/ros2/fastdds_peer.cpp`): `$SALON_FASTDDS_PEER`, else
/// `target/fastdds_peer` (where CI builds it).
fn fastdds_peer() -> Result<PathBuf, String> {
    let peer = std::env::var_os("SALON_FASTDDS_PEER")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/fastdds_peer"));
    match peer.exists() {
        true => Ok(peer),
        false => Err(format!(
            "{} is missing: apt install libfastrtps-dev libfastcdr-dev, then g++ -O2 -std=c++17 \
             tools/ros2/fastdds_peer.cpp -o target/fastdds_peer -lfastrtps -lfastcdr",
            peer.display()
        )),
    }
}

/// The Fast DDS peer, where it and large receive buffers are there (else skipped, or failed in CI).
fn fastdds_peer_and_buffers() -> Option<PathBuf> {
    let peer = fastdds_peer();
    (!cannot_run(small_receive_buffers().or(peer.clone().err()))).then(|| peer.unwrap())
}

/// A record of the peer's files: u16 + topic, u16 + type, i64 log time, u32 + payload (LE).
fn write_record(out: &mut Vec<u8>, topic: &str, type_name: &str, log_time_ns: i64, cdr: &[u8]) {
    for s in [topic, type_name] {
        out.extend_from_slice(&(s.len() as u16).to_le_bytes());
        out.extend_from_slice(s.as_bytes());
    }
    out.extend_from_slice(&log_time_ns.to_le_bytes());
    out.extend_from_slice(&(cdr.len() as u32).to_le_bytes());
    out.extend_from_slice(cdr);
}

/// The payloads of a file of records.
fn read_payloads(mut rest: &[u8]) -> Vec<Vec<u8>> {
    fn take<'a>(rest: &mut &'a [u8], n: usize) -> &'a [u8] {
        let (head, tail) = rest.split_at(n);
        *rest = tail;
        head
    }
    let mut payloads = vec![];
    while !rest.is_empty() {
        for _ in 0..2 {
            let n = u16::from_le_bytes(take(&mut rest, 2).try_into().unwrap()) as usize;
            take(&mut rest, n);
        }
        take(&mut rest, 8);
        let n = u32::from_le_bytes(take(&mut rest, 4).try_into().unwrap()) as usize;
        payloads.push(take(&mut rest, n).to_vec());
    }
    payloads
}

/// eProsima Fast DDS, the default middleware of ROS 2 Humble and Jazzy, in both directions: it
/// plays the whole recording (sensor_msgs/Imu, Image, PointCloud2 and the rest) to the node,
/// which learns from it what `salon replay` learns from the file, and it receives the node's
/// nav_msgs/OccupancyGrid and grid_map_msgs/GridMap as the node wrote them.
#[test]
fn fast_dds_plays_the_recording_to_the_node_and_receives_its_maps_intact() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let Some(peer) = fastdds_peer_and_buffers() else { return };
    let dir = std::env::temp_dir().join(format!("salon-fastdds-{}", std::process::id()));
    let Simulated { bag, profile_path, replayed, .. } = simulated(&dir);
    // Every message of the recording, under its DDS names.
    let mut samples = vec![];
    for m in salon_io::Recording::open(&bag).unwrap() {
        let m = m.unwrap();
        let (topic, type_name) =
            (salon_pipeline::ros2::dds_topic(&m.channel.topic), salon_pipeline::ros2::dds_type(&m.channel.type_name));
        write_record(&mut samples, &topic, &type_name, m.log_time_ns, &m.data);
    }
    let samples_path = dir.join("samples.bin");
    std::fs::write(&samples_path, samples).unwrap();

    let domain = (50 + std::process::id() % 40).to_string(); // Fast DDS takes domains up to 232
    let out = dir.join("node");
    let node = spawn_node(&profile_path, &domain, &out, &[]);
    let maps = [
        ("rt/salon/costmap", "nav_msgs::msg::dds_::OccupancyGrid_", "/salon/costmap"),
        ("rt/salon/maps", "grid_map_msgs::msg::dds_::GridMap_", "/salon/maps"),
    ];
    let subscribers: Vec<_> = maps
        .iter()
        .map(|(topic, type_name, _)| {
            let file = dir.join(format!("{}.bin", topic.replace('/', "_")));
            let child = Command::new(&peer)
                .args(["subscribe", &domain, topic, type_name, path(&file), "30"])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            (child, file)
        })
        .collect();
    let played = Command::new(&peer).args(["publish", &domain, path(&samples_path)]).output().unwrap();
    let said = String::from_utf8_lossy(&played.stdout).to_string();
    assert!(played.status.success(), "fastdds_peer publish: {}{said}", String::from_utf8_lossy(&played.stderr));
    for line in ["rt/camera/image 100", "rt/lidar/points 100", "rt/imu/data 1000"] {
        assert!(said.contains(line), "{line} not in: {said}");
    }
    let node = node.wait_with_output().unwrap();
    assert!(node.status.success(), "salon node: {}", String::from_utf8_lossy(&node.stderr));
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    for row in [
        "| `/camera/image` | sensor_msgs/Image | 100 | 100 |",
        "| `/lidar/points` | sensor_msgs/PointCloud2 | 100 | 100 |",
        "| `/imu/data` | sensor_msgs/Imu | 1000 | 1000 |",
    ] {
        assert!(summary.contains(row), "{row} not in\n{summary}");
    }
    let live = std::fs::read(out.join("maps.mcap")).unwrap();
    assert!(live == replayed, "the node's maps from Fast DDS differ from the replay's\n{summary}");

    // What the node published, message by message, against what Fast DDS received.
    let mut published: std::collections::BTreeMap<String, Vec<Vec<u8>>> = Default::default();
    for m in salon_io::Recording::open(&out.join("maps.mcap")).unwrap() {
        let m = m.unwrap();
        published.entry(m.channel.topic.clone()).or_default().push(m.data);
    }
    for ((child, file), (topic, _, ros_topic)) in subscribers.into_iter().zip(maps) {
        let done = child.wait_with_output().unwrap();
        assert!(done.status.success(), "fastdds_peer subscribe {topic}: {}", String::from_utf8_lossy(&done.stderr));
        let received = read_payloads(&std::fs::read(&file).unwrap());
        let sent = &published[ros_topic];
        assert!(sent.len() >= 8, "{ros_topic}: {} maps", sent.len());
        assert!(
            received.len() * 10 >= sent.len() * 9,
            "{topic}: Fast DDS got {} of {} maps",
            received.len(),
            sent.len()
        );
        for (i, r) in received.iter().enumerate() {
            assert!(sent.contains(r), "{topic}: Fast DDS's map {i} ({} bytes) is not one the node published", r.len());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The row of `topic` in the summary's "Live" table: received, lost (queue full), unreadable,
/// publishers matched, publishers gone, incompatible QoS.
fn live_row(summary: &str, topic: &str) -> Vec<usize> {
    let live = summary.split("## Live").nth(1).unwrap_or_default();
    let row =
        live.lines().find(|l| l.starts_with(&format!("| `{topic}` |"))).unwrap_or_else(|| panic!("{topic}: {live}"));
    row.split('|').skip(2).filter_map(|c| c.trim().parse().ok()).collect()
}

/// What a ROS 2 graph does to a node, in one run: a second node on the same topics, a
/// publisher whose QoS one node's reader refuses, malformed samples, and a publisher that goes
/// away and comes back. Both nodes keep running and map the whole recording as `salon replay`
/// does; each case is counted in their summaries and warned about, naming the topic.
#[test]
fn the_node_keeps_running_through_what_a_graph_does_to_it() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let Some(peer) = fastdds_peer_and_buffers() else { return };
    let dir = std::env::temp_dir().join(format!("salon-graph-{}", std::process::id()));
    let Simulated { bag, profile_path, replayed, .. } = simulated(&dir);
    let last_log = salon_io::Recording::open(&bag).unwrap().map(|m| m.unwrap().log_time_ns).max().unwrap();
    // Malformed sensor_msgs/Imu: a CDR header, then 7 bytes where an Imu takes 320, sent by
    // two publishers one after the other, after the recording's last message.
    let malformed = |first_s: f64| {
        let mut file = vec![];
        for i in 0..5 {
            let log_time_ns = last_log + ((first_s + 0.1 * i as f64) * 1e9) as i64;
            let cdr = [0u8, 1, 0, 0, 7, 0, 0, 0, b'b', b'r', b'o'];
            write_record(&mut file, "rt/imu/data", "sensor_msgs::msg::dds_::Imu_", log_time_ns, &cdr);
        }
        file
    };
    let (first, second) = (dir.join("malformed1.bin"), dir.join("malformed2.bin"));
    std::fs::write(&first, malformed(0.2)).unwrap();
    std::fs::write(&second, malformed(1.2)).unwrap();

    let domain = (50 + (std::process::id() + 7) % 40).to_string();
    let node = |name: &str, extra: &[&str]| spawn_node(&profile_path, &domain, &dir.join(name), extra);
    let best_effort = node("best_effort", &["--until-idle", "10"]);
    let reliable = node("reliable", &["--until-idle", "10", "--reliable"]);
    let played = salon(&["replay", "--publish", "--bag", path(&bag), "--domain", &domain, "--discovery-wait", "4"]);
    assert!(String::from_utf8_lossy(&played.stdout).contains("/camera/image: 100"));
    for file in [&first, &second] {
        // A best-effort publisher: the reliable node's reader does not match it.
        let sent = Command::new(&peer).args(["publish", &domain, path(file), "best-effort"]).output().unwrap();
        assert!(sent.status.success(), "fastdds_peer: {}", String::from_utf8_lossy(&sent.stderr));
    }
    for (name, child) in [("best_effort", best_effort), ("reliable", reliable)] {
        let done = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&done.stderr).to_string();
        assert!(done.status.success(), "{name}: {stderr}");
        let out = dir.join(name);
        let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
        assert!(summary.contains("| `/camera/image` | sensor_msgs/Image | 100 | 100 |"), "{name}: {summary}");
        let live = std::fs::read(out.join("maps.mcap")).unwrap();
        assert!(live == replayed, "{name}: the maps differ from the replay's\n{summary}");
        let imu = live_row(&summary, "/imu/data");
        if name == "best_effort" {
            // The player's publisher and the two malformed ones matched, and went.
            assert_eq!(imu[0], 1010, "{summary}");
            assert!(imu[3] >= 3 && imu[4] >= 2, "publishers matched and gone: {imu:?}\n{summary}");
            let dropped: usize = summary
                .lines()
                .filter(|l| l.starts_with("| /imu/data: cannot decode"))
                .filter_map(|l| l.rsplit('|').nth(1)?.trim().parse::<usize>().ok())
                .sum();
            assert_eq!(dropped, 10, "the malformed samples dropped and counted\n{summary}");
            assert!(stderr.contains("dropped a message: /imu/data"), "{stderr}");
            assert!(stderr.contains("/imu/data: a publisher is gone"), "{stderr}");
        } else {
            assert_eq!(imu[0], 1000, "{summary}");
            assert!(imu[5] >= 1, "incompatible QoS counted: {imu:?}\n{summary}");
            assert!(stderr.contains("/imu/data: a publisher's QoS does not match"), "{stderr}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A receive buffer larger than the kernel allows: the node says so, naming the sysctl that
/// would allow it, and goes on.
#[test]
fn a_receive_buffer_the_kernel_caps_is_warned_about_naming_the_sysctl() {
    let max: usize = std::fs::read_to_string(RMEM).ok().and_then(|s| s.trim().parse().ok()).unwrap_or(0);
    if cannot_run((max == 0).then(|| format!("{RMEM} cannot be read"))) {
        return;
    }
    let wanted_mb = max / (1 << 20) + 1;
    let dir = std::env::temp_dir().join(format!("salon-rmem-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let husky = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../profiles/husky.toml");
    let mut profile: toml::Table = toml::from_str(&std::fs::read_to_string(husky).unwrap()).unwrap();
    let mut node = toml::Table::new();
    node.insert("receive_buffer_mb".into(), (wanted_mb as i64).into());
    profile.insert("node".into(), node.into());
    let profile_path = dir.join("husky.toml");
    std::fs::write(&profile_path, toml::to_string(&profile).unwrap()).unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_salon"))
        .args(["node", "--profile", path(&profile_path), "--domain", "99", "--max-seconds", "1"])
        .args(["--out", path(&dir.join("out"))])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    let advice = format!("sudo sysctl -w net.core.rmem_max={}", wanted_mb << 20);
    assert!(stderr.contains(&advice), "no `{advice}` in: {stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
