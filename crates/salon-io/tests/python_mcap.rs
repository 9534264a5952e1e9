//! What we write, read by the official Python MCAP libraries (`mcap`, `mcap-ros2-support`): an
//! independent reader that seeks through our summary, checks our CRCs, parses our schema texts and
//! decodes our CDR. Skipped with a NOTICE where those libraries are not installed
//! (`pip install mcap mcap-ros2-support`), except in CI (`CI=true`, which installs them), where
//! their absence is a failure.

use salon_io::mcap::{McapWriter, WriteOptions};
use salon_io::messages::*;
use salon_io::schemas::MessageType;
use salon_io::Compression;
use std::path::Path;
use std::process::Command;

fn python_has_mcap() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import mcap, mcap_ros2"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI: python3 with `mcap` and `mcap-ros2-support` is missing (pip install mcap mcap-ros2-support)"
        );
        eprintln!("NOTICE: python3 with `mcap` and `mcap-ros2-support` is absent; skipping");
    }
    ok
}

#[test]
fn the_official_python_reader_decodes_every_type_we_write() {
    if !python_has_mcap() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("salon-io-python-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, compression) in [("zstd", Compression::Zstd), ("lz4", Compression::Lz4), ("none", Compression::None)] {
        let path = dir.join(format!("{name}.mcap"));
        let mut w = McapWriter::new(
            std::fs::File::create(&path).unwrap(),
            WriteOptions { compression, chunk_bytes: 50_000, summary: true },
        )
        .unwrap();
        let mut add = |topic: &str, root: &'static str| {
            let t = MessageType::new(root).unwrap();
            (w.add_channel(topic, &t.name, &t.schema).unwrap(), t)
        };
        let grid = add("/maps", "grid_map_msgs/GridMap");
        let occ = add("/costmap", "nav_msgs/OccupancyGrid");
        let img = add("/image", "sensor_msgs/Image");
        let cloud = add("/points", "sensor_msgs/PointCloud2");
        let imu_t = add("/imu", "sensor_msgs/Imu");
        let odo = add("/odom", "nav_msgs/Odometry");
        let tf = add("/tf", "tf2_msgs/TFMessage");
        let shock = add("/shock", "racepak/RpShockSensors");
        let twist = add("/cmd", "geometry_msgs/TwistStamped");
        let (nx, ny) = (4, 3);
        let cost: Vec<f32> = (0..nx * ny).map(|k| k as f32 * 0.1).collect();
        let speed: Vec<f32> = (0..nx * ny).map(|k| 5.0 - k as f32 * 0.25).collect();
        let known: Vec<bool> = (0..nx * ny).map(|k| k % 3 != 0).collect();
        for step in 0..20i64 {
            let t = 1_000_000_000 + step * 100_000_000;
            let layers = GridLayers {
                stamp_ns: t,
                frame: "odom",
                size: [nx, ny],
                resolution_m: 0.5,
                origin_m: [10.0, -4.0],
                z_m: 0.0,
                layers: vec![("cost", &cost), ("speed", &speed)],
            };
            let mut write = |(id, ty): &(u16, MessageType), v: &salon_io::Value| {
                w.write(*id, t as u64, &ty.encode(v).unwrap()).unwrap()
            };
            write(&grid, &grid_map_value(&layers).unwrap());
            write(&occ, &occupancy_value(&layers, &cost, &known, 1.0));
            let image = salon_core::image::RgbImage::new(8, 2, (0..48).map(|i| i as u8).collect()).unwrap();
            write(&img, &image_value(t, "cam", &image));
            write(&cloud, &point_cloud_value(t, "lidar", &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]));
            let s = salon_core::ImuSample { stamp_ns: t, accel_mps2: [0.5, -0.25, 9.75], gyro_rps: [0.0; 3] };
            write(&imu_t, &imu_value(&s, "imu"));
            let o = salon_core::Odometry {
                stamp_ns: t,
                position_m: [step as f64, 2.0, 0.5],
                orientation: [1.0, 0.0, 0.0, 0.0],
                linear_velocity_mps: [1.5, 0.0, 0.0],
                angular_velocity_rps: [0.0; 3],
            };
            write(&odo, &odometry_value(&o, "odom", "base_link"));
            let transform = StampedTransform {
                stamp_ns: t,
                parent: "odom".into(),
                child: "base_link".into(),
                translation: [1.0, 0.0, 0.0],
                rotation: [1.0, 0.0, 0.0, 0.0],
            };
            write(&tf, &tf_value(&[transform]));
            write(&shock, &shock_value(t, "base_link", 0.125));
            write(&twist, &twist_stamped_value(t, "base_link", &[2.5, 0.0, 0.0, 0.0, 0.0, 0.1]));
        }
        w.finish().unwrap();
        let o = Command::new("python3")
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/check/mcap_python.py"))
            .arg(&path)
            .output()
            .unwrap();
        assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(j["statistics"]["message_count"], 180, "{name}");
        assert_eq!(j["statistics"]["channel_count"], 9);
        assert_eq!(j["statistics"]["end"], 1_000_000_000i64 + 19 * 100_000_000);
        let topics = &j["topics"];
        for t in ["/maps", "/costmap", "/image", "/points", "/imu", "/odom", "/tf", "/shock", "/cmd"] {
            assert_eq!(topics[t]["count"], 20, "{name} {t}");
        }
        let g = &topics["/maps"]["last"];
        assert_eq!(g["layers"], serde_json::json!(["cost", "speed"]));
        assert_eq!(g["dims"], serde_json::json!([["column_index", 3, 12], ["row_index", 4, 4]]));
        assert_eq!(g["centre"], serde_json::json!([11.0, -3.25]));
        // Flat element 0 is grid_map's (row 0, column 0) = our cell (i = 3, j = 2), index 2·4 + 3 = 11.
        assert!((g["first"][0].as_f64().unwrap() - cost[11] as f64).abs() < 1e-6);
        assert!((g["sums"][1].as_f64().unwrap() - speed.iter().map(|&v| v as f64).sum::<f64>()).abs() < 1e-4);
        let c = &topics["/costmap"]["last"];
        assert_eq!((c["width"].as_i64(), c["height"].as_i64(), c["unknown"].as_i64()), (Some(4), Some(3), Some(4)));
        let expected_sum: i64 = cost
            .iter()
            .zip(&known)
            .map(|(&v, &k)| if k { (100.0 * (v as f64).min(1.0)).round() as i64 } else { -1 })
            .sum();
        assert_eq!(c["sum"].as_i64(), Some(expected_sum));
        assert_eq!(topics["/image"]["last"]["sum"].as_i64(), Some((0..48).sum()));
        assert_eq!(topics["/points"]["last"]["points"], 2);
        assert_eq!(topics["/imu"]["last"]["accel"], serde_json::json!([0.5, -0.25, 9.75]));
        assert_eq!(topics["/odom"]["last"]["position"], serde_json::json!([19.0, 2.0, 0.5]));
        assert_eq!(topics["/tf"]["last"]["frames"], serde_json::json!([["odom", "base_link"]]));
        assert_eq!(topics["/shock"]["last"]["rear_left"], 0.125);
        assert_eq!(topics["/cmd"]["last"]["vx"], 2.5);
    }
}
