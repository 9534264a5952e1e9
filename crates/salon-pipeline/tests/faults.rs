//! Fault injection: a recording with one fault at a time, replayed in-process. For every fault
//! the replay must finish (no panic, no error), publish no NaN or infinite value in a known
//! cell of any map, count the fault by kind in its summary, and update its maps again within
//! 1 s of the fault's end (`docs/reliability.md`).

use salon_io::messages::grid_map_layer;
use salon_io::msgdef::Registry;
use salon_io::wire::{encode, Wire};
use salon_io::{RawMessage, Recording, Value};
use salon_pipeline::profile::Profile;
use salon_pipeline::sim_recording::{simulate, SimRun};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const S: i64 = 1_000_000_000;
const HOUR: i64 = 3600 * S;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("salon-faults-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One 20 s simulated ATV recording (camera, lidar, IMU, shock, odometry, TF), shared.
fn recording() -> &'static [RawMessage] {
    static MESSAGES: OnceLock<Vec<RawMessage>> = OnceLock::new();
    MESSAGES.get_or_init(|| {
        let out = temp("recording");
        simulate(&SimRun { camera_every: usize::MAX, ..SimRun::recording("offroad", 4, 20.0, &out) }).unwrap();
        let messages = Recording::open(&out.join("recording.mcap")).unwrap().map(|m| m.unwrap()).collect();
        // Held in memory from here on; the files would stay behind in the temp folder.
        let _ = std::fs::remove_dir_all(&out);
        messages
    })
}

/// A message's value, changed by `edit`, encoded again with the channel's own schema.
fn reencode(m: &RawMessage, edit: impl FnOnce(&mut Value)) -> Vec<u8> {
    let c = &m.channel;
    let mut value = c.decode(&m.data).unwrap();
    edit(&mut value);
    let registry = Registry::parse(&c.type_name, &c.schema).unwrap();
    encode(&value, &c.type_name, &registry, Wire::Cdr).unwrap()
}

/// The field at a dotted path, for editing.
fn field<'v>(v: &'v mut Value, path: &str) -> &'v mut Value {
    path.split('.').fold(v, |v, name| match v {
        Value::Record(fields) => &mut fields.iter_mut().find(|(n, _)| n == name).unwrap_or_else(|| panic!("{name}")).1,
        other => panic!("{name} of {other:?}"),
    })
}

fn set_stamp(v: &mut Value, stamp_ns: i64) {
    *field(v, "header.stamp") = salon_io::value::time_value(stamp_ns);
}

fn stamp(v: &mut Value) -> i64 {
    v.stamp_ns_at("header.stamp").unwrap()
}

/// What a fault does to one message: `None` keeps it, else the messages written instead
/// (log time, bytes).
type Fault<'a> = dyn Fn(&RawMessage, i64) -> Option<Vec<(i64, Vec<u8>)>> + 'a;

/// The recording with `fault` applied, as an MCAP file in `dir`.
fn faulty(dir: &Path, fault: &Fault<'_>) -> PathBuf {
    let path = dir.join("faulty.mcap");
    let options = salon_io::mcap::WriteOptions { compression: salon_io::Compression::None, ..Default::default() };
    let mut w =
        salon_io::mcap::McapWriter::new(std::io::BufWriter::new(std::fs::File::create(&path).unwrap()), options)
            .unwrap();
    let mut ids = std::collections::BTreeMap::new();
    let t0 = recording()[0].log_time_ns;
    for m in recording() {
        let c = &m.channel;
        let id =
            *ids.entry(c.topic.clone()).or_insert_with(|| w.add_channel(&c.topic, &c.type_name, &c.schema).unwrap());
        let out = fault(m, m.log_time_ns - t0).unwrap_or_else(|| vec![(m.log_time_ns, m.data.clone())]);
        for (log_time, bytes) in out {
            w.write(id, log_time.max(0) as u64, &bytes).unwrap();
        }
    }
    w.finish().unwrap();
    path
}

