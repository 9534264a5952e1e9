//! A simulated camera frame beside a real photograph, for `docs/simulator.md`.
//!
//! `cargo run --release -p salon-sim --example frame_beside_photo -- PHOTO.png OUT.png [SEED] [WAYPOINT]`
//! renders the ATV's camera (320 × 240) on the offroad world at a point of the course, facing along
//! it, and puts the photo, scaled to the same size (nearest pixel), on its right.

use salon_core::transform::Rigid;
use salon_sim::camera::{render, CameraConfig};
use salon_sim::course::figure_eight;
use salon_sim::world::{World, WorldConfig};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: frame_beside_photo PHOTO.png OUT.png [SEED] [WAYPOINT]";
    let (photo, out) = (args.first().ok_or(usage)?, args.get(1).ok_or(usage)?);
    let seed: u64 = args.get(2).map_or(Ok(0), |s| s.parse()).map_err(|_| "SEED must be a number")?;
    let waypoint: usize = args.get(3).map_or(Ok(0), |s| s.parse()).map_err(|_| "WAYPOINT must be a number")?;
    let world = World::generate(WorldConfig::offroad(), seed).map_err(|e| e.to_string())?;
    let course = figure_eight([world.config.size_m / 2.0; 2], world.config.course_radius_m, 2.0);
    let (a, b) = (course[waypoint % course.len()], course[(waypoint + 1) % course.len()]);
    let camera = CameraConfig::default();
    let robot =
        Rigid::from_ypr((b[1] - a[1]).atan2(b[0] - a[0]), 0.0, 0.0, [a[0], a[1], world.ground_height(a[0], a[1])]);
    let frame = render(&world, &camera, &robot.compose(&camera.robot_from_camera()), seed);
    let bytes = std::fs::read(photo).map_err(|e| format!("{photo}: {e}"))?;
    let real = salon_sim::textures::decode_png(&bytes, photo).map_err(|e| e.to_string())?;
    let (pw, ph, prgb) = (real.width, real.height, real.rgb);
    let (w, h) = (frame.width, frame.height);
    let mut rgb = vec![0u8; 2 * w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let o = (y * 2 * w + x) * 3;
            rgb[o..o + 3].copy_from_slice(&frame.rgb[(y * w + x) * 3..(y * w + x) * 3 + 3]);
            let (u, v) = (x * pw / w, y * ph / h);
            let o = (y * 2 * w + w + x) * 3;
            rgb[o..o + 3].copy_from_slice(&prgb[(v * pw + u) * 3..(v * pw + u) * 3 + 3]);
        }
    }
    let file = std::fs::File::create(out).map_err(|e| format!("{out}: {e}"))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), 2 * w as u32, h as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(&rgb).map_err(|e| e.to_string())
}
