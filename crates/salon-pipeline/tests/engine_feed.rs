//! The one driver: readings in the order a source gives them, into the engine, with scans
//! described by the latest camera frame. Checked against the describer called directly.

use salon_core::codebook::KMeansConfig;
use salon_core::transform::Rigid;
use salon_core::{ImuSample, Salon, SalonConfig};
use salon_pipeline::describe::Describer;
use salon_pipeline::engine_feed::{EngineFeed, Fed, Reading};
use salon_pipeline::robots::{engine_config, for_world};
use salon_pipeline::scenario::{figure_eight_follower, scenario};
use salon_pipeline::sim_source::scan_readings;
use salon_sim::sim::{SensorEvent, Simulator};
use salon_sim::vehicle::Command;
use salon_vision::spec::BackboneSpec;

fn simulator() -> Simulator {
    let atv = for_world("offroad", None).unwrap();
    let (world, vehicle, sensors) = scenario("offroad", &atv, 7).unwrap();
    let (start, _) = figure_eight_follower(&world, 5.0, 1.0).unwrap();
    Simulator::new(world, vehicle, sensors, start, 7).unwrap()
}

fn describer(sim: &Simulator) -> Describer {
    let backbone = BackboneSpec::default().build().unwrap();
    let frame = sim.render_camera();
    let kmeans = KMeansConfig { k: 4, ..KMeansConfig::default() };
    let codebook = salon_vision::labels::fit_codebook(&[frame], backbone.as_ref(), 2000, &kmeans).unwrap();
    Describer { backbone, codebook, residual_max: None, projection: Default::default() }
}

#[test]
fn a_scan_is_described_with_the_latest_frame_and_fused() {
    let mut sim = simulator();
    let describer = describer(&sim);
    let atv = for_world("offroad", None).unwrap();
    let mut driver = EngineFeed::new(Salon::new(engine_config(&atv, None), 4).unwrap(), Some(&describer), Some(0.15));
    // Half a second standing still: the engine has its pose (the map centres on it).
    for _ in 0..50 {
        for event in sim.advance(&Command::default()) {
            if let SensorEvent::Odometry(o) = event {
                assert!(matches!(driver.feed(Reading::Odometry(o)), Ok(Fed::Used)));
            }
        }
    }
    let stamp = sim.stamp_ns();
    let [camera, scan] = scan_readings(&sim, stamp);
    // Before any frame: refused, and nothing stored.
    let [_, early] = scan_readings(&sim, stamp);
    assert_eq!(driver.feed(early).err().as_deref(), Some("no camera image yet"));
    assert!(driver.engine.bev().known_cells().0.is_empty());
    driver.feed(camera).unwrap();
    let Reading::Scan(boxed) = &scan else { unreachable!() };
    let expected = {
        let frame = sim.render_camera();
        let features = describer.features(&frame, &sim.sensors.camera.intrinsics()).unwrap();
        describer
            .describe(&features, &boxed.points, &boxed.camera_from_points, &boxed.world_from_points.unwrap())
            .unwrap()
    };
    let Ok(Fed::Described { scan: described, fused }) = driver.feed(scan) else { panic!("the scan was not described") };
    assert_eq!(described.descriptors, expected.descriptors);
    assert_eq!(described.points_world, expected.points_world);
    assert!(fused > 100 && !driver.engine.bev().known_cells().0.is_empty(), "{fused} points fused");
    // A scan a second after the frame is refused (the frame is older than 0.15 s).
    let [_, late] = scan_readings(&sim, stamp + 1_000_000_000);
    assert!(driver.feed(late).err().is_some_and(|e| e.contains("within 0.15 s")));
}

#[test]
fn with_a_vision_latency_frames_wait_busy_ones_are_skipped_and_points_move_with_the_robot() {
    let mut sim = simulator();
    let describer = describer(&sim);
    let atv = for_world("offroad", None).unwrap();
    let engine = Salon::new(engine_config(&atv, None), 4).unwrap();
    let mut driver = EngineFeed::new(engine, Some(&describer), Some(0.15)).with_vision_latency(0.3).unwrap();
    assert!(EngineFeed::new(Salon::new(SalonConfig::default(), 4).unwrap(), None, None)
        .with_vision_latency(-1.0)
        .is_err());
    // Driving at 4 m/s, odometry fed as it comes; a camera frame and a scan every 0.1 s.
    let forward = Command { speed_mps: 4.0, ..Command::default() };
    let step = |sim: &mut Simulator, driver: &mut EngineFeed| {
        for _ in 0..10 {
            for event in sim.advance(&forward) {
                if let SensorEvent::Odometry(o) = event {
                    driver.feed(Reading::Odometry(o)).unwrap();
                }
            }
        }
    };
    step(&mut sim, &mut driver);
    let (frame_stamp, frame_pose) = (sim.stamp_ns(), sim.odometry_pose());
    let frame = sim.render_camera();
    let [camera, _] = scan_readings(&sim, frame_stamp);
    assert!(matches!(driver.feed(camera), Ok(Fed::Used)));
    let mut skipped = 0;
    for i in 1..=3 {
        step(&mut sim, &mut driver);
        let [camera, scan] = scan_readings(&sim, sim.stamp_ns());
        // The first frame is in work until 0.3 s after its time: these frames are skipped,
        // and the scans before that have no finished frame.
        skipped += matches!(driver.feed(camera), Ok(Fed::Ignored)) as usize;
        if i < 3 {
            assert_eq!(driver.feed(scan).err().as_deref(), Some("no camera image yet"));
        } else {
            // 0.3 s later the frame is done: the scan is described with it, its points put
            // into the camera where the odometry had it at the frame's time.
            let Reading::Scan(boxed) = &scan else { unreachable!() };
            let world_from_points = boxed.world_from_points.unwrap();
            let camera_then = frame_pose.compose(&sim.sensors.camera.robot_from_camera());
            let expected = {
                let features = describer.features(&frame, &sim.sensors.camera.intrinsics()).unwrap();
                let camera_from_points = camera_then.inverse().compose(&world_from_points);
                describer.describe(&features, &boxed.points, &camera_from_points, &world_from_points).unwrap()
            };
            // Without the move (the calibration's camera_from_points) the points would land
            // where the robot has driven since (about a metre on): other pixels, other descriptors.
            let unmoved = {
                let features = describer.features(&frame, &sim.sensors.camera.intrinsics()).unwrap();
                describer.describe(&features, &boxed.points, &boxed.camera_from_points, &world_from_points).unwrap()
            };
            let Ok(Fed::Described { scan: described, .. }) = driver.feed(scan) else { panic!("not described") };
            assert_eq!(described.points_world, expected.points_world);
            // The engine's pose comes from the odometry messages, the test's from the simulator
            // directly: a point on a pixel's edge may fall either side, so nearly all agree.
            assert_eq!(described.descriptors.len(), expected.descriptors.len());
            let agree =
                described.descriptors.iter().zip(&expected.descriptors).filter(|(a, b)| (*a - *b).abs() < 1e-4).count();
            assert!(
                agree as f64 >= 0.99 * expected.descriptors.len() as f64,
                "{agree} of {}",
                expected.descriptors.len()
            );
            assert_ne!(unmoved.descriptors, expected.descriptors);
        }
    }
    assert_eq!(skipped, 2, "frames at 0.1 and 0.2 s after the first are skipped; the one at 0.3 s is taken");
}

