//! Writes a crop of a world's albedo (top-down, one pixel per texel) as a PNG, to look at the
//! ground's textures, shading and shadows, and the class map beside it.
//!
//! `cargo run -p salon-sim --example world_albedo -- [PRESET] [SEED] [X Y SIDE_M] OUT.png`

use salon_sim::world::{World, WorldConfig};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: &str| args.get(i).cloned().unwrap_or_else(|| default.to_string());
    let out = args.last().cloned().ok_or("usage: world_albedo [PRESET] [SEED] [X Y SIDE_M] OUT.png")?;
    let config = WorldConfig::preset(&arg(0, "offroad")).map_err(|e| e.to_string())?;
    let seed: u64 = arg(1, "0").parse().map_err(|_| "SEED must be a number")?;
    let world = World::generate(config, seed).map_err(|e| e.to_string())?;
    let num = |i: usize, d: &str| arg(i, d).parse::<f64>().map_err(|_| format!("argument {} must be a number", i + 1));
    let (x0, y0, side) = (num(2, "60")?, num(3, "60")?, num(4, "40")?);
    let r = world.config.texture_resolution_m;
    let n = (side / r) as usize;
    let mut rgb = Vec::with_capacity(n * n * 3);
    // North (+y) up: the image's first row is the largest y.
    for row in 0..n {
        for col in 0..n {
            let (x, y) = (x0 + (col as f64 + 0.5) * r, y0 + side - (row as f64 + 0.5) * r);
            rgb.extend_from_slice(&world.albedo_at(x, y));
        }
    }
    let file = std::fs::File::create(&out).map_err(|e| format!("{out}: {e}"))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), n as u32, n as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(&rgb).map_err(|e| e.to_string())
}