/// Replays `bag` with `profile` and checks what every fault must leave true; returns the
/// summary and the maps' stamps (s after the first message).
fn replay_and_check(name: &str, bag: &Path, profile: &Profile, fault_end_s: Option<f64>) -> (String, Vec<f64>) {
    let out = temp(&format!("{name}-out"));
    let report = salon_pipeline::replay::replay(bag, profile, &out, &mut |_, _| {})
        .unwrap_or_else(|e| panic!("{name}: the replay failed: {e:#}"));
    let mut stamps = vec![];
    let mut t0 = None;
    for m in Recording::open(&out.join("maps.mcap")).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/salon/maps" {
            continue;
        }
        let v = m.channel.decode(&m.data).unwrap();
        let known = grid_map_layer(&v, "known").unwrap();
        for layer in ["cost", "speed", "ood"] {
            let values = grid_map_layer(&v, layer).unwrap();
            let bad = values.iter().zip(&known).filter(|(x, &k)| k > 0.5 && !x.is_finite()).count();
            assert_eq!(bad, 0, "{name}: {bad} known cells of `{layer}` are NaN or infinite");
        }
        assert!(known.iter().all(|k| k.is_finite()), "{name}: the known layer");
        // In the clock the maps are stamped with (the sensors'), from the recording's start.
        let t = v.stamp_ns_at("header.stamp").unwrap() as f64 * 1e-9;
        stamps.push(t - *t0.get_or_insert(recording()[0].log_time_ns as f64 * 1e-9));
    }
    if let Some(end) = fault_end_s {
        // Maps again within 1 s of the fault's end (the replay makes one per second of recording).
        assert!(
            stamps.iter().any(|&t| t > end && t <= end + 1.0 + 1e-6),
            "{name}: no map within 1 s after {end} s: {stamps:?}"
        );
    }
    assert!(report.map_updates > 0, "{name}");
    // Checked: the outputs go (a failed check above keeps them for a look).
    let _ = std::fs::remove_dir_all(&out);
    (report.text, stamps)
}

fn atv() -> Profile {
    Profile::load(&repo().join("profiles/atv.toml")).unwrap()
}

/// A fault on `topic` from `from` to `to` seconds, replayed; the summary.
fn inject(name: &str, to: f64, fault: &Fault<'_>) -> String {
    let dir = temp(name);
    let bag = faulty(&dir, fault);
    let summary = replay_and_check(name, &bag, &atv(), Some(to)).0;
    // The faulty recording goes once checked (the huge-cloud one is over 200 MB).
    let _ = std::fs::remove_dir_all(&dir);
    summary
}

/// The number after `marker` in the summary's prose.
fn number_after(summary: &str, marker: &str) -> usize {
    let at = summary.find(marker).unwrap_or_else(|| panic!("`{marker}` in {summary}")) + marker.len();
    summary[at..].split(|c: char| !c.is_ascii_digit()).next().unwrap().parse().unwrap()
}

fn within(t: i64, from: f64, to: f64) -> bool {
    t >= (from * 1e9) as i64 && t < (to * 1e9) as i64
}

fn count(summary: &str, reason: &str) -> usize {
    let Some(at) = summary.find(reason) else { return 0 };
    let rest = &summary[at + reason.len()..];
    let cell = rest.split('|').nth(1).unwrap_or("").trim();
    cell.parse().unwrap_or(0)
}

