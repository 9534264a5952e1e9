//! `salon sim` → `salon replay` end to end in-process, real recordings, robot profiles, and
//! bad input.

use salon_io::messages::grid_map_layer;
use salon_io::Recording;
use salon_pipeline::profile::Profile;
use salon_pipeline::sim_recording::{simulate, SimRun};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// An empty folder under the system's temporary directory, unique to this test process.
fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("salon-pipeline-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The real data sits beside the checkout; without it those tests say so and pass, except in
/// CI (`CI=true`), where its absence is a failure.
fn have_real_data() -> bool {
    let dir = repo().join("../shared/data/real");
    if !dir.exists() {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI: {} is missing", dir.display());
        eprintln!("NOTICE: {} is absent; skipping", dir.display());
    }
    dir.exists()
}

/// One 20 s simulated ATV recording, shared by the tests.
fn recording() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let out = temp("replay-sim");
        let run = SimRun { camera_every: 1000, ..SimRun::recording("offroad", 3, 20.0, &out) };
        simulate(&run).unwrap();
        out.join("recording.mcap")
    })
}

/// The replay's summary, or its error with every cause.
fn replay(bag: &Path, profile: &Path, out: &Path) -> Result<String, String> {
    let profile = Profile::load(profile).map_err(|e| e.to_string())?;
    salon_pipeline::replay::replay(bag, &profile, out, &mut |_, _| {}).map(|r| r.text).map_err(|e| format!("{e:#}"))
}

fn ok(r: &Result<String, String>) -> String {
    r.clone().unwrap_or_else(|e| panic!("{e}"))
}

fn number_after(text: &str, marker: &str) -> usize {
    let at = text.find(marker).unwrap_or_else(|| panic!("`{marker}` in {text}")) + marker.len();
    text[at..].split(|c: char| !c.is_ascii_digit()).next().unwrap().parse().unwrap()
}

