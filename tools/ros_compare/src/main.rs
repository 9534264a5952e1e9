//! salon-io beside two crates the ecosystem offers for what it also does by hand:
//!
//! - ROS 1 bags: salon-io's `Recording` against the `rosbag` crate (memory-mapped, chunk by
//!   chunk), on every `.bag` of the real data: messages read (they must agree on a whole file),
//!   the time to read them all (median of the repeats, interleaved), and what each reads from
//!   copies cut at 50 % and 90 % (a panic counts as a crash);
//! - CDR: decoding every `sensor_msgs/Imu` of the real Husky MCAP, salon-io from the schema the
//!   file carries (to its `Value`, then to an IMU sample) against `cdr-encoding` into a serde
//!   struct written for the type, and each on the same payloads cut in half.
//!
//! `cargo run --release --manifest-path tools/ros_compare/Cargo.toml -- [--repeats N] [DATA]`
//! (DATA: `../shared/data/real` by default).

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Messages salon-io reads from `path` before its first error.
fn with_salon(path: &Path) -> (usize, Option<String>) {
    let recording = match salon_io::Recording::open(path) {
        Ok(r) => r,
        Err(e) => return (0, Some(e.to_string())),
    };
    let mut n = 0;
    for m in recording {
        match m {
            Ok(m) => {
                std::hint::black_box(m.data.len());
                n += 1;
            }
            Err(e) => return (n, Some(e.to_string())),
        }
    }
    (n, None)
}

/// Messages the `rosbag` crate reads from `path` before its first error.
fn with_rosbag(path: &Path) -> (usize, Option<String>) {
    let bag = match rosbag::RosBag::new(path) {
        Ok(b) => b,
        Err(e) => return (0, Some(e.to_string())),
    };
    let mut n = 0;
    for record in bag.chunk_records() {
        match record {
            Ok(rosbag::ChunkRecord::Chunk(chunk)) => {
                for m in chunk.messages() {
                    match m {
                        Ok(rosbag::MessageRecord::MessageData(d)) => {
                            std::hint::black_box(d.data.len());
                            n += 1;
                        }
                        Ok(rosbag::MessageRecord::Connection(_)) => {}
                        Err(e) => return (n, Some(e.to_string())),
                    }
                }
            }
            Ok(rosbag::ChunkRecord::IndexData(_)) => {}
            Err(e) => return (n, Some(e.to_string())),
        }
    }
    (n, None)
}

/// At most 90 characters of `text`, with no table separators.
fn short(text: &str) -> String {
    text.trim_start_matches([' ', ':', ')']).chars().take(90).collect::<String>().replace('|', "/")
}

/// A reader's result, or the panic it raised.
fn guarded(read: impl FnOnce() -> (usize, Option<String>)) -> String {
    match catch_unwind(AssertUnwindSafe(read)) {
        Ok((n, None)) => format!("{n} (whole)"),
        // The file's name says nothing here: keep what follows it.
        Ok((n, Some(e))) => format!("{n} ({})", short(e.rsplit(".cut").next().unwrap_or(&e))),
        Err(panic) => {
            let why = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            format!("CRASH (panicked: {})", short(&why))
        }
    }
}

#[derive(serde::Deserialize)]
#[allow(dead_code)]
struct Time {
    sec: i32,
    nanosec: u32,
}
#[derive(serde::Deserialize)]
#[allow(dead_code)]
struct Header {
    stamp: Time,
    frame_id: String,
}
#[derive(serde::Deserialize)]
#[allow(dead_code)]
struct Imu {
    header: Header,
    orientation: [f64; 4],
    orientation_covariance: [f64; 9],
    angular_velocity: [f64; 3],
    angular_velocity_covariance: [f64; 9],
    linear_acceleration: [f64; 3],
    linear_acceleration_covariance: [f64; 9],
}

fn with_cdr_encoding(payload: &[u8]) -> Result<[f64; 6], String> {
    // The 4-byte encapsulation header first: little-endian plain CDR is 00 01.
    if payload.len() < 4 || payload[..2] != [0, 1] {
        return Err("not little-endian CDR".into());
    }
    let (imu, _) =
        cdr_encoding::from_bytes::<Imu, byteorder::LittleEndian>(&payload[4..]).map_err(|e| e.to_string())?;
    let (a, g) = (imu.linear_acceleration, imu.angular_velocity);
    Ok([a[0], a[1], a[2], g[0], g[1], g[2]])
}

