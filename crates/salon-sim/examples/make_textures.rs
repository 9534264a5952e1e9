//! Cuts the terrain texture patches out of the real images (see `src/textures.rs`).
//!
//! `cargo run -p salon-sim --example make_textures -- DATA_DIR [OUT_DIR] [--sheet FILE]`
//! DATA_DIR is the real-data folder (`../shared/data/real` beside the checkout); OUT_DIR defaults
//! to `crates/salon-sim/assets/textures`. `--sheet` also writes every patch side by side, to look at.

use salon_sim::textures::{cut, decode_png, PATCHES};
use std::path::PathBuf;

fn write_png(path: &std::path::Path, width: usize, height: usize, rgb: &[u8]) -> Result<(), String> {
    let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width as u32, height as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(rgb).map_err(|e| e.to_string())
}

fn main() -> Result<(), String> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let sheet = args.iter().position(|a| a == "--sheet").map(|i| {
        let path = args.get(i + 1).cloned().unwrap_or_else(|| "sheet.png".into());
        args.drain(i..(i + 2).min(args.len()));
        PathBuf::from(path)
    });
    let data = PathBuf::from(args.first().ok_or("usage: make_textures DATA_DIR [OUT_DIR] [--sheet FILE]")?);
    let out = PathBuf::from(args.get(1).map_or("crates/salon-sim/assets/textures", |s| s.as_str()));
    std::fs::create_dir_all(&out).map_err(|e| e.to_string())?;
    let mut cuts = vec![];
    for source in &PATCHES {
        let path = data.join(source.source);
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let image = decode_png(&bytes, source.source).map_err(|e| e.to_string())?;
        let patch = cut(source, &image).map_err(|e| e.to_string())?;
        let (pw, ph, patch) = (patch.width, patch.height, patch.rgb);
        write_png(&out.join(format!("{}.png", source.name)), pw, ph, &patch)?;
        println!("{}: {pw} × {ph} from {} at ({}, {})", source.name, source.source, source.x, source.y);
        cuts.push((pw, ph, patch));
    }
    if let Some(sheet) = sheet {
        // Each patch scaled to 96 × 96 (nearest), in a row of six per line.
        let (tile, per_row) = (96, 6);
        let rows = cuts.len().div_ceil(per_row);
        let (w, h) = (tile * per_row, tile * rows);
        let mut rgb = vec![0u8; w * h * 3];
        for (k, (pw, ph, patch)) in cuts.iter().enumerate() {
            let (x0, y0) = ((k % per_row) * tile, (k / per_row) * tile);
            for y in 0..tile {
                for x in 0..tile {
                    let (u, v) = (x * pw / tile, y * ph / tile);
                    let o = ((y0 + y) * w + x0 + x) * 3;
                    rgb[o..o + 3].copy_from_slice(&patch[(v * pw + u) * 3..(v * pw + u) * 3 + 3]);
                }
            }
        }
        write_png(&sheet, w, h, &rgb)?;
    }
    Ok(())
}
