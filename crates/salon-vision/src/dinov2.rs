//! DINOv2 (ViT-S/14, ViT-B/14, with or without registers), written here rather
//! than taken from candle-transformers, whose version swaps height and width when
//! it resizes the position embeddings for non-square inputs, interpolates nearest
//! instead of bicubic, and uses another LayerNorm eps.
//!
//! On the CPU the forward pass is ours ([`crate::vit`], on the `gemm` crate: 1.5 to
//! 2.7 times faster than candle's graph here, see docs/benchmarks.md); candle reads
//! the weights and runs the model on a CUDA device.
//!
//! Weights: Hugging Face safetensors (`facebook/dinov2-small`, `-base`, and the
//! `-with-registers` models) or the official checkpoints' names, mapped both
//! ways. Checked against Hugging Face transformers on tiny random models
//! (`tests/dinov2_parity.rs`).

use crate::backbone::{Backbone, FeatureImage};
use crate::error::{invalid, Result, VisionError};
use crate::int8::{int8_isa, Int8Dense};
use crate::vit::{patch_rows, Dense, Layer, Scratch, VitBlock, VitSettings};
pub use candle_core;
use candle_core::{DType, Device, Tensor, D};
use salon_core::image::RgbImage;
use std::collections::HashMap;
#[cfg(feature = "hub")]
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

pub const PATCH: usize = 14;

fn model_error(e: candle_core::Error) -> VisionError {
    VisionError::Invalid { field: "DINOv2 model".into(), reason: e.to_string() }
}

trait Ctx<T> {
    fn ctx(self) -> Result<T>;
}
impl<T> Ctx<T> for candle_core::Result<T> {
    fn ctx(self) -> Result<T> {
        self.map_err(model_error)
    }
}

pub use crate::dinov2_config::{DeviceChoice, Dinov2Config, Facet, Precision};

struct Linear {
    /// Transposed weight (in, out), so `x · w` needs no transpose per call.
    w_t: Tensor,
    b: Tensor,
}

impl Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        x.matmul(&self.w_t).ctx()?.broadcast_add(&self.b).ctx()
    }
}

struct Norm {
    w: Tensor,
    b: Tensor,
}

struct Block {
    norm1: Norm,
    qkv: Linear,
    proj: Linear,
    ls1: Tensor,
    norm2: Norm,
    fc1: Linear,
    fc2: Linear,
    ls2: Tensor,
}

/// A loaded DINOv2.
pub struct Dinov2 {
    config: Dinov2Config,
    device: Device,
    dim: usize,
    heads: usize,
    patch: Linear,
    cls: Tensor,
    /// The position table (1 + G², D) on the CPU, for bicubic resizing; G = its side.
    pos: Vec<f32>,
    grid: usize,
    registers: Option<Tensor>,
    blocks: Vec<Block>,
    norm: Norm,
    /// The CPU forward pass (none on a CUDA device, where candle runs the model).
    cpu: Option<CpuModel>,
}

/// A position table resized for a patch grid (rows, columns).
type ResizedPositions = ((usize, usize), Arc<Vec<f32>>);

/// The model's parameters as plain arrays, for [`crate::vit`].
struct CpuModel {
    settings: VitSettings,
    patch: Dense,
    cls: Vec<f32>,
    registers: Vec<f32>,
    blocks: Vec<VitBlock>,
    norm: (Vec<f32>, Vec<f32>),
    /// The position table resized for the last grid used (resizing ViT-B's costs tens of ms).
    positions: Mutex<Option<ResizedPositions>>,
    /// The last pass's buffers, kept for the next (tens of MB: allocating and first touching
    /// them each pass cost a few per cent).
    scratch: Mutex<Option<Scratch>>,
}

impl CpuModel {
    /// Buffers for `tokens`: the kept ones when they fit, else new ones.
    fn take_scratch(&self, tokens: usize, dim: usize) -> Scratch {
        let kept = self.scratch.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).take();
        match kept {
            Some(s) if s.tokens() == tokens => s,
            _ => Scratch::new(tokens, dim, self.blocks[0].fc1.out()),
        }
    }
    fn keep_scratch(&self, scratch: Scratch) {
        *self.scratch.lock().unwrap_or_else(|poisoned| poisoned.into_inner()) = Some(scratch);
    }
    /// The final LayerNorm of `x` (`tokens × dim`).
    fn final_norm(&self, x: &[f32]) -> Vec<f32> {
        let mut normed = vec![0.0f32; x.len()];
        crate::vit::layer_norm(
            x,
            &mut normed,
            self.settings.dim,
            &self.norm.0,
            &self.norm.1,
            self.settings.layer_norm_eps,
        );
        normed
    }
}