fn with_salon_cdr(channel: &salon_io::Channel, payload: &[u8]) -> Result<[f64; 6], String> {
    let value = channel.decode(payload).map_err(|e| e.to_string())?;
    let s = salon_io::messages::imu(&value).map_err(|e| e.to_string())?;
    Ok([s.accel_mps2[0], s.accel_mps2[1], s.accel_mps2[2], s.gyro_rps[0], s.gyro_rps[1], s.gyro_rps[2]])
}

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut repeats = 7;
    if let Some(i) = args.iter().position(|a| a == "--repeats") {
        repeats = args.get(i + 1).and_then(|n| n.parse().ok()).expect("--repeats N");
        args.drain(i..i + 2);
    }
    let data = PathBuf::from(args.first().cloned().unwrap_or_else(|| "../shared/data/real".into()));
    let mut bags: Vec<PathBuf> = std::fs::read_dir(data.join("rosbag1"))
        .expect("DATA/rosbag1")
        .flat_map(|d| std::fs::read_dir(d.unwrap().path()).unwrap())
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "bag"))
        .collect();
    bags.sort();
    std::panic::set_hook(Box::new(|_| {}));

    println!("| bag | messages | salon-io (ms, median of {repeats}) | rosbag crate (ms) | salon-io / rosbag |");
    println!("|---|---:|---:|---:|---:|");
    let mut cuts = String::new();
    let scratch = std::env::temp_dir().join(format!("ros-compare-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    for bag in &bags {
        let name = bag.file_name().unwrap().to_string_lossy().into_owned();
        let (ours, theirs) = (with_salon(bag), with_rosbag(bag));
        assert_eq!(ours.0, theirs.0, "{name}: the readers disagree ({ours:?} vs {theirs:?})");
        let (mut t_ours, mut t_theirs) = (vec![], vec![]);
        for _ in 0..repeats {
            let t = Instant::now();
            std::hint::black_box(with_salon(bag));
            t_ours.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            std::hint::black_box(with_rosbag(bag));
            t_theirs.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let (a, b) = (median(t_ours), median(t_theirs));
        println!("| {name} | {} | {a:.1} | {b:.1} | {:.2} |", ours.0, a / b);
        let bytes = std::fs::read(bag).unwrap();
        for (what, share) in [("cut at 50 %", 0.5), ("cut at 90 %", 0.9)] {
            let cut = scratch.join(format!("{name}.cut"));
            std::fs::write(&cut, &bytes[..(bytes.len() as f64 * share) as usize]).unwrap();
            cuts += &format!(
                "| {name} | {what} | {} | {} |\n",
                guarded(|| with_salon(&cut)),
                guarded(|| with_rosbag(&cut))
            );
        }
    }
    println!("\n| bag | copy | salon-io: messages (why it stopped) | rosbag crate |");
    println!("|---|---|---|---|");
    print!("{cuts}");

    // CDR: every IMU message of the Husky MCAP.
    let husky = data.join("rosbag2_mcap_converted/husky_outdoor_gps_test1");
    let imus: Vec<salon_io::RawMessage> = salon_io::Recording::open(&husky)
        .expect("the Husky MCAP")
        .map(|m| m.unwrap())
        .filter(|m| m.channel.type_name == "sensor_msgs/Imu")
        .collect();
    let channel = imus[0].channel.clone();
    for m in &imus {
        assert_eq!(with_salon_cdr(&channel, &m.data), with_cdr_encoding(&m.data), "the decoders disagree");
    }
    let (mut t_ours, mut t_theirs) = (vec![], vec![]);
    for _ in 0..repeats {
        let t = Instant::now();
        for m in &imus {
            std::hint::black_box(with_salon_cdr(&channel, &m.data)).unwrap();
        }
        t_ours.push(t.elapsed().as_secs_f64() * 1e6 / imus.len() as f64);
        let t = Instant::now();
        for m in &imus {
            std::hint::black_box(with_cdr_encoding(&m.data)).unwrap();
        }
        t_theirs.push(t.elapsed().as_secs_f64() * 1e6 / imus.len() as f64);
    }
    let (a, b) = (median(t_ours), median(t_theirs));
    println!("\n| CDR: {} sensor_msgs/Imu of the Husky MCAP | salon-io, from the file's schema | cdr-encoding, a serde struct |", imus.len());
    println!("|---|---:|---:|");
    println!("| µs per message (median of {repeats}) | {a:.2} | {b:.2} |");
    let halves = |decode: &dyn Fn(&[u8]) -> Result<[f64; 6], String>| {
        let (mut refused, mut crashed) = (0, 0);
        for m in &imus {
            match catch_unwind(AssertUnwindSafe(|| decode(&m.data[..m.data.len() / 2]))) {
                Ok(Err(_)) => refused += 1,
                Ok(Ok(_)) => {}
                Err(_) => crashed += 1,
            }
        }
        format!("{refused} refused, {crashed} crashed")
    };
    println!(
        "| each payload cut in half | {} | {} |",
        halves(&|p| with_salon_cdr(&channel, p)),
        halves(&|p| with_cdr_encoding(p))
    );
    let _ = std::fs::remove_dir_all(&scratch);
}