#[test]
fn sensors_silent_for_half_a_second_to_ten_seconds() {
    for (topic, from, to) in
        [("/imu/data", 5.0, 5.5), ("/imu/data", 5.0, 15.0), ("/camera/image", 5.0, 8.0), ("/lidar/points", 5.0, 15.0)]
    {
        let name = format!("silent{}-{to}", topic.replace('/', "_"));
        let summary = inject(&name, to, &|m, t| (m.channel.topic == topic && within(t, from, to)).then(Vec::new));
        match topic {
            // A gap in the IMU: the roughness windows over it are skipped and counted.
            "/imu/data" => {
                let at = summary.find("skipped:").unwrap();
                let gaps: usize =
                    summary[at..].split(" with gaps").next().unwrap().rsplit(' ').next().unwrap().parse().unwrap();
                assert!(gaps > 0, "{name}: {summary}");
            }
            // Clouds without a recent frame are dropped, and counted.
            "/camera/image" => {
                assert!(count(&summary, "/lidar/points: no camera image within") > 0, "{name}: {summary}")
            }
            _ => {}
        }
        // Every silence is counted, with its length.
        let row = summary.lines().find(|l| l.starts_with(&format!("| `{topic}` | 1 | ")));
        let row = row.unwrap_or_else(|| panic!("{name}: {summary}"));
        let longest: f64 = row.rsplit('|').nth(1).unwrap().trim().parse().unwrap();
        assert!((longest - (to - from)).abs() < 0.15, "{name}: {row}");
    }
}

#[test]
fn clocks_that_jump_by_hours() {
    // The sensors' clock jumps (log times stay as recorded): two hours forward at 8 s; or
    // three hours forward at 4 s and two back at 8 s. Then one IMU stamp three hours ahead.
    for (name, jumps) in [("clock-forward", [(8, 2 * HOUR), (8, 2 * HOUR)]), ("clock-back", [(4, 3 * HOUR), (8, HOUR)])]
    {
        let shift =
            move |t: i64| jumps.iter().filter(|(from, _)| t >= from * S).map(|(_, j)| *j).next_back().unwrap_or(0);
        // The fault ends where the last new clock starts: at 8 s of the recording.
        let summary = inject(name, 8.0 + (shift(8 * S) / S) as f64, &|m, t| {
            let stamped = m.channel.topic != "/tf_static" && m.channel.topic != "/tf";
            (stamped && shift(t) != 0).then(|| {
                vec![(
                    m.log_time_ns,
                    reencode(m, |v| {
                        let s = stamp(v);
                        set_stamp(v, s + shift(t));
                    }),
                )]
            })
        });
        let back = usize::from(name == "clock-back");
        assert_eq!(count(&summary, "clock jumps forward (time series restarted)"), 1, "{name}: {summary}");
        assert_eq!(count(&summary, "clock jumps back (time series restarted)"), back, "{name}: {summary}");
        assert!(number_after(&summary, "Buffer: ") > 0, "{name}: {summary}");
    }
    let summary = inject("clock-glitch", 6.01, &|m, t| {
        (m.channel.topic == "/imu/data" && within(t, 6.0, 6.01)).then(|| {
            vec![(
                m.log_time_ns,
                reencode(m, |v| {
                    let s = stamp(v);
                    set_stamp(v, s + 3 * HOUR);
                }),
            )]
        })
    });
    // There and back again: two jumps, and the replay goes on.
    assert_eq!(count(&summary, "clock jumps forward (time series restarted)"), 1, "{summary}");
    assert_eq!(count(&summary, "clock jumps back (time series restarted)"), 1, "{summary}");
}