fn flat(t: &Tensor) -> Result<Vec<f32>> {
    t.to_dtype(DType::F32).ctx()?.flatten_all().ctx()?.to_vec1().ctx()
}

impl Linear {
    fn dense(&self) -> Result<Dense> {
        let (inp, out) = self.w_t.dims2().ctx()?;
        Ok(Dense { w: flat(&self.w_t)?, b: flat(&self.b)?, inp, out })
    }
}

impl Norm {
    fn arrays(&self) -> Result<(Vec<f32>, Vec<f32>)> {
        Ok((flat(&self.w)?, flat(&self.b)?))
    }
}

/// Looks a tensor up under its Hugging Face name (with or without a `dinov2.` prefix) or its official name.
struct Weights {
    map: HashMap<String, Tensor>,
}

impl Weights {
    fn find(&self, names: &[String]) -> Option<&Tensor> {
        names.iter().find_map(|n| self.map.get(n).or_else(|| self.map.get(&format!("dinov2.{n}"))))
    }
    fn get(&self, hf: &str, official: &str, shape: &[usize]) -> Result<Tensor> {
        let t = self
            .find(&[hf.to_string(), official.to_string()])
            .ok_or_else(|| invalid("DINOv2 weights", format!("missing tensor `{hf}` (official name `{official}`)")))?;
        if t.dims() != shape {
            return Err(invalid(
                "DINOv2 weights",
                format!("tensor `{hf}` has shape {:?}, expected {shape:?}", t.dims()),
            ));
        }
        t.to_dtype(DType::F32).ctx()
    }
    fn linear(&self, hf: &str, official: &str, out: usize, inp: usize) -> Result<Linear> {
        let w = self.get(&format!("{hf}.weight"), &format!("{official}.weight"), &[out, inp])?;
        let b = self.get(&format!("{hf}.bias"), &format!("{official}.bias"), &[out])?;
        Ok(Linear { w_t: w.t().ctx()?.contiguous().ctx()?, b })
    }
    fn norm(&self, hf: &str, official: &str, dim: usize) -> Result<Norm> {
        Ok(Norm {
            w: self.get(&format!("{hf}.weight"), &format!("{official}.weight"), &[dim])?,
            b: self.get(&format!("{hf}.bias"), &format!("{official}.bias"), &[dim])?,
        })
    }
    /// Fused q, k, v: the official `attn.qkv`, or Hugging Face's three projections concatenated.
    fn qkv(&self, i: usize, dim: usize) -> Result<Linear> {
        let official = format!("blocks.{i}.attn.qkv");
        if self.find(&[format!("{official}.weight")]).is_some() {
            return self
                .linear("", &official, 3 * dim, dim)
                .or_else(|_| self.linear(&official, &official, 3 * dim, dim));
        }
        let part = |p: &str| {
            self.linear(&format!("encoder.layer.{i}.attention.attention.{p}"), &format!("{official}.{p}"), dim, dim)
        };
        let (q, k, v) = (part("query")?, part("key")?, part("value")?);
        Ok(Linear {
            w_t: Tensor::cat(&[&q.w_t, &k.w_t, &v.w_t], 1).ctx()?,
            b: Tensor::cat(&[&q.b, &k.b, &v.b], 0).ctx()?,
        })
    }
}

/// PyTorch's bicubic weights (A = −0.75) for one output index, align_corners = false.
fn cubic_taps(out_index: usize, in_size: usize, out_size: usize) -> [(usize, f64); 4] {
    const A: f64 = -0.75;
    let scale = in_size as f64 / out_size as f64;
    let src = scale * (out_index as f64 + 0.5) - 0.5;
    let i0 = src.floor();
    let t = src - i0;
    let near = |x: f64| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let far = |x: f64| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
    let w = [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)];
    std::array::from_fn(|k| (((i0 as i64) - 1 + k as i64).clamp(0, in_size as i64 - 1) as usize, w[k]))
}