#[test]
fn proprioception_goes_where_the_engine_learns_from() {
    let mut imu_driver = EngineFeed::new(Salon::new(SalonConfig::default(), 4).unwrap(), None, None);
    let twists = || Reading::Twists { stamp_ns: 0, commanded: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0], measured: [0.9; 6] };
    assert!(matches!(imu_driver.feed(twists()), Ok(Fed::Ignored)));
    let imu = ImuSample { stamp_ns: 0, accel_mps2: [0.0, 0.0, 9.8], gyro_rps: [0.0; 3] };
    assert!(matches!(imu_driver.feed(Reading::Imu(imu)), Ok(Fed::Used)));
    // A sample with NaN is the engine's to refuse; the driver says so.
    let bad = ImuSample { stamp_ns: 1, accel_mps2: [f64::NAN, 0.0, 9.8], gyro_rps: [0.0; 3] };
    assert!(imu_driver.feed(Reading::Imu(bad)).err().is_some_and(|e| e.starts_with("rejected by the engine")));
    // Without a describer, scans are refused.
    let scan = salon_pipeline::engine_feed::RangeScan {
        stamp_ns: 2,
        points: vec![[1.0, 0.0, 0.0]],
        camera_from_points: Rigid::IDENTITY,
        base_from_points: Rigid::IDENTITY,
        world_from_points: None,
    };
    assert!(imu_driver.feed(Reading::Scan(Box::new(scan))).err().is_some_and(|e| e.contains("no codebook")));
}

#[test]
fn a_recording_comes_out_in_log_time_order_within_its_window_and_late_messages_are_counted() {
    use salon_io::schemas::TypedWriter;
    use salon_pipeline::engine_feed::Source;
    use salon_pipeline::recording::{Outcome, RecordingSource};
    let dir = std::env::temp_dir().join(format!("salon-pipeline-window-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Log times (s), as written: 1.2 before 1.1 (inside the 0.5 s window), then 3.0, which
    // releases everything up to 2.5, then 1.05, too late for the window.
    let written = [1.0, 1.2, 1.1, 3.0, 1.05];
    let stamps_of = |summary: bool| {
        let path = dir.join(format!("imu-{summary}.mcap"));
        let file = std::fs::File::create(&path).unwrap();
        let options = salon_io::mcap::WriteOptions { summary, ..Default::default() };
        let mut w = TypedWriter::new(file, options, &[("/imu/data", "sensor_msgs/Imu")]).unwrap();
        for t in written {
            let stamp_ns = (t * 1e9) as i64;
            let sample = ImuSample { stamp_ns, accel_mps2: [0.0, 0.0, 9.8], gyro_rps: [0.0; 3] };
            w.write(0, stamp_ns, &salon_io::messages::imu_value(&sample, "base_link")).unwrap();
        }
        w.finish().unwrap();
        let profile = salon_pipeline::profile::Profile::default();
        assert_eq!(profile.replay.reorder_window_s, 0.5);
        let mut source = RecordingSource::open(&path, &profile, false, false).unwrap();
        let (mut out, mut stamps) = (vec![], vec![]);
        while source.poll(&mut out).unwrap() {
            assert_eq!(source.last.take().map(|(_, o)| o), Some(Outcome::Used));
            for r in out.drain(..) {
                let Reading::Imu(s) = r else { panic!("an IMU message gave another reading") };
                stamps.push(s.stamp_ns);
            }
        }
        assert_eq!(source.messages_read, 5);
        (stamps, source.dropped.get("/imu/data: arrived later than the reorder window").copied())
    };
    // Without a summary the file is read in its own order, sorted within the window.
    let ns = |t: &[f64]| t.iter().map(|t| (t * 1e9) as i64).collect::<Vec<_>>();
    assert_eq!(stamps_of(false), (ns(&[1.0, 1.1, 1.2, 3.0]), Some(1)));
    // With one, by its index: every message, in log-time order.
    assert_eq!(stamps_of(true), (ns(&[1.0, 1.05, 1.1, 1.2, 3.0]), None));
}