#[test]
fn nan_and_infinity_in_imu_odometry_and_points() {
    let summary = inject("nan-imu", 7.0, &|m, t| {
        (m.channel.topic == "/imu/data" && within(t, 5.0, 7.0)).then(|| {
            vec![(
                m.log_time_ns,
                reencode(m, |v| {
                    *field(v, "linear_acceleration.x") = Value::Float(f64::NAN);
                    *field(v, "angular_velocity.z") = Value::Float(f64::INFINITY);
                }),
            )]
        })
    });
    assert!(count(&summary, "/imu/data: rejected by the engine") > 150, "{summary}");
    let summary = inject("nan-odometry", 7.0, &|m, t| {
        (m.channel.topic == "/odom" && within(t, 5.0, 7.0))
            .then(|| vec![(m.log_time_ns, reencode(m, |v| *field(v, "pose.pose.position.x") = Value::Float(f64::NAN)))])
    });
    assert!(count(&summary, "/odom: rejected by the engine") > 10, "{summary}");
    let summary = inject("nan-points", 7.0, &|m, t| {
        (m.channel.topic == "/lidar/points" && within(t, 5.0, 7.0)).then(|| {
            vec![(
                m.log_time_ns,
                reencode(m, |v| {
                    if let Value::Bytes(data) = field(v, "data") {
                        // Every third point's x is NaN, every fifth's z infinite.
                        let step = 16;
                        for (i, p) in data.chunks_exact_mut(step).enumerate() {
                            if i % 3 == 0 {
                                p[0..4].copy_from_slice(&f32::NAN.to_le_bytes());
                            }
                            if i % 5 == 0 {
                                p[8..12].copy_from_slice(&f32::INFINITY.to_le_bytes());
                            }
                        }
                    }
                }),
            )]
        })
    });
    assert!(count(&summary, "/lidar/points: points with a NaN or infinite coordinate left out") >= 10, "{summary}");
}

#[test]
fn images_of_the_wrong_size_or_encoding() {
    // The camera's intrinsics change mid-run (a 160 × 120 image), then an encoding nobody reads.
    let summary = inject("image-size", 7.0, &|m, t| {
        (m.channel.topic == "/camera/image" && within(t, 5.0, 7.0)).then(|| {
            vec![(
                m.log_time_ns,
                reencode(m, |v| {
                    *field(v, "width") = Value::UInt(160);
                    *field(v, "height") = Value::UInt(120);
                    *field(v, "step") = Value::UInt(480);
                    *field(v, "data") = Value::Bytes(vec![90; 160 * 120 * 3]);
                }),
            )]
        })
    });
    assert!(count(&summary, "/camera/image: image is 160 × 120, the profile's camera 320 × 240") > 10, "{summary}");
    let summary = inject("image-encoding", 7.0, &|m, t| {
        (m.channel.topic == "/camera/image" && within(t, 5.0, 7.0))
            .then(|| vec![(m.log_time_ns, reencode(m, |v| *field(v, "encoding") = Value::Str("yuv422".into())))])
    });
    assert!(summary.contains("encoding `yuv422` is not supported"), "{summary}");
}

#[test]
fn empty_clouds_and_a_cloud_of_ten_million_points() {
    let summary = inject("empty-clouds", 7.0, &|m, t| {
        (m.channel.topic == "/lidar/points" && within(t, 5.0, 7.0)).then(|| {
            vec![(
                m.log_time_ns,
                reencode(m, |v| {
                    *field(v, "width") = Value::UInt(0);
                    *field(v, "row_step") = Value::UInt(0);
                    *field(v, "data") = Value::Bytes(vec![]);
                }),
            )]
        })
    });
    assert!(count(&summary, "/lidar/points: empty clouds (nothing to fuse)") >= 15, "{summary}");
    let summary = inject("huge-cloud", 6.1, &|m, t| {
        (m.channel.topic == "/lidar/points" && within(t, 6.0, 6.1)).then(|| {
            vec![(
                m.log_time_ns,
                reencode(m, |v| {
                    let n = 10_000_000usize;
                    let mut data = Vec::with_capacity(16 * n);
                    for i in 0..n {
                        // A fan of points ahead of the sensor, 2–40 m away.
                        let (a, r) = ((i % 3600) as f32 * 1e-3 - 1.8, 2.0 + (i / 3600) as f32 * 0.0137);
                        for c in [r * a.cos(), r * a.sin(), -1.5f32, 0.0] {
                            data.extend_from_slice(&c.to_le_bytes());
                        }
                    }
                    *field(v, "width") = Value::UInt(n as u64);
                    *field(v, "height") = Value::UInt(1);
                    *field(v, "row_step") = Value::UInt(16 * n as u64);
                    *field(v, "data") = Value::Bytes(data);
                }),
            )]
        })
    });
    assert!(summary.contains("Map updates:"), "{summary}");
}