/// PyTorch's antialiased bicubic weights (`antialias=True`: Keys' cubic with a = −0.5,
/// stretched by the downscale factor, truncated at the borders and renormalised).
fn cubic_taps_antialiased(out_index: usize, in_size: usize, out_size: usize) -> Vec<(usize, f64)> {
    const A: f64 = -0.5;
    let filter = |x: f64| {
        let x = x.abs();
        if x < 1.0 {
            ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
        } else if x < 2.0 {
            ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A
        } else {
            0.0
        }
    };
    let scale = in_size as f64 / out_size as f64;
    let support = if scale >= 1.0 { 2.0 * scale } else { 2.0 };
    let inv = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
    let centre = scale * (out_index as f64 + 0.5);
    let lo = ((centre - support + 0.5) as i64).max(0) as usize;
    let hi = ((centre + support + 0.5) as i64).min(in_size as i64) as usize;
    let taps: Vec<(usize, f64)> = (lo..hi).map(|j| (j, filter((j as f64 - centre + 0.5) * inv))).collect();
    let total: f64 = taps.iter().map(|t| t.1).sum();
    taps.into_iter().map(|(j, w)| (j, if total != 0.0 { w / total } else { w })).collect()
}

/// Resizes a `g × g × dim` table to `h × w × dim` (PyTorch `interpolate(mode="bicubic")`,
/// with `antialias` as the registers models use it).
pub fn resize_bicubic(table: &[f32], g: usize, dim: usize, h: usize, w: usize, antialias: bool) -> Vec<f32> {
    let taps =
        |o: usize, n: usize| if antialias { cubic_taps_antialiased(o, g, n) } else { cubic_taps(o, g, n).to_vec() };
    let mut out = vec![0.0f32; h * w * dim];
    for y in 0..h {
        let ty = taps(y, h);
        for x in 0..w {
            let tx = taps(x, w);
            let o = &mut out[(y * w + x) * dim..(y * w + x + 1) * dim];
            for d in 0..dim {
                let mut v = 0.0f64;
                for &(iy, wy) in &ty {
                    for &(ix, wx) in &tx {
                        v += wy * wx * table[(iy * g + ix) * dim + d] as f64;
                    }
                }
                o[d] = v as f32;
            }
        }
    }
    out
}

impl Dinov2 {
    pub fn load(config: Dinov2Config) -> Result<Dinov2> {
        let device = match config.device {
            DeviceChoice::Cpu => Device::Cpu,
            DeviceChoice::Cuda => {
                Device::new_cuda(0).map_err(|e| invalid("dinov2.device", format!("CUDA is not available: {e}")))?
            }
        };
        let map = candle_core::safetensors::load(&config.weights, &device)
            .map_err(|e| invalid("dinov2.weights", format!("{}: {e}", config.weights.display())))?;
        Dinov2::from_tensors(map, config, device)
    }

