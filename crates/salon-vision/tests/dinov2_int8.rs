//! The int8 forward pass (`precision = "int8"`) against our float32 one: per-patch cosine
//! similarity, the k-means descriptors the pipeline makes of it, and determinism. Skipped, and
//! saying so, on a CPU without VNNI (where int8 is refused).
#![cfg(feature = "dinov2")]

use candle_core::{Device, Tensor};
use salon_core::codebook::KMeansConfig;
use salon_vision::backbone::Backbone;
use salon_vision::dinov2::{Dinov2, Dinov2Config};
use salon_vision::dinov2_config::Precision;
use salon_vision::int8::int8_isa;
use salon_vision::labels::fit_codebook;
use std::path::PathBuf;

mod common;
use common::real;

fn int8_here() -> bool {
    match int8_isa() {
        Some(isa) => {
            eprintln!("int8 products on {}", isa.name());
            true
        }
        None => {
            eprintln!("skipped: this CPU has no AVX2 (run-time detection), so int8 is refused");
            false
        }
    }
}

fn rows(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

/// The smallest cosine similarity between corresponding `dim`-long rows.
fn worst_cosine(a: &[f32], b: &[f32], dim: usize) -> f64 {
    assert_eq!(a.len(), b.len());
    a.chunks_exact(dim)
        .zip(b.chunks_exact(dim))
        .map(|(x, y)| {
            let dot: f64 = x.iter().zip(y).map(|(&p, &q)| p as f64 * q as f64).sum();
            let nx: f64 = x.iter().map(|&p| p as f64 * p as f64).sum::<f64>().sqrt();
            let ny: f64 = y.iter().map(|&q| q as f64 * q as f64).sum::<f64>().sqrt();
            dot / (nx * ny)
        })
        .fold(1.0, f64::min)
}

/// A smooth test image in [0.1, 0.9], as a preprocessed one.
fn pixels(height: usize, width: usize) -> Tensor {
    let data = (0..3 * height * width)
        .map(|i| {
            let (c, y, x) = ((i / (height * width)) as f32, ((i / width) % height) as f32, (i % width) as f32);
            0.5 + 0.4 * (0.031 * x * (c + 1.0) + 0.017 * y).sin() * (0.023 * y - 0.5 * c).cos()
        })
        .collect();
    Tensor::from_vec(data, (3, height, width), &Device::Cpu).unwrap()
}

fn full_size(precision: Precision) -> Dinov2 {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/dinov2/full_size");
    Dinov2::load(Dinov2Config {
        weights: dir.join("model.safetensors"),
        input_width: 686,
        input_height: 364,
        num_heads: Some(2),
        precision,
        ..Dinov2Config::default()
    })
    .unwrap()
}

#[test]
fn int8_patches_keep_their_direction_on_the_full_size_fixture() {
    if !int8_here() {
        return;
    }
    let image = pixels(364, 686);
    let (want, _, _) = full_size(Precision::F32).patch_tokens(&image).unwrap();
    let int8 = full_size(Precision::Int8);
    let (got, _, _) = int8.patch_tokens(&image).unwrap();
    let worst = worst_cosine(&rows(&got), &rows(&want), 32);
    eprintln!("full-size fixture: worst per-patch cosine {worst:.6}");
    assert!(worst >= 0.999, "worst per-patch cosine {worst}");
    let bits = |t: &Tensor| rows(t).iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_ne!(bits(&got), bits(&want), "the int8 pass gave float32's bits: its layers did not run in int8");
    // The same bits again, and with one thread.
    let (again, _, _) = int8.patch_tokens(&image).unwrap();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let (single, _, _) = one.install(|| int8.patch_tokens(&image)).unwrap();
    assert_eq!(bits(&got), bits(&again), "two int8 passes differ");
    assert_eq!(bits(&got), bits(&single), "one thread and the pool's differ");
}

#[test]
fn int8_patches_keep_their_direction_on_random_vit_s_and_vit_b() {
    if !int8_here() {
        return;
    }
    for (name, dim, heads) in [("ViT-S/14", 384, 6), ("ViT-B/14", 768, 12)] {
        for (w, h) in [(224, 224), (686, 364)] {
            let config =
                |precision| Dinov2Config { input_width: w, input_height: h, precision, ..Dinov2Config::default() };
            let image = pixels(h, w);
            let (want, _, _) =
                Dinov2::random(dim, 12, heads, 0, config(Precision::F32), 7).unwrap().patch_tokens(&image).unwrap();
            let (got, _, _) =
                Dinov2::random(dim, 12, heads, 0, config(Precision::Int8), 7).unwrap().patch_tokens(&image).unwrap();
            let worst = worst_cosine(&rows(&got), &rows(&want), dim);
            eprintln!("{name} at {w} × {h}: worst per-patch cosine {worst:.6}");
            assert!(worst >= 0.999, "{name} at {w} × {h}: worst per-patch cosine {worst}");
        }
    }
}

#[test]
fn int8_descriptors_stay_within_one_percent_of_float32_on_a_real_image() {
    if !int8_here() {
        return;
    }
    let Some(path) = real("images/freiburg_forest_adapnetpp/forest2.png") else { return };
    let image = salon_io::image::read_png(&path).unwrap();
    let config = |precision| Dinov2Config { precision, ..Dinov2Config::default() };
    let float = Dinov2::random(384, 12, 6, 0, config(Precision::F32), 3).unwrap();
    let int8 = Dinov2::random(384, 12, 6, 0, config(Precision::Int8), 3).unwrap();
    // The codebook as the pipeline fits it (k-means on float32 features), then each pixel's
    // descriptor (its distances to the k centres) from either pass's features.
    let codebook = fit_codebook(std::slice::from_ref(&image), &float, 2000, &KMeansConfig::default()).unwrap();
    let (ff, fi) = (float.features(&image).unwrap(), int8.features(&image).unwrap());
    let per_pixel = |f: &salon_vision::backbone::FeatureImage| -> Vec<f32> {
        let n = f.height * f.width;
        (0..n).flat_map(|i| (0..f.channels).map(move |c| f.data[c * n + i])).collect()
    };
    let (df, di) = (codebook.descriptors(&per_pixel(&ff)).unwrap(), codebook.descriptors(&per_pixel(&fi)).unwrap());
    let k = codebook.k;
    let relative: Vec<f64> = df
        .chunks_exact(k)
        .zip(di.chunks_exact(k))
        .map(|(a, b)| {
            let diff: f64 = a.iter().zip(b).map(|(&x, &y)| ((x - y) as f64).powi(2)).sum::<f64>().sqrt();
            diff / a.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt()
        })
        .collect();
    let worst = relative.iter().cloned().fold(0.0, f64::max);
    let mean = relative.iter().sum::<f64>() / relative.len() as f64;
    eprintln!("descriptors: mean relative difference {:.4} %, worst pixel {:.4} %", 100.0 * mean, 100.0 * worst);
    assert!(worst <= 0.01, "worst pixel's descriptor differs by {:.3} %", 100.0 * worst);
}
