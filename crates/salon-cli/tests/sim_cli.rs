//! `salon sim` end to end: the files it writes, and that `salon roughness` reads its IMU stream.

mod common;

use common::{salon, temp};

#[test]
fn sim_writes_the_streams_and_its_imu_feeds_roughness() {
    let out = temp("sim");
    let o = salon(&[
        "sim",
        "--world",
        "offroad",
        "--seed",
        "3",
        "--duration",
        "4",
        "--camera-every",
        "20",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "imu.csv",
        "odometry.csv",
        "camera.csv",
        "lidar.csv",
        "truth.csv",
        "meta.toml",
        "world.png",
        "camera/000000.png",
        "lidar/000000.bin",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let imu = std::fs::read_to_string(out.join("imu.csv")).unwrap();
    assert_eq!(imu.lines().count(), 1 + 400, "4 s of 100 Hz IMU");
    let lidar = std::fs::read_to_string(out.join("lidar.csv")).unwrap();
    let first: Vec<&str> = lidar.lines().nth(1).unwrap().split(',').collect();
    let points: usize = first[2].parse().unwrap();
    assert_eq!(std::fs::metadata(out.join(first[1])).unwrap().len() as usize, points * 12);
    // The simulated IMU (with its 50 Hz shock column) goes straight into `salon roughness`.
    let cfg = out.join("sim_roughness.toml");
    std::fs::write(&cfg, "[roughness]\nnormalise = {}\npost_clip_terms = []\noffset = 0.0\nscale = 1.0\n[[roughness.terms]]\nsignal = \"az\"\nweight = 1.0\nf_min_hz = 2.0\nf_max_hz = 30.0\n").unwrap();
    let r = salon(&["roughness", "--imu", out.join("imu.csv").to_str().unwrap(), "--config", cfg.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(String::from_utf8(r.stdout).unwrap().lines().count() > 20);
    // Same seed, same bytes.
    let again = temp("sim-again");
    assert!(salon(&[
        "sim",
        "--world",
        "offroad",
        "--seed",
        "3",
        "--duration",
        "4",
        "--camera-every",
        "20",
        "--out",
        again.to_str().unwrap()
    ])
    .status
    .success());
    for f in ["imu.csv", "odometry.csv", "lidar/000003.bin", "camera/000000.png"] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(again.join(f)).unwrap(),
            "{f} differs between runs"
        );
    }
}

#[test]
fn sim_refuses_unknown_worlds_and_vehicles() {
    let o = salon(&["sim", "--world", "moon", "--out", temp("moon").to_str().unwrap()]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("moon"));
    let o = salon(&["sim", "--vehicle", "tank", "--out", temp("tank").to_str().unwrap()]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("tank"));
}

#[test]
fn worlds_and_robots_from_toml_are_checked_field_by_field() {
    let dir = temp("toml");
    std::fs::create_dir_all(&dir).unwrap();
    let printed = salon(&["sim", "--print-config"]);
    assert!(printed.status.success());
    let text = String::from_utf8(printed.stdout).unwrap();
    let split = text.find("# robot").unwrap();
    let (world, vehicle) = (&text[..split], &text[split..]);
    let (w, v) = (dir.join("world.toml"), dir.join("robot.toml"));
    // A smaller world from the printed preset runs.
    std::fs::write(
        &w,
        world.replace("size_m = 200.0", "size_m = 120.0").replace("course_radius_m = 35.0", "course_radius_m = 20.0"),
    )
    .unwrap();
    std::fs::write(&v, vehicle).unwrap();
    let out = dir.join("out");
    let o = salon(&[
        "sim",
        "--world",
        w.to_str().unwrap(),
        "--robot",
        v.to_str().unwrap(),
        "--duration",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Impossible ones are refused with the field's name.
    for (file, text, field) in [
        (&w, world.replace("size_m = 200.0", "size_m = -5.0"), "world.size_m"),
        (&w, world.replacen("class = \"short_grass\"", "class = \"lava\"", 1), "lava"),
        (
            &v,
            vehicle.replacen("contact_points_m = [[2.0, 0.65]", "contact_points_m = [[9.0, 0.65]", 1),
            "vehicle.contact_points_m[0]",
        ),
    ] {
        std::fs::write(file, &text).unwrap();
        let o = salon(&[
            "sim",
            "--world",
            w.to_str().unwrap(),
            "--robot",
            v.to_str().unwrap(),
            "--duration",
            "1",
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!o.status.success() && err.contains(field), "expected an error naming {field}: {err}");
        std::fs::write(&w, world).unwrap();
        std::fs::write(&v, vehicle).unwrap();
    }
}

#[test]
fn sim_classes_writes_a_class_id_image_per_frame_indexing_meta_classes() {
    let out = temp("sim-classes");
    let o = salon(&[
        "sim",
        "--seed",
        "2",
        "--duration",
        "2",
        "--camera-every",
        "10",
        "--classes",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let meta: toml::Value = std::fs::read_to_string(out.join("meta.toml")).unwrap().parse().unwrap();
    let classes: Vec<&str> = meta["classes"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
    assert_eq!(classes.len(), meta["lethal"].as_array().unwrap().len());
    assert!(classes.contains(&"rutted_grass") && classes.contains(&"tree"), "{classes:?}");
    let (w, h) = (meta["camera"]["width"].as_integer().unwrap(), meta["camera"]["height"].as_integer().unwrap());
    for frame in ["000000", "000010"] {
        let bytes = std::fs::read(out.join(format!("classes/{frame}.png"))).unwrap();
        let mut reader = png::Decoder::new(bytes.as_slice()).read_info().unwrap();
        let mut ids = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut ids).unwrap();
        assert_eq!((info.width as i64, info.height as i64, info.color_type), (w, h, png::ColorType::Grayscale));
        // Sky at the top row's middle, the trail the robot starts on at the bottom row's middle,
        // and every other id a class of the list.
        let at = |x: i64, y: i64| ids[(y * w + x) as usize];
        assert_eq!(at(w / 2, 0), 255, "{frame}: the top of the image is not sky");
        assert_eq!(classes[at(w / 2, h - 1) as usize], "trail", "{frame}");
        assert!(ids.iter().all(|&id| id == 255 || (id as usize) < classes.len()));
    }
}