    pub fn from_tensors(map: HashMap<String, Tensor>, config: Dinov2Config, device: Device) -> Result<Dinov2> {
        config.validate()?;
        let weights = Weights { map };
        let cls_any = weights
            .find(&["embeddings.cls_token".into(), "cls_token".into()])
            .ok_or_else(|| invalid("DINOv2 weights", "missing tensor `embeddings.cls_token` (official `cls_token`)"))?;
        let dim = *cls_any.dims().last().unwrap_or(&0);
        let heads = config.num_heads.unwrap_or(match dim {
            384 => 6,
            768 => 12,
            1024 => 16,
            1536 => 24,
            d => (d / 64).max(1),
        });
        if heads == 0 || dim % heads != 0 {
            return Err(invalid("dinov2.num_heads", format!("{heads} heads do not divide width {dim}")));
        }
        let cls = weights.get("embeddings.cls_token", "cls_token", &[1, 1, dim])?.reshape((1, dim)).ctx()?;
        let pos_t = weights.find(&["embeddings.position_embeddings".into(), "pos_embed".into()]).ok_or_else(|| {
            invalid("DINOv2 weights", "missing tensor `embeddings.position_embeddings` (official `pos_embed`)")
        })?;
        let positions = pos_t.dims().get(1).copied().unwrap_or(0);
        let grid = ((positions.saturating_sub(1)) as f64).sqrt().round() as usize;
        if grid == 0 || grid * grid + 1 != positions || pos_t.dims() != [1, positions, dim] {
            return Err(invalid(
                "DINOv2 weights",
                format!("position embeddings of shape {:?} are not (1, 1 + G², {dim})", pos_t.dims()),
            ));
        }
        let pos: Vec<f32> = pos_t.to_dtype(DType::F32).ctx()?.flatten_all().ctx()?.to_vec1().ctx()?;
        let pw = weights.get(
            "embeddings.patch_embeddings.projection.weight",
            "patch_embed.proj.weight",
            &[dim, 3, PATCH, PATCH],
        )?;
        let patch = Linear {
            w_t: pw.reshape((dim, 3 * PATCH * PATCH)).ctx()?.t().ctx()?.contiguous().ctx()?,
            b: weights.get("embeddings.patch_embeddings.projection.bias", "patch_embed.proj.bias", &[dim])?,
        };
        let registers = match weights.find(&["embeddings.register_tokens".into(), "register_tokens".into()]) {
            Some(t) => {
                let r = t.dims().get(1).copied().unwrap_or(0);
                Some(
                    weights
                        .get("embeddings.register_tokens", "register_tokens", &[1, r, dim])?
                        .reshape((r, dim))
                        .ctx()?,
                )
            }
            None => None,
        };
        let mut blocks = vec![];
        loop {
            let i = blocks.len();
            let hf = format!("encoder.layer.{i}");
            let off = format!("blocks.{i}");
            if weights.find(&[format!("{hf}.norm1.weight"), format!("{off}.norm1.weight")]).is_none() {
                break;
            }
            let hidden = weights
                .find(&[format!("{hf}.mlp.fc1.weight"), format!("{off}.mlp.fc1.weight")])
                .map_or(4 * dim, |t| t.dims()[0]);
            blocks.push(Block {
                norm1: weights.norm(&format!("{hf}.norm1"), &format!("{off}.norm1"), dim)?,
                qkv: weights.qkv(i, dim)?,
                proj: weights.linear(&format!("{hf}.attention.output.dense"), &format!("{off}.attn.proj"), dim, dim)?,
                ls1: weights.get(&format!("{hf}.layer_scale1.lambda1"), &format!("{off}.ls1.gamma"), &[dim])?,
                norm2: weights.norm(&format!("{hf}.norm2"), &format!("{off}.norm2"), dim)?,
                fc1: weights.linear(&format!("{hf}.mlp.fc1"), &format!("{off}.mlp.fc1"), hidden, dim)?,
                fc2: weights.linear(&format!("{hf}.mlp.fc2"), &format!("{off}.mlp.fc2"), dim, hidden)?,
                ls2: weights.get(&format!("{hf}.layer_scale2.lambda1"), &format!("{off}.ls2.gamma"), &[dim])?,
            });
        }
        if blocks.is_empty() {
            return Err(invalid("DINOv2 weights", "no transformer block (`encoder.layer.0.*` or `blocks.0.*`)"));
        }
        if let Some(b) = config.block {
            if b >= blocks.len() {
                return Err(invalid(
                    "dinov2.block",
                    format!("block {b} does not exist; the model has {}", blocks.len()),
                ));
            }
        }
        let norm = weights.norm("layernorm", "norm", dim)?;
        let int8 = match config.precision {
            Precision::F32 => None,
            Precision::Int8 => Some(int8_isa().ok_or_else(|| {
                invalid(
                    "dinov2.precision",
                    "int8 needs AVX2 (AVX-512 VNNI or AVX-VNNI for full speed) and this CPU has none of them (or SALON_SIMD turned them off); use f32",
                )
            })?),
        };
        let layer = |l: &Linear| -> Result<Layer> {
            let dense = l.dense()?;
            Ok(match int8.and_then(|isa| Int8Dense::new(&dense.w, &dense.b, dense.inp, dense.out, isa)) {
                Some(q) => Layer::Int8(q),
                None => Layer::Float(dense),
            })
        };
        let cpu = if device.is_cpu() {
            Some(CpuModel {
                settings: VitSettings {
                    dim,
                    heads,
                    layer_norm_eps: config.layer_norm_eps as f32,
                    attention_query_block: config.attention_query_block,
                },
                patch: patch.dense()?,
                cls: flat(&cls)?,
                registers: match &registers {
                    Some(r) => flat(r)?,
                    None => vec![],
                },
                blocks: blocks
                    .iter()
                    .map(|b| {
                        Ok(VitBlock {
                            norm1: b.norm1.arrays()?,
                            qkv: layer(&b.qkv)?,
                            proj: layer(&b.proj)?,
                            ls1: flat(&b.ls1)?,
                            norm2: b.norm2.arrays()?,
                            fc1: layer(&b.fc1)?,
                            fc2: layer(&b.fc2)?,
                            ls2: flat(&b.ls2)?,
                        })
                    })
                    .collect::<Result<_>>()?,
                norm: norm.arrays()?,
                positions: Mutex::new(None),
                scratch: Mutex::new(None),
            })
        } else {
            None
        };
        Ok(Dinov2 { config, device, dim, heads, patch, cls, pos, grid, registers, blocks, norm, cpu })
    }

