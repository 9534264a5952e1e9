//! `salon bench dinov2`: our DINOv2 forward pass (and, with `candle`, candle's graph) timed on
//! random weights at the given inputs, float32 on the CPU.

use crate::dinov2::candle_core::{Device, Tensor};
use crate::dinov2::{Dinov2, Dinov2Config};
use std::fmt::Write as _;
use std::time::Instant;

/// An input size `WxH`, such as `686x364`.
pub fn parse_size(text: &str) -> std::result::Result<(usize, usize), String> {
    let size = text.split_once('x').and_then(|(w, h)| Some((w.trim().parse().ok()?, h.trim().parse().ok()?)));
    size.ok_or_else(|| format!("`{text}` is not WxH, such as 686x364"))
}

pub fn bench(
    repeats: usize,
    only: Option<&str>,
    candle: bool,
    inputs: &[(usize, usize)],
    register_counts: &[usize],
    json: bool,
) -> Result<String, Box<dyn std::error::Error + Send + Sync>> {
    let mut out = String::new();
    let threads = rayon::current_num_threads();
    if !json {
        writeln!(out, "## salon bench dinov2 --repeats {repeats}\n")?;
        writeln!(out, "threads: {threads}, float32, random weights, one image, one warm-up pass first\n")?;
        writeln!(out, "| implementation | model | registers | input | tokens | median | best |")?;
        writeln!(out, "|---|---|---|---|---|---|---|")?;
    }
    for (name, dim, heads) in [("ViT-S/14", 384, 6), ("ViT-B/14", 768, 12)] {
        if only.is_some_and(|o| o != name) {
            continue;
        }
        for &registers in register_counts {
            for &(w, h) in inputs {
                let config = Dinov2Config { input_width: w, input_height: h, ..Dinov2Config::default() };
                let ours = Dinov2::random(dim, 12, heads, registers, config.clone(), 0)?;
                // Values in [0, 1), as a preprocessed image (zeros would make every patch alike).
                let n = 3 * h * w;
                let data: Vec<f32> = (0..n).map(|i| ((i as u64 * 2_654_435_761) % 1000) as f32 / 1000.0).collect();
                let pixels = Tensor::from_vec(data, (3, h, w), &Device::Cpu)?;
                let mut models = vec![("salon", ours)];
                if candle {
                    let graph = Dinov2::random(dim, 12, heads, registers, config, 0)?.with_candle_graph();
                    models.push(("candle 0.11 graph", graph));
                }
                for (implementation, model) in &models {
                    std::hint::black_box(model.patch_tokens(&pixels)?);
                    let mut times = vec![];
                    for _ in 0..repeats.max(1) {
                        let t = Instant::now();
                        std::hint::black_box(model.patch_tokens(&pixels)?);
                        times.push(t.elapsed().as_secs_f64() * 1e3);
                    }
                    times.sort_by(f64::total_cmp);
                    let median = times[times.len() / 2];
                    let best = times[0];
                    let tokens = 1 + registers + (w / 14) * (h / 14);
                    if json {
                        writeln!(
                            out,
                            "{{\"impl\": \"{implementation}\", \"model\": \"{name}\", \"registers\": {registers}, \
                             \"input\": \"{w}x{h}\", \"tokens\": {tokens}, \"precision\": \"f32\", \"threads\": {threads}, \
                             \"ms_median\": {median:.2}, \"ms_min\": {best:.2}, \"repeats\": {}}}",
                            times.len()
                        )?;
                    } else {
                        writeln!(
                            out,
                            "| {implementation} | {name} | {registers} | {w}×{h} | {tokens} | {median:.1} ms | {best:.1} ms |"
                        )?;
                    }
                }
            }
        }
    }
    Ok(out)
}