#[test]
fn a_simulated_recording_replays_to_deterministic_maps_that_follow_the_terrain() {
    let profile = repo().join("profiles/atv.toml");
    let (a, b) = (temp("replay-a"), temp("replay-b"));
    let summary = ok(&replay(recording(), &profile, &a));
    ok(&replay(recording(), &profile, &b));
    let bytes = std::fs::read(a.join("maps.mcap")).unwrap();
    assert_eq!(bytes, std::fs::read(b.join("maps.mcap")).unwrap(), "two runs give byte-identical maps");
    assert!(summary.contains("0 dropped"), "{summary}");
    let updates = number_after(&summary, "Map updates: ");
    assert!(updates >= 18, "{summary}");
    assert!(std::fs::read_dir(a.join("snapshots")).unwrap().count() >= 4);

    let mut grids = vec![];
    let (mut occupancy, mut overlays) = (None, 0);
    for m in Recording::open(&a.join("maps.mcap")).unwrap() {
        let m = m.unwrap();
        let v = m.channel.decode(&m.data).unwrap();
        match m.channel.topic.as_str() {
            "/salon/maps" => grids.push(v),
            "/salon/costmap" => occupancy = Some(v),
            "/salon/camera_costmap" => {
                assert_eq!((v.i64_at("width").unwrap(), v.i64_at("height").unwrap()), (320, 240));
                overlays += 1;
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    assert_eq!(grids.len(), updates);
    assert_eq!(overlays, updates);
    let last = grids.last().unwrap();
    let cost = grid_map_layer(last, "cost").unwrap();
    let known = grid_map_layer(last, "known").unwrap();
    let ood = grid_map_layer(last, "ood").unwrap();
    assert!(grid_map_layer(last, "speed").unwrap().iter().all(|s| s.is_finite()));
    // The OccupancyGrid is the same cost, scaled to 0–100, unknown −1 (origin cell first, x fastest).
    let occupancy = occupancy.unwrap();
    let data = occupancy.bytes_at("data").unwrap();
    for (k, &o) in data.iter().enumerate() {
        let expected = if known[k] > 0.5 { (100.0 * cost[k].clamp(0.0, 1.0)).round() as i8 } else { -1 };
        assert_eq!(o as i8, expected, "cell {k}");
    }

    // Against the simulator's ground truth: known cells of rougher classes cost more.
    let world =
        salon_sim::world::World::generate(salon_sim::world::WorldConfig::preset("offroad").unwrap(), 3).unwrap();
    let vehicle = salon_sim::vehicle::VehicleConfig::atv();
    let roughness = Profile::load(&profile).unwrap().salon.roughness;
    let n = (known.len() as f64).sqrt() as usize;
    let resolution = last.f64_at("info.resolution").unwrap();
    let origin = [
        last.f64_at("info.pose.position.x").unwrap() - 0.5 * n as f64 * resolution,
        last.f64_at("info.pose.position.y").unwrap() - 0.5 * n as f64 * resolution,
    ];
    let mut per_class: std::collections::BTreeMap<usize, (f64, usize)> = Default::default();
    for k in 0..known.len() {
        if known[k] < 0.5 || ood[k] > 0.5 {
            continue;
        }
        let (x, y) = (origin[0] + ((k % n) as f64 + 0.5) * resolution, origin[1] + ((k / n) as f64 + 0.5) * resolution);
        let class = world.class_at(x, y);
        if world.config.classes[class].lethal {
            continue;
        }
        let e = per_class.entry(class).or_default();
        e.0 += cost[k] as f64;
        e.1 += 1;
    }
    let mut classes: Vec<(f64, f64, &str)> = per_class
        .iter()
        .filter(|(_, (_, count))| *count >= 30)
        .map(|(&c, (sum, count))| {
            (
                salon_sim::sim::expected_roughness(&world, &vehicle, c, 4.0, &roughness),
                sum / *count as f64,
                world.config.classes[c].name.as_str(),
            )
        })
        .collect();
    classes.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert!(classes.len() >= 2, "{classes:?}");
    let (smooth, rough) = (classes.first().unwrap(), classes.last().unwrap());
    assert!(rough.1 > smooth.1, "the roughest class seen costs more than the smoothest: {classes:?}");
}

#[test]
fn the_real_husky_bag_and_its_mcap_copy_replay_to_the_same_maps() {
    if !have_real_data() {
        return;
    }
    let profile = repo().join("profiles/husky.toml");
    let data = repo().join("../shared/data/real");
    let (a, b) = (temp("replay-husky-bag"), temp("replay-husky-mcap"));
    let summary = ok(&replay(&data.join("rosbag1/robot_localization/husky_outdoor_gps_test1.bag"), &profile, &a));
    ok(&replay(&data.join("rosbag2_mcap_converted/husky_outdoor_gps_test1"), &profile, &b));
    assert_eq!(std::fs::read(a.join("maps.mcap")).unwrap(), std::fs::read(b.join("maps.mcap")).unwrap());
    // README counts: 11 865 IMU and 3 952 odometry messages are used, the 989 GPS fixes are not.
    assert!(summary.contains("16806 messages read") && summary.contains("15817 used"), "{summary}");
    assert!(summary.contains("| `/fix` | sensor_msgs/NavSatFix | 989 | 0 |"), "{summary}");
    assert_eq!(number_after(&summary, "Map updates: "), 395, "one per second of 395.3 s");
}

#[test]
fn the_husky_imu_extrinsic_puts_gravity_up() {
    if !have_real_data() {
        return;
    }
    let profile = Profile::load(&repo().join("profiles/husky.toml")).unwrap();
    let base_from_imu = profile.calibration.imu_extrinsic.unwrap().rigid();
    let bag = repo().join("../shared/data/real/rosbag1/robot_localization/husky_outdoor_gps_test1.bag");
    let (mut sum, mut n) = ([0.0; 3], 0.0);
    for m in Recording::open(&bag).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/imu/data" {
            let s = salon_io::messages::imu(&m.channel.decode(&m.data).unwrap()).unwrap();
            let r = base_from_imu.rotate(s.accel_mps2);
            (0..3).for_each(|k| sum[k] += r[k]);
            n += 1.0;
        }
    }
    assert!((sum[2] / n - 9.8).abs() < 0.3 && (sum[0] / n).abs() < 1.0 && (sum[1] / n).abs() < 1.0, "{sum:?}");
}

#[test]
fn the_committed_profiles_are_what_salon_profile_prints() {
    for v in ["atv", "wheelchair", "quadruped"] {
        let printed = salon_pipeline::robots::sim_profile_toml(v).unwrap();
        let file = std::fs::read_to_string(repo().join(format!("profiles/{v}.toml"))).unwrap();
        assert_eq!(printed, file, "regenerate with `salon profile --sim {v} > profiles/{v}.toml`");
    }
    Profile::load(&repo().join("profiles/husky.toml")).unwrap();
}

#[test]
fn a_vision_latency_skips_the_frames_that_come_while_vision_is_busy() {
    let dir = temp("replay-latency");
    let atv = std::fs::read_to_string(repo().join("profiles/atv.toml")).unwrap();
    assert!(atv.contains("vision_latency_s = 0.0"));
    // Camera at 10 Hz, 0.2 s per frame: the frame 0.1 s after a taken one is skipped, the one
    // 0.2 s after is taken: every second frame of the 200, and the clouds before the first
    // frame is done have none.
    let late = dir.join("late.toml");
    std::fs::write(&late, atv.replace("vision_latency_s = 0.0", "vision_latency_s = 0.2")).unwrap();
    let summary = ok(&replay(recording(), &late, &dir.join("late")));
    assert_eq!(number_after(&summary, "(`replay.vision_latency_s`): "), 100, "{summary}");
    assert_eq!(number_after(&summary, "/lidar/points: no camera image yet | "), 2, "{summary}");
    assert!(number_after(&summary, "Points fused: ") > 100_000, "{summary}");
    let plain = ok(&replay(recording(), &repo().join("profiles/atv.toml"), &dir.join("plain")));
    assert!(!plain.contains("skipped while vision"), "{plain}");
    // A negative latency is refused by name.
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, atv.replace("vision_latency_s = 0.0", "vision_latency_s = -0.1")).unwrap();
    assert!(replay(recording(), &bad, &dir.join("bad")).unwrap_err().contains("replay.vision_latency_s"));
}