    /// A randomly initialised model (Hugging Face layout): ViT-S/14 is `(384, 12, 6)`, ViT-B/14
    /// `(768, 12, 12)`. For benchmarks and tests; the position table is the 37 × 37 of 518-pixel training.
    pub fn random(
        dim: usize,
        depth: usize,
        heads: usize,
        registers: usize,
        config: Dinov2Config,
        seed: u64,
    ) -> Result<Dinov2> {
        let device = Device::Cpu;
        let mut rng = salon_core::rng::SeededRng::new(seed);
        let mut map = HashMap::new();
        let mut put = |name: String, shape: Vec<usize>, scale: f64| -> Result<()> {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = (0..n).map(|_| (scale * rng.normal()) as f32).collect();
            map.insert(name, Tensor::from_vec(data, shape, &device).ctx()?);
            Ok(())
        };
        let w = 1.0 / (dim as f64).sqrt();
        put("embeddings.cls_token".into(), vec![1, 1, dim], 0.02)?;
        put("embeddings.position_embeddings".into(), vec![1, 1 + 37 * 37, dim], 0.02)?;
        put("embeddings.patch_embeddings.projection.weight".into(), vec![dim, 3, PATCH, PATCH], 0.05)?;
        put("embeddings.patch_embeddings.projection.bias".into(), vec![dim], 0.01)?;
        if registers > 0 {
            put("embeddings.register_tokens".into(), vec![1, registers, dim], 0.02)?;
        }
        for i in 0..depth {
            let l = format!("encoder.layer.{i}");
            for n in ["norm1", "norm2"] {
                put(format!("{l}.{n}.weight"), vec![dim], 0.1)?;
                put(format!("{l}.{n}.bias"), vec![dim], 0.01)?;
            }
            for p in ["query", "key", "value"] {
                put(format!("{l}.attention.attention.{p}.weight"), vec![dim, dim], w)?;
                put(format!("{l}.attention.attention.{p}.bias"), vec![dim], 0.01)?;
            }
            put(format!("{l}.attention.output.dense.weight"), vec![dim, dim], w)?;
            put(format!("{l}.attention.output.dense.bias"), vec![dim], 0.01)?;
            put(format!("{l}.layer_scale1.lambda1"), vec![dim], 0.1)?;
            put(format!("{l}.layer_scale2.lambda1"), vec![dim], 0.1)?;
            put(format!("{l}.mlp.fc1.weight"), vec![4 * dim, dim], w)?;
            put(format!("{l}.mlp.fc1.bias"), vec![4 * dim], 0.01)?;
            put(format!("{l}.mlp.fc2.weight"), vec![dim, 4 * dim], 0.5 * w)?;
            put(format!("{l}.mlp.fc2.bias"), vec![dim], 0.01)?;
        }
        put("layernorm.weight".into(), vec![dim], 0.1)?;
        put("layernorm.bias".into(), vec![dim], 0.01)?;
        Dinov2::from_tensors(map, Dinov2Config { num_heads: Some(heads), ..config }, device)
    }

    pub fn dim(&self) -> usize {
        self.dim
    }
    pub fn depth(&self) -> usize {
        self.blocks.len()
    }
    pub fn register_count(&self) -> usize {
        self.registers.as_ref().map_or(0, |r| r.dims()[0])
    }

