//! Every message of every real recording in ../shared/data/real decodes, with the
//! counts that folder's README gives (from Python's rosbags and mcap tools).

use salon_io::messages::{imu, odometry};
use salon_io::{RawMessage, Recording, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn real(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real").join(path)
}

/// The real data sits beside the checkout; without it these tests say so and pass, except in CI
/// (`CI=true`), where its absence is a failure.
fn have_real_data() -> bool {
    let present = real("").exists();
    if !present {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI: {} is missing", real("").display());
        eprintln!("NOTICE: {} is absent; skipping", real("").display());
    }
    present
}

const HUSKY_BAG: &str = "rosbag1/robot_localization/husky_outdoor_gps_test1.bag";
const HUSKY_MCAP: &str = "rosbag2_mcap_converted/husky_outdoor_gps_test1/husky_outdoor_gps_test1.mcap";
const MUSTANG_BAG: &str = "rosbag1/robot_localization/mustang_xsens_wheelodom_test1_groovy.bag";
const MUSTANG_MCAP: &str =
    "rosbag2_mcap_converted/mustang_xsens_wheelodom_test1_groovy/mustang_xsens_wheelodom_test1_groovy.mcap";
const JACKAL_BAG: &str = "rosbag1/robot_localization/jackal_test2.bag";

/// Reads everything, decoding each message; returns counts per topic and the messages.
fn read_all(path: &Path) -> (BTreeMap<String, usize>, Vec<(RawMessage, Value)>) {
    let mut counts = BTreeMap::new();
    let mut all = vec![];
    for m in Recording::open(path).unwrap() {
        let m = m.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let v =
            m.channel.decode(&m.data).unwrap_or_else(|e| panic!("{} on {}: {e}", m.channel.type_name, m.channel.topic));
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        all.push((m, v));
    }
    (counts, all)
}

fn expect(counts: &BTreeMap<String, usize>, expected: &[(&str, usize)]) {
    let expected: BTreeMap<String, usize> = expected.iter().map(|(t, n)| (t.to_string(), *n)).collect();
    assert_eq!(counts, &expected);
}

#[test]
fn husky_bag_and_mcap_decode_to_the_same_messages() {
    if !have_real_data() {
        return;
    }
    let (bag_counts, bag) = read_all(&real(HUSKY_BAG));
    let husky = [("/imu/data", 11865), ("/husky_velocity_controller/odom", 3952), ("/fix", 989)];
    expect(&bag_counts, &husky);
    let (mcap_counts, mcap) = read_all(&real(HUSKY_MCAP));
    expect(&mcap_counts, &husky);
    // ROS 1 and CDR decoders agree field by field (the ROS 1 header's `seq` aside), per topic in order.
    for topic in ["/imu/data", "/husky_velocity_controller/odom", "/fix"] {
        let a: Vec<_> = bag.iter().filter(|(m, _)| m.channel.topic == topic).collect();
        let b: Vec<_> = mcap.iter().filter(|(m, _)| m.channel.topic == topic).collect();
        for ((ma, va), (mb, vb)) in a.iter().zip(&b) {
            assert_eq!(ma.log_time_ns, mb.log_time_ns, "{topic}");
            let Value::Record(fa) = va else { panic!() };
            for (name, value) in fa {
                if name == "header" {
                    assert_eq!(value.at("stamp").unwrap(), vb.at("header.stamp").unwrap());
                    assert_eq!(value.at("frame_id").unwrap(), vb.at("header.frame_id").unwrap());
                } else {
                    assert_eq!(Some(value), vb.field(name), "{topic}.{name}");
                }
            }
        }
    }
    // The README: gravity on the IMU's +y axis; the Husky drives at 0.9–1.0 m/s.
    let samples: Vec<_> =
        mcap.iter().filter(|(m, _)| m.channel.topic == "/imu/data").map(|(_, v)| imu(v).unwrap()).collect();
    let mean_y = samples.iter().map(|s| s.accel_mps2[1]).sum::<f64>() / samples.len() as f64;
    assert!((mean_y - 9.8).abs() < 0.3, "mean a_y {mean_y}");
    let speeds: Vec<f64> = mcap
        .iter()
        .filter(|(m, _)| m.channel.topic == "/husky_velocity_controller/odom")
        .map(|(_, v)| odometry(v).unwrap().0.linear_velocity_mps[0])
        .collect();
    let mut sorted = speeds.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    assert!((0.85..=1.05).contains(&median), "median vx {median}");
}

/// ROS 1 messages re-encoded as ROS 2 CDR (what `salon replay --publish` sends of a ROS 1 bag)
/// are the bytes a third-party converter wrote into the MCAP copies, message for message.
#[test]
fn ros1_messages_as_cdr_are_the_converted_mcaps_bytes() {
    if !have_real_data() {
        return;
    }
    for (bag, mcap, types) in [(HUSKY_BAG, HUSKY_MCAP, 3), (MUSTANG_BAG, MUSTANG_MCAP, 2)] {
        let ros1: Vec<RawMessage> = Recording::open(&real(bag)).unwrap().map(Result::unwrap).collect();
        let ros2: Vec<RawMessage> = Recording::open(&real(mcap)).unwrap().map(Result::unwrap).collect();
        let mut convert = salon_io::schemas::Ros1ToCdr::default();
        let mut compared = BTreeMap::new();
        for topic in ros1.iter().map(|m| m.channel.topic.clone()).collect::<std::collections::BTreeSet<_>>() {
            let a: Vec<_> = ros1.iter().filter(|m| m.channel.topic == topic).collect();
            let b: Vec<_> = ros2.iter().filter(|m| m.channel.topic == topic).collect();
            assert_eq!(a.len(), b.len(), "{bag} {topic}");
            for (ma, mb) in a.iter().zip(&b) {
                let (type_name, cdr) = convert.convert(ma).unwrap_or_else(|e| panic!("{bag} {topic}: {e}"));
                assert_eq!(salon_io::msgdef::normalise(&type_name), mb.channel.type_name, "{bag} {topic}");
                assert!(cdr == mb.data, "{bag} {topic} at {}: our CDR differs from the converter's", ma.log_time_ns);
                *compared.entry(type_name).or_insert(0) += 1;
            }
        }
        assert_eq!(compared.len(), types, "{bag}: {compared:?}");
        assert_eq!(compared.values().sum::<usize>(), ros1.len(), "{bag}");
    }
    // A type salon has no ROS 2 definition of is refused by name.
    let custom = salon_io::Channel::new("/x", "my_msgs/Custom", "float64 a\n", Ok(salon_io::wire::Wire::Ros1));
    let m = RawMessage { channel: std::sync::Arc::new(custom), log_time_ns: 0, data: 1.5f64.to_le_bytes().to_vec() };
    let e = salon_io::schemas::Ros1ToCdr::default().convert(&m).unwrap_err().to_string();
    assert!(e.contains("`my_msgs/Custom` has no ROS 2 definition"), "{e}");
}

#[test]
fn mustang_and_jackal_decode_with_the_readme_counts() {
    if !have_real_data() {
        return;
    }
    let mustang = [
        ("/xsens/imu_data", 13334),
        ("/my_odometry2imu/imu_data", 13333),
        ("/wheel_odometry", 1294),
        ("/stereo_odometer/odometry", 1313),
    ];
    let (counts, bag) = read_all(&real(MUSTANG_BAG));
    expect(&counts, &mustang);
    let (counts, _) = read_all(&real(MUSTANG_MCAP));
    expect(&counts, &mustang);
    // The Xsens measures gravity; the other IMU topic is all zeros (README).
    let norm = |topic: &str| {
        let s: Vec<f64> = bag
            .iter()
            .filter(|(m, _)| m.channel.topic == topic)
            .map(|(_, v)| imu(v).unwrap().accel_mps2.iter().map(|a| a * a).sum::<f64>().sqrt())
            .collect();
        s.iter().sum::<f64>() / s.len() as f64
    };
    assert!((norm("/xsens/imu_data") - 9.81).abs() < 0.3);
    assert_eq!(norm("/my_odometry2imu/imu_data"), 0.0);
    let (counts, jackal) = read_all(&real(JACKAL_BAG));
    expect(&counts, &[("/imu/data", 3061), ("/jackal_velocity_controller/odom", 3060)]);
    // Stamps start near 47 s (README): a robot or sim clock.
    let first = jackal.iter().map(|(m, _)| m.log_time_ns).min().unwrap();
    assert!((40e9..60e9).contains(&(first as f64)), "{first}");
}

/// A prefix of the file gives back a prefix of the messages, then one error that says
/// where it stopped.
fn check_cut(path: &str, fraction: f64) {
    let bytes = std::fs::read(real(path)).unwrap();
    let full: Vec<RawMessage> = Recording::open(&real(path)).unwrap().map(|m| m.unwrap()).collect();
    let cut = (bytes.len() as f64 * fraction) as usize;
    let reader = Recording::from_reader(Box::new(std::io::Cursor::new(bytes[..cut].to_vec())), "cut").unwrap();
    let mut got = vec![];
    let mut error = None;
    for m in reader {
        match m {
            Ok(m) => got.push(m),
            Err(e) => {
                assert!(error.is_none(), "one error, then the end");
                error = Some(e.to_string());
            }
        }
    }
    let error = error.expect("a cut file reports the cut");
    assert!(error.contains("at byte") && error.contains("cut off"), "{error}");
    assert!(!got.is_empty() && got.len() < full.len());
    for (a, b) in got.iter().zip(&full) {
        assert_eq!((a.log_time_ns, &a.data, &a.channel.topic), (b.log_time_ns, &b.data, &b.channel.topic));
    }
    // Complete messages inside the cut chunk come back too: more than the whole chunks before the cut.
    let share = got.len() as f64 / full.len() as f64;
    assert!(share > fraction - 0.15, "{path}: {} of {} messages from {fraction} of the bytes", got.len(), full.len());
}

#[test]
fn cut_off_recordings_give_back_every_message_before_the_cut() {
    if !have_real_data() {
        return;
    }
    for fraction in [0.37, 0.61] {
        check_cut(HUSKY_MCAP, fraction);
        check_cut(HUSKY_BAG, fraction);
    }
}

#[test]
fn garbage_is_refused_and_corruption_is_reported() {
    if !have_real_data() {
        return;
    }
    let err = Recording::from_reader(Box::new(std::io::Cursor::new(b"hello world".to_vec())), "x.bin").err().unwrap();
    assert!(err.to_string().contains("neither an MCAP file nor a ROS 1 bag"), "{err}");
    let mut bytes = std::fs::read(real(HUSKY_MCAP)).unwrap();
    let n = bytes.len();
    for b in &mut bytes[n / 2..n / 2 + 64] {
        *b ^= 0x5A;
    }
    let reader = Recording::from_reader(Box::new(std::io::Cursor::new(bytes)), "flipped").unwrap();
    let results: Vec<_> = reader.collect();
    let errors: Vec<_> = results.iter().filter_map(|r| r.as_ref().err()).collect();
    assert_eq!(errors.len(), 1, "reading stops at the damage");
    assert!(results.len() > 1000, "messages before the damage come back");
}

#[test]
fn time_spans_come_from_the_index() {
    if !have_real_data() {
        return;
    }
    for path in [HUSKY_BAG, HUSKY_MCAP] {
        let (start, end) = salon_io::recording::time_span(&real(path)).unwrap();
        let (_, all) = read_all(&real(path));
        let first = all.iter().map(|(m, _)| m.log_time_ns).min().unwrap();
        let last = all.iter().map(|(m, _)| m.log_time_ns).max().unwrap();
        assert_eq!((start, end), (first, last), "{path}");
        // The README: 395.3 s.
        assert!(((end - start) as f64 * 1e-9 - 395.3).abs() < 0.2);
    }
}