#[test]
fn bad_input_is_reported_and_the_replay_goes_on_where_it_can() {
    let dir = temp("replay-bad");
    let atv = std::fs::read_to_string(repo().join("profiles/atv.toml")).unwrap();
    // A cut-off copy: the maps up to the cut, and the summary says where reading stopped.
    let bytes = std::fs::read(recording()).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let summary = ok(&replay(&cut, &repo().join("profiles/atv.toml"), &dir.join("cut")));
    assert!(summary.contains("Reading stopped early") && summary.contains("at byte"), "{summary}");
    assert!(number_after(&summary, "Map updates: ") >= 5, "{summary}");
    // A topic that is not in the recording, and a frame with no transform to it.
    let odd = dir.join("odd.toml");
    std::fs::write(
        &odd,
        atv.replace("shock = \"/shock\"", "shock = \"/nowhere\"")
            .replace("points = \"\"", "points = \"no_such_frame\""),
    )
    .unwrap();
    let summary = ok(&replay(recording(), &odd, &dir.join("odd")));
    assert!(summary.contains("topic `/nowhere` named in the profile is not in the recording"), "{summary}");
    let clouds = number_after(&summary, "/lidar/points: no transform joins `no_such_frame` to `base_link` | ");
    assert_eq!(clouds, 200, "every cloud of 20 s at 10 Hz: {summary}");
    // A typo in the profile: refused with its name and line.
    let typo = dir.join("typo.toml");
    std::fs::write(&typo, atv.replace("shock_field =", "shock_feild =")).unwrap();
    let err = replay(recording(), &typo, &dir.join("typo")).unwrap_err();
    let line = atv.lines().position(|l| l.starts_with("shock_field")).unwrap() + 1;
    assert!(err.contains("shock_feild") && err.contains(&format!("line {line}")), "{err}");
    // Nothing usable: a clear failure that lists what the recording holds.
    if !have_real_data() {
        return;
    }
    let husky = repo().join("../shared/data/real/rosbag2_mcap_converted/husky_outdoor_gps_test1");
    let err = replay(&husky, &repo().join("profiles/atv.toml"), &dir.join("none")).unwrap_err();
    assert!(err.contains("nothing could be done") && err.contains("/fix"), "{err}");
    // Not a recording at all.
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not a recording").unwrap();
    let err = replay(&junk, &repo().join("profiles/atv.toml"), &dir.join("junk")).unwrap_err();
    assert!(err.contains("neither an MCAP file nor a ROS 1 bag"), "{err}");
}