    fn layer_norm(&self, x: &Tensor, n: &Norm) -> Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1).ctx()?;
        let centred = x.broadcast_sub(&mean).ctx()?;
        let var = centred.sqr().ctx()?.mean_keepdim(D::Minus1).ctx()?;
        let y = centred.broadcast_div(&(var + self.config.layer_norm_eps).ctx()?.sqrt().ctx()?).ctx()?;
        y.broadcast_mul(&n.w).ctx()?.broadcast_add(&n.b).ctx()
    }

    fn attention(&self, x: &Tensor, b: &Block) -> Result<Tensor> {
        let t = x.dims()[0];
        let hd = self.dim / self.heads;
        let qkv = b.qkv.forward(x)?.reshape((t, 3, self.heads, hd)).ctx()?.permute((1, 2, 0, 3)).ctx()?;
        let q = qkv.get(0).ctx()?.contiguous().ctx()?;
        let k = qkv.get(1).ctx()?.contiguous().ctx()?;
        let v = qkv.get(2).ctx()?.contiguous().ctx()?;
        let scores =
            (q.matmul(&k.transpose(1, 2).ctx()?.contiguous().ctx()?).ctx()? * (1.0 / (hd as f64).sqrt())).ctx()?;
        let max = scores.max_keepdim(D::Minus1).ctx()?;
        let e = scores.broadcast_sub(&max).ctx()?.exp().ctx()?;
        let p = e.broadcast_div(&e.sum_keepdim(D::Minus1).ctx()?).ctx()?;
        let out = p.matmul(&v).ctx()?.transpose(0, 1).ctx()?.contiguous().ctx()?.reshape((t, self.dim)).ctx()?;
        b.proj.forward(&out)
    }

    /// The patch grid (rows, columns) of a `(3, H, W)` pixel tensor, or why it does not fit.
    fn grid_of(pixels: &Tensor) -> Result<(usize, usize)> {
        let dims = pixels.dims();
        if dims.len() != 3
            || dims[0] != 3
            || !dims[1].is_multiple_of(PATCH)
            || !dims[2].is_multiple_of(PATCH)
            || dims[1] == 0
            || dims[2] == 0
        {
            return Err(invalid(
                "DINOv2 input",
                format!("pixels of shape {dims:?}; need (3, H, W) with H and W multiples of 14"),
            ));
        }
        Ok((dims[1] / PATCH, dims[2] / PATCH))
    }

    /// The position table for an `h × w` patch grid: `(1 + h · w, dim)`, CLS first.
    fn positions(&self, h: usize, w: usize) -> Vec<f32> {
        if h == self.grid && w == self.grid {
            return self.pos.clone();
        }
        let mut p = self.pos[..self.dim].to_vec();
        // The registers models resize with antialiasing (as their reference code does).
        p.extend(resize_bicubic(&self.pos[self.dim..], self.grid, self.dim, h, w, self.registers.is_some()));
        p
    }

    /// The token embeddings of a `(3, H, W)` pixel tensor: [CLS, registers…, patches…] with positions.
    fn embed(&self, pixels: &Tensor) -> Result<(Tensor, usize, usize)> {
        let (h, w) = Self::grid_of(pixels)?;
        let patches = pixels
            .reshape((3, h, PATCH, w, PATCH))
            .ctx()?
            .permute((1, 3, 0, 2, 4))
            .ctx()?
            .contiguous()
            .ctx()?
            .reshape((h * w, 3 * PATCH * PATCH))
            .ctx()?;
        let emb = self.patch.forward(&patches)?;
        let tokens = Tensor::cat(&[&self.cls, &emb], 0).ctx()?;
        let pos = Tensor::from_vec(self.positions(h, w), (1 + h * w, self.dim), &self.device).ctx()?;
        let mut tokens = (tokens + pos).ctx()?;
        if let Some(r) = &self.registers {
            let rest = tokens.narrow(0, 1, h * w).ctx()?;
            tokens = Tensor::cat(&[&tokens.narrow(0, 0, 1).ctx()?, r, &rest], 0).ctx()?;
        }
        Ok((tokens, h, w))
    }

    /// The CPU model's token embeddings (as [`Dinov2::embed`]) as a `tokens × dim` array.
    fn cpu_embed(&self, cpu: &CpuModel, pixels: &Tensor) -> Result<(Vec<f32>, usize, usize)> {
        let (h, w) = Self::grid_of(pixels)?;
        let dim = self.dim;
        let positions = {
            let mut cached = cpu.positions.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
            match &*cached {
                Some((grid, table)) if *grid == (h, w) => table.clone(),
                _ => {
                    let table = Arc::new(self.positions(h, w));
                    *cached = Some(((h, w), table.clone()));
                    table
                }
            }
        };
        let rows = patch_rows(&flat(pixels)?, h * PATCH, w * PATCH, PATCH);
        let registers = cpu.registers.len() / dim;
        let mut x = vec![0.0f32; (1 + registers + h * w) * dim];
        for (o, (&c, &p)) in x[..dim].iter_mut().zip(cpu.cls.iter().zip(&positions[..dim])) {
            *o = c + p;
        }
        x[dim..(1 + registers) * dim].copy_from_slice(&cpu.registers);
        let patches = &mut x[(1 + registers) * dim..];
        cpu.patch.apply(&rows, h * w, patches, rayon::current_num_threads());
        for (o, &p) in patches.iter_mut().zip(&positions[dim..]) {
            *o += p;
        }
        Ok((x, h, w))
    }

    fn tensor(&self, data: Vec<f32>, rows: usize) -> Result<Tensor> {
        Tensor::from_vec(data, (rows, self.dim), &self.device).ctx()
    }

    /// Every hidden state (embeddings, then each block's output) and the final normed output,
    /// each `(tokens, dim)`, plus the value facet of every block.
    pub fn trace(&self, pixels: &Tensor) -> Result<(Vec<Tensor>, Tensor, Vec<Tensor>)> {
        if let Some(cpu) = &self.cpu {
            let (mut x, _, _) = self.cpu_embed(cpu, pixels)?;
            let tokens = x.len() / self.dim;
            let mut scratch = cpu.take_scratch(tokens, self.dim);
            let mut states = vec![self.tensor(x.clone(), tokens)?];
            let mut values = vec![];
            for b in &cpu.blocks {
                cpu.settings.block(b, &mut x, tokens, &mut scratch);
                values.push(self.tensor(scratch.values(self.dim), tokens)?);
                states.push(self.tensor(x.clone(), tokens)?);
            }
            let last = cpu.final_norm(&x);
            cpu.keep_scratch(scratch);
            return Ok((states, self.tensor(last, tokens)?, values));
        }
        let (mut x, _, _) = self.embed(pixels)?;
        let mut states = vec![x.clone()];
        let mut values = vec![];
        for b in &self.blocks {
            let n = self.layer_norm(&x, &b.norm1)?;
            values.push(b.qkv.forward(&n)?.narrow(1, 2 * self.dim, self.dim).ctx()?);
            x = (&x + self.attention(&n, b)?.broadcast_mul(&b.ls1).ctx()?).ctx()?;
            let n2 = self.layer_norm(&x, &b.norm2)?;
            let mlp = b.fc2.forward(&b.fc1.forward(&n2)?.gelu_erf().ctx()?)?;
            x = (&x + mlp.broadcast_mul(&b.ls2).ctx()?).ctx()?;
            states.push(x.clone());
        }
        let last = self.layer_norm(&x, &self.norm)?;
        Ok((states, last, values))
    }

    /// The configured block's facet for the patch tokens on the CPU: `(h · w) × dim` row-major.
    fn cpu_patch_tokens(&self, cpu: &CpuModel, pixels: &Tensor) -> Result<(Vec<f32>, usize, usize)> {
        let (mut x, h, w) = self.cpu_embed(cpu, pixels)?;
        let dim = self.dim;
        let tokens = x.len() / dim;
        let mut scratch = cpu.take_scratch(tokens, dim);
        let last = cpu.blocks.len() - 1;
        let target = self.config.block.unwrap_or(last);
        for (i, b) in cpu.blocks.iter().enumerate().take(target + 1) {
            if i == target && self.config.facet == Facet::Value {
                x = cpu.settings.values(b, &x, tokens, &mut scratch);
                break;
            }
            cpu.settings.block(b, &mut x, tokens, &mut scratch);
            if i == last && self.config.facet == Facet::Output && self.config.final_norm {
                x = cpu.final_norm(&x);
            }
        }
        cpu.keep_scratch(scratch);
        let skip = tokens - h * w;
        x.drain(..skip * dim);
        Ok((x, h, w))
    }

    /// The configured block's facet for the patch tokens: `(h · w, dim)` with the grid size.
    pub fn patch_tokens(&self, pixels: &Tensor) -> Result<(Tensor, usize, usize)> {
        if let Some(cpu) = &self.cpu {
            let (x, h, w) = self.cpu_patch_tokens(cpu, pixels)?;
            return Ok((self.tensor(x, h * w)?, h, w));
        }
        let (mut x, h, w) = self.embed(pixels)?;
        let last = self.blocks.len() - 1;
        let target = self.config.block.unwrap_or(last);
        for (i, b) in self.blocks.iter().enumerate().take(target + 1) {
            let n = self.layer_norm(&x, &b.norm1)?;
            if i == target && self.config.facet == Facet::Value {
                x = b.qkv.forward(&n)?.narrow(1, 2 * self.dim, self.dim).ctx()?;
                break;
            }
            x = (&x + self.attention(&n, b)?.broadcast_mul(&b.ls1).ctx()?).ctx()?;
            let n2 = self.layer_norm(&x, &b.norm2)?;
            let mlp = b.fc2.forward(&b.fc1.forward(&n2)?.gelu_erf().ctx()?)?;
            x = (&x + mlp.broadcast_mul(&b.ls2).ctx()?).ctx()?;
            if i == last && self.config.facet == Facet::Output && self.config.final_norm {
                x = self.layer_norm(&x, &self.norm)?;
            }
        }
        let skip = 1 + self.register_count();
        Ok((x.narrow(0, skip, h * w).ctx()?, h, w))
    }

    /// The same model run by candle's graph on the CPU (for benchmarks and cross-checks; slower).
    pub fn with_candle_graph(mut self) -> Dinov2 {
        self.cpu = None;
        self
    }

    /// The image resized (bilinear, half-pixel centres) to the configured input, in [0, 1],
    /// optionally ImageNet-normalised, as a `(3, H, W)` tensor.
    pub fn preprocess(&self, image: &RgbImage) -> Result<Tensor> {
        let (ow, oh) = (self.config.input_width, self.config.input_height);
        let (iw, ih) = (image.width, image.height);
        const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
        const STD: [f32; 3] = [0.229, 0.224, 0.225];
        let mut data = vec![0.0f32; 3 * oh * ow];
        let tap = |o: usize, i: usize, n: usize| -> (usize, usize, f32) {
            let s = ((o as f64 + 0.5) * i as f64 / n as f64 - 0.5).max(0.0);
            let a = (s.floor() as usize).min(i - 1);
            (a, (a + 1).min(i - 1), (s - a as f64) as f32)
        };
        for y in 0..oh {
            let (y0, y1, fy) = tap(y, ih, oh);
            for x in 0..ow {
                let (x0, x1, fx) = tap(x, iw, ow);
                for c in 0..3 {
                    let p = |xx: usize, yy: usize| image.rgb[(yy * iw + xx) * 3 + c] as f32 / 255.0;
                    let v = (p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx) * (1.0 - fy)
                        + (p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx) * fy;
                    data[c * oh * ow + y * ow + x] =
                        if self.config.imagenet_normalisation { (v - MEAN[c]) / STD[c] } else { v };
                }
            }
        }
        Tensor::from_vec(data, (3, oh, ow), &self.device).ctx()
    }
}

