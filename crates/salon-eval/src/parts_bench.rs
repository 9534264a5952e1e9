//! Speed of the parts the loop is built from: the simulator and the backbone.

use anyhow::Result;
use salon_sim::sim::{SensorEvent, Simulator};
use salon_vision::spec::BackboneSpec;
use std::fmt::Write as _;
use std::time::{Duration, Instant};

/// The simulator alone (no files written): every camera frame rendered, every scan taken.
pub fn bench_sim(world_name: &str, seed: u64, duration: f64) -> Result<String> {
    let mut out = String::new();
    let t = Instant::now();
    let robot = salon_pipeline::robots::for_world(world_name, None)?;
    let (world, vehicle, sensors) = salon_pipeline::scenario::scenario(world_name, &robot, seed)?;
    let generation = t.elapsed();
    let speed = 0.4 * vehicle.max_speed_mps;
    let (start, mut follower) = salon_pipeline::scenario::figure_eight_follower(&world, 3.0 * speed, speed)?;
    let mut sim = Simulator::new(world, vehicle, sensors, start, seed)?;
    let steps = (duration * sim.sensors.imu_rate_hz).round() as usize;
    let (mut physics, mut camera, mut range) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
    let (mut frames, mut scans, mut points) = (0, 0, 0);
    let total = Instant::now();
    for _ in 0..steps {
        let t = Instant::now();
        let command = follower.command(&sim.state, &sim.vehicle);
        let events = sim.advance(&command);
        physics += t.elapsed();
        for e in events {
            match e {
                SensorEvent::CameraDue { .. } => {
                    let t = Instant::now();
                    std::hint::black_box(sim.render_camera());
                    camera += t.elapsed();
                    frames += 1;
                }
                SensorEvent::RangeDue { .. } => {
                    let t = Instant::now();
                    points += std::hint::black_box(sim.range_scan()).0.len();
                    range += t.elapsed();
                    scans += 1;
                }
                _ => {}
            }
        }
    }
    let wall = total.elapsed().as_secs_f64();
    let c = &sim.sensors.camera;
    let _ = writeln!(out, "## salon bench sim --world {world_name} --seed {seed} --duration {duration}\n");
    let _ = writeln!(
        out,
        "threads: {}; world generation {:.2} s\n",
        rayon::current_num_threads(),
        generation.as_secs_f64()
    );
    let _ = writeln!(out, "| part | wall time | per call |");
    let _ = writeln!(out, "|---|---|---|");
    let _ = writeln!(
        out,
        "| physics + IMU + odometry ({} steps at {} Hz) | {:.2} s | {:.1} µs |",
        steps,
        sim.sensors.imu_rate_hz,
        physics.as_secs_f64(),
        physics.as_secs_f64() * 1e6 / steps as f64
    );
    let _ = writeln!(
        out,
        "| camera {}×{} ({frames} frames) | {:.2} s | {:.2} ms |",
        c.width,
        c.height,
        camera.as_secs_f64(),
        camera.as_secs_f64() * 1e3 / frames.max(1) as f64
    );
    let _ = writeln!(
        out,
        "| range sensor ({scans} scans, {:.0} points each) | {:.2} s | {:.2} ms |",
        points as f64 / scans.max(1) as f64,
        range.as_secs_f64(),
        range.as_secs_f64() * 1e3 / scans.max(1) as f64
    );
    let _ = writeln!(out, "| **total** | **{wall:.2} s** | **{:.1}× real time** |", duration / wall);
    Ok(out)
}

/// The backbone on simulated camera frames of the ATV.
pub fn bench_backbone(frames: usize, spec: &BackboneSpec) -> Result<String> {
    let mut out = String::new();
    let atv = salon_pipeline::robots::load("atv")?;
    let (world, vehicle, sensors) = salon_pipeline::scenario::scenario("offroad", &atv, 0)?;
    let course = world.course.clone();
    let sim = Simulator::new(
        world,
        vehicle,
        sensors,
        salon_sim::vehicle::VehicleState::at(course[0][0], course[0][1], 0.5),
        0,
    )?;
    let rgb = sim.render_camera();
    let backbone = spec.build()?;
    let t = Instant::now();
    let mut size = (0, 0, 0);
    for _ in 0..frames.max(1) {
        let f = std::hint::black_box(backbone.features(&rgb)?);
        size = (f.channels, f.width, f.height);
    }
    let per = t.elapsed().as_secs_f64() / frames.max(1) as f64;
    let _ = writeln!(out, "## salon bench backbone --frames {frames}\n");
    let _ = writeln!(out, "| backbone | input | features | per frame | frames/s |");
    let _ = writeln!(out, "|---|---|---|---|---|");
    let _ = writeln!(
        out,
        "| `{}` | {}×{} | {}×{}×{} | {:.2} ms | {:.0} |",
        backbone.id(),
        rgb.width,
        rgb.height,
        size.0,
        size.2,
        size.1,
        per * 1e3,
        1.0 / per
    );
    Ok(out)
}