#[test]
fn unknown_frames_and_a_late_tf() {
    let summary = inject("unknown-frame", 7.0, &|m, t| {
        (m.channel.topic == "/lidar/points" && within(t, 5.0, 7.0))
            .then(|| vec![(m.log_time_ns, reencode(m, |v| *field(v, "header.frame_id") = Value::Str("ghost".into())))])
    });
    assert!(count(&summary, "/lidar/points: no transform joins `ghost` to `base_link`") >= 15, "{summary}");
    // The static transforms arrive 5 s late: the clouds before them are dropped and counted.
    let summary = inject("late-tf", 5.0, &|m, _| {
        (m.channel.topic == "/tf_static").then(|| vec![(m.log_time_ns + 5 * S, m.data.clone())])
    });
    assert!(summary.contains("/lidar/points: no transform joins"), "{summary}");
}

#[test]
fn duplicated_and_reordered_messages() {
    // Every odometry message twice, and each IMU message swapped with its neighbour's log time.
    let summary = inject("duplicates", 10.0, &|m, t| {
        within(t, 5.0, 10.0).then(|| match m.channel.topic.as_str() {
            "/odom" => vec![(m.log_time_ns, m.data.clone()), (m.log_time_ns, m.data.clone())],
            "/imu/data" => {
                vec![(m.log_time_ns + if (t / 10_000_000) % 2 == 0 { 10_000_000 } else { -10_000_000 }, m.data.clone())]
            }
            _ => vec![(m.log_time_ns, m.data.clone())],
        })
    });
    assert!(count(&summary, "/odom: duplicate (same log time and bytes as an earlier message)") > 40, "{summary}");
}

#[test]
fn faults_in_the_real_husky_recording() {
    let dir = repo().join("../shared/data/real/rosbag2_mcap_converted/husky_outdoor_gps_test1");
    if !dir.exists() {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI: {} is missing", dir.display());
        return;
    }
    let messages: Vec<RawMessage> = Recording::open(&dir).unwrap().map(|m| m.unwrap()).collect();
    let profile = Profile::load(&repo().join("profiles/husky.toml")).unwrap();
    let t0 = messages[0].log_time_ns;
    let out = temp("husky");
    let path = out.join("faulty.mcap");
    let mut w = salon_io::mcap::McapWriter::new(std::fs::File::create(&path).unwrap(), Default::default()).unwrap();
    let mut ids = std::collections::BTreeMap::new();
    let (imu, odometry) = (profile.topics.imu.clone(), profile.topics.odometry.clone());
    for m in &messages {
        let c = &m.channel;
        let id =
            *ids.entry(c.topic.clone()).or_insert_with(|| w.add_channel(&c.topic, &c.type_name, &c.schema).unwrap());
        let t = m.log_time_ns - t0;
        let (topic, data) = (&c.topic, &m.data);
        let bytes = if *topic == imu && within(t, 2.0, 3.0) {
            // NaN accelerations.
            reencode(m, |v| *field(v, "linear_acceleration.z") = Value::Float(f64::NAN))
        } else if *topic == odometry && within(t, 4.0, 5.0) {
            // The clock an hour ahead.
            reencode(m, |v| {
                let s = stamp(v);
                set_stamp(v, s + HOUR);
            })
        } else {
            data.clone()
        };
        if *topic == imu && within(t, 6.0, 8.0) {
            continue; // silent IMU
        }
        w.write(id, m.log_time_ns as u64, &bytes).unwrap();
        if *topic == odometry && within(t, 8.0, 9.0) {
            w.write(id, m.log_time_ns as u64, &bytes).unwrap(); // duplicated
        }
    }
    w.finish().unwrap();
    let (summary, _) = replay_and_check("husky", &path, &profile, None);
    let _ = std::fs::remove_dir_all(&out);
    assert!(count(&summary, &format!("{imu}: rejected by the engine")) > 0, "{summary}");
    assert!(count(&summary, &format!("{odometry}: duplicate")) > 0, "{summary}");
}