impl Backbone for Dinov2 {
    fn id(&self) -> String {
        let c = &self.config;
        format!(
            "dinov2 weights={} dim={} depth={} registers={} input={}x{} imagenet={} block={} facet={:?} final_norm={} l2={}",
            c.weights.file_name().map_or(String::new(), |f| f.to_string_lossy().into_owned()),
            self.dim,
            self.blocks.len(),
            self.register_count(),
            c.input_width,
            c.input_height,
            c.imagenet_normalisation,
            c.block.map_or("last".to_string(), |b| b.to_string()),
            c.facet,
            c.final_norm,
            c.l2_normalise
        )
    }

    fn channels(&self) -> usize {
        self.dim
    }

    fn features(&self, image: &RgbImage) -> Result<FeatureImage> {
        let pixels = self.preprocess(image)?;
        let (mut rows, h, w) = match &self.cpu {
            Some(cpu) => self.cpu_patch_tokens(cpu, &pixels)?,
            None => {
                let (tokens, h, w) = self.patch_tokens(&pixels)?;
                (flat(&tokens)?, h, w)
            }
        };
        if self.config.l2_normalise {
            for r in rows.chunks_exact_mut(self.dim) {
                let n = r.iter().map(|v| v * v).sum::<f32>().sqrt();
                if n > 0.0 {
                    r.iter_mut().for_each(|v| *v /= n);
                }
            }
        }
        let mut data = vec![0.0f32; self.dim * h * w];
        for (i, r) in rows.chunks_exact(self.dim).enumerate() {
            for (c, &v) in r.iter().enumerate() {
                data[c * h * w + i] = v;
            }
        }
        Ok(FeatureImage {
            channels: self.dim,
            height: h,
            width: w,
            stride: [image.width as f64 / w as f64, image.height as f64 / h as f64],
            data,
        })
    }
}

/// Downloads a model's safetensors from the Hugging Face hub (needs the network) and returns its local path.
#[cfg(feature = "hub")]
pub fn download(model_id: &str) -> Result<PathBuf> {
    let api = hf_hub::api::sync::Api::new().map_err(|e| invalid("hub", e.to_string()))?;
    api.model(model_id.to_string()).get("model.safetensors").map_err(|e| invalid("hub", format!("{model_id}: {e}")))
}
