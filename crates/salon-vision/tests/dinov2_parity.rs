//! DINOv2 on candle against Hugging Face transformers, on tiny random models
//! made by `tools/golden/make_dinov2_fixture.py` (committed under tests/fixtures/dinov2).
#![cfg(feature = "dinov2")]

use candle_core::{Device, Tensor};
use salon_vision::backbone::Backbone;
use salon_vision::dinov2::{Dinov2, Dinov2Config, Facet};
use std::collections::HashMap;
use std::path::PathBuf;

fn fixture(kind: &str) -> (PathBuf, serde_json::Value) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/dinov2").join(kind);
    let outputs = serde_json::from_str(&std::fs::read_to_string(dir.join("outputs.json")).unwrap()).unwrap();
    (dir.join("model.safetensors"), outputs)
}

fn floats(v: &serde_json::Value) -> Vec<f32> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
}

fn pixels(out: &serde_json::Value) -> Tensor {
    let shape: Vec<usize> =
        out["pixels_shape"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect();
    Tensor::from_vec(floats(&out["pixels"]), (shape[1], shape[2], shape[3]), &Device::Cpu).unwrap()
}

fn close(got: &Tensor, want: &[f32], what: &str) {
    let got: Vec<f32> = got.flatten_all().unwrap().to_vec1().unwrap();
    assert_eq!(got.len(), want.len(), "{what}: length");
    let worst = got.iter().zip(want).map(|(a, b)| (a - b).abs() / (1.0 + b.abs())).fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "{what}: worst relative error {worst}");
}

fn config(weights: PathBuf) -> Dinov2Config {
    Dinov2Config { weights, input_width: 56, input_height: 42, num_heads: Some(4), ..Dinov2Config::default() }
}

#[test]
fn hidden_states_match_hugging_face_with_and_without_registers() {
    for kind in ["plain", "registers"] {
        let (weights, out) = fixture(kind);
        let model = Dinov2::load(config(weights)).unwrap();
        assert_eq!(model.register_count() as u64, out["num_register_tokens"].as_u64().unwrap());
        let (states, last, values) = model.trace(&pixels(&out)).unwrap();
        let want: Vec<Vec<f32>> = out["hidden_states"].as_array().unwrap().iter().map(floats).collect();
        assert_eq!(states.len(), want.len());
        for (i, (s, w)) in states.iter().zip(&want).enumerate() {
            close(s, w, &format!("{kind}: hidden state {i}"));
        }
        close(&last, &floats(&out["last_hidden_state"]), &format!("{kind}: last hidden state"));
        close(&values[1], &floats(&out["value_block_1"]), &format!("{kind}: value facet of block 1"));
    }
}

#[test]
fn official_checkpoint_names_load_to_the_same_model() {
    let (weights, out) = fixture("registers");
    let hf = candle_core::safetensors::load(&weights, &Device::Cpu).unwrap();
    let mut official: HashMap<String, Tensor> = HashMap::new();
    for (k, v) in &hf {
        let name = k
            .replace("embeddings.cls_token", "cls_token")
            .replace("embeddings.mask_token", "mask_token")
            .replace("embeddings.position_embeddings", "pos_embed")
            .replace("embeddings.register_tokens", "register_tokens")
            .replace("embeddings.patch_embeddings.projection", "patch_embed.proj")
            .replace("encoder.layer.", "blocks.")
            .replace("attention.output.dense", "attn.proj")
            .replace("layer_scale1.lambda1", "ls1.gamma")
            .replace("layer_scale2.lambda1", "ls2.gamma")
            .replace("layernorm", "norm");
        if name.contains("attention.attention") {
            continue;
        }
        official.insert(name, v.clone());
    }
    for i in 0..3 {
        let part = |p: &str, s: &str| hf[&format!("encoder.layer.{i}.attention.attention.{p}.{s}")].clone();
        for s in ["weight", "bias"] {
            let fused = Tensor::cat(&[&part("query", s), &part("key", s), &part("value", s)], 0).unwrap();
            official.insert(format!("blocks.{i}.attn.qkv.{s}"), fused);
        }
    }
    let a = Dinov2::load(config(weights.clone())).unwrap();
    let b = Dinov2::from_tensors(official, config(weights), Device::Cpu).unwrap();
    let p = pixels(&out);
    let (ta, _, _) = a.patch_tokens(&p).unwrap();
    let (tb, _, _) = b.patch_tokens(&p).unwrap();
    close(&tb, &ta.flatten_all().unwrap().to_vec1::<f32>().unwrap(), "official names");
}