/// The recording written again with each second's messages in reverse order of their log
/// times (MCAP allows any order; equal times keep theirs) and every IMU message written twice.
fn shuffled_with_duplicates(source: &Path, out: &Path) -> usize {
    let messages: Vec<_> = Recording::open(source).unwrap().map(|m| m.unwrap()).collect();
    let mut writer = salon_io::mcap::McapWriter::new(
        std::io::BufWriter::new(std::fs::File::create(out).unwrap()),
        salon_io::mcap::WriteOptions { chunk_bytes: 1 << 18, ..Default::default() },
    )
    .unwrap();
    let mut channels = std::collections::BTreeMap::new();
    for m in &messages {
        let c = &m.channel;
        channels
            .entry(c.topic.clone())
            .or_insert_with(|| writer.add_channel(&c.topic, &c.type_name, &c.schema).unwrap());
    }
    let mut written = 0;
    let mut start = 0;
    while start < messages.len() {
        let second = messages[start].log_time_ns.div_euclid(1_000_000_000);
        let end =
            start + messages[start..].iter().take_while(|m| m.log_time_ns.div_euclid(1_000_000_000) == second).count();
        // Runs of equal log time, latest run first, each run in its own order.
        let mut runs: Vec<&[salon_io::RawMessage]> =
            messages[start..end].chunk_by(|a, b| a.log_time_ns == b.log_time_ns).collect();
        runs.reverse();
        for m in runs.into_iter().flatten() {
            let copies = if m.channel.topic == "/imu/data" { 2 } else { 1 };
            for _ in 0..copies {
                writer.write(channels[&m.channel.topic], m.log_time_ns as u64, &m.data).unwrap();
                written += 1;
            }
        }
        start = end;
    }
    writer.finish().unwrap();
    written
}

#[test]
fn messages_written_out_of_order_and_twice_replay_like_the_ordered_recording() {
    let dir = temp("replay-shuffled");
    let shuffled = dir.join("shuffled.mcap");
    let written = shuffled_with_duplicates(recording(), &shuffled);
    let original: Vec<_> = Recording::open(recording()).unwrap().map(|m| m.unwrap()).collect();
    let imu = original.iter().filter(|m| m.channel.topic == "/imu/data").count();
    assert_eq!(written, original.len() + imu);
    // Read by its index, the file comes out in log-time order.
    let read: Vec<_> = Recording::open(&shuffled).unwrap().map(|m| m.unwrap()).collect();
    assert_eq!(read.len(), written);
    assert!(read.windows(2).all(|w| w[0].log_time_ns <= w[1].log_time_ns), "not in log-time order");
    // The replay drops exactly the copies and makes the same maps, byte for byte.
    let profile = repo().join("profiles/atv.toml");
    let ordered = ok(&replay(recording(), &profile, &dir.join("ordered")));
    let summary = ok(&replay(&shuffled, &profile, &dir.join("shuffled")));
    assert!(!summary.contains("reorder window"), "{summary}");
    assert_eq!(
        number_after(&summary, "/imu/data: duplicate (same log time and bytes as an earlier message) | "),
        imu,
        "{summary}"
    );
    assert_eq!(number_after(&summary, "Buffer: "), number_after(&ordered, "Buffer: "));
    assert!(number_after(&ordered, "Buffer: ") > 0, "{ordered}");
    let maps = |d: &str| std::fs::read(dir.join(d).join("maps.mcap")).unwrap();
    assert!(maps("ordered") == maps("shuffled"), "the maps differ");
}

/// `maps.mcap` of a replay run on a pool of `threads` threads.
fn maps_with_threads(bag: &Path, profile: &Path, threads: usize, out: &Path) -> Vec<u8> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    let dir = out.join(format!("threads-{threads}"));
    pool.install(|| ok(&replay(bag, profile, &dir)));
    std::fs::read(dir.join("maps.mcap")).unwrap()
}

#[test]
fn replays_are_bit_identical_at_one_two_and_four_threads() {
    let mut cases = vec![(recording().to_path_buf(), repo().join("profiles/atv.toml"))];
    if have_real_data() {
        let real = repo().join("../shared/data/real");
        cases.push((real.join("rosbag2_mcap_converted/husky_outdoor_gps_test1"), repo().join("profiles/husky.toml")));
        cases.push((
            real.join("rosbag1/robot_localization/husky_outdoor_gps_test1.bag"),
            repo().join("profiles/husky.toml"),
        ));
    }
    for (i, (bag, profile)) in cases.iter().enumerate() {
        let out = temp(&format!("threads-{i}"));
        let one = maps_with_threads(bag, profile, 1, &out);
        assert!(!one.is_empty());
        for threads in [2, 4] {
            assert!(
                maps_with_threads(bag, profile, threads, &out) == one,
                "{}: {threads} threads differ",
                bag.display()
            );
        }
    }
}
