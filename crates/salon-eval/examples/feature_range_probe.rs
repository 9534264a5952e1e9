//! How the built-in backbone's features of one terrain move with the distance it is seen from
//! (issue 33, `docs/drive.md`): camera frames of the offroad world with their class ids, every
//! 8th pixel of the ground written with its class, its image row, the depth of flat ground
//! there, and its features in pixel windows (the default) and in metre windows.
//!
//! `cargo run --release -p salon-eval --example feature_range_probe -- SEED OUT.csv`, then
//! `python3 tools/probe/feature_range.py OUT.csv`.

use anyhow::{Context, Result};
use salon_vision::backbone::Backbone;
use salon_vision::builtin::{BuiltinBackbone, BuiltinConfig, GroundView};
use std::fmt::Write;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args.next().context("usage: feature_range_probe SEED OUT.csv")?.parse()?;
    let out = args.next().context("usage: feature_range_probe SEED OUT.csv")?;
    let ground = GroundView::default();
    let pixels = BuiltinBackbone::new(BuiltinConfig { stride: 1, ..BuiltinConfig::default() })?;
    let metres = BuiltinBackbone::new(BuiltinConfig {
        stride: 1,
        scales_m: vec![0.1, 0.2, 0.4],
        gradients: false,
        ground: ground.clone(),
        ..BuiltinConfig::default()
    })?;
    let frames = salon_eval::appearance_bench::frames_with_classes("offroad", seed, 40, 2.0)?;
    let robot = salon_pipeline::robots::for_world("offroad", None)?;
    let camera = &robot.sim.as_ref().context("the offroad robot is simulated")?.sensors.camera;
    let (w, h) = (camera.width, camera.height);
    let mut text =
        format!("class,row,depth_m,pixel_windows x{},metre_windows x{}\n", pixels.channels(), metres.channels());
    for (rgb, classes) in frames {
        let image = salon_core::image::RgbImage::new(w, h, rgb)?;
        let (a, b) = (pixels.features(&image)?, metres.features(&image)?);
        for y in (0..h).step_by(8) {
            let depth = ground.depth_of_row(y, w, h);
            if depth >= ground.max_depth_m {
                continue;
            }
            for x in (0..w).step_by(8) {
                let class = classes[y * w + x];
                if class == salon_sim::camera::SKY_CLASS {
                    continue;
                }
                let values: Vec<String> = a.at(x, y).iter().chain(&b.at(x, y)).map(|v| format!("{v:.4}")).collect();
                let _ = writeln!(text, "{class},{y},{depth:.2},{}", values.join(","));
            }
        }
    }
    std::fs::write(&out, text).with_context(|| format!("writing {out}"))?;
    Ok(())
}