#[test]
fn facets_blocks_and_features_follow_the_configuration() {
    let (weights, out) = fixture("plain");
    let p = pixels(&out);
    // The value facet of block 1, patch tokens only (CLS dropped).
    let value = Dinov2::load(Dinov2Config { block: Some(1), facet: Facet::Value, ..config(weights.clone()) }).unwrap();
    let (tokens, h, w) = value.patch_tokens(&p).unwrap();
    assert_eq!((h, w), (3, 4));
    let all = floats(&out["value_block_1"]);
    close(&tokens, &all[32..], "value facet, patches");
    // A feature image from an RGB image: resized, L2-normalised patches.
    let model = Dinov2::load(config(weights.clone())).unwrap();
    let image =
        salon_core::image::RgbImage::new(112, 84, (0..112 * 84 * 3).map(|i| (i * 7 % 251) as u8).collect()).unwrap();
    let f = model.features(&image).unwrap();
    assert_eq!((f.channels, f.height, f.width), (32, 3, 4));
    assert_eq!(f.stride, [28.0, 28.0]);
    let v = f.at(1, 2);
    assert!((v.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-5);
    assert_ne!(model.id(), value.id());
}

#[test]
fn bad_weights_are_refused_naming_the_tensor() {
    let (weights, _) = fixture("plain");
    let mut map = candle_core::safetensors::load(&weights, &Device::Cpu).unwrap();
    map.remove("encoder.layer.1.mlp.fc2.bias");
    let e = Dinov2::from_tensors(map.clone(), config(weights.clone()), Device::Cpu).err().unwrap().to_string();
    assert!(e.contains("encoder.layer.1.mlp.fc2.bias"), "{e}");
    map.insert("encoder.layer.1.mlp.fc2.bias".into(), Tensor::zeros(7, candle_core::DType::F32, &Device::Cpu).unwrap());
    let e = Dinov2::from_tensors(map, config(weights.clone()), Device::Cpu).err().unwrap().to_string();
    assert!(e.contains("encoder.layer.1.mlp.fc2.bias") && e.contains("shape"), "{e}");
    assert!(Dinov2::load(Dinov2Config { input_width: 50, ..config(weights.clone()) }).is_err());
    assert!(Dinov2::load(Dinov2Config { block: Some(9), ..config(weights) }).is_err());
    assert!(Dinov2::load(config(PathBuf::from("/no/such/model.safetensors"))).is_err());
}

/// The `full_size` fixture's pixels, by the formula of `tools/golden/make_dinov2_fixture.py`
/// (in f64, then f32, as there).
fn full_size_pixels(height: usize, width: usize) -> Tensor {
    let mut data = Vec::with_capacity(3 * height * width);
    for c in 0..3 {
        for y in 0..height {
            for x in 0..width {
                let (c, y, x) = (c as f64, y as f64, x as f64);
                let p = 0.5 + 0.4 * (0.031 * x * (c + 1.0) + 0.017 * y).sin() * (0.023 * y - 0.5 * c).cos();
                data.push(p as f32);
            }
        }
    }
    Tensor::from_vec(data, (3, height, width), &Device::Cpu).unwrap()
}

/// The `full_size` fixture's folder and the settings it was made with (686 × 364, 2 heads).
fn full_size() -> (PathBuf, Dinov2Config) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/dinov2/full_size");
    let config = Dinov2Config {
        weights: dir.join("model.safetensors"),
        input_width: 686,
        input_height: 364,
        num_heads: Some(2),
        ..Dinov2Config::default()
    };
    (dir, config)
}

#[test]
fn hidden_states_match_hugging_face_at_the_real_token_count() {
    // 686 × 364 is 49 × 26 = 1 274 patches, + CLS + 4 registers: 20 blocks of 64 query rows per
    // head, the last one partial, and a position table resized from 37 × 37 with antialiasing.
    let (dir, config) = full_size();
    let want = candle_core::safetensors::load(dir.join("outputs.safetensors"), &Device::Cpu).unwrap();
    let model = Dinov2::load(config.clone()).unwrap();
    assert_eq!(model.register_count(), 4);
    let pixels = full_size_pixels(364, 686);
    let (states, last, values) = model.trace(&pixels).unwrap();
    assert_eq!(states[0].dims(), [1279, 32]);
    let vec = |name: &str| -> Vec<f32> { want[name].flatten_all().unwrap().to_vec1().unwrap() };
    for i in 1..states.len() {
        close(&states[i], &vec(&format!("hidden_state_{i}")), &format!("full size: hidden state {i}"));
    }
    close(&last, &vec("last_hidden_state"), "full size: last hidden state");
    close(&values[1], &vec("value_block_1"), "full size: value facet of block 1");
    // Candle's graph, the independent path on the same weights, agrees too, and the block size of
    // the attention tiles does not change the result beyond rounding.
    let graph = Dinov2::load(config.clone()).unwrap().with_candle_graph();
    let (_, graph_last, _) = graph.trace(&pixels).unwrap();
    close(&graph_last, &vec("last_hidden_state"), "full size, candle graph: last hidden state");
    let odd_blocks = Dinov2::load(Dinov2Config { attention_query_block: 37, ..config }).unwrap();
    let (_, odd_last, _) = odd_blocks.trace(&pixels).unwrap();
    close(&odd_last, &vec("last_hidden_state"), "full size, 37-row attention blocks: last hidden state");
}

#[test]
fn the_same_image_gives_the_same_tokens_bit_for_bit() {
    let model = Dinov2::load(full_size().1).unwrap();
    let pixels = full_size_pixels(364, 686);
    let bits = |t: &Tensor| -> Vec<u32> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().map(|v| v.to_bits()).collect()
    };
    let (a, _, _) = model.patch_tokens(&pixels).unwrap();
    let (b, _, _) = model.patch_tokens(&pixels).unwrap();
    assert_eq!(bits(&a), bits(&b), "two passes over one image differ");
    // And with one thread instead of the pool's.
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let (c, _, _) = one.install(|| model.patch_tokens(&pixels)).unwrap();
    assert_eq!(bits(&a), bits(&c), "one thread and the pool's threads differ");
}
