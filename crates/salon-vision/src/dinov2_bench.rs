//! `salon bench dinov2`: our DINOv2 forward pass (and, with `candle`, candle's graph) timed on
//! random weights at the given inputs, on the CPU, in float32 and (where the CPU has VNNI) int8.

use crate::dinov2::candle_core::{Device, Tensor};
use crate::dinov2::{Dinov2, Dinov2Config};
use crate::dinov2_config::Precision;
use crate::int8::int8_isa;
use std::fmt::Write as _;
use std::time::Instant;

/// An input size `WxH`, such as `686x364`.
pub fn parse_size(text: &str) -> std::result::Result<(usize, usize), String> {
    let size = text.split_once('x').and_then(|(w, h)| Some((w.trim().parse().ok()?, h.trim().parse().ok()?)));
    size.ok_or_else(|| format!("`{text}` is not WxH, such as 686x364"))
}

/// The instructions a pass's products and row passes use on this machine: `gemm`'s own choice
/// for float32 (it dispatches at run time), VNNI's for int8; the row passes follow `SALON_SIMD`.
pub fn cpu_features(precision: Precision) -> String {
    let rows = salon_core::simd::isa().name();
    let products = match precision {
        Precision::Int8 => int8_isa().map_or("none", |i| i.name()),
        Precision::F32 => gemm_kernels(),
    };
    format!("{products} products, {rows} row passes")
}

/// The kernels `gemm` picks on this CPU (its own detection, which `SALON_SIMD` does not change).
fn gemm_kernels() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            return "avx512f";
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return "avx2_fma";
        }
    }
    "baseline"
}

pub fn bench(
    repeats: usize,
    only: Option<&str>,
    candle: bool,
    inputs: &[(usize, usize)],
    register_counts: &[usize],
    precisions: &[Precision],
    json: bool,
) -> Result<String, Box<dyn std::error::Error + Send + Sync>> {
    let mut out = String::new();
    let threads = rayon::current_num_threads();
    if !json {
        writeln!(out, "## salon bench dinov2 --repeats {repeats}\n")?;
        writeln!(out, "threads: {threads}, random weights, one image, one warm-up pass first\n")?;
        writeln!(
            out,
            "| implementation | model | registers | input | tokens | precision | instructions | median | best |"
        )?;
        writeln!(out, "|---|---|---|---|---|---|---|---|---|")?;
    }
    for (name, dim, heads) in [("ViT-S/14", 384, 6), ("ViT-B/14", 768, 12)] {
        if only.is_some_and(|o| o != name) {
            continue;
        }
        for &registers in register_counts {
            for &(w, h) in inputs {
                let config = Dinov2Config { input_width: w, input_height: h, ..Dinov2Config::default() };
                // Values in [0, 1), as a preprocessed image (zeros would make every patch alike).
                let n = 3 * h * w;
                let data: Vec<f32> = (0..n).map(|i| ((i as u64 * 2_654_435_761) % 1000) as f32 / 1000.0).collect();
                let pixels = Tensor::from_vec(data, (3, h, w), &Device::Cpu)?;
                let mut models = vec![];
                for &precision in precisions {
                    let config = Dinov2Config { precision, ..config.clone() };
                    models.push(("salon", precision, Dinov2::random(dim, 12, heads, registers, config, 0)?));
                }
                if candle {
                    let graph = Dinov2::random(dim, 12, heads, registers, config, 0)?.with_candle_graph();
                    models.push(("candle 0.11 graph", Precision::F32, graph));
                }
                for (implementation, precision, model) in &models {
                    let features = if *implementation == "salon" { cpu_features(*precision) } else { "candle".into() };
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
                             \"input\": \"{w}x{h}\", \"tokens\": {tokens}, \"precision\": \"{}\", \"cpu_features\": \"{features}\", \
                             \"threads\": {threads}, \"ms_median\": {median:.2}, \"ms_min\": {best:.2}, \"repeats\": {}}}",
                            precision.name(),
                            times.len()
                        )?;
                    } else {
                        writeln!(
                            out,
                            "| {implementation} | {name} | {registers} | {w}×{h} | {tokens} | {} | {features} | {median:.1} ms | {best:.1} ms |",
                            precision.name()
                        )?;
                    }
                }
            }
        }
    }
    Ok(out)
}
